"""crane-brake-sim montecarlo: study files, seeded truncated draws, the runs table read back
with pyarrow against the model, the report's statistics against the table, resume, Dask."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy import stats

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from cli_runner import cli  # noqa: E402
from crane_brake_sim.model.parameters import load_config  # noqa: E402
from crane_brake_sim.studies import StudyError  # noqa: E402
from crane_brake_sim.studies import points as P  # noqa: E402
from crane_brake_sim.studies.sampling import load_study  # noqa: E402
from crane_brake_sim.studies.statistics import clopper_pearson  # noqa: E402

EXAMPLE = REPO_ROOT / "config" / "studies" / "brake_scatter_hoisting.yaml"

SMALL = """\
scenario: {scenario}
set: {{simulation.duration_s: 1.0, simulation.sample_rate_hz: 1000.0}}
runs: 12
seed: 7
uncertain:
  brakes.brake4.delay_s+brakes.brake6.delay_s: {{distribution: normal, mean: 0.2, std: 0.03,
                                                min: 0.15, max: 0.25}}
  brakes.brake4.capacity_factor: {{distribution: lognormal, median: 0.9, sigma: 0.1, max: 1.0,
                                  min: 0.5}}
  payload_mass_kg: {{distribution: uniform, min: 16000, max: 32816}}
  brakes.brake6.failed: {{distribution: bernoulli, p: 0.25}}
limits:
  peak_rope_force_N: {{max: 300000}}
  braking_time_s: {{max: 0.5}}
