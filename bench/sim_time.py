#!/usr/bin/env python3
"""Benchmark of brake_sim_node's simulated time: sim-mode throughput, lockstep round trip,
lockstep determinism under load.

1. ``sim`` mode, ``real_time_factor`` 0 (as fast as the machine allows), recording on, 1 kHz,
   n = 10, scenarios A and B (both start at the 2 m upper limit: the run brakes at once and is
   then held): simulated seconds per wall second over a ``--sim-seconds`` run (the node's own
   timing log), the node's CPU use, and where the time of a tick goes, measured on the same
   code outside the node: the model (``advance_to`` in the loop's chunks), encoding the
   messages (``SampleEncoder``), the sensors (``SensorSet`` + ``SensorEncoder``, one sample per
   call as at 1 kHz in real time), publishing (rclpy publishers, no subscriber) and writing
   to MCAP (``RunRecorder``).
2. ``lockstep``: the ``step`` service's round trip from a client in another process, raw
   (service call and reply) and as ``CraneSim.step`` (waits until the step's samples have
   arrived too): p50 / p99.
3. The same controller script (0.3 s hoisting, stop, held, 0.1 s more) run twice in lockstep,
   the second time with both cores loaded by two busy processes: MCAP telemetry messages and
   braking summary identical, byte for byte.

Prints the figures and writes them to ``bench/results/sim_time.json``.

Usage: ``python bench/sim_time.py [--sim-seconds 60] [--steps 2000]``
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _results  # noqa: E402

from crane_brake_sim.model.parameters import config_dir, load_config  # noqa: E402
from crane_brake_sim.testing import CraneSim  # noqa: E402
from crane_brake_sim.testing.harness import (NodeProcess, Peer, reserve_domain,  # noqa: E402
                                             wait_for)

CLK_TCK = os.sysconf("SC_CLK_TCK")
SCENARIOS = {"A": "scenario_a.yaml", "B": "scenario_b.yaml"}


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def sim_mode_throughput(scenario: str, sim_seconds: float, workdir: Path,
                        subscriber: bool) -> dict:
    """Run the node in sim mode at factor 0 until ``sim_seconds`` of simulated time, with or
    without a (Python, lossless) subscriber on every telemetry topic: in sim mode the node
    waits for its reliable readers, so a slow reader sets the pace."""
    domain = reserve_domain()
    log = workdir / "timing.npz"
    node = NodeProcess(workdir, domain.domain_id, {
        "clock_mode": "sim", "real_time_factor": 0.0, "timing_log": str(log),
        "config_file": str(config_dir() / "scenarios" / scenario)})
    peer = Peer(domain.domain_id, keep=False, telemetry=subscriber)
    try:
        # CPU over the run itself, not the start-up (imports, first run)
        wait_for(lambda: peer.clock_ns >= 0.5e9, 3600, "the first simulated 0.5 s",
                 interval=0.01)
        cpu0, wall0 = cpu_s(node.proc.pid), time.monotonic()
        wait_for(lambda: peer.clock_ns >= sim_seconds * 1e9, 3600, "the simulated run",
                 interval=0.05)
        cpu = (cpu_s(node.proc.pid) - cpu0) / (time.monotonic() - wall0)
    finally:
        peer.close()
        node.stop()
        domain.release()
    d = np.load(log)
    sim_ns, wake = d["node_ns"], d["wake_ns"]
    k = int(np.searchsorted(sim_ns, sim_seconds * 1e9))
    k = min(k, len(sim_ns) - 1)
    wall_s = (wake[k] - wake[0]) / 1e9
    sim_s = (sim_ns[k] - sim_ns[0]) / 1e9
    busy = (d["done_ns"][:k] - d["wake_ns"][:k]) / 1e6
    return {"scenario": scenario, "simulated_s": sim_s, "wall_s": wall_s,
            "real_time_factor": sim_s / wall_s,
            "cpu_percent_of_one_core": 100.0 * cpu,
            "ticks": int(k), "samples_per_tick_median": float(np.median(d["samples"][:k])),
            "tick_ms_p50": float(np.percentile(busy, 50)),
            "tick_ms_p99": float(np.percentile(busy, 99))}


def tick_breakdown(scenario: str, workdir: Path, seconds: float = 5.0) -> dict:
    """Per-sample cost of each part of a tick, on the node's own code outside the node."""
    import rclpy
    from rclpy.node import Node

    from crane_brake_sim.numerics.simulator import BrakingSimulator
    from crane_brake_sim.recording.cdr import SampleEncoder
    from crane_brake_sim.recording.recorder import RunRecorder
    from crane_brake_sim.ros import messages as M
    from crane_brake_sim.ros.topics import LOSSLESS_TELEMETRY_QOS

    cfg = load_config(config_dir() / "scenarios" / scenario)
    sim = BrakingSimulator(cfg, sample_rate_hz=1000.0, start_time_s=0.0)
    t0 = time.perf_counter()
    blocks = []
    t = 0.0
    while t < seconds:        # the loop's chunks after the stop (the scenario stops at 0)
        t = min(t + 0.05, seconds)
        blocks.append(sim.advance_to(t))
    model_s = time.perf_counter() - t0
    n = sum(len(b) for b in blocks)
    tel0 = blocks[0]
    enc = SampleEncoder(tel0.shaft_names, tel0.brake_names, tel0.body_names)
    t0 = time.perf_counter()
    encoded = [e for b in blocks for e in enc.encode_block(b, 0)]
    encode_s = time.perf_counter() - t0
    from crane_brake_sim.recording.cdr import SensorEncoder
    from crane_brake_sim.sensors import SensorSet

    sensors, sensor_enc = SensorSet(cfg, 1000.0), SensorEncoder()
    t0 = time.perf_counter()
    for b in blocks:       # one sample at a time, as the node at real time publishes them
        for k in range(len(b)):
            sensor_enc.encode_block(sensors.measure(b, k, k + 1), 0)
    sensors_s = time.perf_counter() - t0
    rec = RunRecorder(workdir / "breakdown.mcap")
    names = [f"/crane/{topic}" for topic in M.SAMPLE_TOPICS]
    for name, topic in zip(names, M.SAMPLE_TOPICS):
        rec.add_topic(name, M.TOPICS[topic][1])
    t0 = time.perf_counter()
    for ns, datas in encoded:
        for name, data in zip(names, datas):
            rec.write(name, data, ns, ns)
    rec.close()
    mcap_s = time.perf_counter() - t0
    domain = reserve_domain()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain.domain_id)
    try:
        node = Node("breakdown", context=ctx)
        pubs = [node.create_publisher(M.TOPICS[t][0], t, LOSSLESS_TELEMETRY_QOS)
                for t in M.SAMPLE_TOPICS]
        t0 = time.perf_counter()
        for _, datas in encoded:
            for pub, data in zip(pubs, datas):
                pub.publish(data)
        publish_s = time.perf_counter() - t0
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        domain.release()
    per = lambda s: 1e6 * s / n  # noqa: E731 - microseconds per sample
    return {"samples": n, "us_per_sample": {"model": per(model_s), "encode": per(encode_s),
                                            "sensors_one_sample_per_call": per(sensors_s),
                                            "publish_5_topics_no_subscriber": per(publish_s),
                                            "mcap_write": per(mcap_s)}}


