#!/usr/bin/env python3
"""Fieldbus gateway figures at 1 kHz (wall clock) with a 10 ms client cycle, Modbus and OPC UA.

Each round starts the node twice, gateway off and gateway on (both servers, a Modbus client
and an OPC UA client each cycling every 10 ms, 10.037 to see every phase of the node's tick
(CYCLE_S): read the inputs, write the heartbeat), in alternating order, and measures over
the same window length:

* missed ticks (status ``missed_ticks`` over the window, as a share of the ticks due:
  ``ticks`` + ``missed_ticks``), off vs on, paired;
* the node process's CPU over the window (user + system, % of one core), the CPU ms per
  second of its threads by name (``brake-sim`` the simulation thread; ``fieldbus-ipc`` the
  thread answering the servers' process, or ``fieldbus-modbus`` / ``fieldbus-opcua`` with
  ``--in-process``: what they take of the GIL is at most that) and of the servers' process,
  and the machine's load average (1 min) at the window's start and end (it may be shared);
* input age (Modbus): the client's clock when a read's answer is in, minus the instant of the
  sample it shows (run origin + ``sample_index`` / rate; 1 ms resolution at 1 kHz), both the
  system clock (CLOCK_REALTIME, time.time_ns: the node clock in wall mode);
* command write to applied in the model, end to end: after the window, speed set-points
  written by each client, each a value of its own (Modbus 700.0, 700.1, ... rpm; OPC UA
  650.0, ...), every 20 ms. The client stamps the steady clock (CLOCK_MONOTONIC,
  time.monotonic_ns: one clock for every process of the machine) just before it sends each;
  the servers' process stamps where its socket delivered the write (Modbus: the request's
  bytes in; OPC UA: the write request decoded); the node's timing log (``timing_log``) has,
  for each action the model applied, that stamp, the instant the node's queue took it and
  the instant the simulation thread applied it in the model. Matched by value:
  ``write_to_applied`` (send -> applied: the figure of the target), and its legs
  ``write_to_server``, ``server_to_applied``, ``queue_to_applied``; the client's round trip
  ``write_rtt``; the node's own ``gateway_to_applied`` (status:
  ``fieldbus.<iface>_apply_latency_*``).

Each client runs in a process of its own, as two controllers would be two devices (``--clients
threads``: both as threads of the benchmark's process, beside its ROS peer, as before: a
client's stamps then also wait for that process's GIL, up to its 5 ms switch interval).

    python bench/fieldbus_latency.py [--rounds 2] [--window-s 20] [--in-process]
        [--interfaces both|modbus|opcua] [--ros-reader telemetry|status]
        [--realtime-priority N] [--client-realtime-priority N]

(``--interfaces modbus``: only the Modbus server and its client, as one PLC speaks one
protocol; ``opcua`` likewise, its client then taking the outputs over; ``both``, the
default: two controllers on the machine at once.)

(``--in-process``: the servers as threads of the node, ``fieldbus.server_process`` false;
figures of that to ``--out``, e.g. bench/results/fieldbus_latency_threads.json.)

Targets (issue 23): write to applied p99 < 2 ms (Modbus), < 5 ms (OPC UA); input age p99
< 2 ms (Modbus); missed ticks up by at most 0.5 points. Figures: bench/results/
fieldbus_latency.json.
"""
from __future__ import annotations

import argparse
import asyncio
import multiprocessing
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results  # noqa: E402

from crane_brake_sim.runtime.realtime import REFUSED, use_priority  # noqa: E402
from crane_brake_sim.testing.harness import NodeProcess, Peer, reserve_domain  # noqa: E402

RATE_HZ = 1000.0
WAIT_S = 120.0
#: the clients' cycle: 10 ms and a little more. The node ticks every 1 ms of the same steady
#: clock, so a cycle of exactly 10 ms would read at one phase of the tick for the whole run
#: (the phase it happened to start at: an input age of a few tenths of a millisecond in one
#: run, over a millisecond in the next). A PLC's own clock is not the node's; 37 us more a
#: cycle sweeps every phase of the 1 ms tick once in 27 cycles, so a run sees them all alike.
CYCLE_S = 0.010037


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values, float), q)) if len(values) else float("nan")


