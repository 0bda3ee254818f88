"""Issue 25, item 8: values a crane cannot have are refused, with the range.

Probes: a speed command of +-1e9 rpm was applied ("reached at 1404493 s"); ``mode: bias``
without ``value:`` was accepted and ``value:`` on ``stuck`` silently ignored; two faults on one
brake at the same instant were both applied without a word; a Monte Carlo limit on an unknown
column was refused only after every run."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.cli.main import main  # noqa: E402
from crane_brake_sim.model.actions import SpeedCommand  # noqa: E402
from crane_brake_sim.model.parameters import check_action  # noqa: E402
from crane_brake_sim.model.parameters import ConfigError, load_config  # noqa: E402
from crane_brake_sim.studies import points  # noqa: E402

EXAMPLE = REPO_ROOT / "config" / "studies" / "brake_scatter_hoisting.yaml"


@pytest.mark.parametrize("rpm", [1e9, -1e9, 3000.5, float("nan"), float("inf")])
def test_a_speed_command_beyond_the_drive_is_refused_with_the_range(rpm):
    with pytest.raises(ValueError, match=r"speed_command = .* must be a number >= -3000 and "
                                         r"<= 3000"):
        check_action(SpeedCommand(rpm))


def test_a_speed_command_within_the_range_is_taken():
    check_action(SpeedCommand(-712.0))
    check_action(SpeedCommand(3000.0))


def _faults(tmp_path, body: str):
    path = tmp_path / "f.yaml"
    path.write_text("faults:\n" + body)
    return load_config(path)


@pytest.mark.parametrize("body, needle", [
    ("  - {at_s: 0.1, sensor: load_cell, mode: bias}\n", "faults[0].value: missing"),
    ("  - {at_s: 0.1, sensor: load_cell, mode: stuck, value: 5}\n",
     "faults[0].value = 5: only with mode bias"),
    ("  - {at_s: 0.1, brake: brake4, capacity_factor: 0.5}\n"
     "  - {at_s: 0.1, brake: brake4, capacity_factor: 0.2}\n",
     "faults[1]: brake brake4 capacity_factor at at_s = 0.1 again (faults[0]"),
    ("  - {at_s: 0.3, brake: brake6, released: false}\n"
     "  - {at_s: 0.3, brake: brake6, released: true}\n", "brake brake6 released"),
    ("  - {at_s: 0.2, sensor: drum_encoder, mode: stuck}\n"
     "  - {at_s: 0.2, sensor: drum_encoder, mode: dropout}\n", "sensor drum_encoder mode"),
])
def test_fault_entries_a_crane_cannot_have_are_refused(tmp_path, body, needle):
    with pytest.raises(ConfigError) as err:
        _faults(tmp_path, body)
    assert needle in str(err.value) and str(tmp_path / "f.yaml") in str(err.value)


def test_different_changes_of_one_brake_at_one_instant_are_fine(tmp_path):
    config = _faults(tmp_path, "  - {at_s: 0.1, brake: brake4, capacity_factor: 0.5}\n"
                               "  - {at_s: 0.1, brake: brake4, delay_s: 0.3}\n"
                               "  - {at_s: 0.1, brake: brake6, capacity_factor: 0.5}\n"
                               "  - {at_s: 0.2, sensor: load_cell, mode: bias, value: 10}\n")
    assert len(config.faults) == 4


def test_a_monte_carlo_limit_on_an_unknown_column_is_refused_before_the_runs(tmp_path, capsys,
                                                                          monkeypatch):
    study = tmp_path / "s.yaml"
    study.write_text(EXAMPLE.read_text().replace("../scenarios/scenario_a.yaml", str(
        REPO_ROOT / "config" / "scenarios" / "scenario_a.yaml")).replace(
        "braking_time_s: {max: 0.60}", "braking_tme_s: {max: 0.60}"))
    runs = []
    real = points.run_point
    monkeypatch.setattr(points, "run_point", lambda *a: runs.append(a) or real(*a))
    rc = main(["montecarlo", str(study), "--runs", "20", "-j", "1", "-q",
               "--out", str(tmp_path / "r.csv")])
    _, err = capsys.readouterr()
    assert rc == 2 and "braking_tme_s" in err and "braking_time_s" in err
    assert len(runs) <= 1                       # the one run that gives the columns
    assert not (tmp_path / "r.csv").exists() and not (tmp_path / "r.csv.partial").exists()


def test_the_node_refuses_a_speed_command_of_1e9_rpm_and_runs_on(tmp_path):
    from crane_brake_sim.testing import CraneSim

    with CraneSim(tmp_path / "n", {"rope_length_m": 30.0}) as sim:
        sim.run_for(0.1)
        sim.speed_command(1e9)
        sim.run_for(0.1)
        assert sim.applied_actions() == 0
        speed = sim.latest("joint_states").velocity[0]
        sim.speed_command(-356.0)              # a speed the drive has: taken
        sim.run_for(0.1)
        assert sim.applied_actions() == 1
        assert sim.status()["mechanism"].get("phase") != "failed"
    assert abs(speed) < 1e4
    assert "speed_command = 1000000000.0 rpm: must be" in sim.node.log()
