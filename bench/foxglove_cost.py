#!/usr/bin/env python3
"""What the Foxglove server costs the node: paired runs of ``bench/node_timing.py``.

Alternates runs without and with the Foxglove server (``--foxglove``: ``foxglove.enabled``
and one WebSocket client subscribed to every channel, at ``--rate``), ``--pairs`` times, each
``--duration`` seconds, the same stop/reset cycle in both. Per run: missed ticks (% of ticks)
of the scheduled instants and the node's CPU (% of one core); per pair, on minus off. Issue 24's budget: missed ticks
+0.5 points at most, CPU +15 points of a core at most. Written to
``bench/results/foxglove_cost.json``.

Usage: ``python bench/foxglove_cost.py [--pairs 2] [--duration 60] [--rate 1000]``
"""
from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import node_timing  # noqa: E402
from _results import write  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(duration: float, rate: float, foxglove: bool, domain: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="foxglove_cost_")) / "run.json"
    argv = ["--duration", str(duration), "--rate", str(rate), "--baseline", "0",
            "--domain-id", str(domain), "--out", str(out)]
    if foxglove:
        argv += ["--foxglove", str(_free_port())]
    node_timing.main(argv)
    r = json.loads(out.read_text())
    t = r["node_tick_lateness"]
    run = {"foxglove": foxglove,
           "ticks": t["ticks"], "missed_ticks": t["missed_ticks"],
           # of the scheduled instants: those run plus those skipped
           "missed_ticks_percent": 100.0 * t["missed_ticks"]
           / max(t["ticks"] + t["missed_ticks"], 1),
           "node_cpu_percent_of_one_core": r["cpu"]["node_percent_of_one_core"],
           "tick_lateness_p99_ms": t.get("p99"),
           "node_exit_code": r["node_exit_code"]}
    if foxglove:
        run["client"] = r.get("foxglove_client", {})
        rt = r.get("node_status_at_end", {})
        run["node_foxglove_messages"] = rt.get("foxglove_messages")
        run["peer_rope_force_received"] = r.get("peer_received")
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--domain-id", type=int, default=93)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    runs, pairs = [], []
    for i in range(args.pairs):
        off = one_run(args.duration, args.rate, False, args.domain_id)
        on = one_run(args.duration, args.rate, True, args.domain_id)
        runs += [off, on]
        pairs.append({
            "missed_ticks_points": on["missed_ticks_percent"] - off["missed_ticks_percent"],
            "cpu_points": on["node_cpu_percent_of_one_core"]
            - off["node_cpu_percent_of_one_core"]})
        print(f"pair {i + 1}: missed ticks {off['missed_ticks_percent']:.3f} % -> "
              f"{on['missed_ticks_percent']:.3f} %, node CPU "
              f"{off['node_cpu_percent_of_one_core']:.1f} % -> "
              f"{on['node_cpu_percent_of_one_core']:.1f} % of a core", flush=True)
    worst = {k: max(p[k] for p in pairs) for k in ("missed_ticks_points", "cpu_points")}
    result = {"config": vars(args), "runs": runs, "pairs": pairs, "worst_pair": worst,
              "budget": {"missed_ticks_points": 0.5, "cpu_points": 15.0},
              "within_budget": worst["missed_ticks_points"] <= 0.5
              and worst["cpu_points"] <= 15.0}
    print(f"worst pair: missed ticks {worst['missed_ticks_points']:+.3f} points, CPU "
          f"{worst['cpu_points']:+.1f} points (budget +0.5, +15)")
    write("foxglove_cost", result, args.out or None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
