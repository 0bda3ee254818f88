"""Benchmark: how long ``crane-brake-sim`` takes as a whole process, the way a user times it.

Python start to exit, median of N, for ``crane-brake-sim --help``, ``COMMAND --help`` of every
command, and ``simulate config/scenarios/scenario_a.yaml`` (until held, default settle) with
the kernels compiled ahead of time (``CRANE_BRAKE_SIM_KERNELS=aot``, the default: the module
in the user's cache, built first by ``python -m crane_brake_sim.numerics.kernels.build``),
and with numba's JIT kernels of the same source (``=jit``: numba imported, its cached
kernels loaded); the kernels are the model's one implementation. ``python -c pass`` (the interpreter and the
environment's site packages) is measured alongside as the floor. Each run's peak resident
memory (the child's ru_maxrss) and the 1-minute load average are kept with its time.

    .venv/bin/python bench/cli_startup.py [--runs 7] [--only TEXT] [--base DIR] [--out FILE]

``--only TEXT``: only the cases whose name contains TEXT (e.g. ``simulate``) and the floor.

``--base-kernels KIND``: the base tree's simulate runs with CRANE_BRAKE_SIM_KERNELS=KIND
(``numpy``: a tree from before 0.3.0 on its numpy path, the issue's "compiled never slower
than the numpy path" pairing).

``--base DIR``: also run the tool from the source tree DIR (for example ``git archive 72ae0b9
| tar -x -C DIR``), paired with this tree: each repetition runs both, in alternating order,
one right after the other, and the ratio of each pair is reported (load on a shared machine
moves both alike). Both trees run through the same launcher (the console script's two lines,
with the tree first on sys.path). The first run of every case is a warm-up (byte-code and
numba caches) and is not counted. Writes bench/results/cli_startup.json.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import _results  # noqa: E402

# what the console script does (setuptools' generated crane-brake-sim), with a tree to load
LAUNCHER = ("import sys; sys.path.insert(0, sys.argv.pop(1)); "
            "from crane_brake_sim.cli.main import main; sys.exit(main())")
COMMANDS = ("simulate", "sweep", "montecarlo", "worstcase", "report", "plot", "watch", "stop",
            "reset")
SCENARIO = str(REPO / "config" / "scenarios" / "scenario_a.yaml")
AOT, JIT = "simulate scenario_a (aot kernels)", "simulate scenario_a (jit kernels)"
TARGETS_S = {"--help": 0.25, AOT: 0.6}


NOTES = ("Whole process, python start to exit (stdout to /dev/null), median of the counted "
         "runs; 'base/this (paired)' is the median over repetitions of base time / this "
         "tree's time, both run one right after the other. On a shared 2-core VM the absolute "
         "figures move with the load (context.load_average_at_end, load_average_at_start); "
         "'python -c pass' is the floor of any command. slowest_imports_this_tree: one "
         "python -X importtime run of each target command line.")


def cases() -> list[tuple[str, list[str], dict[str, str]]]:
    """(name, arguments, environment changes) of every measured command line."""
    out = [("python -c pass", [], {}), ("--help", ["--help"], {})]
    out += [(f"{c} --help", [c, "--help"], {}) for c in COMMANDS]
    out += [(name, ["simulate", SCENARIO], {"CRANE_BRAKE_SIM_KERNELS": how})
            for name, how in ((AOT, "aot"), (JIT, "jit"))]
    return out


def run_once(tree: Path, args: list[str], env_changes: dict[str, str]) -> tuple[float, float]:
    """(wall time in s, peak resident memory in MB) of one whole process."""
    env = {k: v for k, v in os.environ.items() if k != "CRANE_BRAKE_SIM_KERNELS"}
    env.update(env_changes)
    argv = ([sys.executable, "-c", "pass"] if not args else
            [sys.executable, "-c", LAUNCHER, str(tree), *args])
    t0 = time.perf_counter()
    child = subprocess.Popen(argv, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    stderr = child.stderr.read()
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t0
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args)} exited {child.returncode}:\n{stderr}")
    return wall, usage.ru_maxrss / 1024


def import_profile(tree: Path, args: list[str], env_changes: dict[str, str], top: int = 12):
    """The slowest imports of one run (``python -X importtime``: cumulative microseconds of
    every module imported by the tool's modules or at top level), slowest first."""
    env = dict(os.environ, **env_changes)
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", LAUNCHER, str(tree), *args],
                          cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    rows = []
    for line in done.stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        _, cumulative, name = line[len("import time:"):].split("|")
        depth = (len(name) - len(name.lstrip())) // 2
        if depth <= 2:  # the tool's own imports and what they import directly
            rows.append((int(cumulative), name.strip()))
    rows.sort(reverse=True)
    return [{"module": name, "cumulative_ms": round(us / 1000, 1)} for us, name in rows[:top]]


def summary(samples: list[float], rss: list[float], load: list[float]) -> dict:
    return {"median_s": round(statistics.median(samples), 4), "min_s": round(min(samples), 4),
            "max_s": round(max(samples), 4), "samples_s": [round(s, 4) for s in samples],
            "peak_rss_MB_median": round(statistics.median(rss), 1),
            "load_average_1min": [round(x, 2) for x in load]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7, help="counted runs per case (default 7)")
    ap.add_argument("--only", default="", help="only the cases whose name contains this")
    ap.add_argument("--base", type=Path, help="a second source tree, run paired with this one")
    ap.add_argument("--base-label", default="",
                    help="what --base is, for the results (e.g. 'commit 72ae0b9')")
    ap.add_argument("--base-kernels", default="",
                    help="CRANE_BRAKE_SIM_KERNELS for every simulate run of --base (e.g. "
                         "'numpy': a tree before 0.3.0 on its numpy path, paired with this "
                         "tree's kernels)")
    ap.add_argument("--out", help="default bench/results/cli_startup.json")
    args = ap.parse_args(argv)
    trees = {"this tree": REPO}
    if args.base:
        if not (args.base / "crane_brake_sim" / "cli" / "main.py").is_file():
            ap.error(f"--base {args.base}: not a crane_brake_sim source tree")
        trees = {"base": args.base.resolve(), "this tree": REPO}
    load_before = list(os.getloadavg())
    chosen = [c for c in cases() if args.only in c[0] or not c[1]]
    samples = {(case, tree): [] for case, _, _ in chosen for tree in trees}
    rss = {key: [] for key in samples}
    loads = {key: [] for key in samples}
    for rep in range(args.runs + 1):
        order = list(trees) if rep % 2 == 0 else list(reversed(trees))
        for case, case_args, env in chosen:
            for tree in order:
                run_env = env
                if tree == "base" and args.base_kernels and "CRANE_BRAKE_SIM_KERNELS" in env:
                    run_env = dict(env, CRANE_BRAKE_SIM_KERNELS=args.base_kernels)
                wall, peak = run_once(trees[tree], case_args, run_env)
                if rep:  # the first repetition warms the caches
                    samples[case, tree].append(wall)
                    rss[case, tree].append(peak)
                    loads[case, tree].append(os.getloadavg()[0])
        print(f"repetition {rep}/{args.runs} done", file=sys.stderr)

    result = {"runs": args.runs, "trees": {k: str(v) for k, v in trees.items()},
              "base_label": args.base_label, "base_kernels": args.base_kernels, "notes": NOTES,
              "load_average_at_start": [round(x, 2) for x in load_before], "cases": {}}
    print(f"{'case':42s}" + "".join(f"{t:>14s}" for t in trees)
          + ("      base/this (paired)" if args.base else ""))
    for case, _, _ in chosen:
        entry = {tree: summary(samples[case, tree], rss[case, tree], loads[case, tree])
                 for tree in trees}
        line = f"{case:42s}" + "".join(f"{entry[t]['median_s']:8.3f}s {entry[t]['peak_rss_MB_median']:4.0f}MB"
                                       for t in trees)
        if args.base:
            ratios = [b / t for b, t in zip(samples[case, "base"], samples[case, "this tree"])]
            entry["paired_ratio_base_over_this"] = round(statistics.median(ratios), 3)
            line += f"{entry['paired_ratio_base_over_this']:20.2f}x"
        if case in TARGETS_S:
            entry["target_s"] = TARGETS_S[case]
            entry["target_met"] = entry["this tree"]["median_s"] < TARGETS_S[case]
            line += f"   (target < {TARGETS_S[case]:g} s: " \
                    f"{'met' if entry['target_met'] else 'NOT met'})"
        result["cases"][case] = entry
        print(line)
    result["slowest_imports_this_tree"] = {
        case: import_profile(REPO, case_args, env) for case, case_args, env in chosen
        if case in TARGETS_S}
    for tree in trees:  # the ways of compiling against each other, paired within a tree
        for name, (one, other) in {"aot_over_jit_paired": (AOT, JIT)}.items():
            if (one, tree) not in samples or (other, tree) not in samples:
                continue
            ratio = statistics.median(a / b for a, b in zip(samples[one, tree],
                                                            samples[other, tree]))
            result.setdefault(name, {})[tree] = round(ratio, 3)
            print(f"{tree}: {name} (median of the paired ratios) {ratio:.2f}")
    _results.write("cli_startup", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