def lockstep_round_trip(steps: int, workdir: Path) -> dict:
    with CraneSim(workdir, {"rope_length_m": 30.0}) as sim:
        sim.step(100)
        out = {}
        for label, fn in (("service_call", lambda: sim.peer.trigger("step")),
                          ("crane_sim_step", sim.step)):
            ts = []
            for _ in range(steps):
                t = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t)
            a = np.array(ts) * 1e3
            out[label] = {"n": steps, "p50_ms": float(np.percentile(a, 50)),
                          "p99_ms": float(np.percentile(a, 99))}
            if label == "service_call":   # the raw calls did not wait for the samples
                sim.peer.wait_until(lambda: min(sim.peer.last_stamp.values()) >= sim.time_ns,
                                    60, "samples")
    return out


def _busy(stop_at: float) -> None:  # pragma: no cover - a CPU hog in a child process
    x = 0
    while time.time() < stop_at:
        x += 1


def controller_run(workdir: Path) -> tuple[dict, dict]:
    from mcap.reader import make_reader

    with CraneSim(workdir, {"rope_length_m": 30.0}) as sim:
        sim.run_for(0.3)
        sim.stop()
        assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
        sim.run_for(0.1)
        outcome = sim.outcome()
        path = sim.status()["real-time"]["mcap_file"]
    outcome.mcap_path = ""
    telemetry: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            if not ch.topic.endswith("/status"):
                telemetry.setdefault(ch.topic, []).append(bytes(msg.data))
    return telemetry, outcome.__dict__


