"""The gateway core without a server: outputs, ownership, watchdog, input image, contacts."""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewayError, GatewaySettings
from crane_brake_sim.fieldbus.io_map import io_map
from crane_brake_sim.model.actions import BrakeRelease, SpeedCommand
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.runtime.commands import ApplyAction, EmergencyStop
from crane_brake_sim.runtime.run import prepare_run

BRAKES = ("brake4", "brake6")


class Bench:
    """A gateway whose commands land in a list, on a clock the test sets."""

    def __init__(self, owns="stop", watchdog_ms=100.0, feedback_ms=20.0):
        self.sent = []
        self.t_ns = 0
        self.resets = []
        self.gw = FieldbusGateway(
            io_map(BRAKES), BRAKES,
            GatewaySettings(owns=owns, watchdog_ms={"modbus": watchdog_ms},
                            feedback_delay_ms=feedback_ms),
            submit=self.sent.append, now_ns=lambda: self.t_ns,
            request_reset=lambda src: (self.resets.append(src) or (True, "ok")),
            log=logging.getLogger("test"), motor_speed_rpm=736.0)

    def write(self, **values):
        self.gw.write("modbus", "conn1", values)

    def stops(self):
        return [c.source for c in self.sent if isinstance(c, EmergencyStop)]

    def actions(self):
        return [c.action for c in self.sent if isinstance(c, ApplyAction)]


def test_nothing_acts_before_the_first_heartbeat_then_the_stop_channel_does():
    b = Bench()
    b.write(stop_channel=0, brake_1_release=0)
    assert b.sent == [] and not b.gw.armed
    b.write(heartbeat=1)                      # the take-over: the stop channel is 0
    assert b.stops() == ["modbus"] and b.gw.armed
    b.write(stop_channel=0, heartbeat=2)      # still 0: no second stop
    assert b.stops() == ["modbus"]


def test_a_healthy_controller_stops_on_a_falling_stop_channel_only():
    b = Bench()
    b.write(stop_channel=1, heartbeat=1)
    for hb in range(2, 6):
        b.t_ns += 10_000_000
        b.write(stop_channel=1, heartbeat=hb)
        b.gw.check_watchdog()
    assert b.sent == []
    b.write(stop_channel=0)
    assert b.stops() == ["modbus"]


def test_watchdog_trips_on_a_frozen_heartbeat_by_the_node_clock():
    b = Bench(watchdog_ms=50.0)
    b.write(stop_channel=1, heartbeat=7)
    b.t_ns = 50_000_000
    b.write(heartbeat=7)                      # written, not changed: does not feed it
    b.gw.check_watchdog()
    assert b.sent == []                       # exactly the limit: not yet
    b.t_ns = 50_000_001
    b.gw.check_watchdog()
    assert b.stops() == ["fieldbus_watchdog"] and not b.gw.armed
    assert b.gw.status()["fieldbus.watchdog_trips"] == 1
    b.t_ns += 10**9
    b.gw.check_watchdog()                     # released: no more trips
    assert b.stops() == ["fieldbus_watchdog"]
    b.write(heartbeat=8)                      # a new heartbeat takes the outputs again
    assert b.gw.armed


def test_watchdog_trips_when_the_controllers_connection_closes():
    b = Bench()
    b.write(stop_channel=1, heartbeat=1)
    b.gw.connection_closed("modbus", "other")   # an HMI, say: not the controller
    assert b.sent == []
    b.gw.connection_closed("modbus", "conn1")
    assert b.stops() == ["fieldbus_watchdog"]


def test_outputs_not_owned_keep_todays_behaviour():
    b = Bench(owns="stop")
    b.write(stop_channel=1, brake_1_release=0, drive_enable=0, speed_setpoint=-100.0,
            heartbeat=1)
    assert b.sent == []


def test_owned_brakes_and_drive_act_at_the_take_over_and_on_change():
    b = Bench(owns="stop,brakes,drive")
    b.write(stop_channel=1, brake_1_release=1, brake_2_release=0, drive_enable=1,
            speed_setpoint=736.0, heartbeat=1)
    assert b.actions() == [BrakeRelease("brake6", False)]   # the drive is at 736 rpm already
    b.write(speed_setpoint=-200.0)
    b.write(brake_2_release=1, brake_1_release=1)
    assert b.actions()[1:] == [SpeedCommand(-200.0), BrakeRelease("brake6", True)]
    b.write(drive_enable=0)
    assert b.stops() == ["fieldbus_drive_disabled"]


def test_bad_writes_are_refused_and_change_nothing():
    b = Bench(owns="stop,brakes,drive")
    b.write(stop_channel=1, drive_enable=1, speed_setpoint=736.0, brake_1_release=1,
            brake_2_release=1, heartbeat=1)
    with pytest.raises(GatewayError) as exc:
        b.write(speed_setpoint=3000.1, brake_1_release=0)
    assert exc.value.code == 3
    assert b.gw.outputs["brake_1_release"] and b.actions() == []
    with pytest.raises(GatewayError) as exc:
        b.gw.write("modbus", "conn1", {"brake_3_release": 1})
    assert exc.value.code == 2
    with pytest.raises(GatewayError) as exc:
        b.gw.write("modbus", "conn1", {"phase": 1})   # an input
    assert exc.value.code == 2
    assert b.gw.status()["fieldbus.refused_writes"] == 3