def summary(values) -> dict:
    return {"n": len(values), "p50": pct(values, 50), "p99": pct(values, 99),
            "max": float(np.max(values)) if len(values) else float("nan")}


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def rt(peer) -> dict:
    return peer.last_status().get("real-time", {})


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def thread_names(pid: int) -> dict[int, str]:
    """Native thread id -> Python thread name of a process (py-spy dump, without pausing
    it); {} without py-spy."""
    exe = Path(sys.executable).with_name("py-spy")
    try:
        out = subprocess.run([str(exe), "dump", "--nonblocking", "--pid", str(pid)],
                             capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return {}
    return {int(tid, 0): name for tid, name in
            re.findall(r'Thread (0x[0-9a-fA-F]+|\d+) \([^)]*\): "([^"]+)"', out)}


def thread_cpu_s(pid: int, names: dict[int, str]) -> dict[str, float]:
    """CPU seconds (user + system) so far of each named thread of a process, by name (the
    threads of one name summed; "other": the rest)."""
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        name = names.get(int(task.name), "other")
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


#: the node's threads by role (Python thread names)
SIM_THREAD = "brake-sim"
GATEWAY_THREADS = ("fieldbus-modbus", "fieldbus-opcua", "fieldbus-ipc")


def ticks(peer) -> tuple[int, int]:
    r = rt(peer)
    return int(r["ticks"]), int(r["missed_ticks"])


class ModbusCycle(threading.Thread):
    """A 10 ms cycle: read every input, write the heartbeat; notes the input age."""

    def __init__(self, host, port, origin_ns: int):
        super().__init__(daemon=True)
        from pymodbus.client import ModbusTcpClient

        self.client = ModbusTcpClient(host, port=port, timeout=10, retries=0)
        assert self.client.connect()
        self.origin_ns = origin_ns
        self.stop = threading.Event()
        self.ages_ms: list[float] = []
        self.hb = 0
        self.client.write_coils(0, [True, True, False, True, True], device_id=1)
        self.client.write_registers(0, [1, 7120], device_id=1)

    def run(self):
        nxt = time.monotonic()
        while not self.stop.is_set():
            regs = self.client.read_input_registers(0, count=19, device_id=1)
            now = time.time_ns()
            if not regs.isError():
                k = (regs.registers[16] << 16) | regs.registers[17]
                self.ages_ms.append((now - self.origin_ns - k * 1e9 / RATE_HZ) / 1e6)
            self.client.read_discrete_inputs(0, count=10, device_id=1)
            self.hb = (self.hb + 1) & 0xFFFF
            self.client.write_register(0, self.hb, device_id=1)
            nxt += CYCLE_S
            self.stop.wait(max(nxt - time.monotonic(), 0.0))

    def set_points(self, n: int) -> tuple[list[float], dict[int, int]]:
        """``n`` speed set-points, each a value of its own (700.0, 700.1, ... rpm): the round
        trips (ms) and, by raw value, the steady clock just before each was sent."""
        rtts, sent = [], {}
        for i in range(n):
            raw = SET_POINT_RAW["modbus"] + i
            sent[raw] = t0 = time.monotonic_ns()
            self.client.write_register(1, raw, device_id=1)
            rtts.append((time.monotonic_ns() - t0) / 1e6)
            time.sleep(0.02)
        return rtts, sent


class OpcUaCycle(threading.Thread):
    """The same cycle with asyncua's client (its own loop in this thread). ``take_over``: the
    only client (``--interfaces opcua``), it writes the outputs the Modbus client would first
    (stop channel healthy, brakes lifted, drive enabled at 712.0 rpm) and then its heartbeat."""

    def __init__(self, endpoint: str, take_over: bool = False):
        super().__init__(daemon=True)
        self.endpoint = endpoint
        self.take_over = take_over
        self.stop = threading.Event()
        self.ready = threading.Event()
        self.requests: list = []
        self.rtts: list[float] = []
        self.sent: dict[int, int] = {}
        self.error = ""

    def run(self):
        try:
            asyncio.run(self._main())
        except Exception as exc:  # noqa: BLE001 - reported
            self.error = repr(exc)
            self.ready.set()

    async def _main(self):
        from asyncua import Client, ua

        from crane_brake_sim.fieldbus.opcua_server import NAMESPACE
        for _ in range(300):
            client = Client(self.endpoint, timeout=30)
            try:
                await client.connect()
                break
            except (OSError, asyncio.TimeoutError):
                await asyncio.sleep(0.2)
        idx = await client.get_namespace_index(NAMESPACE)
        node = lambda p: client.get_node(ua.NodeId(p, idx))  # noqa: E731
        hb, sim_time = node("Crane/Commands/heartbeat"), node("Crane/Link/sim_time")
        speed = node("Crane/Commands/speed_setpoint")
        if self.take_over:
            for name in ("stop_channel", "drive_enable", "brake_1_release", "brake_2_release"):
                await node(f"Crane/Commands/{name}").write_value(ua.DataValue(ua.Variant(
                    True, ua.VariantType.Boolean)))
            await speed.write_value(ua.DataValue(ua.Variant(712.0, ua.VariantType.Double)))
        self.ready.set()
        beat = 30000   # the Modbus client counts from 0: their heartbeats never coincide
        nxt = time.monotonic()
        while not self.stop.is_set():
            if self.requests:
                n = self.requests.pop()
                for i in range(n):
                    raw = SET_POINT_RAW["opcua"] + i
                    self.sent[raw] = t0 = time.monotonic_ns()
                    await speed.write_value(ua.DataValue(ua.Variant(
                        raw / 10.0, ua.VariantType.Double)))
                    self.rtts.append((time.monotonic_ns() - t0) / 1e6)
                    await asyncio.sleep(0.02)
                self.done.set()
            await sim_time.read_value()
            beat = (beat + 1) & 0xFFFF
            await hb.write_value(ua.DataValue(ua.Variant(beat, ua.VariantType.UInt16)))
            nxt += CYCLE_S
            await asyncio.sleep(max(nxt - time.monotonic(), 0.0))
        await client.disconnect()

    def set_points(self, n: int) -> tuple[list[float], dict[int, int]]:
        self.done = threading.Event()
        self.requests.append(n)
        end = time.monotonic() + WAIT_S + 5.0 * n
        while not self.done.wait(0.5):
            assert not self.error, f"OPC UA client failed: {self.error}"
            assert time.monotonic() < end, (f"OPC UA set-points: {len(self.rtts)} of {n} "
                                            "written in time")
        return self.rtts, self.sent


def _client_main(conn, kind: str, args: tuple, priority: int = 0) -> None:
    """A client's process: its cycle (a :class:`ClientThreads`), then what the benchmark asks
    over ``conn``. ``priority``: SCHED_FIFO for the process's threads (``--client-realtime-
    priority``: a controller on a device of its own is not queued behind this machine's other
    work; the threads started here inherit it)."""
    held = use_priority(priority)
    client = ClientThreads(kind, *args)
    conn.send(client.error or ("" if not held.startswith(REFUSED) else
                               f"client_realtime_priority {priority}: {held}"))
    while True:
        msg = conn.recv()
        if msg[0] == "ages":          # the cycle ends; its input ages
            conn.send(client.ages())
        elif msg[0] == "set_points":
            try:
                conn.send(("ok", client.set_points(msg[1])))
            except AssertionError as exc:
                conn.send(("failed", str(exc)))
        else:
            client.close()
            conn.send("closed")
            return


class ClientProcess:
    """A :class:`ClientThreads` in a process of its own (spawned), with the same calls."""

    def __init__(self, kind: str, *args, priority: int = 0):
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_client_main, args=(child, kind, args, priority),
                                daemon=True)
        self.proc.start()
        child.close()
        assert self.conn.poll(WAIT_S), f"the {kind} client did not start"
        self.error = self.conn.recv()

    def ages(self) -> list[float]:
        self.conn.send(("ages",))
        return self.conn.recv()

    def set_points(self, n: int) -> tuple[list[float], dict[int, int]]:
        self.conn.send(("set_points", n))
        status, result = self.conn.recv()
        assert status == "ok", result
        return result

    def close(self) -> None:
        try:
            self.conn.send(("close",))
            self.conn.poll(60) and self.conn.recv()
        except (OSError, EOFError):
            pass
        self.proc.join(10)
        if self.proc.is_alive():
            self.proc.kill()


