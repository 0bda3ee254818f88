"""Issue 25, item 2: resuming a study takes only rows that read back exactly as written.

The probes: a row of ``NAME.partial`` pasted twice gave a finished table with that point twice
(121 rows for 120 points); a cut cell (``972.795403181716`` -> ``972.``) was copied into the
finished table; a partial file with a byte that is not UTF-8 ended in a traceback-like line
without the file's name."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from cli_runner import cli, interrupt_run_point_at, read_csv  # noqa: E402
from crane_brake_sim.studies import points  # noqa: E402
from crane_brake_sim.studies import table as T  # noqa: E402

GRID = ["--grid", "rope_length_m=3,6,9", "--duration", "0.2", "--set",
        "simulation.sample_rate_hz=500", "--jobs", "1", "-q"]


@pytest.fixture
def interrupted(tmp_path, capsys, monkeypatch):
    """A sweep of 3 points stopped after 2 rows: its partial table, as the engine wrote it."""
    out = tmp_path / "sw.csv"
    real = interrupt_run_point_at(monkeypatch, 3)
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", out)
    assert rc == 130, err
    monkeypatch.setattr(points, "run_point", real)
    partial = out.with_name("sw.csv.partial")
    assert len(read_csv(partial)) == 2
    return out, partial


def test_a_row_pasted_twice_gives_one_row_per_point(interrupted, capsys):
    out, partial = interrupted
    lines = partial.read_text().splitlines(keepends=True)
    partial.write_text(lines[0] + lines[1] + lines[2] + lines[1])
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", out)
    assert rc == 0, err
    assert "1 repeated row(s)" in err
    rows = read_csv(out)
    assert [r["rope_length_m"] for r in rows] == ["3.0", "6.0", "9.0"]


def test_a_cut_cell_is_run_again_not_copied(interrupted, capsys):
    out, partial = interrupted
    rows = read_csv(partial)
    header = list(rows[0])
    original = rows[0]["peak_rope_force_N"]
    assert "." in original and len(original) > 6
    cut = original[: original.index(".") + 1]              # 972.795403181716 -> 972.
    lines = partial.read_text().splitlines(keepends=True)
    assert lines[1].count(original) == 1
    lines[1] = lines[1].replace(original, cut)
    partial.write_text("".join(lines))
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", out)
    assert rc == 0, err
    assert "1 damaged row(s)" in err
    finished = read_csv(out)
    assert finished[0]["peak_rope_force_N"] == original     # the re-run, not the cut cell
    assert list(finished[0]) == [c for c in header if c != T.CHECK_COLUMN]


def test_a_damaged_cell_of_an_old_partial_without_checks_is_found_too(interrupted, capsys):
    out, partial = interrupted
    rows = read_csv(partial)
    header = [c for c in rows[0] if c != T.CHECK_COLUMN]
    original = rows[1]["peak_rope_force_N"]
    rows[1]["peak_rope_force_N"] = original[: original.index(".") + 1]
    T.write_csv_table(partial, header, ([r[c] for c in header] for r in rows))
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", out)
    assert rc == 0, err
    assert "1 damaged row(s)" in err
    assert read_csv(out)[1]["peak_rope_force_N"] == original


def test_a_partial_that_is_not_text_names_the_file_and_how_to_continue(interrupted, capsys):
    out, partial = interrupted
    data = bytearray(partial.read_bytes())
    data[len(data) // 2] = 0x8D
    partial.write_bytes(bytes(data))
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", out)
    assert rc == 2
    line = [ln for ln in err.splitlines() if ln.startswith("crane-brake-sim: error:")]
    assert len(line) == 1
    assert str(partial) in line[0] and "0x8d" in line[0] and "--fresh" in line[0]
    assert partial.read_bytes() == bytes(data)              # kept for the user to look at
    rc, _, err = cli(capsys, "sweep", *GRID, "--out", out, "--fresh")
    assert rc == 0 and len(read_csv(out)) == 3
