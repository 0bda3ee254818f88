"""Sensor faults (stuck, dropout, bias, recovery) on the readings of a real braking run, in any
chunking, and the node's encoder leaving out a sensor in dropout."""
from __future__ import annotations

import numpy as np
import pytest

from crane_brake_sim.model.actions import SensorFault
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.recording.cdr import SensorEncoder
from crane_brake_sim.sensors import SensorSet

RATE = 1000.0
T_FAULT = 0.3005     # between samples: the fault acts from the sample at 0.301 s
T_CLEAR = 0.6


@pytest.fixture(scope="module")
def run():
    cfg = load_config(overrides={"motor_speed_rpm": -712.0, "rope_length_m": 20.0,
                                 "simulation.pre_stop_s": 0.2})
    return cfg, simulate(cfg, duration_s=1.0, sample_rate_hz=RATE).telemetry


def _measure(cfg, tel, faults, chunks=(len,)):
    sensors = SensorSet(cfg, RATE)
    for t, fault in faults:
        sensors.apply(fault, t)
    n = len(tel)
    edges = sorted({0, n, *[c for c in chunks if isinstance(c, int)]})
    parts = [sensors.measure(tel, a, b) for a, b in zip(edges[:-1], edges[1:])]
    return {name: np.concatenate([getattr(p, name) for p in parts])
            for name in ("time_s", "motor_angle_rad", "motor_speed_rad_s", "drum_angle_rad",
                         "drum_speed_rad_s", "load_cell_N", "hook_position_m")}


def test_stuck_holds_the_last_reading_then_recovers(run):
    cfg, tel = run
    healthy = _measure(cfg, tel, [])
    faulty = _measure(cfg, tel, [(T_FAULT, SensorFault("motor_encoder", "stuck")),
                                 (T_CLEAR, SensorFault("motor_encoder", "none"))])
    t = healthy["time_s"]
    before, during, after = t < T_FAULT, (t >= T_FAULT) & (t < T_CLEAR), t >= T_CLEAR
    k_last = int(np.flatnonzero(before)[-1])
    for key in ("motor_angle_rad", "motor_speed_rad_s"):
        assert np.array_equal(faulty[key][before], healthy[key][before])
        assert np.all(faulty[key][during] == healthy[key][k_last])
        assert np.array_equal(faulty[key][after], healthy[key][after])
    # the true speed changes a lot meanwhile (the brakes act): the fault is visible
    assert np.ptp(healthy["motor_speed_rad_s"][during]) > 10
    # the other sensors are untouched
    assert np.array_equal(faulty["load_cell_N"], healthy["load_cell_N"])


def test_dropout_gives_no_reading_and_no_message(run):
    cfg, tel = run
    faulty = _measure(cfg, tel, [(T_FAULT, SensorFault("load_cell", "dropout"))])
    t = faulty["time_s"]
    assert np.all(np.isnan(faulty["load_cell_N"][t >= T_FAULT]))
    assert np.all(np.isfinite(faulty["load_cell_N"][t < T_FAULT]))
    sensors = SensorSet(cfg, RATE)
    sensors.apply(SensorFault("load_cell", "dropout"), T_FAULT)
    encoded = SensorEncoder().encode_block(sensors.measure(tel), 0)
    load = [datas[2] for _, datas in encoded]
    n_before = int(np.sum(t < T_FAULT))
    assert all(d is not None for d in load[:n_before])
    assert all(d is None for d in load[n_before:])
    assert all(datas[0] is not None for _, datas in encoded)   # the encoders still publish


def test_bias_offsets_the_reading_and_drifts_the_encoder_angle(run):
    cfg, tel = run
    healthy = _measure(cfg, tel, [])
    faulty = _measure(cfg, tel, [(T_FAULT, SensorFault("drum_encoder", "bias", 0.5)),
                                 (T_FAULT, SensorFault("hook_position", "bias", -0.25))])
    t = healthy["time_s"]
    on = t >= T_FAULT
    assert np.allclose(faulty["drum_speed_rad_s"][on] - healthy["drum_speed_rad_s"][on], 0.5)
    assert np.allclose(faulty["drum_angle_rad"][on] - healthy["drum_angle_rad"][on],
                       0.5 * (t[on] - T_FAULT))
    assert np.allclose(faulty["hook_position_m"][on] - healthy["hook_position_m"][on], -0.25)
    assert np.array_equal(faulty["hook_position_m"][~on], healthy["hook_position_m"][~on])


def test_faults_give_the_same_readings_in_any_chunking(run):
    cfg, tel = run
    faults = [(T_FAULT, SensorFault("motor_encoder", "stuck")),
              (0.45, SensorFault("load_cell", "dropout")),
              (0.5, SensorFault("motor_encoder", "bias", 2.0)),
              (T_CLEAR, SensorFault("load_cell", "none"))]
    whole = _measure(cfg, tel, faults)
    # chunk edges on, just before and just after the fault instants
    chunked = _measure(cfg, tel, faults, chunks=(1, 300, 301, 302, 450, 451, 599, 600, 777))
    for key, values in whole.items():
        assert np.array_equal(values, chunked[key], equal_nan=True), key


@pytest.mark.parametrize("fault, message", [
    (SensorFault("gyro", "stuck"), "sensor 'gyro' is not a sensor"),
    (SensorFault("load_cell", "frozen"), "mode 'frozen'"),
    (SensorFault("load_cell", "bias", float("nan")), "must be finite"),
])
def test_bad_sensor_faults_are_refused(run, fault, message):
    cfg, _ = run
    with pytest.raises(ValueError, match=message):
        SensorSet(cfg, RATE).apply(fault, 0.0)
