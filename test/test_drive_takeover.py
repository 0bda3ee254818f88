"""Brake-failure takeover (issue 22, item 6): after a stop with both brakes failed the drive is
enabled again (DriveTakeover), holds the load at zero speed with its own torque limit, lowers
it at creep speed on command, and lets it run away where its limit is below the load. Checked
against independent physics (payload weight, drum radius, reeving and gear ratio from the
config file), no ROS."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.model.actions import (DriveTakeover, SpeedCommand,  # noqa: E402
                                           action_from_dict, action_of_record, action_record,
                                           action_to_dict)
from crane_brake_sim.model.parameters import ConfigError, load_config  # noqa: E402
from crane_brake_sim.model.telemetry import Telemetry  # noqa: E402
from crane_brake_sim.numerics.batch import simulate  # noqa: E402
from crane_brake_sim.numerics.simulator import BrakingSimulator  # noqa: E402
from crane_brake_sim.numerics.takeover import HOLD_SPEED_TOLERANCE_RPM, JUDGE_STEP_S  # noqa: E402
from crane_brake_sim.runtime.finality import FinalityTracker  # noqa: E402
from crane_brake_sim.runtime.refusals import CommandState  # noqa: E402

RATE = 1000.0
BOTH_FAILED_LOWERING = {"motor_speed_rpm": -712.0, "brakes.brake4.failed": True,
                        "brakes.brake6.failed": True}
TAKEOVER_S = 0.1   # after the stop at 0


def config(**extra):
    return load_config(overrides={**BOTH_FAILED_LOWERING, **extra})


def static_motor_torque(cfg) -> float:
    """Payload weight x hook travel per drum radian (R_d / m_s) / gear ratio: the torque on the
    motor shaft that holds the load at rest with no mechanism resistance."""
    v = cfg.values
    r = v["crane.rope.drum_radius_m"] / v["crane.rope.reeving"]
    return cfg.payload_mass_kg * cfg.gravity_m_s2 * r / v["crane.drivetrain.gear_ratio"]


def creep_hook_speed(cfg, rpm: float) -> float:
    """Motor rpm -> hook speed through the gear ratio and the drum radius / reeving (m/s)."""
    v = cfg.values
    drum_rad_s = rpm * 2.0 * math.pi / 60.0 / v["crane.drivetrain.gear_ratio"]
    return drum_rad_s * v["crane.rope.drum_radius_m"] / v["crane.rope.reeving"]


def taken_over(cfg, until_s: float = 3.0):
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.trigger_emergency_stop(0.0, "test")
    blocks = [sim.advance_to(TAKEOVER_S)]
    ev = sim.apply(DriveTakeover(), TAKEOVER_S)
    blocks.append(sim.advance_to(until_s))
    return sim, ev, blocks


def test_the_drive_holds_the_load_with_the_static_torque_without_resistance():
    """Efficiency 1 (no Coulomb resistance on the drum): at rest the PI loop's torque is the
    static load torque alone, r m_Q g / i_g (the payload still bounces slowly on the girders
    and the rope: over 3.3 s, about one period of that, the mean shaft torque next to the
    motor is the static torque)."""
    cfg = config(**{"crane.drivetrain.efficiency": 1.0})
    sim, ev, blocks = taken_over(cfg, 8.0)
    assert ev.kind == "drive_takeover" and "drive enabled" in ev.detail
    assert sim.outcome == "drive_holding", [e for e in sim.events if e.kind == "outcome"]
    tel = blocks[-1]
    assert abs(tel.motor_speed_rpm[-1]) < HOLD_SPEED_TOLERANCE_RPM / 10
    static = static_motor_torque(cfg)
    late = tel.time_s > 8.0 - 3.3
    assert np.mean(tel.shaft_torque_Nm[late, 0]) == pytest.approx(static, rel=3e-3)
    assert sim.motor_torque_Nm == pytest.approx(static, rel=5e-3)
    # the runaway of the first 0.1 s (no braking means) was withdrawn by the takeover
    outcomes = [(e.subject, e.detail) for e in sim.events if e.kind == "outcome"]
    assert outcomes[0][0] == "runaway"
    assert outcomes[1] == ("", "runaway withdrawn: the drive took over")
    assert "drive_creeping" not in [name for name, _ in outcomes]
    assert outcomes[-1][0] == "drive_holding"
    # the hook stopped: its travel after the takeover is that of the reference's ramp from
    # the takeover's speed to zero at drive.decel_rpm_per_s, v0^2 / (2 a), plus the loop's lag
    v0 = abs(creep_hook_speed(cfg, float(blocks[0].motor_speed_rpm[-1])))
    a = creep_hook_speed(cfg, 712.0)   # (drive.decel_rpm_per_s, per second)
    travel = abs(tel.hook_position_m[-1] - blocks[0].hook_position_m[-1])
    assert 0.9 * v0 ** 2 / (2 * a) < travel < 1.3 * v0 ** 2 / (2 * a)


def test_with_the_mechanism_resistance_the_torque_balances_on_the_drum():
    """Default efficiency: the drum at rest can be held partly by the resistance (Coulomb):
    motor torque x i_g + resistance torque = r T (drum axis), within (1 - eta) of the static."""
    cfg = config()
    sim, _, blocks = taken_over(cfg, 4.0)
    assert sim.outcome == "drive_holding"
    tel, v = blocks[-1], cfg.values
    r = v["crane.rope.drum_radius_m"] / v["crane.rope.reeving"]
    ig, eta = v["crane.drivetrain.gear_ratio"], v["crane.drivetrain.efficiency"]
    balance = sim.motor_torque_Nm * ig + tel.resistance_torque_Nm[-1] - r * tel.rope_force_N[-1]
    assert abs(balance) < 1e-3 * r * tel.rope_force_N[-1]
    static = static_motor_torque(cfg)
    assert abs(sim.motor_torque_Nm - static) <= (1 - eta) * static * 1.001


def test_a_creep_command_lowers_at_the_creep_speed_through_gear_and_drum():
    cfg = config(**{"crane.drivetrain.efficiency": 1.0})
    sim, _, _ = taken_over(cfg, 3.0)
    ev = sim.apply(SpeedCommand(-50.0), 3.0)
    assert "reached at" in ev.detail
    tel = sim.advance_to(8.0)
    late = tel.time_s > 8.0 - 3.3   # (about one period of the payload's slow bounce)
    assert np.mean(tel.motor_speed_rpm[late]) == pytest.approx(-50.0, rel=1e-3)
    assert np.mean(tel.hook_velocity_m_s[late]) == pytest.approx(creep_hook_speed(cfg, -50.0),
                                                                 rel=2e-3)
    assert sim.outcome == "drive_creeping"
    sim.apply(SpeedCommand(0.0), 8.0)
    sim.advance_to(10.0)
    assert sim.outcome == "drive_holding"


def test_a_command_beyond_the_creep_speed_is_ignored_by_the_model_and_refused_by_the_node():
    cfg = config(**{"drive.creep_speed_rpm": 40.0})
    sim, _, _ = taken_over(cfg, 1.5)
    target = sim.drive.reference.target
    ev = sim.apply(SpeedCommand(-50.0), 1.5)
    assert ev.detail.startswith("ignored: -50 rpm is beyond the takeover's creep speed "
                                "(drive.creep_speed_rpm = 40)")
    assert sim.drive.reference.target == target
    state = CommandState(cfg)
    state.on_stop(0.0, "topic")
    assert "until a reset or a drive takeover" in state.refusal(SpeedCommand(-10.0))
    state.on_applied(DriveTakeover())
    assert "creep speed" in state.refusal(SpeedCommand(-50.0))
    assert state.refusal(SpeedCommand(-40.0)) == ""
    assert state.refusal(SpeedCommand(0.0)).startswith("unchanged")   # it holds 0 already
    assert state.refusal(DriveTakeover()).startswith("repeat")


def test_a_torque_limit_below_the_load_lets_it_run_away():
    cfg = config(**{"drive.takeover_torque_limit_Nm": 300.0})
    assert 300.0 < static_motor_torque(cfg)
    sim, _, blocks = taken_over(cfg, 1.0)
    tel = blocks[-1]
    speed = tel.motor_speed_rpm[tel.time_s > 0.2]
    assert speed[-1] < blocks[0].motor_speed_rpm[-1] < 0   # faster downwards than at takeover
    assert np.all(np.diff(speed[::100]) < 0)                # still accelerating (per 0.1 s)
    assert sim.drive_mode == "limit+"
    assert sim.motor_torque_Nm == pytest.approx(300.0)
    assert sim.outcome == "runaway"
    runaway = [e for e in sim.events if e.kind == "outcome" and e.subject == "runaway"][-1]
    assert runaway.time_s >= TAKEOVER_S and "takeover torque limit" in runaway.detail


def test_refused_before_the_stop_as_a_repeat_and_while_the_drive_has_power():
    cfg = config()
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.advance_to(0.05)
    with pytest.raises(ValueError, match="the drive is on .running."):
        sim.apply(DriveTakeover(), 0.05)
    sim.trigger_emergency_stop(0.05, "test")
    sim.advance_to(0.1)
    sim.apply(DriveTakeover(), 0.1)
    with pytest.raises(ValueError, match="repeat: the drive took over at t = 0.100000 s"):
        sim.apply(DriveTakeover(), 0.1)
    cat2 = BrakingSimulator(config(stop_category=2), RATE, 0.0)
    cat2.trigger_emergency_stop(0.0, "test")
    cat2.advance_to(0.1)
    with pytest.raises(ValueError, match="category 2 stop, power not removed"):
        cat2.apply(DriveTakeover(), 0.1)
    state = CommandState(cfg)
    assert state.refusal(DriveTakeover()).startswith("the drive is on (running)")


def test_the_record_and_a_replay_of_it_give_the_same_run():
    """The action's record form, and simulate(actions=...) (the path of simulate --from)."""
    assert action_from_dict(action_to_dict(DriveTakeover())) == DriveTakeover()
    record = action_record(DriveTakeover(), TAKEOVER_S, "topic")
    assert record == {"t_s": TAKEOVER_S, "source": "topic", "type": "DriveTakeover"}
    assert action_of_record(record) == DriveTakeover()
    cfg = config()
    runs = [simulate(cfg, duration_s=3.0, actions=[(TAKEOVER_S, action_of_record(record))])
            for _ in range(2)]
    for res in runs:
        assert [a["type"] for a in res.actions] == ["DriveTakeover"]
        assert res.summary["outcome"] == "drive_holding"
    assert np.array_equal(runs[0].telemetry.hook_position_m, runs[1].telemetry.hook_position_m)
    # scheduled before the stop for a time after it: acts at its instant
    takeover = [e for e in runs[0].events if e.kind == "drive_takeover"]
    assert [e.time_s for e in takeover] == [TAKEOVER_S]


