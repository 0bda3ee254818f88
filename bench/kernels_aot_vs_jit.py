"""Benchmark: the kernels compiled ahead of time against numba's JIT kernels, in one process.

Both compilers' kernels are loaded in the same process (kernels.use switches between them)
and alternate round by round, each round a few warm runs of scenarios A and B (1 s and 2 s
after the stop, the crane's modes kept), so that the machine's load moves both alike: a
closer comparison than two processes on a shared machine. CPU time per run; medians over
all rounds. Prints them and writes bench/results/kernels_aot_vs_jit.json.

    .venv/bin/python bench/kernels_aot_vs_jit.py [--rounds 20] [--runs 5]
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import _results  # noqa: E402
from crane_brake_sim import process  # noqa: E402
from crane_brake_sim.model.parameters import config_dir, load_config  # noqa: E402
from crane_brake_sim.numerics import kernels  # noqa: E402
from crane_brake_sim.numerics.batch import simulate  # noqa: E402


def main(argv=None) -> int:
    process.prepare_process()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--runs", type=int, default=5, help="timed warm runs per case and round")
    ap.add_argument("--out", default=None, help="default bench/results/kernels_aot_vs_jit.json")
    args = ap.parse_args(argv)
    cases = {f"{name} {d:g} s": (load_config(config_dir() / "scenarios" / f"{name}.yaml"), d)
             for name in ("scenario_a", "scenario_b") for d in (1.0, 2.0)}
    cpu = {(how, case): [] for how in ("aot", "jit") for case in cases}
    loads = []
    for rnd in range(args.rounds):
        for how in (("aot", "jit") if rnd % 2 == 0 else ("jit", "aot")):
            kernels.use(how)
            assert kernels.kind() == how, kernels.kind()
            for case, (cfg, duration) in cases.items():
                simulate(cfg, duration_s=duration)  # (warm: this compiler's first call)
                for _ in range(args.runs):
                    t0 = time.process_time()
                    simulate(cfg, duration_s=duration)
                    cpu[how, case].append(time.process_time() - t0)
        loads.append(round(os.getloadavg()[0], 2))
    rows = {}
    for case in cases:
        a, j = (statistics.median(cpu[how, case]) for how in ("aot", "jit"))
        rows[case] = {"aot_ms": a * 1e3, "jit_ms": j * 1e3, "aot_over_jit": a / j}
        print(f"{case}: aot {a * 1e3:.2f} ms, jit {j * 1e3:.2f} ms (aot/jit {a / j:.3f})")
    _results.write("kernels_aot_vs_jit", {"rounds": args.rounds, "runs_per_round": args.runs,
                                          "load_average_1min_each_round": loads,
                                          "medians": rows}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