class ClientThreads:
    """A :class:`ModbusCycle` or :class:`OpcUaCycle` as a thread of this process (``--clients
    threads``; in a :class:`ClientProcess`, of that process): ``ages`` (ends the cycle),
    ``set_points``, ``close``."""

    def __init__(self, kind: str, *args, priority: int = 0):
        assert not priority, "--client-realtime-priority needs --clients processes"
        self.cycle = ModbusCycle(*args) if kind == "modbus" else OpcUaCycle(*args)
        self.cycle.start()
        ready = kind != "opcua" or self.cycle.ready.wait(WAIT_S)
        self.error = getattr(self.cycle, "error", "") or ("" if ready else
                                                         f"the {kind} client not ready")

    def ages(self) -> list[float]:
        self.cycle.stop.set()
        self.cycle.join()
        return self.cycle.ages_ms

    def set_points(self, n: int):
        return self.cycle.set_points(n)

    def close(self) -> None:
        self.cycle.stop.set()
        self.cycle.join(30)


#: the speed set-points' raw values (0.1 rpm) start here, one value per write: each applied
#: SpeedCommand is matched to the write that caused it by its value
SET_POINT_RAW = {"modbus": 7000, "opcua": 6500}


def latency_phase(out: dict, peer, mb, ua_c, n_cmds: int) -> dict[str, dict[int, int]]:
    """Speed set-points from each client; round trips here, the node's own figures from
    status; returns the send instants (steady clock) by interface and raw value, to match
    with the node's timing log (:func:`end_to_end`). (The OPC UA client's heartbeat keeps the
    outputs owned meanwhile; the set-points come before any stop: after one, the wall
    clock's look-ahead would re-compute the run for each, which is not what is measured.)"""
    sent = {}
    for iface, client in (("modbus", mb), ("opcua", ua_c)):
        if client is not None:
            rtts, sent[iface] = client.set_points(n_cmds)
            out[f"write_rtt_ms_{iface}"] = summary(rtts)
    last = "opcua" if ua_c is not None else "modbus"
    peer.wait_status(lambda s: int(s["real-time"].get(
        f"fieldbus.{last}_apply_latency_n", 0)) >= n_cmds, WAIT_S, "latency on status")
    r = rt(peer)
    for iface in ("modbus", "opcua"):
        for name, key in (("apply_latency", "gateway_to_applied"),
                          ("server_to_applied", "server_to_applied_status")):
            p = f"fieldbus.{iface}_{name}"
            if p + "_n" in r:
                out[f"{key}_ms_{iface}"] = {
                    "n": int(r[p + "_n"]), "p50": float(r[p + "_p50_ms"]),
                    "p99": float(r[p + "_p99_ms"]), "max": float(r[p + "_max_ms"])}
    return sent