confidence: 0.9
"""


@pytest.fixture()
def small_study(tmp_path):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL.format(scenario=REPO_ROOT / "config/scenarios/scenario_a.yaml"))
    return path


# --------------------------------------------------------------------------- draws

def test_draws_are_seeded_per_run_and_respect_the_bounds(small_study):
    study = load_study(small_study)
    more = load_study(small_study, runs=5000)
    assert [study.draws(i) for i in range(12)] == [more.draws(i) for i in range(12)]
    draws = [more.draws(i) for i in range(5000)]
    delay = np.array([d["brakes.brake4.delay_s"] for d in draws])
    assert all(d["brakes.brake4.delay_s"] == d["brakes.brake6.delay_s"] for d in draws)  # linked
    assert delay.min() >= 0.15 and delay.max() <= 0.25
    # against scipy's truncated normal (an independent implementation of the truncation)
    a = (0.15 - 0.2) / 0.03
    assert np.median(delay) == pytest.approx(0.2, abs=0.003)
    assert delay.std() == pytest.approx(0.03 * stats.truncnorm(a, -a).std(), rel=0.05)
    factor = np.array([d["brakes.brake4.capacity_factor"] for d in draws])
    assert factor.min() >= 0.5 and factor.max() <= 1.0
    lo, hi = (math.log(0.5) - math.log(0.9)) / 0.1, (math.log(1.0) - math.log(0.9)) / 0.1
    expected_median = 0.9 * math.exp(0.1 * stats.truncnorm(lo, hi).median())
    assert np.median(factor) == pytest.approx(expected_median, abs=0.005)
    payload = np.array([d["payload_mass_kg"] for d in draws])
    assert 16000 <= payload.min() and payload.max() <= 32816
    failed = np.array([d["brakes.brake6.failed"] for d in draws])
    assert failed.dtype == bool and 0.22 < failed.mean() < 0.28
    assert load_study(small_study).draws(3) != load_study(small_study).draws(4)


@pytest.mark.parametrize("line, message", [
    ("  nope_m: {distribution: uniform, min: 1, max: 2}", "nope_m: unknown parameter"),
    ("  rope_length_m: {distribution: weibull, k: 2}", "distribution = 'weibull': must be one of"),
    ("  rope_length_m: {distribution: normal, mean: 5}", "normal takes mean, std"),
    ("  rope_length_m: {distribution: normal, mean: 5, std: 1}",
     "normal without min can draw values beyond what rope_length_m allows"),
    ("  brakes.brake4.capacity_factor: {distribution: uniform, min: 0.9, max: 1.2}",
     "capacity_factor = 1.2: must be a number >= 0 and <= 1"),
    ("  payload_mass_kg: {distribution: bernoulli, p: 0.5}", "bernoulli is for true/false keys"),
    ("  rope_length_m: {distribution: uniform, min: 5, max: 3}", "min = 5 must be < max = 3"),
])
def test_study_errors_name_key_value_and_what_is_allowed(tmp_path, line, message):
    path = tmp_path / "bad.yaml"
    path.write_text(f"runs: 3\nuncertain:\n{line}\n")
    with pytest.raises(StudyError, match=message):
        load_study(path)


def test_clopper_pearson_interval():
    lo, hi = clopper_pearson(0, 40, 0.95)
    assert lo == 0 and hi == pytest.approx(1 - 0.025 ** (1 / 40))   # closed form at k = 0
    lo, hi = clopper_pearson(40, 40, 0.95)
    assert hi == 1 and lo == pytest.approx(0.025 ** (1 / 40))
    lo, hi = clopper_pearson(5, 100, 0.95)
    assert lo < 0.05 < hi and (round(lo, 4), round(hi, 4)) == (0.0164, 0.1128)


# --------------------------------------------------------------------------- the command

def test_montecarlo_table_and_report_match_the_model(tmp_path, capsys, small_study):
    out = tmp_path / "mc.parquet"
    rc, stdout, err = cli(capsys, "montecarlo", small_study, "--out", out, "--jobs", "2",
                          "--report", tmp_path / "report")
    assert rc == 0, err
    study = load_study(small_study)
    table = pq.read_table(out)
    rows = table.to_pylist()
    assert [r["run"] for r in rows] == list(range(12))
    assert table.schema.field("payload_mass_kg").metadata[b"unit"] == b"kg"
    base = load_config(REPO_ROOT / "config/scenarios/scenario_a.yaml",
                       overrides={"simulation.duration_s": 1.0,
                                  "simulation.sample_rate_hz": 1000.0})
    for r in rows:
        drawn = study.draws(r["run"])
        assert {k: r[k] for k in drawn} == drawn
    for r in rows[:3]:                                     # the row is the model's result
        expected = P.run_point(base, study.draws(r["run"])).row
        for col in ("peak_rope_force_N", "braking_distance_m", "max_abs_shaft_torque_Nm"):
            assert r[col] == expected[col]
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    assert report["runs"] == 12 and report["ok"] == 12 and report["seed"] == 7
    force = np.array([r["peak_rope_force_N"] for r in rows])
    dist = next(d for d in report["distributions"] if d["column"] == "peak_rope_force_N")
    assert dist["p50"] == pytest.approx(np.percentile(force, 50))
    assert dist["p95"] == pytest.approx(np.percentile(force, 95))
    assert dist["max"] == force.max()
    ex = next(e for e in report["exceedance"] if e["limit"] == "peak_rope_force_N > 300000")
    assert ex["exceeded"] == int((force > 300000).sum()) and ex["n"] == 12
    assert ex["lower"] <= ex["probability"] <= ex["upper"] and ex["confidence"] == 0.9
    held = [r["braking_time_s"] for r in rows]
    ex_t = next(e for e in report["exceedance"] if e["limit"] == "braking_time_s > 0.5")
    assert ex_t["no_value"] == sum(t is None for t in held)
    assert ex_t["exceeded"] == sum(t is not None and t > 0.5 for t in held)
    for kind in ("hist", "cdf"):
        png = tmp_path / "report" / f"{kind}_peak_rope_force_N.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "peak_rope_force_N > 300000" in stdout and "90% interval" in stdout
    # more runs: the first twelve are kept, not re-run, and keep their values
    rc, _, err = cli(capsys, "montecarlo", small_study, "--out", out, "--runs", "15")
    assert rc == 0, err
    assert "12 already in the table, 3 to run" in err
    again = pq.read_table(out).to_pylist()
    assert again[:12] == rows and len(again) == 15
    # another seed cannot continue this table
    small_study.write_text(small_study.read_text().replace("seed: 7", "seed: 8"))
    rc, _, err = cli(capsys, "montecarlo", small_study, "--out", out)
    assert rc == 2 and "other fixed settings" in err


def test_montecarlo_on_a_local_dask_cluster_equals_local_processes(tmp_path, capsys,
                                                                    small_study):
    rc, _, err = cli(capsys, "montecarlo", small_study, "--runs", "6", "--out",
                     tmp_path / "local.parquet", "--jobs", "2", "-q")
    assert rc == 0, err
    rc, _, err = cli(capsys, "montecarlo", small_study, "--runs", "6", "--out",
                     tmp_path / "dask.parquet", "--scheduler", "local", "--jobs", "2", "-q")
    assert rc == 0, err

    def cells(path):
        return [{k: v for k, v in r.items() if k != "wall_time_s"}
                for r in pq.read_table(path).to_pylist()]
    assert cells(tmp_path / "dask.parquet") == cells(tmp_path / "local.parquet")


def test_example_study_loads_and_its_bounds_are_valid_configurations(capsys, tmp_path):
    study = load_study(EXAMPLE)
    assert study.runs == 1000 and len(study.uncertain) == 9 and len(study.limits) == 4
    rc, _, err = cli(capsys, "montecarlo", EXAMPLE, "--runs", "2", "--out",
                     tmp_path / "ex.csv", "--jobs", "1", "-q")
    assert rc == 0, err
    assert len((tmp_path / "ex.csv").read_text().splitlines()) == 3
