"""The scenario's ``faults:`` schedule (issue 9 item 4): loading, validation, execution."""
import numpy as np
import pytest

from crane_brake_sim.model.actions import BrakeFault, BrakeRelease, SensorFault
from crane_brake_sim.model.faults import FaultSchedule
from crane_brake_sim.model.parameters import ConfigError, config_dir, load_config
from crane_brake_sim.numerics.batch import simulate

SCEN = config_dir() / "scenarios"

SCHEDULE = """\
motor_speed_rpm: -712.0   # scenario B (layered on the shipped crane)
rope_length_m: 2.0
simulation:
  pre_stop_s: 1.0
faults:
  - at_s: 0.35            # seconds after the emergency stop
    brake: brake4
    capacity_factor: 0.0
  - at_s: -0.5            # before it: run time pre_stop_s + at_s
    sensor: motor_encoder
    mode: stuck
  - at_s: -0.5
    sensor: load_cell
    mode: bias
    value: 1500.0
"""


def write(tmp_path, text, name="faults.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_schedule_on_disk_is_loaded_kept_out_of_the_flat_keys_and_executed(tmp_path):
    cfg = load_config(write(tmp_path, SCHEDULE))
    assert [f.at_s for f in cfg.faults] == [0.35, -0.5, -0.5]
    assert cfg.faults[0].action == BrakeFault("brake4", capacity_factor=0.0)
    assert cfg.faults[1].action == SensorFault("motor_encoder", "stuck")
    assert not any(k.startswith("faults") for k in cfg.values)      # not a ROS parameter
    assert cfg.with_overrides({"payload_mass_kg": 30000.0}).faults == cfg.faults
    r = simulate(cfg, until_held=True)
    # the brake fault acted at 0.35 s after the stop, like the same fault applied by hand
    ev = [e for e in r.events if e.kind == "brake_fault"]
    assert [(e.time_s, e.subject) for e in ev] == [(0.35, "brake4")]
    by_hand = simulate(load_config(SCEN / "scenario_b.yaml",
                                   overrides={"simulation.pre_stop_s": 1.0}),
                       until_held=True, actions=[(0.35, BrakeFault("brake4", capacity_factor=0.0))])
    assert r.summary == by_hand.summary
    assert np.array_equal(r.telemetry.shaft_torque_Nm, by_hand.telemetry.shaft_torque_Nm)
    # the sensor faults are handed back for the sensors, at clock time -0.5 (run time 0.5)
    assert r.sensor_faults == [(-0.5, SensorFault("motor_encoder", "stuck")),
                               (-0.5, SensorFault("load_cell", "bias", 1500.0))]
    assert {"t_s": 0.35, "source": "schedule", "type": "BrakeFault", "brake": "brake4",
            "failed": None, "capacity_factor": 0.0, "delay_s": None} in r.actions
    assert [a["t_s"] for a in r.actions] == [-0.5, -0.5, 0.35]
    # a brake stop between the intact one and brake 4 failed from the start
    intact = simulate(load_config(SCEN / "scenario_b.yaml"), until_held=True).summary
    assert r.summary["braking_time_s"] > intact["braking_time_s"]


def test_schedule_entries_relative_to_the_stop_wait_for_it():
    cfg = load_config(SCEN / "scenario_b.yaml", overrides={"simulation.pre_stop_s": 2.0})
    cfg = cfg.with_overrides({})  # (the schedule survives)
    from crane_brake_sim.model.parameters import build_config

    cfg = build_config(cfg.values, faults=[{"at_s": 0.1, "brake": "brake6", "failed": True},
                                           {"at_s": -1.0, "brake": "brake4", "released": False}])
    sched = FaultSchedule(cfg, start_time_s=0.0)   # the node's run clock: the run starts at 0
    assert sched.due(0.5, None) == [] and sched.due(0.0, 0.5, None) == []  # (both forms)
    assert sched.due(0.5, 1.0, None) == [(1.0, BrakeRelease("brake4", False))]  # run time 2 - 1
    assert sched.due(1.0, 5.0, None) == []                       # no stop yet
    assert sched.due(1.0, 5.0, 3.0) == [(3.1, BrakeFault("brake6", failed=True))]
    assert sched.due(5.0, 9.0, 3.0) == [] and not sched.pending  # each entry once


def test_a_brake_dropped_by_the_schedule_before_the_stop(tmp_path):
    text = SCHEDULE.split("faults:")[0] + "faults:\n  - at_s: -0.5\n    brake: brake4\n    released: false\n"
    r = simulate(load_config(write(tmp_path, text)), until_held=True)
    tel = r.telemetry
    i4 = list(tel.brake_names).index("brake4")
    k = int(np.argmin(np.abs(tel.time_s - (-0.5 + 0.2 + 0.05))))
    assert tel.brake_capacity_Nm[k, i4] == pytest.approx(315.0, rel=1e-9)
    assert r.summary["outcome"] == "held"


@pytest.mark.parametrize("entry, needle", [
    ("  - brake: brake4\n    failed: true\n", r"faults\[0\]\.at_s: missing"),
    ("  - at_s: 0.1\n    brake: brake9\n    failed: true\n",
     r"faults\[0\]\.brake = 'brake9': unknown brake; allowed: brake4, brake6"),
    ("  - at_s: 0.1\n    sensor: gyro\n    mode: stuck\n",
     r"faults\[0\]\.sensor = 'gyro': unknown sensor; allowed: motor_encoder, drum_encoder, "
     r"load_cell, hook_position"),
    ("  - at_s: 0.1\n    sensor: load_cell\n    mode: frozen\n",
     r"faults\[0\]\.mode = 'frozen': must be one of none, stuck, dropout, bias"),
    ("  - at_s: 0.1\n    brake: brake4\n    capacity_factor: 1.5\n",
     r"faults\[0\]\.capacity_factor = 1.5: must be a number >= 0 and <= 1"),
    ("  - at_s: -3.0\n    brake: brake4\n    failed: true\n",
     r"faults\[0\]\.at_s = -3.0: must be a number >= -1"),
    ("  - at_s: 0.1\n    brake: brake4\n", r"faults\[0\]: brake brake4 without a change"),
    ("  - at_s: 0.1\n    brake: brake4\n    failed: true\n    capacity: 2\n",
     r"faults\[0\]\.capacity: unknown key; allowed: at_s, brake"),
    ("  - at_s: 0.1\n    brake: brake4\n    sensor: load_cell\n    mode: stuck\n",
     r"faults\[0\]: needs exactly one of brake"),
    ("  - 0.35\n", r"faults\[0\] = 0.35: must be a mapping"),
])
def test_bad_entries_are_refused_at_load_time_naming_the_key(tmp_path, entry, needle):
    text = SCHEDULE.split("faults:")[0] + "faults:\n" + entry
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=needle) as info:
        load_config(path)
    assert str(path) in str(info.value)