def test_until_held_ends_once_the_drive_has_held_for_the_settle_time():
    res = simulate(config(), until_held=True, actions=[(TAKEOVER_S, DriveTakeover())])
    assert res.summary["outcome"] == "drive_holding"
    assert res.telemetry.time_s[-1] < 5.0


def test_finality_of_drive_holding_is_the_motor_at_zero_speed_for_the_settle_time():
    cfg = config()
    sim, _, blocks = taken_over(cfg, 4.0)
    tracker = FinalityTracker(settle_s=0.5)
    tracker.update(blocks[0])
    assert not tracker.is_final("runaway" and "drive_holding")
    tracker.update(blocks[1], drive_holding=True)
    assert tracker.is_final("drive_holding")
    status = tracker.status("drive_holding")
    assert "the drive holding the load at zero speed" in status["outcome_final_reason"]
    slow = np.abs(blocks[1].motor_speed_rpm) <= HOLD_SPEED_TOLERANCE_RPM
    k = len(slow) - np.argmin(slow[::-1])   # the first sample of the last settled stretch
    assert status["settled_since_s"] == pytest.approx(blocks[1].time_s[k])


@pytest.mark.parametrize("key,value", [("drive.takeover_torque_limit_Nm", 0.0),
                                       ("drive.creep_speed_rpm", -5.0),
                                       ("drive.creep_speed_rpm", 5000.0)])
