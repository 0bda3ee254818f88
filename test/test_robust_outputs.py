"""Issue 25, items 1 and 10: no output may overwrite an input or another output; every
output follows one rule for its directory; write errors name the user's file.

Each case is a probe of the issue kept as a test: the command must refuse with one line
``crane-brake-sim: error: ...`` naming both files, exit status 2, and leave every file as it
was (bytes compared)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.cli.main import main  # noqa: E402
from cli_runner import cli  # noqa: E402

SCENARIOS = REPO_ROOT / "config" / "scenarios"
SHORT = ["--duration", "0.2", "--set", "simulation.sample_rate_hz=500",
         "--set", "simulation.pre_stop_s=0.02"]


def error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("crane-brake-sim: error:")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    rc = main(["simulate", *SHORT, "--out", str(d / "run.mcap"), "-q"])
    assert rc == 0
    return d / "run.mcap"


def _copy(src: Path, dst: Path) -> Path:
    dst.write_bytes(src.read_bytes())
    return dst


def test_report_json_over_the_recording_is_refused(recording, tmp_path, capsys):
    rec = _copy(recording, tmp_path / "X.mcap")
    before = rec.read_bytes()
    rc, _, err = cli(capsys, "report", rec, "--json", rec, "--no-plots")
    assert rc == 2
    line = error_line(err)
    assert "--json" in line and str(rec) in line and "same file" in line
    assert rec.read_bytes() == before


def test_a_symlink_to_the_input_counts_as_the_input(recording, tmp_path, capsys):
    rec = _copy(recording, tmp_path / "X.mcap")
    link = tmp_path / "summary.json"
    link.symlink_to(rec)
    before = rec.read_bytes()
    rc, _, err = cli(capsys, "report", rec, "--json", link, "--no-plots")
    assert rc == 2 and "same file" in error_line(err)
    assert rec.read_bytes() == before and link.is_symlink()


def test_a_hard_link_to_the_input_counts_as_the_input(recording, tmp_path, capsys):
    rec = _copy(recording, tmp_path / "X.mcap")
    hard = tmp_path / "other.json"
    os.link(rec, hard)
    rc, _, err = cli(capsys, "report", rec, "--json", hard, "--no-plots")
    assert rc == 2 and "same file" in error_line(err)
    assert hard.read_bytes() == recording.read_bytes()


def test_simulate_two_outputs_on_one_file_are_refused(tmp_path, capsys):
    f = tmp_path / "F"
    rc, out, err = cli(capsys, "simulate", *SHORT, "--json", f, "--out", f)
    assert rc == 2
    line = error_line(err)
    assert "--json" in line and "--out" in line and "same file" in line
    assert not f.exists() and out == ""  # refused before the run


def test_simulate_from_over_its_own_recording_is_refused(recording, tmp_path, capsys):
    rec = _copy(recording, tmp_path / "NODE.mcap")
    before = rec.read_bytes()
    rc, _, err = cli(capsys, "simulate", "--from", rec, "--out", rec, "-q")
    assert rc == 2
    line = error_line(err)
    assert "--from" in line and "--out" in line
    assert rec.read_bytes() == before


def test_simulate_csv_directory_over_the_scenario_is_refused(tmp_path, capsys):
    scenario = _copy(SCENARIOS / "scenario_b.yaml", tmp_path / "summary.csv")
    before = scenario.read_bytes()
    rc, _, err = cli(capsys, "simulate", scenario, *SHORT, "--csv", tmp_path)
    assert rc == 2 and "--csv" in error_line(err)
    assert scenario.read_bytes() == before


def test_sweep_out_over_its_scenario_is_refused(tmp_path, capsys):
    scenario = _copy(SCENARIOS / "scenario_b.yaml", tmp_path / "s.yaml")
    before = scenario.read_bytes()
    rc, _, err = cli(capsys, "sweep", scenario, "--grid", "rope_length_m=5,10",
                     "--out", scenario, "-j", "1", "-q")
    assert rc == 2 and "scenario" in error_line(err)
    assert scenario.read_bytes() == before


def test_worstcase_json_over_its_scenario_is_refused_before_any_run(tmp_path, capsys):
    scenario = _copy(SCENARIOS / "scenario_b.yaml", tmp_path / "s.yaml")
    rc, _, err = cli(capsys, "worstcase", scenario, "--bound", "rope_length_m=5:10",
                     "--json", scenario, "-q")
    assert rc == 2 and "same file" in error_line(err)
    assert scenario.read_bytes() == (SCENARIOS / "scenario_b.yaml").read_bytes()


def test_distinct_outputs_still_work(recording, tmp_path, capsys):
    rc, _, err = cli(capsys, "report", recording, "--json", tmp_path / "r.json", "--no-plots",
                     "-q")
    assert rc == 0, err
    assert (tmp_path / "r.json").read_text().startswith("{")


def test_dev_null_may_take_two_outputs(tmp_path, capsys):
    rc, _, err = cli(capsys, "simulate", *SHORT, "--json", os.devnull, "--out", os.devnull, "-q")
    assert rc == 0, err
