"""Parity check: the model's results against a snapshot taken on another version of the code.

Runs every shipped scenario (config/scenarios/*.yaml) until held, stop categories 1 and 2,
the slack-rope case, brake faults (from the config, the ``faults:`` schedule, actions given
to simulate() and to a simulator advanced in node-sized steps), speed commands, a run far
out on the clock (the stop at t = 200 s) and the sensors (with sensor faults) on a run's
telemetry, and keeps each case's summary numbers, events, telemetry arrays and exact
extrema. ``--save`` writes them to an .npz snapshot; ``--compare`` checks the code now
against one: summary numbers within ``--rtol`` (1e-12) relative, telemetry arrays (and
sensor readings and extrema values) within ``--rtol`` of each field's range, integer
arrays, event kinds and subjects exactly, event times within rtol of the clock value.

    .venv/bin/python bench/parity.py --save /work/parity_base.npz
    .venv/bin/python bench/parity.py --compare /work/parity_base.npz

Exit status 0 where every case agrees, 1 otherwise (each difference printed). Keep the
snapshot outside the repository: it is a few tens of MB, and it belongs to a commit.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from crane_brake_sim.model.actions import BrakeFault, BrakeRelease, SensorFault, SpeedCommand  # noqa: E402
from crane_brake_sim.model.parameters import config_dir, load_config  # noqa: E402
from crane_brake_sim.model.summary import summarize  # noqa: E402
from crane_brake_sim.numerics.batch import simulate  # noqa: E402
from crane_brake_sim.numerics.simulator import BrakingSimulator  # noqa: E402

SCENARIOS = config_dir() / "scenarios"
SLACK = {"rope_length_m": 2, "motor_speed_rpm": 712, "payload_mass_kg": 500,
         "brakes.brake4.capacity_Nm": 7000, "brakes.brake6.capacity_Nm": 7000,
         "brakes.brake4.ramp_s": 0.01, "brakes.brake6.ramp_s": 0.01}
SCHEDULE = """\
motor_speed_rpm: -712.0
rope_length_m: 2.0
simulation:
  pre_stop_s: 1.0
faults:
  - at_s: 0.35
    brake: brake4
    capacity_factor: 0.0
  - at_s: -0.5
    sensor: motor_encoder
    mode: stuck
  - at_s: 0.2
    brake: brake6
    delay_s: 0.05
