#!/usr/bin/env python3
"""The fieldbus benchmark of this tree and of another, alternately: a paired comparison.

On a machine whose speed drifts (a shared VM) one run of each code an hour apart compares
the hours, not the code. This runs ``bench/fieldbus_latency.py --rounds 1`` from the other
tree (e.g. ``git archive COMMIT | tar -x -C /tmp/old``; its own node, servers and clients:
``PYTHONPATH`` is that tree) and from this one, in turn, ``--pairs`` times (the first of
each pair alternates), and writes every run's figures side by side with the p99s per pair.

    .venv/bin/python bench/fieldbus_paired.py /tmp/old --other-commit X [--pairs 2]
        [--window-s 20] [--out bench/results/fieldbus_latency_paired.json]
        [--ros-reader status] [--realtime-priority N]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

FIGURES = (("missed_points", None), ("write_to_applied_ms_modbus", "p99"),
           ("write_to_applied_ms_opcua", "p99"), ("input_age_ms_modbus", "p99"),
           ("write_to_applied_ms_modbus", "p50"), ("input_age_ms_modbus", "p50"))


def one(tree: Path, window_s: float, out: Path, extra: list[str]) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    subprocess.run([sys.executable, str(tree / "bench" / "fieldbus_latency.py"), "--rounds",
                    "1", "--window-s", str(window_s), "--out", str(out), *extra], env=env,
                   check=True, stdout=subprocess.DEVNULL)
    return row_of(json.loads(out.read_text()))


def row_of(result: dict) -> dict:
    """The figures of one ``fieldbus_latency.py --rounds 1`` result."""
    on = next(r for r in result["runs"] if r["gateway"])
    off = next(r for r in result["runs"] if not r["gateway"])
    row = {"missed_points": on["missed_pct"] - off["missed_pct"], "load": result[
        "loadavg_1min_range"], "runs": result["runs"]}
    for name, q in FIGURES[1:]:
        row[f"{name}_{q}"] = on.get(name, {}).get(q, float("nan"))
    return row


def main(argv=None) -> int:
    import _results

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other tree (a checkout of another commit)")
    ap.add_argument("--other-commit", default="")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--window-s", type=float, default=20.0)
    ap.add_argument("--out", default=None)
    ap.add_argument("--ros-reader", default=None,
                    help="passed to both trees' fieldbus_latency.py (the other tree's must "
                         "know it: copy this tree's benchmark there)")
    ap.add_argument("--realtime-priority", type=int, default=0,
                    help="the node's realtime_priority in both trees (0: the normal "
                         "scheduler; the other tree's benchmark must know it)")
    args = ap.parse_args(argv)
    extra = ["--ros-reader", args.ros_reader] if args.ros_reader else []
    if args.realtime_priority:
        extra += ["--realtime-priority", str(args.realtime_priority)]
    trees = {"this": HERE.parent, "other": Path(args.other).resolve()}
    pairs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.pairs):
            pair = {}
            for name in (("other", "this") if i % 2 == 0 else ("this", "other")):
                pair[name] = one(trees[name], args.window_s, Path(tmp) / f"{name}_{i}.json",
                                 extra)
                print(f"pair {i + 1} {name}: " + ", ".join(
                    f"{k} {v:.2f}" for k, v in pair[name].items() if isinstance(v, float)),
                    flush=True)
            pairs.append(pair)
    result = {"other_commit": args.other_commit, "pairs": pairs, "window_s": args.window_s,
              "ros_reader": args.ros_reader or "telemetry",
              "realtime_priority": args.realtime_priority}
    for name, q in FIGURES:
        key = name if q is None else f"{name}_{q}"
        result[key] = {tree: [p[tree][key] for p in pairs] for tree in trees}
        print(f"{key}: this " + " / ".join(f"{v:.2f}" for v in result[key]["this"])
              + "; other " + " / ".join(f"{v:.2f}" for v in result[key]["other"]))
    _results.write("fieldbus_latency_paired", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
