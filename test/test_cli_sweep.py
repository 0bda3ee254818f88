"""crane-brake-sim sweep and plot: grid parsing, parallel runs vs the model, resume, plots."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # the package is not installed in the venv
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.cli.common import extend_summary, flatten_summary  # noqa: E402
from crane_brake_sim.studies import StudyError  # noqa: E402
from crane_brake_sim.studies import grid as S  # noqa: E402
from crane_brake_sim.studies import points  # noqa: E402
from cli_runner import cli, interrupt_run_point_at, read_csv  # noqa: E402
from crane_brake_sim.model.parameters import load_config  # noqa: E402
from crane_brake_sim.numerics import batch, simulator  # noqa: E402

SCENARIOS = REPO_ROOT / "config" / "scenarios"
PNG = b"\x89PNG\r\n\x1a\n"


def model_row(config) -> dict[str, str]:
    flat = flatten_summary(extend_summary(batch.simulate(config).summary, config))
    from crane_brake_sim.cli.export import csv_value

    return {k: csv_value(v) for k, v in flat.items()}


# --------------------------------------------------------------------------- grid parsing

def test_grid_parsing():
    a = S.parse_grid_arg("rope_length_m=2:43:21")
    assert a.keys == ("rope_length_m",) and len(a.values) == 21
    assert a.values[0] == 2.0 and a.values[-1] == 43.0 and a.values[1] == 4.05
    a = S.parse_grid_arg("motor_speed_rpm=712,-712,71.2")
    assert a.values == (712.0, -712.0, 71.2)
    a = S.parse_grid_arg("brakes.brake4.ramp_s+brakes.brake6.ramp_s=0.1,0.3")
    assert a.keys == ("brakes.brake4.ramp_s", "brakes.brake6.ramp_s")
    points = S.expand([S.parse_grid_arg("brakes.brake4.failed=false,true"), a])
    assert points[1] == {"brakes.brake4.failed": False, "brakes.brake4.ramp_s": 0.3,
                         "brakes.brake6.ramp_s": 0.3}
    assert len(points) == 4
    for bad, needle in (("rope_length_m", "expected KEY="),
                        ("nope=1,2", "nope: unknown parameter"),
                        ("rope_length_m=2:43:0", "count"),
                        ("rope_length_m=-1,2", "rope_length_m = -1"),
                        ("girder_modes=1.5", "girder_modes"),
                        ("rope_length_m=2,2", "repeated value"),
                        ("rope_length_m=2,,3", "empty value")):
        with pytest.raises(StudyError, match=needle):
            S.parse_grid_arg(bad)


def test_grid_file(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text(
        "scenario: scenario_b.yaml\n"
        "set:\n  simulation:\n    duration_s: 0.4\n"
        "grid:\n"
        "  rope_length_m: {start: 5, stop: 15, count: 3}\n"
        "  brakes.brake4.capacity_Nm+brakes.brake6.capacity_Nm: [630, 1250]\n")
    (tmp_path / "scenario_b.yaml").write_text((SCENARIOS / "scenario_b.yaml").read_text())
    axes, scenario, fixed = S.load_grid_file(grid)
    assert [a.name for a in axes] == ["rope_length_m",
                                      "brakes.brake4.capacity_Nm+brakes.brake6.capacity_Nm"]
    assert axes[0].values == (5.0, 10.0, 15.0)
    assert Path(scenario) == (tmp_path / "scenario_b.yaml").resolve()
    assert fixed == {"simulation.duration_s": 0.4}
    (tmp_path / "bad.yaml").write_text("grid: {rope_length_m: [1]}\nextra: 1\n")
    with pytest.raises(StudyError, match="unknown top-level keys extra"):
        S.load_grid_file(tmp_path / "bad.yaml")


# --------------------------------------------------------------------------- runs

def test_sweep_rows_match_the_model(tmp_path, capsys):
    out = tmp_path / "t.csv"
    rc, stdout, err = cli(capsys, "sweep", "--grid", "motor_speed_rpm=712,-356",
                          "--grid", "rope_length_m=2:12:2", "--duration", "0.6",
                          "--jobs", "2", "--out", out)
    assert rc == 0, err
    assert not out.with_name("t.csv.partial").exists()
    rows = read_csv(out)
    header = list(rows[0])
    assert header[:3] == ["motor_speed_rpm", "rope_length_m", "run_status"]
    assert header[-3:] == ["wall_time_s", "base_hash", "error"]
    # grid order, first axis slowest
    assert [(r["motor_speed_rpm"], r["rope_length_m"]) for r in rows] == [
        ("712.0", "2.0"), ("712.0", "12.0"), ("-356.0", "2.0"), ("-356.0", "12.0")]
    base = load_config(overrides={"simulation.duration_s": 0.6})
    for r in rows:
        assert r["run_status"] == "ok" and r["error"] == ""
        config = base.with_overrides({"motor_speed_rpm": float(r["motor_speed_rpm"]),
                                      "rope_length_m": float(r["rope_length_m"])})
        expected = model_row(config)
        for key in ("peak_rope_force_N", "braking_time_s", "braking_distance_m",
                    "peak_shaft_torque_Nm.ts3", "min_shaft_torque_Nm.ts2",
                    "friction_work_J.brake4", "final_brake_torque_Nm.brake6",
                    "stick_slip_transitions.brake4", "reversed_before_stop",
                    "peak_girder_moment_Nm", "max_abs_shaft_torque_Nm"):
            assert r[key] == expected[key], (key, r)
    assert "sweep [" in err and "4/4" in err           # progress bar on stderr
    assert "worst case" in stdout and "peak rope force" in stdout


def test_sweep_resume(tmp_path, capsys):
    out = tmp_path / "r.csv"
    args = ["sweep", "--grid", "rope_length_m=3,9", "--duration", "0.3", "--jobs", "1",
            "--out", out]
    rc, _, err = cli(capsys, *args, "--grid", "motor_speed_rpm=712")
    assert rc == 0, err
    first = {r["rope_length_m"]: r for r in read_csv(out)}
    # extend the grid: the two rows already there are kept, not re-run
    rc, _, err = cli(capsys, *args, "--grid", "motor_speed_rpm=712,-712")
    assert rc == 0, err
    assert "2 already in the table, 2 to run" in err
    rows = read_csv(out)
    assert len(rows) == 4
    for r in rows:
        if r["motor_speed_rpm"] == "712.0":
            assert r == first[r["rope_length_m"]]
    # an interrupted sweep: OUT.partial with a complete row and a row cut by a kill
    partial = out.with_name("r.csv.partial")
    text = out.read_text().splitlines(keepends=True)
    out.unlink()
    partial.write_text(text[0] + text[1] + text[2][: len(text[2]) // 2])
    rc, _, err = cli(capsys, *args, "--grid", "motor_speed_rpm=712,-712")
    assert rc == 0, err
    assert "dropped 1 incomplete" in err and "1 already in the table, 3 to run" in err
    assert not partial.exists()
    assert [(r["rope_length_m"], r["motor_speed_rpm"]) for r in read_csv(out)] == [
        ("3.0", "712.0"), ("3.0", "-712.0"), ("9.0", "712.0"), ("9.0", "-712.0")]
    # another fixed setting or another grid cannot continue this table
    rc, _, err = cli(capsys, *args, "--grid", "motor_speed_rpm=712,-712", "--set",
                     "payload_mass_kg=20000")
    assert rc == 2 and "other fixed settings" in err
    rc, _, err = cli(capsys, *args)
    assert rc == 2 and "holds a sweep over rope_length_m, motor_speed_rpm" in err
    rc, _, err = cli(capsys, *args, "--fresh")
    assert rc == 0 and len(read_csv(out)) == 2


def test_sweep_interrupted_then_resumed(tmp_path, capsys, monkeypatch):
    out = tmp_path / "i.csv"
    real = interrupt_run_point_at(monkeypatch, 3)
    args = ["sweep", "--grid", "rope_length_m=3,6,9,12", "--duration", "0.25", "--jobs", "1",
            "--out", out]
    rc, _, err = cli(capsys, *args)
    assert rc == 130 and "interrupted: 2/4 rows saved" in err
    assert not out.exists()                       # no finished-looking table
    assert len(read_csv(out.with_name("i.csv.partial"))) == 2
    monkeypatch.setattr(points, "run_point", real)
    rc, _, err = cli(capsys, *args)
    assert rc == 0 and "2 already in the table, 2 to run" in err
    assert len(read_csv(out)) == 4


def test_sweep_failed_run_is_recorded_and_retried(tmp_path, capsys, monkeypatch):
    out = tmp_path / "f.csv"
    real = batch.simulate

    def fails_for_long_ropes(config, *a, **k):
        if config.rope_length_m > 10:
            raise simulator.SimulationError("chattering (test)")
        return real(config, *a, **k)

    monkeypatch.setattr(batch, "simulate", fails_for_long_ropes)
    args = ["sweep", "--grid", "rope_length_m=3,20", "--duration", "0.25", "--jobs", "1",
            "--out", out]
    rc, _, err = cli(capsys, *args)
    assert rc == 3 and "1 run(s) failed" in err
    rows = read_csv(out)
    assert [r["run_status"] for r in rows] == ["ok", "error"]
    assert "chattering (test)" in rows[1]["error"]
    monkeypatch.setattr(batch, "simulate", real)
    rc, _, err = cli(capsys, *args)
    assert rc == 0 and "1 already in the table, 1 to run" in err
    assert [r["run_status"] for r in read_csv(out)] == ["ok", "ok"]


def test_sweep_bad_points_are_input_errors(tmp_path, capsys):
    rc, _, err = cli(capsys, "sweep", "--grid", "trolley_position_m=1,30", "--out",
                     tmp_path / "x.csv")
    assert rc == 2 and "trolley_position_m = 30" in err
    rc, _, err = cli(capsys, "sweep", "--out", tmp_path / "x.csv")
    assert rc == 2 and "no grid" in err
    rc, _, err = cli(capsys, "sweep", "--grid", "rope_length_m=3", "--grid", "rope_length_m=4",
                     "--out", tmp_path / "x.csv")
    assert rc == 2 and "given twice" in err
    rc, _, err = cli(capsys, "sweep", "--grid", "rope_length_m=3", "--out",
                     tmp_path / "no" / "x.csv")
    assert rc == 2 and "does not exist" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- plots

def test_sweep_plots_and_plot_command(tmp_path, capsys):
    grid = tmp_path / "fig.yaml"
    grid.write_text("set: {simulation.duration_s: 0.7, simulation.sample_rate_hz: 1000}\n"
                    "grid:\n"
                    "  motor_speed_rpm: [712, -712]\n"
                    "  trolley_position_m: [11.305, 0.245]\n"
                    "  rope_length_m: '2:22:3'\n")
    out = tmp_path / "fig15.csv"
    rc, _, err = cli(capsys, "sweep", "--grid-file", grid, "--out", out, "--plot",
                     tmp_path / "figs", "--y", "peak_rope_force_N", "--y", "braking_time_s")
    assert rc == 0, err
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["fig15_braking_time_s.png", "fig15_peak_rope_force_N.png"]  # 12 runs
    # small grid: the history overlays too (Figures 9-11, 13)
    out2 = tmp_path / "ramp.csv"
    rc, _, err = cli(capsys, "sweep", "--grid", "brakes.brake4.ramp_s+brakes.brake6.ramp_s="
                     "0.1,0.3", "--grid", "brakes.brake4.failed=false,true", "--duration", "0.8",
                     "--set", "simulation.sample_rate_hz=1000", "--out", out2, "--plot",
                     tmp_path / "hist", "--jobs", "1")
    assert rc == 0, err
    names = sorted(p.name for p in (tmp_path / "hist").iterdir())
    for kind in ("shaft_torques", "brake_torques", "rope_force", "girder_moment"):
        assert f"ramp_histories_{kind}.png" in names
    assert "ramp_peak_rope_force_N.png" in names
    for p in (tmp_path / "hist").iterdir():
        assert p.read_bytes()[:8] == PNG
    # plot command on an existing table
    rc, _, err = cli(capsys, "plot", out, "--out", tmp_path / "again", "--x", "rope_length_m",
                     "--panels", "trolley_position_m")
    assert rc == 0, err
    assert (tmp_path / "again" / "fig15_peak_rope_force_N.png").read_bytes()[:8] == PNG
    rc, _, err = cli(capsys, "plot", out, "--out", tmp_path / "x", "--x", "payload_mass_kg")
    assert rc == 2 and "not a grid column" in err
    assert not (tmp_path / "x").exists()