"""


def _until_held(path, overrides=None, **kw):
    cfg = load_config(path, overrides=overrides or {})
    if cfg.values.get("stop_category") == 2:  # (held with the brakes open: a 30 s run)
        kw.setdefault("sample_rate_hz", 200.0)
    return _of_result(simulate(cfg, until_held=True, **kw))


def _of_result(result):
    return result.telemetry, result.events, result.summary


def _schedule():
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "faults.yaml"
        p.write_text(SCHEDULE)
        cfg = load_config(p)
    return _of_result(simulate(cfg, until_held=True))


def _actions():
    """Brake actions handed to simulate(): a drop before the stop, a capacity factor in the
    ramp, a lift and a drop again while braking."""
    cfg = load_config(SCENARIOS / "scenario_b.yaml")
    actions = [(-0.3, BrakeRelease("brake4", released=False)),
               (0.12, BrakeFault("brake6", capacity_factor=0.6)),
               (0.4, BrakeRelease("brake4", released=True)),
               (0.55, BrakeRelease("brake4", released=False))]
    return _of_result(simulate(cfg, duration_s=1.5, actions=actions))


def _stepped(start_s, stop_s, steps, step_s=0.05, actions=(), rate=1000.0,
             path=SCENARIOS / "node_hoist_to_upper_limit.yaml", overrides=None):
    """A simulator advanced in node-sized steps (as the node does), with actions."""
    cfg = load_config(path, overrides=overrides or {})
    sim = BrakingSimulator(cfg, rate, start_time_s=start_s)
    for t, action in actions:
        sim.apply(action, t)
    if stop_s is not None:
        sim.trigger_emergency_stop(stop_s, "parity")
    from crane_brake_sim.model.telemetry import Telemetry
    blocks = [sim.advance_to(start_s + step_s * (i + 1)) for i in range(steps)]
    tel = Telemetry.concatenate([b for b in blocks if len(b)])
    events = sim.events
    return tel, events, summarize(tel, events, cfg)


def _speed_commands():
    return _stepped(0.0, 2.5, 70, actions=[(0.5, SpeedCommand(400.0)),
                                           (1.4, SpeedCommand(650.0))],
                    path=SCENARIOS / "scenario_b.yaml",
                    overrides={"rope_length_m": 20.0, "drive.torque_limit_Nm": 700.0})


def _brake_first():
    return _stepped(0.0, 1.5, 40, actions=[(0.5, BrakeRelease("brake4", released=False))])


def _far_clock():
    """The stop 200 s into a node's run: the clock's spacing is ~3e-14 s there."""
    return _stepped(199.0, 200.0, 60, rate=1000.0, path=SCENARIOS / "scenario_b.yaml",
                    overrides={"rope_length_m": 20.0},
                    actions=[(200.3, BrakeFault("brake6", capacity_factor=0.5))])


def _far_clock_category_1():
    return _stepped(149.5, 150.0, 60, rate=500.0, path=SCENARIOS / "scenario_a.yaml",
                    overrides={"stop_category": 1, "rope_length_m": 8.0})


def cases():
    """name -> function giving (telemetry, events, summary)."""
    out = {p.stem: (lambda p=p: _until_held(p)) for p in sorted(SCENARIOS.glob("*.yaml"))}
    a, b = SCENARIOS / "scenario_a.yaml", SCENARIOS / "scenario_b.yaml"
    out.update({
        "scenario_a_category_1": lambda: _until_held(a, {"stop_category": 1}),
        "scenario_a_category_2": lambda: _until_held(a, {"stop_category": 2}),
        "scenario_b_category_1": lambda: _until_held(b, {"stop_category": 1}),
        "scenario_b_category_2": lambda: _until_held(b, {"stop_category": 2}),
        "slack_rope": lambda: _until_held(a, SLACK),
        "slack_rope_category_1": lambda: _until_held(a, dict(SLACK, stop_category=1)),
        "brake4_failed_lowering": lambda: _until_held(b, {"brakes.brake4.failed": True}),
        "both_failed_lowering": lambda: _of_result(simulate(load_config(b, overrides={
            "brakes.brake4.failed": True, "brakes.brake6.failed": True}), until_held=True,
            sample_rate_hz=500.0)),
        "fault_schedule": _schedule,
        "brake_actions": _actions,
        "brake_first_then_stop": _brake_first,
        "speed_commands": _speed_commands,
        "far_clock": _far_clock,
        "far_clock_category_1": _far_clock_category_1,
    })
    return out


def _sensor_readings(arrays):
    """The sensors (with a stuck, a dropout and a bias fault) on scenario B's telemetry."""
    from crane_brake_sim.sensors import SensorSet
    cfg = load_config(overrides={"motor_speed_rpm": -712.0, "rope_length_m": 20.0,
                                 "simulation.pre_stop_s": 0.2})
    tel = simulate(cfg, duration_s=1.0, sample_rate_hz=1000.0).telemetry
    sensors = SensorSet(cfg, 1000.0)
    for t, fault in [(0.3005, SensorFault("motor_encoder", "stuck")),
                     (0.6, SensorFault("motor_encoder", "none")),
                     (0.25, SensorFault("load_cell", "dropout")),
                     (0.4, SensorFault("drum_encoder", "bias", 0.5))]:
        sensors.apply(fault, t)
    parts = [sensors.measure(tel, a, b) for a, b in ((0, 333), (333, 700), (700, len(tel)))]
    for name in ("time_s", "motor_angle_rad", "motor_speed_rad_s", "drum_angle_rad",
                 "drum_speed_rad_s", "load_cell_N", "hook_position_m"):
        arrays[f"sensors/tel/{name}"] = np.concatenate([getattr(p, name) for p in parts])


def _numbers(summary, prefix=""):
    out = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            out.update(_numbers(value, f"{prefix}{key}."))
        elif isinstance(value, bool) or isinstance(value, str) or value is None:
            out[prefix + key] = value
        elif isinstance(value, (int, float)):
            out[prefix + key] = float(value)
        elif isinstance(value, (list, tuple)):
            out[prefix + key] = json.loads(json.dumps(value, default=str))
    return out