def end_to_end(out: dict, timing_log: Path, sent: dict[str, dict[int, int]]) -> None:
    """Write to applied, end to end: each speed set-point applied in the model (the node's
    timing log: the steady clock when the simulation thread applied it, and when the
    servers' socket delivered the write) matched by its value to the client's send instant.
    CLOCK_MONOTONIC (time.monotonic_ns) is one clock for every process of the machine."""
    d = np.load(timing_log)
    for iface, by_raw in sent.items():
        pick = (d["action_source"] == iface) & (d["action_type"] == "SpeedCommand")
        w2a, c2s, s2a, q2a = [], [], [], []
        for value, rx, queued, applied in zip(d["action_value"][pick],
                                              d["action_received_mono_ns"][pick],
                                              d["action_queued_mono_ns"][pick],
                                              d["action_applied_mono_ns"][pick]):
            t_send = by_raw.get(int(round(value * 10)))
            if t_send is None:
                continue           # (the set-point written before the window)
            w2a.append((applied - t_send) / 1e6)
            q2a.append((applied - queued) / 1e6)
            if rx:
                c2s.append((rx - t_send) / 1e6)
                s2a.append((applied - rx) / 1e6)
        out[f"write_to_applied_ms_{iface}"] = summary(w2a)
        out[f"write_to_server_ms_{iface}"] = summary(c2s)
        out[f"server_to_applied_ms_{iface}"] = summary(s2a)
        out[f"queue_to_applied_ms_{iface}"] = summary(q2a)
        out[f"unmatched_writes_{iface}"] = len(by_raw) - len(w2a)


