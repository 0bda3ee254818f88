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
