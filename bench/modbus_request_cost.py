#!/usr/bin/env python3
"""Benchmark: the Modbus/TCP server's cost per request, ours against pymodbus's own hand-off.

A PLC's cycle as the fieldbus benchmark runs it (read the 19 input registers, read the 10
discrete inputs, write the heartbeat: three requests) from pymodbus's client in a process of
its own, back to back, against ``ModbusGatewayServer`` in this process on a gateway fed with
the default crane's samples. Figures: the server thread's CPU per request (its CPU-time
clock) and the client's round trip of a cycle (p50 / p99). Two variants, alternately, in the
same process: ``ours`` (``_Handler.handle_later``: a task in the loop's thread) and
``pymodbus`` (its ``handle_later``: ``run_coroutine_threadsafe``, a wake-up of the loop
through its self-pipe for each request).

    .venv/bin/python bench/modbus_request_cost.py [--rounds 6] [--cycles 1500]

Writes bench/results/modbus_request_cost.json (or ``--out``).
"""
from __future__ import annotations

import argparse
import logging
import multiprocessing
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

RATE_HZ = 1000.0


def client(port: int, cycles: int, out) -> None:
    """The cycles, back to back; their round trips (s) to ``out``."""
    from pymodbus.client import ModbusTcpClient

    c = ModbusTcpClient("127.0.0.1", port=port, timeout=10, retries=0)
    assert c.connect()
    rtts = []
    for i in range(cycles):
        t0 = time.perf_counter()
        c.read_input_registers(0, count=19, device_id=1)
        c.read_discrete_inputs(0, count=10, device_id=1)
        c.write_register(0, (i + 1) & 0xFFFF, device_id=1)
        rtts.append(time.perf_counter() - t0)
    c.close()
    out.put(rtts)


def fed_gateway():
    """A gateway whose image shows 0.3 s of the default crane's run."""
    from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewaySettings
    from crane_brake_sim.fieldbus.io_map import io_map
    from crane_brake_sim.model.parameters import load_config
    from crane_brake_sim.runtime.run import prepare_run

    config = load_config(overrides={"publish_rate_hz": RATE_HZ})
    brakes = tuple(b.name for b in config.brakes)
    gw = FieldbusGateway(io_map(brakes), brakes, GatewaySettings(owns="stop"),
                         submit=lambda cmd: None, now_ns=lambda: 0,
                         request_reset=lambda src: (True, ""), log=logging.getLogger("bench"))
    run = prepare_run(config, 1, lambda c, s: None)
    tel = run.sim.advance_to(0.3)
    gw.on_samples(run, tel, 0, len(tel), run.sensors.measure(tel))
    return gw


def one(variant: str, cycles: int, ctx) -> dict:
    from pymodbus.server.requesthandler import ServerRequestHandler

    from crane_brake_sim.fieldbus import modbus_server as M

    ours = M._Handler.handle_later
    if variant == "pymodbus":
        M._Handler.handle_later = ServerRequestHandler.handle_later
    try:
        srv = M.ModbusGatewayServer(fed_gateway(), host="127.0.0.1", port=0,
                                    log=logging.getLogger("bench")).start()
        try:
            q = ctx.Queue()
            warm = ctx.Process(target=client, args=(srv.port, 200, q))
            warm.start(), q.get(), warm.join()
            # (the server thread's own CPU clock: ns, where /proc counts 10 ms ticks)
            cpu_clock = time.pthread_getcpuclockid(srv._thread.ident)
            c0 = time.clock_gettime(cpu_clock)
            p = ctx.Process(target=client, args=(srv.port, cycles, q))
            p.start()
            rtts = sorted(q.get())
            p.join()
            cpu = time.clock_gettime(cpu_clock) - c0
        finally:
            srv.close()
    finally:
        M._Handler.handle_later = ours
    return {"variant": variant, "server_cpu_us_per_request": 1e6 * cpu / (3 * cycles),
            "cycle_rtt_ms_p50": 1e3 * rtts[len(rtts) // 2],
            "cycle_rtt_ms_p99": 1e3 * rtts[int(0.99 * len(rtts))]}


def main(argv=None) -> int:
    sys.path.insert(0, str(HERE))
    import _results

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--cycles", type=int, default=1500)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    logging.getLogger("bench").setLevel(logging.ERROR)   # (each client's close trips it)
    ctx = multiprocessing.get_context("spawn")
    rows = []
    for r in range(args.rounds):
        for variant in (("pymodbus", "ours") if r % 2 == 0 else ("ours", "pymodbus")):
            rows.append({"round": r, **one(variant, args.cycles, ctx)})
            x = rows[-1]
            print(f"round {r} {variant:8s}: {x['server_cpu_us_per_request']:.0f} us CPU a "
                  f"request; cycle p50 {x['cycle_rtt_ms_p50']:.3f} ms, p99 "
                  f"{x['cycle_rtt_ms_p99']:.3f} ms", flush=True)
    result = {"cycles": args.cycles, "requests_per_cycle": 3, "rounds": rows}
    for variant in ("ours", "pymodbus"):
        got = [x for x in rows if x["variant"] == variant]
        for key in ("server_cpu_us_per_request", "cycle_rtt_ms_p50", "cycle_rtt_ms_p99"):
            vals = sorted(x[key] for x in got)
            result[f"{variant}_{key}_range"] = [vals[0], vals[-1]]
    ratio = [o["server_cpu_us_per_request"] / p["server_cpu_us_per_request"]
             for o, p in zip((x for x in rows if x["variant"] == "ours"),
                             (x for x in rows if x["variant"] == "pymodbus"))]
    result["cpu_ours_over_pymodbus_by_round"] = ratio
    print("ours / pymodbus CPU a request, round by round: "
          + ", ".join(f"{v:.2f}" for v in ratio))
    _results.write("modbus_request_cost", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
