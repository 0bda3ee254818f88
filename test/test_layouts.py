"""Brake layouts other than the paper's, and the shipped Foxglove layout."""
import json
import re

import pytest

from crane_brake_sim.model.crane import CraneModel
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator

J1 = {"crane.drivetrain.inertia_kgm2.J1": 5000.0, "crane.drivetrain.stiffness_Nm_per_rad.k1": 2.0e9}


@pytest.mark.parametrize("overrides, bodies", [
    ({**J1, "brakes.brake6.body": "J1"}, ("J1", "J2", "J3", "J4", "J5")),   # motor's second shaft end
    ({"brakes.brake4.body": "J3"}, ("J2", "J3", "J4", "J5", "J6")),          # brake on the coupling
])
def test_other_brake_layouts_stop_and_hold(overrides, bodies):
    cfg = load_config(config_dir() / "scenarios" / "scenario_b.yaml", overrides=overrides)
    mdl = CraneModel(cfg)
    assert mdl.body_names == bodies
    r = simulate(cfg, duration_s=3.0)
    assert r.summary["final_phase"] == "held"
    assert r.telemetry.shaft_torque_Nm.shape[1] == len(bodies) - 1
    # the held load: rope force about the payload weight
    W = cfg.payload_mass_kg * cfg.gravity_m_s2
    assert r.telemetry.rope_force_N[-2500:].mean() == pytest.approx(W, rel=5e-3)


def test_brake_less_end_body_is_removed():
    cfg = load_config(overrides={"brakes.brake6.body": "J3"})
    assert "J6" not in CraneModel(cfg).body_names  # no brake on J6: J6 and k5 dropped


def test_all_brakes_failed_never_holds():
    cfg = load_config(config_dir() / "scenarios" / "scenario_b.yaml",
                      overrides={"brakes.brake4.failed": True, "brakes.brake6.failed": True})
    r = simulate(cfg, duration_s=1.0)
    assert r.summary["braking_time_s"] is None and r.summary["final_phase"] == "braking"
    # the load runs away downwards, accelerating
    assert r.telemetry.hook_velocity_m_s[-1] < r.telemetry.hook_velocity_m_s[0] < 0


def test_foxglove_layout_plots_existing_fields():
    layout = json.loads((config_dir() / "foxglove_layout.json").read_text())
    sim = BrakingSimulator(load_config(), sample_rate_hz=100.0)
    tel = sim.advance_to(0.05)
    from crane_brake_sim.ros import messages as M
    msgs = M.sample_messages(tel, 0, 0)
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert paths
    for path in paths:
        m = re.fullmatch(r"/crane/(\w+)\.(.+)", path)
        assert m and m.group(1) in M.TOPICS, path
        obj = msgs[m.group(1)]
        for part in m.group(2).split("."):
            name, index = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part).groups()
            obj = getattr(obj, name)
            if index is not None:
                assert int(index) < len(obj), path
                obj = obj[int(index)]
        assert isinstance(obj, float), path
    # every panel of the mosaic has a config
    ids = re.findall(r'"([A-Za-z]+![a-z0-9]+)"', json.dumps(layout["layout"]))
    assert set(ids) == set(layout["configById"])
