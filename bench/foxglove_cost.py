#!/usr/bin/env python3
"""What the Foxglove server costs the node: paired runs of ``bench/node_timing.py``.

Alternates runs without and with the Foxglove server (``--foxglove``: ``foxglove.enabled``
and one WebSocket client subscribed to every channel, at ``--rate``), ``--pairs`` times, each
``--duration`` seconds, the same stop/reset cycle in both. Per run: missed ticks (% of ticks)
of the scheduled instants and the node's CPU (% of one core); per pair, on minus off. Issue 24's budget: missed ticks
+0.5 points at most, CPU +15 points of a core at most. Written to
``bench/results/foxglove_cost.json``.

Third figure: the simulation thread's Foxglove calls alone, in this process (the recorded
bytes of a real run, one client in another process): CPU time per sample.

Second figure, less at the mercy of a busy machine: CPU time of the node process per
published sample in lockstep (``--lockstep-samples`` samples, stepped by a client; no clock to
miss), without and with the server and its one client, paired the same way.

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
        run["client"] = r.get("foxglove_client", {})   # bytes, and the client's own CPU
        rt = r.get("node_status_at_end", {})
        run["node_foxglove_messages"] = rt.get("foxglove_messages")
        run["peer_rope_force_received"] = r.get("peer_received")
    return run


def _process_cpu_s(pid: int) -> float:
    return node_timing.cpu_ticks(pid) / node_timing.CLK_TCK


def lockstep_cpu(samples: int, foxglove: bool) -> dict:
    """Node CPU seconds per sample over ``samples`` samples in lockstep (100 per step: the
    step's service round trip, the same with and without, spread over many samples)."""
    from crane_brake_sim.testing import CraneSim
    from crane_brake_sim.testing.foxglove_client import FoxgloveClient

    params = {"rope_length_m": 30.0}
    if foxglove:
        params.update({"foxglove.enabled": True, "foxglove.port": 0})
    work = Path(tempfile.mkdtemp(prefix="foxglove_cost_lockstep_"))
    with CraneSim(work, params, step_s=0.1, keep_messages=False) as sim:
        sim.step()
        client = None
        if foxglove:
            client = FoxgloveClient(sim.status()["real-time"]["foxglove_url"])
            client.wait(lambda: len(client.channels) >= 12, 60.0, "the channels")
            client.subscribe(sorted(client.topics()))
            sim.step(2)
        pid = sim.node.proc.pid
        cpu0 = _process_cpu_s(pid)
        sim.step(samples // 100)
        cpu1 = _process_cpu_s(pid)
        out = {"foxglove": foxglove, "samples": samples,
               "node_cpu_us_per_sample": (cpu1 - cpu0) / samples * 1e6,
               "mcap_file": sim.status()["real-time"]["mcap_file"]}
        if client is not None:
            end = sim.time_ns
            client.wait(lambda: any(ns >= end for ns, _ in client.received(
                "/crane/rope_force")[-3:]), 120.0, "the client's last sample")
            out["client_messages"] = sum(client.count(t) for t in client.topics())
            client.close()
    return out


class _StubNode:
    """What :class:`~crane_brake_sim.foxglove.server.FoxgloveServer` reads of the node, for
    timing its publishing path alone (no ROS node, no services called)."""

    clock_mode = "sim"

    def __init__(self, topics: list[tuple[str, str]]):
        from types import SimpleNamespace

        sample = [t for t, _ in topics if not t.endswith(("/status", "/applied_actions"))]
        self.sink = SimpleNamespace(recorded_topics=lambda: list(topics),
                                    sample_topic_names=sample,
                                    stop_topic_name="/crane/emergency_stop")
        self.queue = None
        self._on_reset_service = self._on_step_service = self._on_pause_service = None

    def resolve_topic_name(self, name):
        return "/crane/" + name

    resolve_service_name = resolve_topic_name

    def get_fully_qualified_name(self):
        return "/crane/brake_sim_node"


_CLIENT = """
import sys, time
from crane_brake_sim.testing.foxglove_client import FoxgloveClient
c = FoxgloveClient(sys.argv[1])
c.wait(lambda: len(c.channels) >= int(sys.argv[2]), 60, "channels")
c.subscribe(sorted(c.topics()))
print("subscribed", flush=True)
expected = int(sys.stdin.readline())
try:
    c.wait(lambda: sum(c.count(t) for t in c.topics()) >= expected, 120, "every message")
except AssertionError:
    pass
print(sum(c.count(t) for t in c.topics()), flush=True)
"""


def mirror_cost(mcap_path: str, samples: int) -> dict:
    """CPU time of the simulation thread's Foxglove calls per sample (``write_sample`` with
    the recorded bytes of real samples and ``clock``), one client subscribed to every channel
    in another process."""
    import subprocess
    import time

    from mcap.reader import make_reader

    from crane_brake_sim.foxglove.server import FoxgloveServer

    by_topic: dict[str, list[bytes]] = {}
    types: dict[str, str] = {}
    with open(mcap_path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            by_topic.setdefault(ch.topic, []).append(bytes(msg.data))
            types[ch.topic] = schema.name
    topics = [(t, types[t]) for t in by_topic if t != "/crane/emergency_stop"]
    node = _StubNode(topics)
    server = FoxgloveServer(node, [], host="127.0.0.1", port=0, queue_messages=10000)
    names = node.sink.sample_topic_names
    n = min(len(by_topic[t]) for t in names)
    client = subprocess.Popen([sys.executable, "-c", _CLIENT, server.url, str(len(topics) + 1)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert client.stdout.readline().strip() == "subscribed"
        time.sleep(1.0)   # the subscription reaches the server
        period = 1_000_000   # 1 kHz, on an absolute schedule as the node's wall clock

        def paced(call: bool) -> tuple[int, int, float]:
            t0, p0 = time.thread_time_ns(), time.process_time_ns()
            start = time.monotonic_ns()
            for k in range(samples):
                delay = start + k * period - time.monotonic_ns()
                if delay > 0:
                    time.sleep(delay * 1e-9)
                datas = [by_topic[t][k % n] for t in names]
                if call:
                    server.write_sample(datas, k * period)
                    server.clock(k * period)
            return (time.thread_time_ns() - t0, time.process_time_ns() - p0,
                    (time.monotonic_ns() - start) * 1e-9)

        # the same paced loop without the calls: its own cost (sleeps, the loop) is the floor
        floor_t, floor_p, _ = paced(False)
        busy_t, busy_p, wall = paced(True)
        t1, t0 = busy_t - floor_t, 0
        p1, p0 = busy_p - floor_p, 0
        client.stdin.write(f"{server.messages}\n")
        client.stdin.flush()
        received = int(client.stdout.readline() or 0)
    finally:
        client.stdin.close()
        client.wait(60)
        server.close()
    return {"samples": samples, "messages_per_sample": len(names), "wall_s": wall,
            "simulation_thread_us_per_sample": (t1 - t0) / samples / 1e3,
            "simulation_thread_percent_of_a_core_at_1kHz": (t1 - t0) / samples / 1e4,
            # the process's CPU time: the calls and the SDK's sending threads (each figure
            # less the same paced loop without the calls)
            "process_us_per_sample": (p1 - p0) / samples / 1e3,
            "process_percent_of_a_core_at_1kHz": (p1 - p0) / samples / 1e4,
            "client_received": received, "handed_to_server": server.messages}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--lockstep-samples", type=int, default=20000)
    ap.add_argument("--mirror-samples", type=int, default=20000)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    # a ROS domain no other process on this machine has reserved (the tests' lock files):
    # a fixed one picked up another session's brake commands here once
    from crane_brake_sim.testing.harness import reserve_domain

    domain = reserve_domain()
    args.domain_id = domain.domain_id
    lockstep = []
    for i in range(args.pairs):
        off = lockstep_cpu(args.lockstep_samples, False)
        on = lockstep_cpu(args.lockstep_samples, True)
        mcap_file = on.pop("mcap_file")
        lockstep.append({"off": off, "on": on, "extra_us_per_sample":
                         on["node_cpu_us_per_sample"] - off["node_cpu_us_per_sample"]})
        off.pop("mcap_file")
        print(f"lockstep pair {i + 1}: node CPU {off['node_cpu_us_per_sample']:.0f} -> "
              f"{on['node_cpu_us_per_sample']:.0f} us per sample", flush=True)
    mirror = mirror_cost(mcap_file, args.mirror_samples)
    print(f"publishing path alone: simulation thread "
          f"{mirror['simulation_thread_us_per_sample']:.1f} us per sample "
          f"({mirror['messages_per_sample']} messages); with the SDK's threads "
          f"{mirror['process_percent_of_a_core_at_1kHz']:.1f} % of a core at 1 kHz; the "
          f"client got {mirror['client_received']} of {mirror['handed_to_server']}", flush=True)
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
    extra = [p["extra_us_per_sample"] for p in lockstep]
    result = {"config": vars(args), "publishing_path": mirror, "lockstep_cpu": lockstep,
              "lockstep_extra_us_per_sample_median": float(sorted(extra)[len(extra) // 2]),
              "runs": runs, "pairs": pairs, "worst_pair": worst,
              "budget": {"missed_ticks_points": 0.5, "cpu_points": 15.0},
              "within_budget": worst["missed_ticks_points"] <= 0.5
              and worst["cpu_points"] <= 15.0}
    print(f"worst pair: missed ticks {worst['missed_ticks_points']:+.3f} points, CPU "
          f"{worst['cpu_points']:+.1f} points (budget +0.5, +15)")
    write("foxglove_cost", result, args.out or None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
