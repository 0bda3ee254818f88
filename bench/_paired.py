"""Shared by the paired benchmarks (model_speed_paired.py, tick_cost.py): two checkouts of
the code run alternately in the same minutes, a process per checkout and round (the other
code first in even rounds, second in odd ones), pinned to one core."""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
SIDES = ("other", "this")


def add_arguments(ap: argparse.ArgumentParser, results_name: str) -> None:
    """The arguments every paired benchmark takes: the other checkout, this one, rounds,
    the core, the output file, the two commits (for trees that are no git checkouts)."""
    ap.add_argument("other", help="the other code's checkout (a git worktree or archive export)")
    ap.add_argument("--this", default=str(ROOT), help="this code's checkout (default: here)")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--core", type=int, default=0, help="the core both codes run on")
    ap.add_argument("--out", default=None, help=f"default bench/results/{results_name}.json")
    ap.add_argument("--other-commit", default=None,
                    help="the other code's commit, where its tree is no git checkout "
                         "(e.g. a git archive export)")
    ap.add_argument("--this-commit", default=None, help="likewise for this code's tree")


def trees(args) -> dict[str, str]:
    return {"other": str(Path(args.other).resolve()), "this": str(Path(args.this).resolve())}


def labels(args) -> dict[str, str]:
    """Each side's commit: given, or its tree's HEAD."""
    paths = trees(args)
    return {"other": args.other_commit or _commit(Path(paths["other"])),
            "this": args.this_commit or _commit(Path(paths["this"]))}


def run_rounds(args, child: str, child_args: list[str],
               env_of: Callable[[str], dict] | None = None) -> dict[str, list[dict]]:
    """``args.rounds`` rounds of ``python -c child TREE *child_args`` for each side, in
    alternating order, pinned to ``args.core`` (taskset, where there is one); each child
    prints its result as JSON on its last line. Returns the results by side, in order."""
    paths = trees(args)
    pin = ["taskset", "-c", str(args.core)] if shutil.which("taskset") else []
    out: dict[str, list[dict]] = {side: [] for side in SIDES}
    for rnd in range(args.rounds):
        for side in (SIDES if rnd % 2 == 0 else SIDES[::-1]):
            done = subprocess.run(pin + [sys.executable, "-c", child, paths[side], *child_args],
                                  capture_output=True, text=True, check=True,
                                  env=env_of(side) if env_of else None)
            out[side].append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def _commit(tree: Path) -> str:
    out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True, check=False)
    return out.stdout.strip() or "unknown"