def test_reset_request_on_a_rising_edge_and_not_with_the_stop_channel_at_0():
    b = Bench()
    b.write(stop_channel=0, heartbeat=1)
    b.write(reset_request=1)
    b.write(reset_request=0, stop_channel=1)
    b.write(reset_request=1)
    b.write(reset_request=1)
    import time
    deadline = time.monotonic() + 30
    while not b.resets and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    assert b.resets == ["modbus"]


def _run(**overrides):
    config = load_config(overrides=overrides) if overrides else load_config()
    return prepare_run(config, 1, lambda c, s: None)


def _feed(gw, run, t_end, chunk=0.01, stop_at=None):
    """Advance the model in chunks, as the loop publishes; returns (time, image) per chunk."""
    out = []
    sim = run.sim
    while sim.time_s < t_end - 1e-12:
        t = min(sim.time_s + chunk, t_end)
        if stop_at is not None and t >= stop_at:
            t = stop_at
        tel = sim.advance_to(t)
        if stop_at is not None and t == stop_at:
            sim.trigger_emergency_stop(stop_at, source="test")
            stop_at = None
        if len(tel):
            gw.on_samples(run, tel, 0, len(tel), run.sensors.measure(tel))
            out.append((float(tel.time_s[-1]), dict(gw.inputs.raw)))
    return out


def test_input_image_follows_the_sensors():
    b = Bench()
    run = _run()
    images = _feed(b.gw, run, 0.2)
    t, raw = images[-1]
    assert raw["sample_index"] == round(t * run.config.publish_rate_hz)
    assert raw["sim_time"] == round(t * 1e3)
    assert raw["phase"] == 0 and raw["stop_latched"] == 0 and raw["stop_source"] == 0
    sig = {s.name: s for s in io_map(BRAKES)}
    rpm = run.config.motor_speed_rpm
    res_rpm = run.sensors.speed_resolution_rad_s[0] * 60 / (2 * math.pi)
    assert sig["motor_speed"].value_of(raw["motor_speed"]) == pytest.approx(rpm, abs=res_rpm)
    assert raw["motor_encoder_ok"] == raw["drum_encoder_ok"] == raw["load_cell_ok"] == 1
    cpr = run.config.values["sensors.motor_encoder.counts_per_rev"]
    twin = _run().sim.advance_to(t)      # the same model, not through the gateway
    j2 = list(twin.body_names).index("J2")
    assert abs(raw["motor_encoder_counts"] - twin.body_angle_rad[-1, j2] * cpr / (2 * math.pi)) <= 1
    assert raw["motor_encoder_counts"] == pytest.approx(rpm / 60 * t * cpr, rel=0.01)
    tel = twin
    weight = run.config.values["payload_mass_kg"] * 9.81
    assert raw["load_cell"] == pytest.approx(weight, rel=0.02)
    assert raw["hook_position"] == pytest.approx(float(tel.hook_position_m[-1]) * 1e3, abs=2)
    assert raw["brake_1_lifted"] == raw["brake_2_lifted"] == 1


@pytest.mark.parametrize("failed", [False, True])
def test_brake_feedback_contacts_drop_after_the_armature_and_the_switching_delay(failed):
    b = Bench(feedback_ms=20.0)
    run = _run(**({"brakes.brake6.failed": True} if failed else {}))
    images = _feed(b.gw, run, 0.45, chunk=0.001, stop_at=0.1)
    delay = run.config.brakes[0].delay_s
    period = 1.0 / run.config.publish_rate_hz
    for i in (1, 2):
        first = next(t for t, raw in images if not raw[f"brake_{i}_lifted"])
        # the armature drops at t_bs (the lining starts to act), the contact 20 ms later
        assert 0.1 + delay + 0.020 - 1e-9 <= first <= 0.1 + delay + 0.020 + 2 * period, i
    assert images[-1][1]["stop_latched"] == 1


def test_drive_enable_0_then_1_is_the_brake_failure_takeover_once_per_run():
    from crane_brake_sim.model.actions import DriveTakeover

    b = Bench(owns="stop,brakes,drive")
    b.write(stop_channel=1, brake_1_release=1, brake_2_release=1, drive_enable=1,
            speed_setpoint=736.0, heartbeat=1)
    b.write(drive_enable=0)
    assert b.stops() == ["fieldbus_drive_disabled"]
    b.write(drive_enable=1, speed_setpoint=-50.0)
    assert b.actions() == [DriveTakeover(), SpeedCommand(-50.0)]
    b.write(speed_setpoint=0.0)
    b.write(drive_enable=0)
    b.write(drive_enable=1)        # no second takeover in the run (nor a second stop)
    assert b.actions() == [DriveTakeover(), SpeedCommand(-50.0), SpeedCommand(0.0)]
    assert b.stops() == ["fieldbus_drive_disabled"]


