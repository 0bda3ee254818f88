"""The sensors against the model's own telemetry: what each reading must be, and that a run
measured in any chunks gives the same readings."""
from __future__ import annotations

import math

import numpy as np
import pytest

from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.sensors import SensorSet
from crane_brake_sim.sensors.conditioning import ChainSettings, MeasurementChain
from crane_brake_sim.sensors.encoder import Encoder, EncoderSettings

RATE = 1000.0
IDEAL = {"sensors.motor_encoder.counts_per_rev": 0, "sensors.motor_encoder.speed_window_s": 0.0,
         "sensors.drum_encoder.counts_per_rev": 0, "sensors.drum_encoder.speed_window_s": 0.0,
         "sensors.load_cell.resolution_N": 0.0, "sensors.load_cell.noise_N": 0.0,
         "sensors.load_cell.lag_s": 0.0, "sensors.hook_position.resolution_m": 0.0}


@pytest.fixture(scope="module")
def lowering():
    """Scenario B-like: lowering the rated load, stopped at 0.2 s, 2 s in all."""
    cfg = load_config(overrides={"motor_speed_rpm": -712.0, "rope_length_m": 20.0,
                                 "simulation.pre_stop_s": 0.2})
    return cfg, simulate(cfg, duration_s=1.8, sample_rate_hz=RATE).telemetry


def test_ideal_sensors_read_the_true_values(lowering):
    cfg, tel = lowering
    m = SensorSet(cfg.with_overrides(IDEAL), RATE).measure(tel)
    j2, j5 = list(tel.body_names).index("J2"), list(tel.body_names).index("J5")
    assert np.array_equal(m.motor_angle_rad, tel.body_angle_rad[:, j2])
    assert np.array_equal(m.drum_speed_rad_s, tel.body_speed_rad_s[:, j5])
    assert np.array_equal(m.load_cell_N, tel.rope_force_N)
    assert np.array_equal(m.hook_position_m, tel.hook_position_m)


def test_encoder_speed_is_the_window_mean_to_one_count(lowering):
    cfg, tel = lowering
    sensors = SensorSet(cfg, RATE)
    m = sensors.measure(tel)
    j2 = list(tel.body_names).index("J2")
    theta = tel.body_angle_rad[:, j2]
    w = int(round(cfg.values["sensors.motor_encoder.speed_window_s"] * RATE))
    true_mean = (theta[w:] - theta[:-w]) / (w / RATE)
    quantum = sensors.speed_resolution_rad_s[0]
    assert quantum == pytest.approx(2 * math.pi / 2048 / 0.01)
    err = np.abs(m.motor_speed_rad_s[w:] - true_mean)
    assert err.max() <= quantum * (1 + 1e-9), f"{err.max() / quantum:.3f} counts"
    # the angle is whole counts, never ahead of the true angle
    counts = m.motor_angle_rad / (2 * math.pi / 2048)
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(m.motor_angle_rad <= theta + 1e-9)
    assert np.all(theta - m.motor_angle_rad < 2 * math.pi / 2048 + 1e-9)
    # it sees the braking: lowering (negative) before, at rest once held
    assert m.motor_speed_rad_s[150] < -70 and abs(m.motor_speed_rad_s[-1]) <= quantum * (1 + 1e-9)


def test_any_chunks_give_the_same_readings(lowering):
    cfg, tel = lowering
    whole = SensorSet(cfg, RATE).measure(tel)
    pieces = SensorSet(cfg, RATE)
    parts = [pieces.measure(tel, k, min(k + n, len(tel)))
             for k, n in zip(range(0, len(tel), 7), [7] * len(tel))]
    for name in ("motor_speed_rad_s", "drum_angle_rad", "load_cell_N", "hook_position_m"):
        assert np.array_equal(np.concatenate([getattr(p, name) for p in parts]),
                              getattr(whole, name)), name


def test_noise_is_seeded_and_has_its_standard_deviation(lowering):
    cfg, tel = lowering
    a = SensorSet(cfg, RATE).measure(tel).load_cell_N
    b = SensorSet(cfg, RATE).measure(tel).load_cell_N
    c = SensorSet(cfg.with_overrides({"sensors.seed": 2}), RATE).measure(tel).load_cell_N
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    chain = MeasurementChain(ChainSettings(noise=100.0), RATE, np.random.default_rng(0))
    y = chain.apply(np.full(20000, 5.0))
    assert abs(np.std(y) - 100.0) < 5 * 100.0 / math.sqrt(2 * 20000)
    assert abs(np.mean(y) - 5.0) < 5 * 100.0 / math.sqrt(20000)


