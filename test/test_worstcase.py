"""crane-brake-sim worstcase: the search finds a case at least as bad as a grid over the same
envelope (every grid point run directly through the model), the confirmation grid, errors."""
from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from cli_runner import cli  # noqa: E402
from crane_brake_sim.model.parameters import load_config  # noqa: E402
from crane_brake_sim.studies import StudyError  # noqa: E402
from crane_brake_sim.studies import points as P  # noqa: E402
from crane_brake_sim.studies import worstcase as W  # noqa: E402

FIXED = ["--duration", "0.8", "--set", "simulation.sample_rate_hz=1000"]
ENVELOPE = ["--bound", "brakes.brake4.delay_s=0.15:0.3", "--bound",
            "payload_mass_kg=10000:32816"]


def test_search_is_at_least_as_bad_as_a_grid_and_is_confirmed(tmp_path, capsys):
    rc, stdout, err = cli(capsys, "worstcase", *ENVELOPE, *FIXED, "--maximize",
                          "max_abs_shaft_torque_Nm", "--popsize", "6", "--maxiter", "15",
                          "--jobs", "2", "--json", tmp_path / "w.json")
    assert rc == 0, err
    result = json.loads((tmp_path / "w.json").read_text())
    assert result["quantity"] == "max_abs_shaft_torque_Nm" and result["unit"] == "N m"
    worst = result["worst_case"]
    assert 0.15 <= worst["brakes.brake4.delay_s"] <= 0.3
    assert 10000 <= worst["payload_mass_kg"] <= 32816
    base = load_config(overrides={"simulation.duration_s": 0.8,
                                  "simulation.sample_rate_hz": 1000.0})
    # the reported value is the model's value at the reported point
    at_worst = P.run_point(base, worst).row["max_abs_shaft_torque_Nm"]
    assert at_worst == pytest.approx(result["value"], rel=1e-12)
    # a 5 x 5 grid over the envelope finds nothing worse (beyond the search's tolerance)
    grid = [P.run_point(base, {"brakes.brake4.delay_s": d, "payload_mass_kg": m})
            .row["max_abs_shaft_torque_Nm"]
            for d, m in itertools.product(np.linspace(0.15, 0.3, 5), np.linspace(10000, 32816, 5))]
    assert result["value"] >= max(grid) * (1 - 1e-3)
    c = result["confirmation"]
    assert c["runs"] == 9 and c["confirmed"] is True
    assert c["best_value"] <= result["value"] * (1 + 1e-3)
    assert result["search"]["runs"] > 0 and result["equivalent_grid_runs"] == 51 * 51
    assert stdout.startswith("worst case: maximum max_abs_shaft_torque_Nm = ")
    assert "confirmed" in stdout


def test_neighbour_grid_is_clipped_to_the_envelope():
    bounds = [W.parse_bound("rope_length_m=2:43"), W.parse_bound("brakes.brake4.failed=false:true")]
    grid = W.neighbour_grid(bounds, {"rope_length_m": 43.0, "brakes.brake4.failed": True}, 0.1)
    assert sorted({p["rope_length_m"] for p in grid}) == [pytest.approx(38.9), 43.0]
    assert {p["brakes.brake4.failed"] for p in grid} == {False, True}
    assert W.equivalent_grid_runs(bounds, 0.1) == 11 * 2


@pytest.mark.parametrize("args, message", [
    (["--bound", "rope_length_m"], "expected KEY=LOW:HIGH"),
    (["--bound", "nope=1:2"], "nope: unknown parameter"),
    (["--bound", "rope_length_m=40:3"], "LOW must be < HIGH"),
    (["--bound", "rope_length_m=0:3"], "rope_length_m = 0"),
    (["--bound", "rope_length_m=2:3", "--maximize", "a", "--minimize", "b"], "give one"),
    ([], "no envelope"),
    (["--bound", "rope_length_m=2:3", "--maximize", "peak_nothing_N"],
     "--maximize peak_nothing_N: not a numeric summary column (columns: brakes_dropped_s, "
     "braking_distance_m"),
])
def test_bad_envelopes_are_one_line_input_errors(capsys, args, message):
    rc, _, err = cli(capsys, "worstcase", *args, "--jobs", "1")
    assert rc == 2, err
    assert message in err and len(err.strip().splitlines()) == 1


def test_parse_bound_types():
    assert W.parse_bound("girder_modes=2:20").kind is int
    b = W.parse_bound("brakes.brake6.failed=false:true")
    assert b.kind is bool and (b.low, b.high) == (0.0, 1.0) and b.value(0.7) is True
    with pytest.raises(StudyError, match="must be < HIGH"):
        W.parse_bound("motor_speed_rpm=5:5")


def test_search_on_a_local_dask_cluster_equals_local_processes(tmp_path, capsys):
    common = ["worstcase", "--bound", "rope_length_m=2:43", *FIXED, "--maximize",
              "braking_distance_m", "--popsize", "5", "--maxiter", "4", "--jobs", "2"]
    rc, _, err = cli(capsys, *common, "--json", tmp_path / "local.json")
    assert rc == 0, err
    rc, _, err = cli(capsys, *common, "--scheduler", "local", "--json", tmp_path / "dask.json")
    assert rc == 0, err
    assert "Dask worker thread(s) at LocalCluster" in err
    local, dask = (json.loads((tmp_path / f).read_text()) for f in ("local.json", "dask.json"))
    # same seed, same deterministic runs: the same search, point for point
    assert dask["worst_case"] == local["worst_case"] and dask["value"] == local["value"]
    assert dask["search"]["runs"] == local["search"]["runs"]
    assert dask["confirmation"]["best_value"] == local["confirmation"]["best_value"]
