"""The command line run in-process, as the CLI tests call it, and the CSV tables it writes
read back (shared by the test modules of the CLI and the studies)."""
from __future__ import annotations

import csv
from pathlib import Path

from crane_brake_sim.cli.main import main


def cli(capsys, *argv) -> tuple[int, str, str]:
    """``crane-brake-sim *argv`` in this process: (exit status, stdout, stderr)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's errors (exit status 2) leave through SystemExit
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def interrupt_run_point_at(monkeypatch, n: int):
    """Make the study engine's n-th run (studies.points.run_point) raise KeyboardInterrupt,
    as a Ctrl-C during a sweep does; returns the real run_point, to put back."""
    from crane_brake_sim.studies import points

    real = points.run_point
    calls = []

    def interrupted_at_n(base, point):
        calls.append(point)
        if len(calls) == n:
            raise KeyboardInterrupt
        return real(base, point)

    monkeypatch.setattr(points, "run_point", interrupted_at_n)
    return real