def one_run(on: bool, window_s: float, n_cmds: int, workdir: Path,
            server_process: bool = True, clients: str = "processes",
            ros_reader: str = "telemetry", realtime_priority: int = 0,
            client_priority: int = 0, interfaces: tuple = ("modbus", "opcua")) -> dict:
    domain = reserve_domain()
    endpoint = f"opc.tcp://127.0.0.1:{free_port()}/crane_brake_sim/"
    timing_log = workdir / "timing.npz"
    params = {"record": False, "publish_rate_hz": RATE_HZ, "timing_log": str(timing_log),
              "realtime_priority": realtime_priority}
    if on:
        # (each client's heartbeat pauses while it writes its set-points: 20 ms apart, 6 s
        # for 300; the watchdog is not what is measured)
        params.update({"modbus.enabled": "modbus" in interfaces, "modbus.port": 0,
                       "opcua.enabled": "opcua" in interfaces,
                       "opcua.endpoint": endpoint, "modbus.watchdog_ms": 60000.0,
                       "opcua.watchdog_ms": 60000.0, "fieldbus.owns": "stop,brakes,drive",
                       "fieldbus.server_process": server_process})
    node = NodeProcess(workdir, domain.domain_id, params)
    # the benchmark's ROS peer: every telemetry topic at 1 kHz (a ROS user watching beside the
    # PLC) or the status only (a PLC alone; the node's publishes then reach no reader)
    peer = Peer(domain.domain_id, telemetry=ros_reader == "telemetry")
    out: dict = {"gateway": on}
    sent = None
    mb = ua_c = None
    try:
        # (asyncua builds its address space for seconds: the window starts once it is up)
        peer.wait_status(lambda s: "ticks" in s.get("real-time", {}) and (
            not on or ("opcua" not in interfaces
                       or s["real-time"].get("fieldbus.opcua_up") == "true")
            and ("modbus" not in interfaces
                 or "fieldbus.modbus_endpoint" in s["real-time"])), WAIT_S, "status")
        if on:
            # the Modbus client takes the outputs over (coils, then heartbeat) and cycles;
            # the OPC UA client then joins with its own heartbeat (alone, it takes them over)
            client = ClientProcess if clients == "processes" else ClientThreads
            if "modbus" in interfaces:
                host, port = rt(peer)["fieldbus.modbus_endpoint"].rsplit(":", 1)
                mb = client("modbus", host, int(port), int(rt(peer)["run_origin_ns"]),
                            priority=client_priority)
                assert not mb.error, mb.error
            if "opcua" in interfaces:
                ua_c = client("opcua", endpoint, "modbus" not in interfaces,
                              priority=client_priority)
                assert not ua_c.error, ua_c.error
        time.sleep(3.0)                                   # warm-up
        names = {}
        for _ in range(3):    # (a dump can miss the threads: the node was busy; look again)
            names = thread_names(node.proc.pid)
            if SIM_THREAD in names.values():
                break
        server_pid = int(rt(peer).get("fieldbus.server_pid", 0) or 0)   # its own process
        t0, m0 = ticks(peer)
        bells0 = rt(peer).get("fieldbus.ring_doorbells")
        s0 = cpu_s(server_pid) if server_pid else 0.0
        # (the clients' processes: two controllers' CPU on the same machine)
        client_pids = {} if not on else {
            k: c.proc.pid for k, c in (("modbus", mb), ("opcua", ua_c)) if hasattr(c, "proc")}
        k0 = {k: cpu_s(pid) for k, pid in client_pids.items()}
        c0, w0, load0 = cpu_s(node.proc.pid), time.monotonic(), os.getloadavg()[0]
        b0 = time.process_time()   # this process: the ROS peer (and clients as threads)
        th0 = thread_cpu_s(node.proc.pid, names)
        time.sleep(window_s)
        t1, m1 = ticks(peer)
        c1, w1 = cpu_s(node.proc.pid), time.monotonic()
        out["bench_process_cpu_ms_per_s"] = 1e3 * (time.process_time() - b0) / (w1 - w0)
        th1 = thread_cpu_s(node.proc.pid, names)
        if server_pid:   # the servers' process (fieldbus.server_process): CPU, not GIL
            out["server_process_cpu_ms_per_s"] = 1e3 * (cpu_s(server_pid) - s0) / (w1 - w0)
        for k, pid in client_pids.items():
            out[f"client_{k}_cpu_ms_per_s"] = 1e3 * (cpu_s(pid) - k0[k]) / (w1 - w0)
        out["ticks"], out["missed_ticks"] = t1 - t0, m1 - m0
        out["node_cpu_pct"] = 100.0 * (c1 - c0) / (w1 - w0)
        # CPU ms per second of each thread (the GIL's share they took: load-robust)
        out["thread_cpu_ms_per_s"] = {k: 1e3 * (th1.get(k, 0.0) - v) / (w1 - w0)
                                      for k, v in sorted(th0.items())}
        out["loadavg_1min"] = [load0, os.getloadavg()[0]]
        # of the ticks due in the window, the share skipped (a tick that wakes after the next
        # was due counts those it skipped as missed; ticks counts the ones that ran)
        out["missed_pct"] = 100.0 * (m1 - m0) / max((t1 - t0) + (m1 - m0), 1)
        if on and bells0 is not None:
            # (the servers' process rang the node: it had not taken the writes for 2 ms)
            out["ring_doorbells_per_s"] = (int(rt(peer)["fieldbus.ring_doorbells"])
                                           - int(bells0)) / (w1 - w0)
        if on:
            if mb is not None:
                out["input_age_ms_modbus"] = summary(mb.ages())
            try:
                sent = latency_phase(out, peer, mb, ua_c, n_cmds)
            except AssertionError as exc:   # a slow machine: keep the figures there are
                out["latency_error"] = str(exc) or "timed out"
            for c in (ua_c, mb):
                if c is not None:
                    c.close()
    finally:
        peer.close()
        node.stop()
        domain.release()
    if sent is not None:    # (the timing log is written as the node ends)
        end_to_end(out, timing_log, sent)
    return out


