"""Issue 25, item 10: recording limits kept, damaged files said to be damaged.

Probes: ``record_max_size_mb=0.01`` wrote files 4.8 to 137 times the cap (one lockstep step of
5 s made one 1.37 MB file, the size was only checked between ticks and only counted what was on
disk); the last file of a split run could hold only a status message; an MCAP file with 64
bytes flipped in the middle reported "not finished (writer killed?)" with exit status 0 and
dropped 55 % of its samples without saying so."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.cli.main import main  # noqa: E402
from crane_brake_sim.recording.mcap_reader import read_run  # noqa: E402

CAP_MB = 0.05


def _messages(path: Path) -> dict[str, int]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {summary.channels[c].topic.rsplit("/", 1)[-1]: n
            for c, n in summary.statistics.channel_message_counts.items()}


def test_one_long_lockstep_step_is_split_within_the_size_cap(tmp_path):
    from crane_brake_sim.testing import CraneSim

    with CraneSim(tmp_path / "cap", {"rope_length_m": 30.0, "record_max_size_mb": CAP_MB},
                  step_s=2.0) as sim:
        sim.step()                  # 2 s (2001 samples) in one tick
        sim.stop()
        sim.step()
    files = sorted(sim.mcap_files, key=lambda p: (len(p.name), p.name))
    assert len(files) > 3
    sizes = [p.stat().st_size for p in files]
    assert max(sizes) <= CAP_MB * 1e6, sizes
    total = 0
    for path in files:
        counts = _messages(path)
        assert counts.get("rope_force", 0) > 0, (path, counts)   # no status-only file
        rec = read_run(path, with_status=False)               # report can read each one
        assert not rec.damage
        total += len(rec)
    assert total == 4001                                         # every sample once


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    d = tmp_path_factory.mktemp("damaged")
    assert main(["simulate", "--duration", "2", "--out", str(d / "good.mcap"), "-q"]) == 0
    data = bytearray((d / "good.mcap").read_bytes())
    middle = len(data) // 2
    for i in range(64):
        data[middle + i] ^= 0xFF
    (d / "bad.mcap").write_bytes(bytes(data))
    return d


def test_report_of_a_damaged_file_says_what_was_lost_and_fails(damaged, capsys):
    good = read_run(damaged / "good.mcap", with_status=False)
    rc = main(["report", str(damaged / "bad.mcap"), "--no-plots"])
    out, err = capsys.readouterr()
    assert rc == 2
    line = [ln for ln in err.splitlines() if ln.startswith("crane-brake-sim: error:")]
    assert len(line) == 1 and "damaged" in line[0] and "not finished" not in err
    bad = read_run(damaged / "bad.mcap", with_status=False)
    lost = len(good) - len(bad)
    assert lost > 0
    # the count said is the count missing (give or take the one sample torn across topics)
    said = int(line[0].split(" telemetry samples are lost")[0].split()[-3])
    assert abs(said - lost) <= 1, (said, lost, line[0])
    # the chunks after the damaged one are read: far more than the first half survives
    assert len(bad) > 0.9 * len(good)
    assert "emergency stop" in out          # the summary of what could be read is shown


def test_replay_of_a_damaged_file_is_refused(damaged, capsys):
    rc = main(["simulate", "--from", str(damaged / "bad.mcap"), "-q"])
    _, err = capsys.readouterr()
    assert rc == 2 and "damaged" in err


def test_a_killed_writers_file_is_still_read_to_where_it_ends(damaged, capsys, tmp_path):
    data = (damaged / "good.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    rc = main(["report", str(cut), "--no-plots", "-q"])
    _, err = capsys.readouterr()
    assert rc == 0 and "not finished" in err


def test_every_output_directory_needs_its_parent(tmp_path, capsys):
    for argv in (["simulate", "--duration", "0.1", "--csv", tmp_path / "no" / "csv"],
                 ["simulate", "--duration", "0.1", "--plot", tmp_path / "no" / "plots"],
                 ["simulate", "--duration", "0.1", "--json", tmp_path / "no" / "s.json"]):
        rc = main([str(a) for a in argv])
        _, err = capsys.readouterr()
        assert rc == 2 and "does not exist" in err, (argv, err)
    assert not (tmp_path / "no").exists()


@pytest.mark.parametrize("errno_, with_name", [(30, True), (28, False)])
def test_a_write_error_names_the_users_file_not_the_temporary_one(tmp_path, capsys, monkeypatch,
                                                                   errno_, with_name):
    """EROFS names the temporary file, ENOSPC from a write names none: the user's table is
    named either way (as root a read-only directory cannot be made, so the error is raised
    where the file system would raise it: renaming the finished table into place)."""
    import os

    from crane_brake_sim import files

    table = tmp_path / "sw.csv"

    def failing_replace(src, dst):
        if str(dst) == str(table):
            raise (OSError(errno_, os.strerror(errno_), str(src)) if with_name
                   else OSError(errno_, os.strerror(errno_)))
        return os.rename(src, dst)

    monkeypatch.setattr(files.os, "replace", failing_replace)
    rc = main(["sweep", "--grid", "rope_length_m=3,6", "--duration", "0.1", "-j", "1",
               "--out", str(table), "-q"])
    _, err = capsys.readouterr()
    assert rc == 2 and f"{table}: {os.strerror(errno_)}" in err and ".tmp-" not in err, err
    assert not table.exists() and table.with_name("sw.csv.partial").exists()  # nothing lost