def collect(names=None) -> tuple[dict, dict]:
    """(arrays, meta) of every case: the telemetry arrays and extrema by "case/tel/field",
    and per case its summary numbers and events."""
    arrays, meta = {}, {}
    for name, run in cases().items():
        if names and name not in names:
            continue
        tel, events, summary = run()
        for f in dataclasses.fields(tel):
            value = getattr(tel, f.name)
            if isinstance(value, np.ndarray):
                arrays[f"{name}/tel/{f.name}"] = value
        if tel.extrema is not None:
            for f in ("sample", "column", "value", "time_s"):
                arrays[f"{name}/tel/extrema.{f}"] = np.asarray(getattr(tel.extrema, f))
        meta[name] = {"summary": _numbers(summary),
                      "events": [(e.kind, e.subject, float(e.time_s)) for e in events]}
        print(f"  {name}: {len(tel)} samples, {len(events)} events", flush=True)
    if not names or "sensors" in names:
        _sensor_readings(arrays)
        meta["sensors"] = {"summary": {}, "events": []}
    return arrays, meta


def save(path: Path) -> None:
    arrays, meta = collect()
    np.savez_compressed(path, __meta__=np.array(json.dumps(meta)), **arrays)
    print(f"wrote {path}: {len(meta)} cases, {len(arrays)} arrays")


def _close(a, b, rtol) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= rtol * max(abs(a), abs(b))
    return a == b


def compare(path: Path, rtol: float) -> int:
    base = np.load(path)
    meta = json.loads(str(base["__meta__"]))
    arrays, now = collect(set(meta))
    problems = []
    for name, m in meta.items():
        got = now.get(name)
        if got is None:
            problems.append(f"{name}: not run")
            continue
        for key, value in m["summary"].items():
            if key not in got["summary"]:
                problems.append(f"{name}: summary {key} missing")
            elif not _close(value, got["summary"][key], rtol):
                problems.append(f"{name}: summary {key} {got['summary'][key]!r} != {value!r}")
        for key in set(got["summary"]) - set(m["summary"]):
            problems.append(f"{name}: summary {key} new")
        ev_a, ev_b = m["events"], got["events"]
        if [list(e[:2]) for e in ev_a] != [list(e[:2]) for e in ev_b]:
            problems.append(f"{name}: events differ: {len(ev_a)} vs {len(ev_b)}")
        else:
            for (k, s, ta), (_, _, tb) in zip(ev_a, ev_b):
                if abs(ta - tb) > rtol * max(1.0, abs(ta)):
                    problems.append(f"{name}: event {k} {s} at {tb!r} != {ta!r}")
    worst = {}
    for key in base.files:
        if key == "__meta__":
            continue
        a, b = base[key], arrays.get(key)
        if b is None:
            problems.append(f"{key}: missing")
            continue
        if a.shape != b.shape:
            problems.append(f"{key}: shape {b.shape} != {a.shape}")
            continue
        if a.dtype.kind != "f":
            if not np.array_equal(a, b):
                problems.append(f"{key}: {int((a != b).sum())} entries differ")
            continue
        nan_a, nan_b = np.isnan(a), np.isnan(b)
        if not np.array_equal(nan_a, nan_b):
            problems.append(f"{key}: NaNs differ")
            continue
        fa, fb = a[~nan_a], b[~nan_b]
        if not fa.size:
            continue
        scale = max(float(np.ptp(fa)), float(np.abs(fa).max()) * 1e-3, 1e-300)
        err = float(np.abs(fa - fb).max()) / scale
        worst[key] = err
        if err > rtol:
            problems.append(f"{key}: differs by {err:.3g} of its range")
    for p in problems:
        print("DIFF", p)
    top = sorted(worst.items(), key=lambda kv: -kv[1])[:5]
    print("largest differences (of the field's range):",
          ", ".join(f"{k} {v:.2g}" for k, v in top))
    print("PARITY OK" if not problems else f"PARITY FAILED: {len(problems)} differences")
    return 0 if not problems else 1


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", type=Path, help="write a snapshot (.npz)")
    group.add_argument("--compare", type=Path, help="compare with a snapshot")
    ap.add_argument("--rtol", type=float, default=1e-12)
    args = ap.parse_args(argv)
    if args.save:
        save(args.save)
        return 0
    return compare(args.compare, args.rtol)


if __name__ == "__main__":
    sys.exit(main())
