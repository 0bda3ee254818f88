"""Benchmark: what the compiled kernels cost and bring per process (the one-implementation
question of docs/architecture.md, "The numerics core").

Starts fresh processes in turn on the kernels compiled ahead of time
(CRANE_BRAKE_SIM_KERNELS=aot: the module in the user's cache, numba not imported), on
numba's JIT kernels of the same source (=jit) and, with --other, on another checkout, each pinned
to one core, and measures in each: importing numpy + scipy, importing the kernels package,
loading the kernels (kernels.warm_up: the compiled module, or numba and its cached JIT
kernels), the first run
of scenario A until held (what a single ``crane-brake-sim simulate`` computes), the warm
runs after it (the same crane again: a study, a HIL rig's reset) and the process's peak
resident memory. Prints the medians and writes them to bench/results/kernel_cost.json.
(Until 0.2 the model also had a numpy path, CRANE_BRAKE_SIM_KERNELS=numpy; the figures
of that comparison are in the results file of that time's commit.)

    .venv/bin/python bench/kernel_cost.py [--rounds 5] [--warm-runs 9]
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

import _results

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, os, resource, statistics, sys, time
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"
sys.path.insert(0, sys.argv[1])
runs = int(sys.argv[2])
t0 = time.perf_counter()
import numpy, scipy.linalg  # noqa: E401
t1 = time.perf_counter()
from crane_brake_sim.numerics import kernels
t2 = time.perf_counter()
kernels.warm_up()
t3 = time.perf_counter()
from crane_brake_sim.model.parameters import config_dir, load_config
try:  # (batch.py since issue 20; before, simulator.py)
    from crane_brake_sim.numerics.batch import simulate
except ImportError:
    from crane_brake_sim.numerics.simulator import simulate
cfg = load_config(config_dir() / "scenarios" / "scenario_a.yaml")
t4 = time.perf_counter()
simulate(cfg, until_held=True)
t5 = time.perf_counter()
warm = []
for _ in range(runs):
    a = time.perf_counter()
    simulate(cfg, until_held=True)
    warm.append(time.perf_counter() - a)
print(json.dumps({"kind": getattr(kernels, "kind", lambda: None)(),
                  "numba_imported": "numba" in sys.modules, "numpy_scipy_import_s": t1 - t0,
                  "numba_and_kernels_import_s": t2 - t1, "kernels_load_s": t3 - t2,
                  "first_run_s": t5 - t4, "warm_run_s": statistics.median(warm),
                  "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--warm-runs", type=int, default=9)
    ap.add_argument("--core", type=int, default=0)
    ap.add_argument("--other", default=None,
                    help="another checkout measured alternately with this one ('other'), "
                         "e.g. a git worktree of the code before")
    ap.add_argument("--out", default=None, help="default bench/results/kernel_cost.json")
    args = ap.parse_args(argv)
    pin = ["taskset", "-c", str(args.core)] if shutil.which("taskset") else []
    paths = {"aot": (ROOT, {"CRANE_BRAKE_SIM_KERNELS": "aot"}),
             "jit": (ROOT, {"CRANE_BRAKE_SIM_KERNELS": "jit"})}
    if args.other:
        paths["other"] = (Path(args.other).resolve(), {})
    samples: dict = {name: [] for name in paths}
    for rnd in range(args.rounds):
        order = list(paths) if rnd % 2 == 0 else list(paths)[::-1]
        for name in order:
            tree, extra = paths[name]
            env = dict(os.environ, **extra)
            done = subprocess.run(pin + [sys.executable, "-c", CHILD, str(tree),
                                         str(args.warm_runs)],
                                  env=env, capture_output=True, text=True, check=True)
            row = json.loads(done.stdout.strip().splitlines()[-1])
            row["load_average_1min"] = os.getloadavg()[0]
            samples[name].append(row)
    result = {"this": _results.context()["commit"], "other": args.other, "rounds": args.rounds, "warm_runs": args.warm_runs, "scenario": "scenario_a",
              "until_held": True}
    for name, rows in samples.items():
        if name in ("aot", "jit"):  # (not the fallback: the kind asked for)
            assert all(r["kind"] == name for r in rows), (name, [r["kind"] for r in rows])
        med = {key: statistics.median(r[key] for r in rows) for key in rows[0]
               if not isinstance(rows[0][key], (bool, str, type(None)))}
        med["numba_imported"] = any(r["numba_imported"] for r in rows)
        med["load_average_1min_each"] = [round(r["load_average_1min"], 2) for r in rows]
        result[name] = med
        print(f"{name:15s} " + "  ".join(f"{k} {v:.3f}" for k, v in med.items()
                                        if isinstance(v, float)))
    for name in ("aot", "jit"):
        c = result[name]
        c["process_overhead_s"] = c["numba_and_kernels_import_s"] + c["kernels_load_s"]
        print(f"{name}: importing and loading the kernels costs {c['process_overhead_s']:.2f} s")
    if args.other:
        result["warm_run_ratio_other_to_aot"] = (result["other"]["warm_run_s"]
                                                 / result["aot"]["warm_run_s"])
    result["aot_warm_run_over_jit"] = result["aot"]["warm_run_s"] / result["jit"]["warm_run_s"]
    _results.write("kernel_cost", result, args.out)


if __name__ == "__main__":
    main()
