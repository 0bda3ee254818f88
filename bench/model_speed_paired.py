"""Benchmark: the model's warm CPU per run against another version of the code, in pairs.

This VM's speed drifts by up to 1.75x within an hour, so two codes measured minutes apart
cannot be compared; this runs them alternately in the same minutes: each round starts one
process per code (the older code first in even rounds, second in odd ones), pinned to one
core, that runs scenarios A and B for 1 s and 2 s, 2 runs to warm up and ``--runs`` timed
warm runs each (a fresh simulator per run, the crane's modes kept). Prints the medians over
all rounds and writes them to bench/results/model_speed_paired.json.

    git worktree add /tmp/old <commit>
    .venv/bin/python bench/model_speed_paired.py /tmp/old [--rounds 6] [--runs 9]

Each tree is put first on sys.path of its process, so the other tree needs no install
(this checkout's .venv serves both; its numba compiles the older kernels where it has any).

``--this-kernels`` / ``--other-kernels`` set CRANE_BRAKE_SIM_KERNELS for one side (aot,
jit or numpy): the kernels compiled ahead of time against numba's JIT kernels of the same
tree, for example, in the same minutes:

    .venv/bin/python bench/model_speed_paired.py . --other-kernels jit --this-kernels aot \
        --out bench/results/model_speed_aot_vs_jit.json
"""
from __future__ import annotations

import argparse
import os
import statistics

import _paired
import _results


# the child: warm runs of one tree, CPU seconds per run as JSON
CHILD = r"""
import json, os, sys, time
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"
tree, runs = sys.argv[1], int(sys.argv[2])
sys.path.insert(0, tree)
import crane_brake_sim
assert crane_brake_sim.__file__.startswith(tree), crane_brake_sim.__file__
try:  # a tree after issue 20: the heap setting is made by the program, not at import
    from crane_brake_sim.process import prepare_process
    prepare_process()
except ImportError:
    pass
from crane_brake_sim.model.parameters import config_dir, load_config
try:  # (batch.py since issue 20; before, simulator.py)
    from crane_brake_sim.numerics.batch import simulate
except ImportError:
    from crane_brake_sim.numerics.simulator import simulate
out = {}
for name in ("scenario_a", "scenario_b"):
    cfg = load_config(config_dir() / "scenarios" / f"{name}.yaml")
    for duration in (1.0, 2.0):
        simulate(cfg, duration_s=duration)
        simulate(cfg, duration_s=duration)
        cpu = []
        for _ in range(runs):
            t0 = time.process_time()
            simulate(cfg, duration_s=duration)
            cpu.append(time.process_time() - t0)
        out[f"{name} {duration:g} s"] = cpu
from crane_brake_sim.numerics import kernels
out["kernels"] = getattr(kernels, "kind", lambda: None)() or ("numba" if kernels.ENABLED else "numpy")
out["load_average_1min"] = os.getloadavg()[0]
print(json.dumps(out))
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _paired.add_arguments(ap, "model_speed_paired")
    ap.add_argument("--runs", type=int, default=9, help="timed warm runs per round")
    ap.add_argument("--other-kernels", default=None, choices=("aot", "jit", "numpy"),
                    help="CRANE_BRAKE_SIM_KERNELS of the other code's processes")
    ap.add_argument("--this-kernels", default=None, choices=("aot", "jit", "numpy"),
                    help="CRANE_BRAKE_SIM_KERNELS of this code's processes")
    args = ap.parse_args(argv)
    other, this = "other", "this"
    trees = _paired.trees(args)
    chosen = {other: args.other_kernels, this: args.this_kernels}

    def env_of(side: str) -> dict:
        env = {k: v for k, v in os.environ.items() if k != "CRANE_BRAKE_SIM_KERNELS"}
        if chosen[side]:
            env["CRANE_BRAKE_SIM_KERNELS"] = chosen[side]
        return env

    cpu: dict = {side: {} for side in trees}
    facts: dict = {side: {"kernels": set(), "load_average_1min": []} for side in trees}
    for side, results in _paired.run_rounds(args, CHILD, [str(args.runs)], env_of).items():
        for row in results:
            facts[side]["kernels"].add(row.pop("kernels"))
            facts[side]["load_average_1min"].append(round(row.pop("load_average_1min"), 2))
            for key, values in row.items():
                cpu[side].setdefault(key, []).extend(values)
    label = _paired.labels(args)
    for side in trees:
        if chosen[side]:
            label[side] += f" ({chosen[side]})"
    rows = {}
    for key in cpu[other]:
        a, b = statistics.median(cpu[other][key]), statistics.median(cpu[this][key])
        rows[key] = {"other_ms": a * 1e3, "this_ms": b * 1e3, "speed_up": a / b,
                     "this_real_time_factor": float(key.split()[1]) / b}
        print(f"{key}: {label[other]} {a * 1e3:.2f} ms -> {label[this]} "
              f"{b * 1e3:.2f} ms ({(b / a - 1) * 100:+.1f} %, {a / b:.2f}x faster)")
    result = {side: {"tree": trees[side], "commit": label[side],
                     "kernels": sorted(facts[side]["kernels"]),
                     "load_average_1min": facts[side]["load_average_1min"]} for side in trees}
    result.update({"rounds": args.rounds, "runs_per_round": args.runs, "medians": rows})
    _results.write("model_speed_paired", result, args.out)


if __name__ == "__main__":
    main()
