#!/usr/bin/env python3
"""Benchmark: the simulation loop's CPU per tick without ROS, against another checkout, in pairs.

The loop of the node (runtime/loop.py) in ``wall`` mode at 1 kHz on a clock the benchmark sets
(no waiting, no timing of the machine's clock), publishing into a sink that keeps nothing:
what a tick costs besides rclpy's publish. Steady motion, then one speed set-point (the drive's
PI loop: the model on its dynamic path, as in ``bench/fieldbus_latency.py`` once its client
has written the set-point), then the ticks timed (CPU time, one core). Each round runs a
process per checkout, alternately, pinned to one core.

    python bench/tick_cost.py OTHER_CHECKOUT [--rounds 6] [--ticks 3000] [--other-commit C]

Figures: ``bench/results/tick_cost.json``.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _paired  # noqa: E402
import _results  # noqa: E402


#: one process: the tree's loop, ``ticks`` timed ticks; prints the CPU per tick (us)
CHILD = r"""
import json, logging, sys, threading, time
sys.path.insert(0, sys.argv[1])
from crane_brake_sim.process import prepare_process
prepare_process()
from crane_brake_sim.model.actions import SpeedCommand
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.simulator import BrakingSimulator
from crane_brake_sim.recording.cdr import SampleEncoder
from crane_brake_sim.runtime.clock import Tick, WallClock
from crane_brake_sim.runtime.commands import ApplyAction, CommandQueue
from crane_brake_sim.runtime.loop import SimulationLoop
from crane_brake_sim.runtime.run import prepare_run

P = 1_000_000
now = [10**15]


class Sink:
    sample_topic_names = [f"t{i}" for i in range(32)]
    status_topic_name = actions_topic_name = stop_topic_name = "x"

    def publish_sample(self, datas): pass
    def publish_action(self, data): pass
    def publish_status(self, *args): return b""
    def publish_clock(self, ns): pass


def encoder(config, sim_cls):
    tel = sim_cls(config, sample_rate_hz=config.publish_rate_hz,
                  start_time_s=0.0).advance_to(5.5 / config.publish_rate_hz)
    return SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)


clock = WallClock(P, read_ns=lambda: now[0])
queue = CommandQueue(clock)
loop = SimulationLoop(clock=clock, queue=queue, sink=Sink(), log=logging.getLogger("bench"),
                      start_recording=lambda run: None, runtime_status=lambda *a: {},
                      on_fatal=sys.exit, use_lookahead=False)
config = load_config(overrides={"publish_rate_hz": 1000.0})
loop._begin(prepare_run(config, 1, encoder))
origin = loop.run.origin_ns


def tick(k):
    now[0] = origin + k * P + 20_000
    loop._tick(Tick(now[0], []))


for k in range(1, 200):
    tick(k)
cmd = ApplyAction(action=SpeedCommand(700.0), source="bench")
cmd.t_ns = origin + 199 * P + 300_000
cmd.done = threading.Event()
now[0] = cmd.t_ns
loop._tick(Tick(cmd.t_ns, [cmd]))
for k in range(200, 400):
    tick(k)
n = int(sys.argv[2])
t = time.process_time()
for k in range(400, 400 + n):
    tick(k)
print(json.dumps({"us_per_tick": (time.process_time() - t) / n * 1e6}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _paired.add_arguments(ap, "tick_cost")
    ap.add_argument("--ticks", type=int, default=3000, help="timed ticks per process")
    args = ap.parse_args(argv)
    trees = _paired.trees(args)
    per_tick = {side: [row["us_per_tick"] for row in results] for side, results in
                _paired.run_rounds(args, CHILD, [str(args.ticks)]).items()}
    label = _paired.labels(args)
    a, b = statistics.median(per_tick["other"]), statistics.median(per_tick["this"])
    print(f"CPU per tick (no ROS publish): {label['other']} {a:.1f} us -> {label['this']} "
          f"{b:.1f} us ({(b / a - 1) * 100:+.1f} %)")
    _results.write("tick_cost", {
        "other": {"tree": trees["other"], "commit": label["other"],
                  "us_per_tick": per_tick["other"]},
        "this": {"tree": trees["this"], "commit": label["this"],
                 "us_per_tick": per_tick["this"]},
        "rounds": args.rounds, "ticks_per_process": args.ticks,
        "median_us_per_tick": {"other": a, "this": b}, "ratio_this_to_other": b / a}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