def test_lag_delay_and_resolution_do_what_they_say():
    rng = np.random.default_rng(0)
    step = np.r_[np.zeros(10), np.ones(200)]
    lag = MeasurementChain(ChainSettings(lag_s=0.02), RATE, rng).apply(step)
    # first order, time constant 20 ms: 1 - 1/e of the step after 20 samples
    assert lag[10 + 20] == pytest.approx(1 - math.exp(-21 / 20), rel=1e-12)
    assert np.all(np.diff(lag) >= 0) and lag[-1] < 1
    delayed = MeasurementChain(ChainSettings(delay_s=0.005), RATE, rng)
    out = np.concatenate([delayed.apply(step[:13]), delayed.apply(step[13:])])
    assert np.array_equal(out[5:], step[:-5]) and np.all(out[:5] == step[0])
    q = MeasurementChain(ChainSettings(resolution=10.0), RATE, rng).apply(
        np.linspace(-100, 100, 1001))
    assert np.all(np.abs(q - np.linspace(-100, 100, 1001)) <= 5.0 + 1e-9)
    assert np.allclose(q / 10.0, np.round(q / 10.0))


def test_steady_motion_before_the_run_fills_the_first_window():
    enc = Encoder(EncoderSettings(counts_per_rev=1024, speed_window_s=0.01), RATE)
    t = np.arange(50) / RATE
    speed = np.full(50, 10.0)
    _, est = enc.apply(10.0 * t, speed)
    assert np.all(np.abs(est - 10.0) <= enc.speed_resolution_rad_s)


def test_sensor_messages_encode_as_rclpy_does(lowering):
    """The node's and the CLI's sensor CDR decodes to the messages ros/messages.py builds."""
    pytest.importorskip("rclpy")
    from rclpy.serialization import deserialize_message, serialize_message

    from crane_brake_sim.recording.cdr import SensorEncoder
    from crane_brake_sim.ros import messages as M

    cfg, tel = lowering
    m = SensorSet(cfg, RATE).measure(tel, 0, 300)
    enc = SensorEncoder()
    origin = 1_700_000_000_000_000_000
    for k, (ns, datas) in enumerate(enc.encode_block(m, origin)):
        msgs = M.sensor_messages(m, k, ns)
        for topic, data in zip(M.SENSOR_TOPICS, datas):
            assert deserialize_message(data, type(msgs[topic])) == msgs[topic], (topic, k)
            ref = serialize_message(msgs[topic])
            assert all(a == b for i, (a, b) in enumerate(zip(ref, data))
                       if i not in enc.pad[topic]), (topic, k)


def test_the_lag_of_a_few_samples_is_lfilters_bit_for_bit():
    """The node's ticks (one sample) take the lag's recursion in Python; a block of any
    length gives the same bits through lfilter, as one block or in pieces of 1 to 3."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=600) * 10.0 ** rng.integers(-3, 5, size=600)
    for lag_s in (0.0005, 0.02, 1.0):
        whole = MeasurementChain(ChainSettings(lag_s=lag_s), RATE, rng).apply(x)
        chain = MeasurementChain(ChainSettings(lag_s=lag_s), RATE, rng)
        cuts = np.cumsum(rng.integers(1, 4, size=600))
        pieces = [chain.apply(p) for p in np.split(x, cuts[cuts < x.size]) if p.size]
        assert np.array_equal(np.concatenate(pieces), whole), lag_s


@pytest.mark.parametrize("settings", [
    ChainSettings(lag_s=0.02, noise=3.0, resolution=0.5, delay_s=0.003),
    ChainSettings(noise=0.2, resolution=1.0),   # zeros of either sign from the rounding
    ChainSettings(resolution=0.25, delay_s=0.001),
])
def test_a_chain_in_ticks_gives_the_bits_of_one_block(settings):
    """Blocks of up to 8 samples (the node's ticks) are conditioned on Python floats; any
    cut of a signal gives the same bytes as the whole through numpy (lfilter, np.round),
    the sign of a rounded zero included, and the same noise draws."""
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(size=300) * 10.0 ** rng.integers(-3, 3, size=300),
                        np.linspace(-0.6, 0.6, 97), [0.0, -0.0, 0.25, -0.25, 0.125, -0.125]])
    whole = MeasurementChain(settings, RATE, np.random.default_rng(9)).apply(x)
    chain = MeasurementChain(settings, RATE, np.random.default_rng(9))
    cuts = np.cumsum(rng.integers(1, 9, size=x.size))
    pieces = [chain.apply(p) for p in np.split(x, cuts[cuts < x.size]) if p.size]
    assert np.concatenate(pieces).tobytes() == whole.tobytes()
    zeros = whole == 0.0
    assert (zeros & np.signbit(whole)).any() and (zeros & ~np.signbit(whole)).any()
