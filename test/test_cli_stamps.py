"""``simulate --out`` stamps on a fixed origin by default (issue 22 item 10).

Two identical runs wrote different bytes: every message was stamped from the wall clock of the
run. Now the run's start is stamp 0 (simulated time, as the node's sim and lockstep modes stamp
a run) unless ``--wall-clock-stamps`` asks for real times; read back with the independent
reader (mcap).
"""
import time

from mcap.reader import make_reader

from crane_brake_sim.cli.main import main

ARGS = ("simulate", "--set", "rope_length_m=20", "--set", "simulation.pre_stop_s=0.05",
        "--duration", "0.05", "-q")


def stamps(path):
    with open(path, "rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages()]


def test_identical_runs_write_identical_files_stamped_from_zero(tmp_path, capsys):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert main([*ARGS, "--out", str(a)]) == 0
    assert main([*ARGS, "--out", str(b)]) == 0
    capsys.readouterr()
    assert a.read_bytes() == b.read_bytes()
    times = stamps(a)
    assert min(times) == 0                       # the run's first sample
    assert max(times) < 1_000_000_000           # 0.1 s of run: stamps are simulated time


def test_wall_clock_stamps_on_request(tmp_path, capsys):
    out = tmp_path / "w.mcap"
    before = time.time_ns()
    assert main([*ARGS, "--wall-clock-stamps", "--out", str(out)]) == 0
    capsys.readouterr()
    times = stamps(out)
    assert before - 1_000_000 <= min(times) <= time.time_ns()