def test_bad_takeover_settings_fail_at_load_naming_the_key(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(overrides={key: value})


def test_a_takeover_after_the_drum_passed_the_overspeed_limit_holds_but_the_runaway_stays():
    cfg = config()
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.trigger_emergency_stop(0.0, "test")
    before = sim.advance_to(0.6)
    overspeed_rpm = cfg.values["safety.overspeed_factor"] * 712.0
    assert abs(before.motor_speed_rpm[-1]) > overspeed_rpm   # (the drum passed 1.5 n_e)
    sim.apply(DriveTakeover(), 0.6)
    after = sim.advance_to(4.0)
    assert abs(after.motor_speed_rpm[-1]) < HOLD_SPEED_TOLERANCE_RPM   # the drive holds it
    assert sim.outcome == "runaway" and sim.outcome_time_s == 0.0
    kept = [e for e in sim.events if e.kind == "outcome"][-1]
    assert kept.detail.startswith("runaway kept: the drum at")


def test_no_stick_margin_while_the_drive_holds():
    sim, _, blocks = taken_over(config(), 4.0)
    tracker = FinalityTracker(settle_s=0.5)
    tracker.update(blocks[1], drive_holding=True)
    assert "settled_since_s" in tracker.status("drive_holding")
    assert "stick_margin" not in tracker.status("drive_holding")


def test_stepped_as_the_node_steps_it_the_takeover_run_is_the_batch_run():
    """(The kernels are the one implementation: no numpy path to compare with.) The model
    advanced in 20 ms steps, as the node advances it, with the takeover applied ahead for its
    instant, gives the batch run's samples to round-off and its events at the same instants;
    drive_holding is judged at segment ends, within JUDGE_STEP_S of the batch run's."""
    cfg = config()
    batch = simulate(cfg, duration_s=3.0, actions=[(TAKEOVER_S, DriveTakeover())])
    sim = BrakingSimulator(cfg, None, start_time_s=-cfg.simulation.pre_stop_s)
    sim.apply(DriveTakeover(), TAKEOVER_S)
    sim.trigger_emergency_stop(0.0, source="batch")
    blocks = [sim.advance_to(k * 0.02) for k in range(151)]
    stepped = Telemetry.concatenate([b for b in blocks if len(b)])
    assert [(e.kind, e.subject, e.detail.split(" at ")[0]) for e in batch.events] == \
        [(e.kind, e.subject, e.detail.split(" at ")[0]) for e in sim.events]
    holding = [k for k, e in enumerate(batch.events) if e.subject == "drive_holding"]
    assert len(holding) == 2 and sim.outcome == batch.summary["outcome"] == "drive_holding"
    for k, (e, f) in enumerate(zip(batch.events, sim.events)):
        assert abs(e.time_s - f.time_s) <= (JUDGE_STEP_S if k in holding else 1e-9), e
    for name in ("motor_speed_rpm", "shaft_torque_Nm", "rope_force_N", "hook_position_m"):
        x, y = getattr(batch.telemetry, name), getattr(stepped, name)
        assert x.shape == y.shape, name
        assert np.all(np.abs(x - y) <= 1e-9 * np.maximum(np.abs(y).max(axis=0), 1e-6)), name


def test_refused_once_the_load_has_dropped():
    cfg = config(**{"safety.ground_rope_length_m": 10.2})   # (the ground 0.2 m down)
    sim = BrakingSimulator(cfg, RATE, 0.0)
    sim.trigger_emergency_stop(0.0, "test")
    sim.advance_to(3.0)
    assert sim.ended_at_s is not None and sim.outcome == "runaway"
    with pytest.raises(ValueError, match="the model ended at t = "):
        sim.apply(DriveTakeover(), 3.0)