@pytest.mark.parametrize("failed", [False, True])
def test_the_image_built_on_read_is_the_image_built_at_every_sample(failed):
    """The simulation thread only notes the blocks; the image is built when read. A reader
    every sample, one every 7 blocks and one that never reads (the simulation thread folds
    the blocks itself every MAX_PENDING) see the same images, through a stop, the contacts'
    switching and sensor dropouts (a dropout shows the last finite reading)."""
    import dataclasses

    from crane_brake_sim.fieldbus.gateway import MAX_PENDING

    overrides = {"brakes.brake6.failed": True} if failed else {}
    benches = [Bench(feedback_ms=20.0) for _ in range(3)]
    runs = [_run(**overrides) for _ in benches]
    every, sparse, never = (b.gw for b in benches)
    blocks = 0
    while runs[0].sim.time_s < 0.6 - 1e-12:
        t = min(runs[0].sim.time_s + 0.001 * (1 + blocks % 3), 0.6)
        for gw, run in zip((every, sparse, never), runs):
            tel = run.sim.advance_to(t)
            if abs(t - 0.1) < 0.0015 and run.sim.stop_time_s is None:
                run.sim.trigger_emergency_stop(t, source="test")
            if not len(tel):
                continue
            m = run.sensors.measure(tel)
            drop = (tel.time_s > 0.05) & (tel.time_s < 0.08) | (tel.time_s > 0.3)
            m = dataclasses.replace(m, load_cell_N=np.where(drop, np.nan, m.load_cell_N),
                                    drum_speed_rad_s=np.where(tel.time_s > 0.2, np.nan,
                                                              m.drum_speed_rad_s))
            gw.on_samples(run, tel, 0, len(tel), m)
            assert len(gw._pending) < MAX_PENDING
        blocks += 1
        raw = dict(every.inputs.raw)
        if blocks % 7 == 0:
            assert sparse.inputs.raw == raw, blocks
    assert never.inputs.raw == sparse.inputs.raw == every.inputs.raw
    last = every.inputs.raw
    assert last["load_cell_ok"] == 0 and last["stop_latched"] == 1
    assert last["brake_1_lifted"] == last["brake_2_lifted"] == 0


def test_the_contacts_follow_the_armature_as_a_sample_by_sample_switch_would():
    """BrakeContacts works on whole blocks (numpy); against the plain per-sample rule on
    random armature sequences, block lengths and switching delays."""
    import random

    from crane_brake_sim.fieldbus.contacts import BrakeContacts

    def per_sample(state, times, lifted):
        for t, up in zip(times, lifted):
            t = float(t)
            if bool(up) != state["target"]:
                state["target"], state["at"] = bool(up), t + state["switch"]
            if t + 1e-12 >= state["at"]:
                state["lifted"], state["at"] = state["target"], math.inf

    rng = random.Random(23)
    for _ in range(2000):
        switch = rng.choice([0.0, 0.001, 0.0025, 0.02])
        n = rng.randint(1, 60)
        times = np.arange(1, n + 1) * 0.001
        p_drop = rng.random() * 0.3
        lifted = np.array([rng.random() > p_drop for _ in range(n)])
        contacts = BrakeContacts(["b"], [0.1], switch)
        ref = {"target": True, "at": math.inf, "switch": switch, "lifted": True}
        i = 0
        while i < n:
            j = min(n, i + rng.randint(1, 12))
            contacts._follow(0, times[i:j], lifted[i:j])
            per_sample(ref, times[i:j], lifted[i:j])
            assert (contacts.lifted[0], contacts._target[0], contacts._switch_at[0]) == (
                ref["lifted"], ref["target"], ref["at"]), (switch, lifted.tolist(), i, j)
            i = j


@pytest.mark.parametrize("failed", [False, True])
def test_the_contacts_of_one_sample_at_a_time_are_those_of_whole_blocks(failed):
    """A node's tick gives the contacts one sample (a float path); a block goes through numpy.
    Over a run through a stop (a failed lining: the armature drops at its t_bs), sample by
    sample and in random blocks, the contacts agree at every block's end."""
    import random

    from crane_brake_sim.fieldbus.contacts import BrakeContacts
    from crane_brake_sim.model.telemetry import Telemetry

    run = _run(**({"brakes.brake6.failed": True} if failed else {}))
    before = run.sim.advance_to(0.1)
    run.sim.trigger_emergency_stop(0.1, source="test")
    tel = Telemetry.concatenate([before, run.sim.advance_to(0.5)])
    names = [b.name for b in run.config.brakes]
    delays = [b.delay_s for b in run.config.brakes]
    one, blocks = (BrakeContacts(names, delays, 0.02) for _ in range(2))
    rng = random.Random(5)
    k, n, changes = 0, len(tel), 0
    while k < n:
        j = min(n, k + rng.randint(1, 9))
        for i in range(k, j):
            one.update(tel, i, i + 1, 0.1, run.actions)
        blocks.update(tel, k, j, 0.1, run.actions)
        assert (one.lifted, one._target, one._switch_at) == (
            blocks.lifted, blocks._target, blocks._switch_at), k
        changes += one.lifted != [True] * len(names)
        k = j
    assert changes and one.lifted == [False] * len(names)
