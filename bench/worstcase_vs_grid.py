#!/usr/bin/env python3
"""Runs the worst-case search needs against a grid over the same envelope.

Envelope (hoisting and lowering, any load, anywhere on the lift, slow brake 4):
motor_speed_rpm -712..712, payload_mass_kg 8,204..32,816, rope_length_m 2..43,
brakes.brake4.delay_s 0.15..0.30; quantity: max_abs_shaft_torque_Nm (maximised), 1 s
simulated at 1 kHz. The search is ``crane-brake-sim worstcase``'s (differential evolution,
generations in parallel, then the 3^4 confirmation grid). The grid: ``--grid-points`` per axis
(default 6: 1,296 runs) through the sweep engine on the same workers; and the size of the full
grid at the confirmation spacing (2 % of each range: 51 per axis, 6.8 million runs) that the
search stands in for. Writes ``bench/results/worstcase_vs_grid.json``.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from crane_brake_sim.process import prepare_process  # noqa: E402

prepare_process()  # as the CLI: one BLAS thread before numpy loads, heap kept

import _results  # noqa: E402
from crane_brake_sim.cli.common import load_run_config  # noqa: E402
from crane_brake_sim.cli.sweep import run_sweep  # noqa: E402
from crane_brake_sim.studies import worstcase as W  # noqa: E402
from crane_brake_sim.studies.grid import make_axis  # noqa: E402
from crane_brake_sim.studies.table import typed_rows  # noqa: E402

ENVELOPE = ["motor_speed_rpm=-712:712", "payload_mass_kg=8204:32816", "rope_length_m=2:43",
            "brakes.brake4.delay_s=0.15:0.3"]
QUANTITY = "max_abs_shaft_torque_Nm"
STEP = 0.02


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--grid-points", type=int, default=6)
    ap.add_argument("--popsize", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    base = load_run_config(None, ["simulation.sample_rate_hz=1000"], 1.0)
    bounds = [W.parse_bound(b) for b in ENVELOPE]

    map_function, pool = W.pool_map(args.jobs)
    try:
        worst = W.search(base, bounds, QUANTITY, map_function=map_function,
                         popsize=args.popsize, seed=args.seed,
                         progress=lambda n, v: print(f"  search: {n} runs, worst {v:.1f} N m"))
        worst.confirmation = W.confirm(base, worst, bounds, map_function=map_function, step=STEP)
    finally:
        pool.terminate()
        pool.join()

    axes = [make_axis(b.key, f"{b.low}:{b.high}:{args.grid_points}") for b in bounds]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(base, axes, Path(tmp) / "grid.csv", jobs=args.jobs, quiet=True,
                        fresh=True)
        grid_wall = time.perf_counter() - t0
    _, rows = typed_rows(res.header, res.rows)
    ok = [r for r in rows if r["run_status"] == "ok"]
    grid_best = max(ok, key=lambda r: r[QUANTITY])
    grid_runs = len(rows)
    c = worst.confirmation
    search_runs = worst.runs + c.points
    result = {
        "benchmark": "worstcase_vs_grid", "quantity": QUANTITY,
        "envelope": {b.key: [b.low, b.high] for b in bounds}, "jobs": args.jobs,
        "search": {"runs": worst.runs, "generations": worst.generations,
                   "converged": worst.converged, "value": worst.value,
                   "point": worst.overrides, "wall_s": round(worst.wall_s, 2),
                   "confirmation_runs": c.points, "confirmed": c.confirmed,
                   "confirmation_margin": c.relative_margin},
        "grid": {"points_per_axis": args.grid_points, "runs": grid_runs,
                 "value": grid_best[QUANTITY],
                 "point": {b.key: grid_best[b.key] for b in bounds},
                 "wall_s": round(grid_wall, 2)},
        "search_vs_grid_value": worst.value / grid_best[QUANTITY] - 1.0,
        "full_grid_at_confirmation_spacing_runs": W.equivalent_grid_runs(bounds, STEP),
    }
    print(f"search: {search_runs} runs ({worst.runs} + {c.points} confirmation), worst "
          f"{worst.value:.2f} N m, {'confirmed' if c.confirmed else 'NOT confirmed'}")
    print(f"grid {args.grid_points}^4: {grid_runs} runs, worst {grid_best[QUANTITY]:.2f} N m "
          f"({(worst.value / grid_best[QUANTITY] - 1) * 100:+.2f} % for the search)")
    print(f"full grid at {STEP:g} spacing: {W.equivalent_grid_runs(bounds, STEP):,} runs")
    _results.write("worstcase_vs_grid", result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