def determinism(workdir: Path) -> dict:
    quiet_tel, quiet_sum = controller_run(workdir / "quiet")
    stop_at = time.time() + 600
    hogs = [multiprocessing.Process(target=_busy, args=(stop_at,), daemon=True)
            for _ in range(2)]
    for h in hogs:
        h.start()
    try:
        t0 = time.perf_counter()
        loaded_tel, loaded_sum = controller_run(workdir / "loaded")
        loaded_wall = time.perf_counter() - t0
    finally:
        for h in hogs:
            h.terminate()
    return {"telemetry_identical": quiet_tel == loaded_tel,
            "messages": sum(len(v) for v in quiet_tel.values()),
            "summary_identical": quiet_sum == loaded_sum,
            "loaded_wall_s": loaded_wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-seconds", type=float, default=60.0)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default=str(HERE / "results" / "sim_time.json"))
    args = ap.parse_args(argv)
    results: dict = {"machine": platform.machine(), "python": platform.python_version(),
                     "cpus": os.cpu_count(), "sim_mode": {}, "tick_breakdown": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, scenario in SCENARIOS.items():
            for subscriber in (False, True):
                label = f"{name}, " + ("a Python subscriber on every topic" if subscriber
                                       else "no telemetry subscriber")
                r = sim_mode_throughput(scenario, args.sim_seconds,
                                        tmp / f"sim_{name}_{subscriber}", subscriber)
                results["sim_mode"][label] = r
                print(f"sim mode, factor 0, scenario {label}: {r['simulated_s']:.1f} s "
                      f"simulated in {r['wall_s']:.1f} s = {r['real_time_factor']:.1f}x real "
                      f"time, CPU {r['cpu_percent_of_one_core']:.0f} % of one core, tick p50 "
                      f"{r['tick_ms_p50']:.2f} ms ({r['samples_per_tick_median']:.0f} samples)")
            b = tick_breakdown(scenario, tmp / f"breakdown_{name}")
            results["tick_breakdown"][name] = b
            print("  per sample: " + ", ".join(f"{k} {v:.1f} us"
                                             for k, v in b["us_per_sample"].items()))
        rtt = lockstep_round_trip(args.steps, tmp / "rtt")
        results["lockstep_round_trip"] = rtt
        for label, r in rtt.items():
            print(f"lockstep {label}: p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms "
                  f"(n = {r['n']})")
        det = determinism(tmp / "det")
        results["lockstep_determinism"] = det
        print(f"lockstep, same script quiet and with both cores loaded: telemetry identical "
              f"{det['telemetry_identical']} ({det['messages']} messages), summary identical "
              f"{det['summary_identical']}")
    _results.write("sim_time", results, args.out)
    return 0 if det["telemetry_identical"] and det["summary_identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
