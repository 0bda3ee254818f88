#!/usr/bin/env python3
"""Timing benchmark of ``brake_sim_node``: jitter, emergency-stop latency, CPU and memory.

Starts the node as a subprocess (recording on, per-tick timing log on) on its own ROS domain
with discovery kept on localhost, and runs a peer in this process that subscribes to
``rope_force`` and ``status``, and every ``--cycle`` seconds publishes an emergency stop on
``emergency_stop``, lets the crane come to rest and calls ``reset``. At the end the node is
stopped with SIGINT and writes its timing log.

Figures (printed and written to ``bench/results/node_timing.json``):

* machine baseline: a bare Python loop with the same absolute schedule (``t_next += period``,
  sleep until ``t_next``) run for ``--baseline`` seconds before the node starts: the wake-up
  lateness this machine gives any process, the floor under the node's figures;
* node tick lateness (wake-up after the scheduled instant) and missed ticks;
* publish-interval jitter: |interval between consecutive telemetry publishes - period|, from
  the node's own clock readings at publish time (node side) and from the peer's receive times of
  ``rope_force`` (end to end, through DDS and a Python subscriber);
* publish delay: node clock at publishing minus the sample's stamp (how late after its instant a
  sample goes out);
* emergency-stop latency in the node's clock: from the peer's publish (the DDS source
  timestamp) to the instant the node applied the stop in the model (the node clock when its
  executor took the message); plus the time from taking it to the simulation thread applying it;
* CPU (% of one core, user + system) and memory (RSS) of the node and its look-ahead process.

With ``--foxglove PORT`` the node also serves Foxglove (``foxglove.enabled``) and one
WebSocket client (``_foxglove_drain.py``, a process of its own that reads without parsing)
subscribes to every channel (``bench/foxglove_cost.py``
runs this paired with a run without it).

Usage: ``python bench/node_timing.py [--duration 300] [--rate 1000] [--foxglove PORT]``
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def pct(a, q):
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def stats_ms(values_ns) -> dict:
    a = np.asarray(values_ns, dtype=float) / 1e6
    if not a.size:
        return {"n": 0}
    return {"n": int(a.size), "p50_ms": pct(a, 50), "p99_ms": pct(a, 99),
            "p99_9_ms": pct(a, 99.9), "max_ms": float(a.max()), "mean_ms": float(a.mean())}


def baseline(duration_s: float, period_ns: int) -> dict:
    """A bare absolute-schedule loop: how late this machine wakes a sleeping process."""
    lates, missed = [], 0
    t_next = time.monotonic_ns()
    end = t_next + int(duration_s * 1e9)
    while t_next < end:
        d = t_next - time.monotonic_ns()
        if d > 0:
            time.sleep(d * 1e-9)
        wake = time.monotonic_ns()
        late = wake - t_next
        lates.append(late)
        t_next += period_ns
        if late >= period_ns:
            missed += late // period_ns
            t_next += (late // period_ns) * period_ns
    out = stats_ms(lates)
    out["missed_ticks"] = int(missed)
    out["ticks"] = len(lates)
    out["stalls_over_10ms"] = int(sum(1 for x in lates if x > 10_000_000))
    return out


def children(pid: int) -> list[int]:
    out = []
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def cpu_ticks(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime, stime
    except OSError:
        return 0


def rss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * PAGE
    except OSError:
        return 0


class Peer:
    """rclpy peer: rope_force receive times, status, stop publisher, reset client."""

    def __init__(self, domain_id: int, namespace: str = "/crane"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger

        self.rclpy = rclpy
        self.Bool, self.Trigger = Bool, Trigger
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node("bench_peer", context=self.ctx)
        self.recv_ns: list[int] = []
        self.stamps_ns: list[int] = []
        self.status: dict[str, dict[str, str]] = {}
        self.lock = threading.Lock()
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(WrenchStamped, f"{namespace}/rope_force", self._on_rope, qos)
        self.node.create_subscription(DiagnosticArray, f"{namespace}/status", self._on_status, 10)
        self.stop_pub = self.node.create_publisher(
            Bool, f"{namespace}/emergency_stop",
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.reset_cli = self.node.create_client(Trigger, f"{namespace}/reset")
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._spin = threading.Thread(target=self._spin_main, daemon=True)
        self._running = True
        self._spin.start()

    def _spin_main(self):
        while self._running and self.ctx.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_rope(self, msg):
        self.recv_ns.append(time.time_ns())
        self.stamps_ns.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _on_status(self, msg):
        with self.lock:
            for st in msg.status:
                self.status[st.name.split(": ", 1)[-1]] = {kv.key: kv.value for kv in st.values}

    def wait_matched(self, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (self.stop_pub.get_subscription_count() > 0
                    and self.node.count_publishers("/crane/rope_force") > 0
                    and self.reset_cli.service_is_ready() and self.recv_ns):
                return True
            time.sleep(0.05)
        return False

    def value(self, group: str, key: str) -> str | None:
        with self.lock:
            return self.status.get(group, {}).get(key)

    def stop(self) -> int:
        t = time.time_ns()
        self.stop_pub.publish(self.Bool(data=True))
        return t

    def reset(self, timeout: float = 10.0):
        fut = self.reset_cli.call_async(self.Trigger.Request())
        end = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.01)
        return fut.result() if fut.done() else None

    def close(self):
        self._running = False
        self._spin.join(2.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=300.0, help="node run time, s (300)")
    ap.add_argument("--rate", type=float, default=1000.0, help="publish_rate_hz (1000)")
    ap.add_argument("--cycle", type=float, default=10.0,
                    help="seconds per stop/reset cycle (10)")
    ap.add_argument("--baseline", type=float, default=10.0,
                    help="seconds of the bare-loop machine baseline (10; 0 = skip)")
    ap.add_argument("--domain-id", type=int, default=91)
    ap.add_argument("--out", default=str(HERE / "results" / "node_timing.json"))
    ap.add_argument("--foxglove", type=int, default=0, metavar="PORT",
                    help="serve Foxglove on PORT, one client subscribed to every channel")
    args = ap.parse_args(argv)

    period_ns = int(round(1e9 / args.rate))
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})

    result: dict = {"config": {"duration_s": args.duration, "publish_rate_hz": args.rate,
                               "cycle_s": args.cycle, "machine": platform.platform(),
                               "cpus": os.cpu_count(), "python": platform.python_version()}}
    if args.baseline > 0:
        print(f"machine baseline: bare absolute-schedule loop for {args.baseline:g} s ...",
              flush=True)
        result["machine_baseline_lateness"] = baseline(args.baseline, period_ns)

    tmp = Path(tempfile.mkdtemp(prefix="node_timing_"))
    tlog = tmp / "timing.npz"
    cmd = [sys.executable, "-m", "crane_brake_sim.ros.node", "--ros-args",
           "-p", f"record_dir:={tmp / 'runs'}", "-p", f"timing_log:={tlog}",
           "-p", f"publish_rate_hz:={args.rate:.1f}", "-p", "rope_length_m:=30.0"]
    if args.foxglove:
        cmd += ["-p", "foxglove.enabled:=true", "-p", f"foxglove.port:={args.foxglove}"]
    fox = None
    log = open(tmp / "node.log", "w")
    node = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp)
    peer = Peer(args.domain_id)
    stops = []          # (peer publish time, node's stop report)
    rss_samples = []
    try:
        if not peer.wait_matched(60.0):
            raise SystemExit("the node did not come up (see " + str(tmp / "node.log") + ")")
        if args.foxglove:
            # a client in a process of its own that reads without parsing: the node's cost
            fox = subprocess.Popen([sys.executable, str(HERE / "_foxglove_drain.py"),
                                    f"ws://127.0.0.1:{args.foxglove}", "12"],
                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            if fox.stdout.readline().strip() != "subscribed":
                raise SystemExit("the Foxglove client did not subscribe")
            fox_cpu0 = cpu_ticks(fox.pid)
        kids = children(node.pid)
        pids = [node.pid] + kids
        cpu0 = {p: cpu_ticks(p) for p in pids}
        t_start = time.monotonic()
        print(f"node pid {node.pid} (look-ahead {kids}); running {args.duration:g} s at "
              f"{args.rate:g} Hz ...", flush=True)
        next_cycle = t_start + 1.0
        while time.monotonic() - t_start < args.duration:
            now = time.monotonic()
            rss_samples.append({p: rss_bytes(p) for p in pids})
            if now >= next_cycle and time.monotonic() - t_start + 3.0 < args.duration:
                run_before = peer.value("real-time", "run")
                t_pub = peer.stop()
                # wait for this run's stop report, then let it hold a while and reset
                end = time.monotonic() + 5.0
                while time.monotonic() < end:
                    if (peer.value("real-time", "run") == run_before
                            and peer.value("real-time", "stop.received_ns")):
                        break
                    time.sleep(0.01)
                stops.append(t_pub)
                time.sleep(min(2.5, max(0.5, args.cycle - 3.0)))
                res = peer.reset()
                if res is None or not res.success:
                    print("reset failed:", res, flush=True)
                next_cycle = time.monotonic() + max(1.0, args.cycle - 3.0)
            time.sleep(0.5)
        elapsed = time.monotonic() - t_start
        cpu1 = {p: cpu_ticks(p) for p in pids}
        status = {g: dict(v) for g, v in peer.status.items()}
        if fox is not None:
            fox_cpu = cpu_ticks(fox.pid) - fox_cpu0
            fox.stdin.close()
            result["foxglove_client"] = {
                "bytes_received": int(fox.stdout.readline() or 0),
                "client_process_percent_of_one_core": 100.0 * fox_cpu / CLK_TCK / elapsed}
    finally:
        if fox is not None:
            if not fox.stdin.closed:
                fox.stdin.close()
            fox.wait(30)
        node.send_signal(signal.SIGINT)
        try:
            rc = node.wait(30)
        except subprocess.TimeoutExpired:
            node.kill()
            rc = node.wait()
        peer.close()
        log.close()

    d = np.load(tlog)
    wake, sched = d["wake_ns"], d["scheduled_ns"]
    node_ns, samples, first = d["node_ns"], d["samples"], d["first_stamp_ns"]
    runs = d["run"]
    lateness = wake - sched
    result["node_tick_lateness"] = stats_ms(lateness)
    # missed ticks: scheduled instants skipped because a tick woke a whole period late
    missed = int(np.sum(np.maximum(lateness // period_ns, 0)))
    result["node_tick_lateness"]["missed_ticks"] = missed
    result["node_tick_lateness"]["ticks"] = int(wake.size)
    result["node_tick_duration"] = stats_ms(d["done_ns"] - wake)
    pub = samples > 0
    idx = np.nonzero(pub)[0]
    same_run = runs[idx][1:] == runs[idx][:-1]
    intervals = np.diff(node_ns[idx])[same_run]
    n_between = samples[idx][1:][same_run]
    jitter = np.abs(intervals - n_between * period_ns)
    result["publish_interval_jitter_node"] = stats_ms(jitter)
    result["publish_delay_after_stamp"] = stats_ms((node_ns - first)[pub])
    recv = np.array(peer.recv_ns, dtype=np.int64)
    st = np.array(peer.stamps_ns, dtype=np.int64)
    if recv.size > 2:
        dstamp = np.diff(st)
        ok = (dstamp > 0) & (dstamp < 10 * period_ns)  # same run, consecutive samples
        result["publish_interval_jitter_peer"] = stats_ms(np.abs(np.diff(recv)[ok] - dstamp[ok]))
        result["end_to_end_delay_peer"] = stats_ms(recv - st)
        result["peer_received"] = int(recv.size)
    src = d["stop_source_timestamp_ns"]
    rcv = d["stop_received_ns"]
    stamp = d["stop_stamp_ns"]
    ok = src > 0
    result["emergency_stop"] = {
        "stops": int(ok.sum()),
        "latency_publish_to_applied": stats_ms((stamp - src)[ok]),
        "applied_instant_minus_received": stats_ms((stamp - rcv)[ok]),
        "receipt_to_simulation_thread_wall": stats_ms(d["stop_apply_delay_ms"][ok] * 1e6),
    }
    ticks_node = sum(cpu1[p] - cpu0[p] for p in pids if p == node.pid)
    ticks_kids = sum(cpu1[p] - cpu0[p] for p in pids if p != node.pid)
    rss_node = [s.get(node.pid, 0) for s in rss_samples]
    rss_kids = [sum(v for p, v in s.items() if p != node.pid) for s in rss_samples]
    result["cpu"] = {
        "node_percent_of_one_core": 100.0 * ticks_node / CLK_TCK / elapsed,
        "lookahead_process_percent_of_one_core": 100.0 * ticks_kids / CLK_TCK / elapsed,
        "elapsed_s": elapsed,
    }
    result["memory"] = {
        "node_rss_mb_start": rss_node[0] / 2**20 if rss_node else None,
        "node_rss_mb_max": max(rss_node) / 2**20 if rss_node else None,
        "node_rss_mb_end": rss_node[-1] / 2**20 if rss_node else None,
        "lookahead_rss_mb_max": max(rss_kids) / 2**20 if rss_kids else None,
        "note": "node RSS includes the timing log kept for this benchmark (40 B per tick)",
    }
    result["node_status_at_end"] = status.get("real-time", {})
    result["node_exit_code"] = rc
    result["mcap_files"] = sorted(str(p) for p in (tmp / "runs").glob("*.mcap"))

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print_report(result)
    print(f"written {out}")
    return 0


def print_report(r: dict) -> None:
    def line(name, s):
        if not s or not s.get("n"):
            print(f"  {name:44s} (no data)")
            return
        print(f"  {name:44s} p50 {s['p50_ms']:7.3f}  p99 {s['p99_ms']:7.3f}  "
              f"p99.9 {s['p99_9_ms']:7.3f}  max {s['max_ms']:8.3f} ms  (n={s['n']})")

    c = r["config"]
    print(f"\nbrake_sim_node timing, {c['duration_s']:g} s at {c['publish_rate_hz']:g} Hz "
          f"({c['cpus']} CPUs, Python {c['python']})")
    if "machine_baseline_lateness" in r:
        b = r["machine_baseline_lateness"]
        line("machine baseline: bare loop lateness", b)
        print(f"  {'':44s} missed {b['missed_ticks']} of {b['ticks']} ticks, "
              f"{b['stalls_over_10ms']} stalls > 10 ms")
    t = r["node_tick_lateness"]
    line("node tick lateness", t)
    print(f"  {'':44s} missed {t['missed_ticks']} of {t['ticks']} ticks")
    line("node tick duration", r["node_tick_duration"])
    line("publish-interval jitter (node clock)", r["publish_interval_jitter_node"])
    line("publish-interval jitter (peer receive)", r.get("publish_interval_jitter_peer"))
    line("publish delay after the sample's stamp", r["publish_delay_after_stamp"])
    line("end-to-end delay stamp -> peer callback", r.get("end_to_end_delay_peer"))
    e = r["emergency_stop"]
    print(f"  emergency stops: {e['stops']}")
    line("  stop latency peer publish -> applied", e["latency_publish_to_applied"])
    line("  applied instant - receipt", e["applied_instant_minus_received"])
    line("  receipt -> simulation thread (wall)", e["receipt_to_simulation_thread_wall"])
    cpu, mem = r["cpu"], r["memory"]
    print(f"  CPU: node {cpu['node_percent_of_one_core']:.1f} % of one core, look-ahead process "
          f"{cpu['lookahead_process_percent_of_one_core']:.1f} %")
    print(f"  memory: node RSS {mem['node_rss_mb_start']:.1f} MB at start, "
          f"{mem['node_rss_mb_max']:.1f} MB max; look-ahead {mem['lookahead_rss_mb_max']:.1f} MB")


if __name__ == "__main__":
    sys.exit(main())
