"""Benchmark: CPU cost of one SummaryAccumulator.update() call as the node makes it.

The node advances the model once per published tick and feeds the summary that tick's
block, usually ONE sample (with the exact extrema the model located up to it). This runs
scenario A at 5 kHz for 1.2 s from 0.1 s before the stop, one advance_to per sample, and
times update() alone on each block (the blocks are made first), several passes with a fresh
accumulator each. Prints the figures and writes them to bench/results/summary_update.json.

    .venv/bin/python bench/summary_update.py [--passes 3] [--scenario scenario_a]
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core (set before numpy loads)

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _results  # noqa: E402

from crane_brake_sim.model.parameters import config_dir, load_config  # noqa: E402
from crane_brake_sim.model.summary import SummaryAccumulator  # noqa: E402
from crane_brake_sim.numerics.simulator import BrakingSimulator  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--scenario", default="scenario_a")
    ap.add_argument("--rate", type=float, default=5000.0, help="samples (and ticks) per second")
    ap.add_argument("--duration", type=float, default=1.2, help="simulated seconds after the stop")
    ap.add_argument("--out", default=str(HERE / "results" / "summary_update.json"))
    args = ap.parse_args(argv)
    cfg = load_config(config_dir() / "scenarios" / f"{args.scenario}.yaml")
    pre = 0.1
    n_ticks = int(round((pre + args.duration) * args.rate))
    times = []
    with_extrema = 0
    for _ in range(args.passes):
        sim = BrakingSimulator(cfg, args.rate, start_time_s=-pre)
        sim.trigger_emergency_stop(0.0, "bench")
        ticks = []
        for i in range(n_ticks):
            tel = sim.advance_to(-pre + (i + 1) / args.rate)
            ticks.append((tel, sim.pop_events()))
        with_extrema = sum(1 for tel, _ in ticks if tel.extrema is not None and len(tel.extrema))
        acc = SummaryAccumulator(cfg)
        for tel, events in ticks:
            t0 = time.process_time()
            acc.update(tel, events)
            times.append(time.process_time() - t0)
    ts = np.array(times)
    # process_time has a coarse tick on some kernels: the mean over all calls is the robust
    # figure; the median and p99 also from perf_counter-free CPU time
    row = {"scenario": args.scenario, "rate_hz": args.rate, "calls": int(ts.size),
           "calls_with_extrema_per_pass": with_extrema, "samples_per_call": 1,
           "cpu_us_mean": float(ts.mean() * 1e6), "cpu_us_median": float(np.median(ts) * 1e6),
           "cpu_us_p99": float(np.percentile(ts, 99) * 1e6)}
    results = {"machine": platform.processor() or platform.machine(),
               "python": platform.python_version(), "numpy": np.__version__, "update": row}
    print(f"SummaryAccumulator.update(), one sample per call ({args.scenario}, {args.rate:g} Hz, "
          f"{ts.size} calls, {with_extrema} of {n_ticks} per pass with extrema): mean "
          f"{row['cpu_us_mean']:.1f} us, median {row['cpu_us_median']:.1f} us, "
          f"p99 {row['cpu_us_p99']:.1f} us CPU")
    _results.write("summary_update", results, args.out)


if __name__ == "__main__":
    main()