def _mean_thread(runs, on: bool, names) -> float:
    """Mean over the runs (gateway ``on``) of the CPU ms/s of the threads ``names``."""
    values = [sum(x.get("thread_cpu_ms_per_s", {}).get(n, 0.0) for n in names)
              for x in runs if x["gateway"] == on]
    return float(np.mean(values)) if values else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--window-s", type=float, default=20.0)
    ap.add_argument("--commands", type=int, default=300,
                    help="set-points written by each client (a p99 of 300: their 4th worst)")
    ap.add_argument("--out", default=None)
    ap.add_argument("--in-process", action="store_true",
                    help="the servers as threads of the node (fieldbus.server_process false)")
    ap.add_argument("--clients", choices=("processes", "threads"), default="processes",
                    help="the Modbus and OPC UA clients each in a process of its own "
                         "(default) or as threads of the benchmark's process")
    ap.add_argument("--ros-reader", choices=("telemetry", "status"), default="telemetry",
                    help="what the benchmark's ROS peer reads: every telemetry topic and the "
                         "status (default), or the status only")
    ap.add_argument("--realtime-priority", type=int, default=0,
                    help="the node's realtime_priority (0: the normal scheduler)")
    ap.add_argument("--interfaces", choices=("both", "modbus", "opcua"), default="both",
                    help="the servers and clients of the gateway-on runs: both at once "
                         "(default: two controllers on the machine) or one, as a PLC speaks "
                         "one protocol")
    ap.add_argument("--client-realtime-priority", type=int, default=0,
                    help="SCHED_FIFO priority of the clients' processes (0: the normal "
                         "scheduler), as controllers on devices of their own would not wait "
                         "behind this machine's other work")
    args = ap.parse_args(argv)
    interfaces = ("modbus", "opcua") if args.interfaces == "both" else (args.interfaces,)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            order = (False, True) if r % 2 == 0 else (True, False)
            for on in order:
                res = one_run(on, args.window_s, args.commands, Path(tmp) / f"r{r}_{int(on)}",
                              server_process=not args.in_process, clients=args.clients,
                              ros_reader=args.ros_reader,
                              realtime_priority=args.realtime_priority,
                              client_priority=args.client_realtime_priority,
                              interfaces=interfaces)
                res["round"] = r
                runs.append(res)
                print({k: v for k, v in res.items()}, flush=True)
    off = [x["missed_pct"] for x in runs if not x["gateway"]]
    on = [x for x in runs if x["gateway"]]
    result = {
        "rate_hz": RATE_HZ, "client_cycle_ms": CYCLE_S * 1e3, "window_s": args.window_s,
        "server_process": not args.in_process, "clients": args.clients,
        "ros_reader": args.ros_reader, "realtime_priority": args.realtime_priority,
        "client_realtime_priority": args.client_realtime_priority,
        "interfaces": list(interfaces),
        "runs": runs,
        "missed_pct_off_mean": float(np.mean(off)),
        "missed_pct_on_mean": float(np.mean([x["missed_pct"] for x in on])),
        "missed_points_on_minus_off": float(np.mean([x["missed_pct"] for x in on]) - np.mean(off)),
        "node_cpu_pct_off_mean": float(np.mean([x["node_cpu_pct"] for x in runs
                                                if not x["gateway"]])),
        "node_cpu_pct_on_mean": float(np.mean([x["node_cpu_pct"] for x in on])),
        "sim_thread_cpu_ms_per_s_off_mean": _mean_thread(runs, False, (SIM_THREAD,)),
        "sim_thread_cpu_ms_per_s_on_mean": _mean_thread(runs, True, (SIM_THREAD,)),
        "gateway_threads_cpu_ms_per_s_mean": _mean_thread(runs, True, GATEWAY_THREADS),
        "server_process_cpu_ms_per_s_mean": float(np.mean(
            [x.get("server_process_cpu_ms_per_s", 0.0) for x in on])),
        "loadavg_1min_range": [min(min(x["loadavg_1min"]) for x in runs),
                               max(max(x["loadavg_1min"]) for x in runs)],
        "input_age_p99_ms_modbus_worst": max(
            (x.get("input_age_ms_modbus", {}).get("p99", float("nan")) for x in on)),
        "write_to_applied_p99_ms_modbus_worst": max(
            (x.get("write_to_applied_ms_modbus", {}).get("p99", float("nan")) for x in on)),
        "write_to_applied_p99_ms_opcua_worst": max(
            (x.get("write_to_applied_ms_opcua", {}).get("p99", float("nan")) for x in on)),
        "targets": {"write_to_applied_p99_ms_modbus": 2.0, "write_to_applied_p99_ms_opcua": 5.0,
                    "input_age_p99_ms_modbus": 2.0, "missed_points_on_minus_off": 0.5},
    }
    for k in ("missed_points_on_minus_off", "node_cpu_pct_off_mean", "node_cpu_pct_on_mean",
              "sim_thread_cpu_ms_per_s_off_mean", "sim_thread_cpu_ms_per_s_on_mean",
              "gateway_threads_cpu_ms_per_s_mean", "server_process_cpu_ms_per_s_mean",
              "input_age_p99_ms_modbus_worst",
              "write_to_applied_p99_ms_modbus_worst",
              "write_to_applied_p99_ms_opcua_worst"):
        print(f"{k}: {result[k]:.3f}")
    _results.write("fieldbus_latency", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
