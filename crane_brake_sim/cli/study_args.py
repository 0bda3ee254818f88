"""Arguments and messages the study commands share (sweep, montecarlo): where the runs
execute (``--jobs``, ``--scheduler``), the study's messages and progress bar on stderr (the
callbacks of :func:`~crane_brake_sim.studies.engine.run_study`) and the line that reports a
finished study."""
from __future__ import annotations

import os

from .common import CliError, Progress, info


def add_runner_arguments(p) -> None:
    """--jobs and --scheduler: where the runs of a study execute (sweep, montecarlo)."""
    p.add_argument("--jobs", "-j", type=int, default=None,
                   help="local worker processes, or LocalCluster workers with --scheduler "
                        f"local (default: os.cpu_count() = {os.cpu_count()})")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786|local",
                   help="run on a dask.distributed cluster: the address of a running 'dask "
                        "scheduler' (its workers need crane_brake_sim installed), or 'local' "
                        "for a LocalCluster here (default: local worker processes)")


def check_runner_arguments(args) -> None:
    if args.jobs is not None and args.jobs < 1:
        raise CliError(f"--jobs {args.jobs}: must be >= 1")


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

    return {"log": log, "progress": progress}
