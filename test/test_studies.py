"""Study engine backends and table formats with real parts: Parquet read back with pyarrow,
a real `dask scheduler` with two `dask worker` processes on localhost, a LocalCluster.

The model rows of every backend must be identical to the local processes' rows (same inputs,
same deterministic model); only wall_time_s differs.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.cli.main import main  # noqa: E402
from cli_runner import cli, read_csv  # noqa: E402
from crane_brake_sim.studies import runner as R  # noqa: E402
from crane_brake_sim.studies.table import unit_of  # noqa: E402

GRID = ["--grid", "motor_speed_rpm=712,-356", "--grid", "rope_length_m=3:12:3",
        "--duration", "1.0"]
NOT_COMPARED = {"wall_time_s"}


def model_cells(rows):
    return [{k: v for k, v in r.items() if k not in NOT_COMPARED} for r in rows]


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    """The reference: the grid on local worker processes, as CSV text rows."""
    out = tmp_path_factory.mktemp("local") / "local.csv"
    assert main(["sweep", *GRID, "--jobs", "2", "--out", str(out), "-q"]) == 0
    return read_csv(out)


# --------------------------------------------------------------------------- Parquet

def test_parquet_table_holds_the_csv_values_with_units(tmp_path, capsys, local_rows):
    out = tmp_path / "t.parquet"
    rc, stdout, err = cli(capsys, "sweep", *GRID, "--jobs", "2", "--out", out)
    assert rc == 0, err
    assert not (tmp_path / "t.parquet.partial.csv").exists()
    table = pq.read_table(out)
    rows = table.to_pylist()
    assert len(rows) == len(local_rows) == 6
    for got, want in zip(rows, local_rows):
        assert got["motor_speed_rpm"] == float(want["motor_speed_rpm"])
        assert got["rope_length_m"] == float(want["rope_length_m"])
        assert got["run_status"] == "ok"
        for col in ("peak_rope_force_N", "braking_time_s", "peak_shaft_torque_Nm.ts3",
                    "friction_work_J.brake4"):
            assert got[col] == float(want[col]), col      # exact: float64, repr round trip
        assert got["stick_slip_transitions.brake4"] == int(want["stick_slip_transitions.brake4"])
        assert got["reversed_before_stop"] is (want["reversed_before_stop"] == "true")
    schema = table.schema
    units = {name: schema.field(name).metadata[b"unit"].decode() for name in schema.names}
    assert units["peak_rope_force_N"] == "N"
    assert units["peak_shaft_torque_Nm.ts3"] == "N m"
    assert units["braking_time_s"] == "s" and units["braking_distance_m"] == "m"
    assert units["motor_speed_rpm"] == "rpm" and units["friction_work_J.brake4"] == "J"
    assert units["dynamic_factor"] == "" and units["run_status"] == ""
    assert str(schema.field("peak_rope_force_N").type) == "double"
    assert str(schema.field("stick_slip_transitions.brake4").type) == "int64"
    assert str(schema.field("reversed_before_stop").type) == "bool"
    assert b"crane_brake_sim.table" in schema.metadata
    # resume from the Parquet table: the grid grows, the old rows are kept, not re-run
    rc, _, err = cli(capsys, "sweep", *GRID, "--grid", "payload_mass_kg=32816", "--out", out)
    assert rc == 2 and "holds a sweep over" in err      # other grid keys: refused
    rc, _, err = cli(capsys, "sweep", "--grid", "motor_speed_rpm=712,-356,178", "--grid",
                     "rope_length_m=3:12:3", "--duration", "1.0", "--jobs", "1", "--out", out)
    assert rc == 0 and "6 already in the table, 3 to run" in err
    assert pq.read_table(out).num_rows == 9
    # the plot command reads Parquet tables too
    rc, _, err = cli(capsys, "plot", out, "--out", tmp_path / "figs", "--y", "braking_time_s")
    assert rc == 0, err
    assert (tmp_path / "figs" / "t_braking_time_s.png").exists()


def test_unit_of_column_names():
    assert unit_of("final_brake_torque_Nm.brake6") == "N m"
    assert unit_of("peak_friction_power_W") == "W"
    assert unit_of("payload_mass_kg") == "kg"
    assert unit_of("brakes.brake4.delay_s") == "s"      # the unit is after the last dot too
    assert unit_of("run") == ""


# --------------------------------------------------------------------------- Dask

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def dask_cluster(tmp_path):
    """A real `dask scheduler` and two single-threaded `dask worker` processes on 127.0.0.1."""
    from distributed import Client

    dask = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO_ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    logs = []
    procs = []

    def start(name, *args):
        log = open(tmp_path / f"{name}.log", "w")
        logs.append(log)
        procs.append(subprocess.Popen([dask, *args], env=env, cwd=tmp_path, stdout=log,
                                      stderr=subprocess.STDOUT))

    start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port),
          "--no-dashboard")
    for n in (1, 2):
        start(f"worker{n}", "worker", address, "--nthreads", "1", "--no-dashboard",
              "--host", "127.0.0.1", "--name", f"w{n}")
    try:
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()


def test_sweep_on_a_dask_scheduler_with_two_workers(tmp_path, capsys, local_rows, dask_cluster):
    out = tmp_path / "d.csv"
    # half of the grid first, then the whole grid: the resume works the same on Dask
    rc, _, err = cli(capsys, "sweep", "--grid", "motor_speed_rpm=712", "--grid",
                     "rope_length_m=3:12:3", "--duration", "1.0", "--scheduler", dask_cluster,
                     "--out", out)
    assert rc == 0, err
    assert f"2 Dask worker thread(s) at {dask_cluster}" in err
    rc, stdout, err = cli(capsys, "sweep", *GRID, "--scheduler", dask_cluster, "--out", out)
    assert rc == 0, err
    assert "3 already in the table, 3 to run" in err
    assert model_cells(read_csv(out)) == model_cells(local_rows)


def test_sweep_on_a_local_dask_cluster(tmp_path, capsys, local_rows):
    out = tmp_path / "lc.parquet"
    rc, _, err = cli(capsys, "sweep", *GRID, "--scheduler", "local", "--jobs", "2", "--out", out)
    assert rc == 0, err
    assert "Dask worker thread(s) at LocalCluster" in err
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", tmp_path / "lc.csv", "--jobs", "1")
    assert rc == 0, err
    parquet_as_text = [{k: ("" if v is None else v) for k, v in r.items()}
                       for r in read_csv(tmp_path / "lc.csv")]
    assert model_cells(parquet_as_text) == model_cells(local_rows)
    assert pq.read_table(out).num_rows == 6


def test_no_scheduler_is_a_clear_input_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(R, "CONNECT_TIMEOUT_S", 2.0)
    address = f"tcp://127.0.0.1:{_free_port()}"       # nothing listens there
    rc, _, err = cli(capsys, "sweep", *GRID, "--scheduler", address, "--out", tmp_path / "x.csv")
    assert rc == 2
    assert f"--scheduler {address}: no Dask scheduler answered within 2 s" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()


def test_workers_with_other_model_code_are_refused(tmp_path, capsys, monkeypatch):
    # this process pretends to run other model code than the LocalCluster's workers
    monkeypatch.setattr(R, "local_model_digest", lambda: "0000000000000000")
    rc, _, err = cli(capsys, "sweep", *GRID, "--scheduler", "local", "--jobs", "1", "--out",
                     tmp_path / "x.csv")
    assert rc == 2
    assert "run other model code (digest " in err and "here 0000000000000000" in err
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("kind", ["grid", "study"])
def test_study_files_refuse_duplicate_keys_and_binary_files(tmp_path, kind):
    from crane_brake_sim.studies import StudyError
    from crane_brake_sim.studies.grid import load_grid_file
    from crane_brake_sim.studies.sampling import load_study

    load = load_grid_file if kind == "grid" else load_study
    dup = tmp_path / "dup.yaml"
    dup.write_text("runs: 10\nseed: 1\nruns: 20\n")
    with pytest.raises(StudyError, match=r"key 'runs' given twice \(first at line 1\)"):
        load(dup)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    with pytest.raises(StudyError, match="not a text file"):
        load(binary)


def test_a_scenario_fault_schedule_reaches_the_sweep_workers(tmp_path, capsys):
    """The scenario's faults: go with the base configuration to every worker process."""
    import yaml

    scenario = tmp_path / "faulty.yaml"
    scenario.write_text(yaml.safe_dump({
        "extends": str(Path(__file__).resolve().parents[1] / "config" / "scenarios"
                       / "scenario_b.yaml"),
        "faults": [{"at_s": 0.35, "brake": "brake4", "capacity_factor": 0.0}]}))
    rows = {}
    for name, args in (("faulty", [scenario]), ("intact", [])):
        out = tmp_path / f"{name}.csv"
        rc, _, err = cli(capsys, "sweep", *args, "--grid", "payload_mass_kg=32816,30000",
                         "--duration", "6", "--jobs", "2", "--out", out, "-q")
        assert rc == 0, err
        rows[name] = read_csv(out)
    from crane_brake_sim.model.parameters import load_config
    from crane_brake_sim.numerics.batch import simulate

    expected = simulate(load_config(scenario, overrides={"simulation.duration_s": 6.0})
                        ).summary["braking_time_s"]
    assert float(rows["faulty"][0]["braking_time_s"]) == pytest.approx(expected, rel=1e-12)
    assert float(rows["faulty"][0]["braking_time_s"]) > 2 * float(
        rows["intact"][0]["braking_time_s"])
