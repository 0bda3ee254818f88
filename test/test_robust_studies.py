"""Issue 25, items 3, 4 and 7: studies sized before they start, a ``--scheduler`` that is not a
Dask scheduler, YAML 1.1 base-60 numbers on the command line.

Probes: ``sweep --grid rope_length_m=2:43:10000000`` validated points for over an hour at
3.4 GB; a 50 MB study file ran past 900 s; ``--scheduler`` at a silent TCP service hung for
ever, at an HTTP server ended in ``_ArrayMemoryError: Unable to allocate 3.07 EiB``;
``--scheduler ""`` ran locally; ``--set motor_speed_rpm=5:00`` ran at 300 rpm."""
from __future__ import annotations

import socket
import sys
import threading
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from cli_runner import cli  # noqa: E402
from crane_brake_sim.studies import runner as R  # noqa: E402

FAST = ["--duration", "0.1", "--jobs", "1", "-q"]


def error_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("crane-brake-sim: error:")]
    assert len(lines) == 1, err
    return lines[0]


# --------------------------------------------------------------------------- item 3: size

def test_an_axis_of_ten_million_values_is_refused_at_once(tmp_path, capsys):
    rc, _, err = cli(capsys, "sweep", "--grid", "rope_length_m=2:43:10000000", *FAST,
                     "--out", tmp_path / "t.csv")
    assert rc == 2 and "10,000,000" in error_line(err)
    assert not list(tmp_path.iterdir())


def test_a_grid_of_ten_million_points_is_sized_and_refused(tmp_path, capsys):
    rc, _, err = cli(capsys, "sweep", "--grid", "rope_length_m=2:43:4000",
                     "--grid", "payload_mass_kg=8000:32000:2500", *FAST, "--yes",
                     "--out", tmp_path / "t.csv")
    line = error_line(err)
    assert rc == 2 and "10,000,000 runs" in line and " h on " in line and "memory" in line
    assert not list(tmp_path.iterdir())


def test_a_large_grid_needs_yes(tmp_path, capsys):
    rc, _, err = cli(capsys, "sweep", "--grid", "rope_length_m=2:43:200",
                     "--grid", "payload_mass_kg=8000:32000:100", *FAST,
                     "--out", tmp_path / "t.csv")
    line = error_line(err)
    assert rc == 2 and "20,000 runs" in line and "--yes" in line


def test_a_huge_study_file_is_refused_before_it_is_parsed(tmp_path, capsys):
    study = tmp_path / "big.yaml"
    with open(study, "w") as f:
        f.write("runs: 10\nseed: 1\nuncertain:\n  rope_length_m: {distribution: uniform, "
                "min: 5, max: 10}\nlimits:\n")
        for i in range(60_000):
            f.write(f"  column_{i:06d}: {{max: 1}}\n")
    rc, _, err = cli(capsys, "montecarlo", study, "-j", "1", "-q", "--out", tmp_path / "r.csv")
    line = error_line(err)
    assert rc == 2 and str(study) in line and "MB" in line


def test_many_monte_carlo_runs_need_yes(tmp_path, capsys):
    study = REPO_ROOT / "config" / "studies" / "brake_scatter_hoisting.yaml"
    rc, _, err = cli(capsys, "montecarlo", study, "--runs", "50000", "-j", "1", "-q",
                     "--out", tmp_path / "r.csv")
    assert rc == 2 and "50,000 runs" in error_line(err) and "--yes" in err


def test_a_long_faults_schedule_is_parsed_once(tmp_path, monkeypatch):
    from crane_brake_sim.model import parameters as P

    scenario = tmp_path / "faults.yaml"
    scenario.write_text("faults:\n" + "".join(
        f"  - {{at_s: {0.001 * i:.3f}, brake: brake4, capacity_factor: 0.5}}\n"
        for i in range(2000)))
    parses = []
    real = P.load_yaml_text
    monkeypatch.setattr(P, "load_yaml_text", lambda text, path: parses.append(path) or
                        real(text, path))
    config = P.load_config(scenario)
    assert len(config.faults) == 2000
    assert sum(1 for p in parses if Path(p) == scenario) == 1


# --------------------------------------------------------------------------- item 4: scheduler

class _Server:
    """A TCP service on localhost that is not a Dask scheduler: ``banner`` is what it sends
    on accepting a connection (None: nothing, ever)."""

    def __init__(self, banner: bytes | None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.banner = banner
        self.conns: list[socket.socket] = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()


    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.banner is not None:
                conn.sendall(self.banner)

    def close(self) -> None:
        self.sock.close()
        for c in self.conns:
            c.close()


@pytest.mark.parametrize("banner, needle", [
    (None, "sent nothing within 2 s"),
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "HTTP/1.1 400"),
])
def test_a_service_that_is_not_a_dask_scheduler_is_named(tmp_path, capsys, monkeypatch,
                                                           banner, needle):
    monkeypatch.setattr(R, "CONNECT_TIMEOUT_S", 2.0)
    server = _Server(banner)
    try:
        rc, _, err = cli(capsys, "sweep", "--grid", "rope_length_m=5,10", *FAST,
                         "--scheduler", server.address, "--out", tmp_path / "t.csv")
    finally:
        server.close()
    line = error_line(err)
    assert rc == 2 and server.address in line and "not a Dask scheduler" in line
    assert needle in line


@pytest.mark.parametrize("command", ["sweep", "worstcase"])
def test_an_empty_scheduler_is_refused(tmp_path, capsys, command):
    axis = ["--grid", "rope_length_m=5,10"] if command == "sweep" else [
        "--bound", "rope_length_m=5:10"]
    rc, _, err = cli(capsys, command, *axis, "-j", "1", "-q", "--scheduler", "")
    assert rc == 2 and "--scheduler ''" in error_line(err)


# --------------------------------------------------------------------------- item 7: base 60

@pytest.mark.parametrize("argv", [
    ["simulate", "--set", "motor_speed_rpm=5:00", "--duration", "0.1"],
    ["sweep", "--grid", "motor_speed_rpm=5:00,6:00", *FAST],
    ["worstcase", "--bound", "motor_speed_rpm=1:2:3", "-j", "1", "-q"],
])
def test_base_60_numbers_are_refused(tmp_path, capsys, argv):
    rc, out, err = cli(capsys, *argv, *(["--out", tmp_path / "t.csv"]
                                         if argv[0] == "sweep" else []))
    line = error_line(err)
    assert rc == 2 and "motor_speed_rpm" in line and "base-60" in line
    assert out == ""


def test_plain_numbers_still_parse():
    from crane_brake_sim.model.parameters import parse_overrides

    assert parse_overrides(["motor_speed_rpm=300", "rope_length_m=1e1",
                            "brakes.brake4.failed=true"]) == {
        "motor_speed_rpm": 300.0, "rope_length_m": 10.0, "brakes.brake4.failed": True}
