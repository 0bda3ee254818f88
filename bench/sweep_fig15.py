#!/usr/bin/env python3
"""Wall time of the paper's Figure 15 grid with ``crane-brake-sim sweep``'s machinery.

Grid: 8 motor speeds (+-1, +-0.5, +-0.25, +-0.1 n_e, n_e = 712 rpm) x 2 trolley positions
(11.305 m: wheel O4 over the most unfavourable section; 0.245 m: span end) x 21 initial rope
lengths (2 .. 43 m) = 336 runs of the shipped 32 t crane (2 s after the stop, 5 kHz samples),
over os.cpu_count() worker processes (``--jobs`` to change). Prints the figures and writes
``bench/results/sweep_fig15.json``; ``--table``/``--plot`` keep the table and the Figure 15
plot. The command-line equivalent::

    crane-brake-sim sweep --grid motor_speed_rpm=712,-712,356,-356,178,-178,71.2,-71.2 \\
        --grid trolley_position_m=11.305,0.245 --grid rope_length_m=2:43:21 \\
        --out fig15.csv --plot figures/
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from crane_brake_sim.process import prepare_process  # noqa: E402

prepare_process()  # as the CLI: one BLAS thread before numpy loads, heap kept

import numpy as np  # noqa: E402

from crane_brake_sim.cli.common import load_run_config  # noqa: E402
from crane_brake_sim.cli.sweep import run_sweep, worst_cases  # noqa: E402
from crane_brake_sim.studies.grid import make_axis  # noqa: E402
from crane_brake_sim.studies.table import typed_rows  # noqa: E402

N_E = 712.0
SPEEDS = [s * f * N_E for f in (1.0, 0.5, 0.25, 0.1) for s in (1, -1)]
TROLLEY = [11.305, 0.245]
TARGET_S = 60.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count())
    ap.add_argument("--table", help="keep the results table here (default: a temporary file)")
    ap.add_argument("--plot", metavar="DIR", help="also write the Figure 15 plots into DIR")
    ap.add_argument("--json", default=str(REPO / "bench" / "results" / "sweep_fig15.json"))
    args = ap.parse_args()

    base = load_run_config(None)
    axes = [make_axis("motor_speed_rpm", [float(f"{v:.6g}") for v in SPEEDS]),
            make_axis("trolley_position_m", TROLLEY),
            make_axis("rope_length_m", "2:43:21")]
    runs = int(np.prod([len(a.values) for a in axes]))
    with tempfile.TemporaryDirectory() as tmp:
        table_path = Path(args.table) if args.table else Path(tmp) / "fig15.csv"
        if table_path.exists():
            table_path.unlink()
        t0 = time.perf_counter()
        res = run_sweep(base, axes, table_path, jobs=args.jobs, quiet=False, fresh=True)
        wall = time.perf_counter() - t0
        keys, typed = typed_rows(res.header, res.rows)
        per_run = np.array([float(r["wall_time_s"]) for r in res.rows])
        if args.plot:
            from crane_brake_sim.cli import plots
            from crane_brake_sim.cli.common import Outputs

            with Outputs() as outs:
                d = outs.directory(args.plot, "--plot")
                plots.table_plots(typed, [a.keys[0] for a in axes], d, outs,
                                  columns=["peak_rope_force_N"], x="rope_length_m",
                                  panels="trolley_position_m", prefix="fig15")
    try:
        commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        commit = ""
    peak = max((r for r in typed if r.get("run_status") == "ok"),
               key=lambda r: r["peak_rope_force_N"])
    result = {
        "benchmark": "sweep_fig15",
        "grid": {"motor_speed_rpm": list(axes[0].values),
                 "trolley_position_m": list(axes[1].values),
                 "rope_length_m": list(axes[2].values)},
        "runs": runs,
        "failed": res.failed,
        "jobs": res.workers,
        "cpu_count": os.cpu_count(),
        "wall_time_s": round(wall, 3),
        "sweep_time_s": round(res.wall_s, 3),
        "runs_per_s": round(runs / wall, 2),
        "model_time_per_run_s": {"mean": round(float(per_run.mean()), 4),
                                 "median": round(float(np.median(per_run)), 4),
                                 "max": round(float(per_run.max()), 4),
                                 "sum": round(float(per_run.sum()), 3)},
        "simulated_time_per_run_s": base.simulation.duration_s,
        "sample_rate_hz": base.simulation.sample_rate_hz,
        "target_s": TARGET_S,
        "within_target": wall < TARGET_S,
        "max_peak_rope_force_N": peak["peak_rope_force_N"],
        "max_peak_rope_force_at": {k: peak[k] for k in keys},
        "worst_cases": [dict(zip(("quantity", "value", "unit", "at"), w))
                        for w in worst_cases(typed, keys)],
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "platform": platform.platform(), "processor": platform.processor()},
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", ""),
        "commit": commit,
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    print(f"Figure 15 grid: {runs} runs ({len(SPEEDS)} speeds x {len(TROLLEY)} trolley positions "
          f"x 21 rope lengths), {res.workers} worker(s) on {os.cpu_count()} CPU(s)")
    print(f"wall time {wall:.2f} s ({runs / wall:.1f} runs/s; target < {TARGET_S:g} s: "
          f"{'met' if wall < TARGET_S else 'MISSED'})")
    print(f"model time per run: mean {per_run.mean():.3f} s, median {np.median(per_run):.3f} s, "
          f"max {per_run.max():.3f} s (sum {per_run.sum():.1f} s)")
    print(f"max peak rope force {peak['peak_rope_force_N']:.0f} N at "
          + ", ".join(f"{k} = {peak[k]:g}" for k in keys))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, out)
    print(f"wrote {out}")
    return 0 if not res.failed else 1


if __name__ == "__main__":
    sys.exit(main())
