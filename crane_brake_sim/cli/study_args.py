"""Arguments and messages the study commands share (sweep, montecarlo): where the runs
execute (``--jobs``, ``--scheduler``), the study's messages and progress bar on stderr (the
callbacks of :func:`~crane_brake_sim.studies.engine.run_study`) and the line that reports a
finished study."""
from __future__ import annotations

import os

from .common import CliError, Progress, info, warn


def add_runner_arguments(p) -> None:
    """--jobs and --scheduler: where the runs of a study execute (sweep, montecarlo)."""
    p.add_argument("--jobs", "-j", type=int, default=None,
                   help="local worker processes, or LocalCluster workers with --scheduler "
                        f"local (default: os.cpu_count() = {os.cpu_count()})")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786|local",
                   help="run on a dask.distributed cluster: the address of a running 'dask "
                        "scheduler' (its workers need crane_brake_sim installed), or 'local' "
                        "for a LocalCluster here (default: local worker processes)")


    p.add_argument("--yes", "-y", action="store_true",
                   help=f"run a study of more than {RUNS_WITHOUT_YES:,} runs (without it such a "
                        "study is refused, with its size, before anything runs)")


def check_runner_arguments(args) -> None:
    if args.jobs is not None and args.jobs < 1:
        raise CliError(f"--jobs {args.jobs}: must be >= 1")
    if args.scheduler is not None and not args.scheduler.strip():
        raise CliError("--scheduler '': empty; allowed: tcp://HOST:PORT of a Dask scheduler, "
                       "or 'local' (leave the option out to run on local processes)")


# --------------------------------------------------------------------------- study size
#
# A study is sized before it starts, as ``simulate`` sizes a run: a grid of 10 million points
# used to be validated point by point for over an hour, at 3.4 GB, before the first run.

RUNS_WITHOUT_YES = 10_000
#: model time of a typical run (bench/results: montecarlo_10k 0.019 s, sweep_fig15 0.11 s)
TYPICAL_RUN_S = 0.05
#: memory a run of a study holds until the table is written: its point and its row
#: (measured: 6.0 kB per row of 72 summary columns, about 1 kB per point)
BYTES_PER_RUN = 8_000


def check_study_size(runs: int, what: str, args) -> None:
    """Refuse (exit 2) a study too large for this machine's memory, and one of more than
    RUNS_WITHOUT_YES runs unless ``--yes``; the message gives the runs, the estimated time
    and memory."""
    from .common import MEMORY_SHARE, _bytes_text, available_memory_bytes

    need = runs * BYTES_PER_RUN
    workers = max(1, int(args.jobs or os.cpu_count() or 1))
    hours = runs * TYPICAL_RUN_S / workers / 3600
    size = (f"{runs:,} runs ({what}): about {hours:,.3g} h on {workers} worker(s) at a typical "
            f"{TYPICAL_RUN_S:g} s a run, and {_bytes_text(need)} of memory for the points and "
            "the table")
    available = available_memory_bytes()
    if available is not None and need > MEMORY_SHARE * available:
        raise CliError(f"{size}, more than the {_bytes_text(MEMORY_SHARE * available)} it may "
                       "use; allowed: a smaller study (fewer values per axis, or --runs)")
    if runs > RUNS_WITHOUT_YES and not getattr(args, "yes", False):
        raise CliError(f"{size}; more than {RUNS_WITHOUT_YES:,} runs need --yes")


def finished_message(label: str, res) -> str:
    return (f"{label}: {len(res.rows)} rows in {res.out} ({res.ran} run now in "
            f"{res.wall_s:.1f} s on {res.runner}, {res.skipped} from before, "
            f"{res.failed} failed)")


def study_reporters(label: str, quiet: bool = False, stream=None) -> dict:
    """run_study's ``log`` and ``progress`` callbacks (as keyword arguments): messages on
    stderr, and a progress bar on ``stream`` (default stderr) started when the runs start;
    nothing with ``quiet``."""
    def log(message: str) -> None:
        info(message, quiet)

    def progress(total: int):
        return Progress(total, label, stream=stream, quiet=quiet).update

    return {"log": log, "progress": progress, "warn": warn}
