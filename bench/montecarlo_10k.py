#!/usr/bin/env python3
"""10,000 Monte Carlo runs of the shipped example study on this machine, with the progress bar.

    .venv/bin/python bench/montecarlo_10k.py [--runs 10000] [--jobs N] [--scheduler ADDR]

The study is ``config/studies/brake_scatter_hoisting.yaml`` (9 uncertain parameters, 2 s
simulated after the stop at 1 kHz output), run by the same code as
``crane-brake-sim montecarlo STUDY --runs 10000 --fresh``. Target: under 3 minutes on 2 cores.
Prints the figures and writes ``bench/results/montecarlo_10k.json``.
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from crane_brake_sim.process import prepare_process  # noqa: E402

prepare_process()  # as the CLI: one BLAS thread before numpy loads, heap kept

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

import _results  # noqa: E402
from crane_brake_sim.cli.main import main as cli_main  # noqa: E402

STUDY = REPO / "config" / "studies" / "brake_scatter_hoisting.yaml"
TARGET_S = 180.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--name", default="montecarlo_10k",
                    help="results file bench/results/NAME.json (default montecarlo_10k)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "mc.parquet"
        argv = ["montecarlo", str(STUDY), "--runs", str(args.runs), "--out", str(out),
                "--fresh", "--report", str(Path(tmp) / "report")]
        if args.jobs:
            argv += ["--jobs", str(args.jobs)]
        if args.scheduler:
            argv += ["--scheduler", args.scheduler]
        t0 = time.perf_counter()
        rc = cli_main(argv)
        wall = time.perf_counter() - t0
        # CPU seconds of this process and its (finished) pool workers: what the study costs
        # whatever else shares the cores; wall time / this = the share of the cores it got
        cpu = sum(getattr(resource.getrusage(who), f) for who in
                  (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
                  for f in ("ru_utime", "ru_stime"))
        table = pq.read_table(out)
        per_run = np.array(table.column("wall_time_s").to_pylist(), dtype=float)
        ok = sum(s == "ok" for s in table.column("run_status").to_pylist())
    result = {
        "benchmark": "montecarlo_10k", "study": str(STUDY.relative_to(REPO)),
        "runs": args.runs, "ok_runs": ok, "exit_status": rc,
        "jobs": args.jobs, "scheduler": args.scheduler or "local processes",
        "wall_time_s": round(wall, 2), "runs_per_s": round(args.runs / wall, 1),
        "model_time_per_run_s": {"mean": round(float(per_run.mean()), 4),
                                 "median": round(float(np.median(per_run)), 4),
                                 "max": round(float(per_run.max()), 4),
                                 "sum": round(float(per_run.sum()), 1)},
        "target_s": TARGET_S, "within_target": wall < TARGET_S,
        "cpu_s": round(cpu, 1), "cpu_per_run_ms": round(cpu / args.runs * 1e3, 2),
        "cores_obtained": round(cpu / wall, 2),
    }
    print(f"\n{args.runs} Monte Carlo runs in {wall:.1f} s ({args.runs / wall:.1f} runs/s; "
          f"target < {TARGET_S:g} s: {'met' if wall < TARGET_S else 'MISSED'}); model time "
          f"per run: median {np.median(per_run) * 1e3:.1f} ms, sum {per_run.sum():.0f} s; CPU "
          f"{cpu:.0f} s ({cpu / args.runs * 1e3:.1f} ms per run), {cpu / wall:.2f} cores "
          "obtained")
    _results.write(args.name, result)
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
