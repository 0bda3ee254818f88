#!/usr/bin/env python3
"""An example soft PLC: a crane safety controller on brake_sim_node's Modbus/TCP gateway.

A PLC-style scan cycle every 10 ms, over pymodbus's client: read the inputs (one request
for the input registers, one for the discrete inputs), run the logic, write the outputs (the
stop channel and the heartbeat; with ``fieldbus.owns`` including the drive, drive enable and
the speed set-point too). Safety functions:

* overspeed trip: |motor speed| above ``overspeed_rpm``;
* hoist limit trip: the hook above ``hoist_limit_mm``;
* brake monitor: once every brake's feedback contact reports "dropped", the drum encoder
  must stop within ``brake_budget_s``; a drum still turning after that is a brake failure
  (``brake_failure``), and, where it owns the drive, the PLC has the drive take over: drive
  enable 0 for one scan, then 1 with set-point 0 (the gateway's brake-failure takeover: the
  edge 0 -> 1 after the stop enables the drive again, which holds the load at zero speed;
  docs/fieldbus.md).

A trip opens the stop channel (0) and latches until :meth:`SoftPlc.acknowledge`. Timers use
the node's ``sim_time`` (in lockstep the whole cycle is then deterministic). Run it beside a
node started with ``-p modbus.enabled:=true``:

    python examples/soft_plc/soft_plc.py --port 1502 --hoist-limit-mm 500
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass, field

from pymodbus.client import ModbusTcpClient

# the I/O map (crane-brake-sim io-map): input registers 0..18, discrete inputs 0..9,
# coils 0..6, holding registers 0..1; 32-bit values high word first (modbus.word_order big)
IR_COUNT, DI_COUNT = 19, 10


def _s16(u: int) -> int:
    return u - 0x10000 if u >= 0x8000 else u


def _s32(hi: int, lo: int) -> int:
    u = (hi << 16) | lo
    return u - 0x100000000 if u >= 0x80000000 else u


@dataclass
class Inputs:
    motor_counts: int
    drum_counts: int
    motor_rpm: float
    drum_rpm: float
    load_N: int
    hook_mm: int
    phase: int
    stop_source: int
    sim_time_ms: int
    sample_index: int
    stop_latched: bool
    owned: bool
    brakes_lifted: list[bool]

    @classmethod
    def decode(cls, regs: list[int], bits: list[bool], n_brakes: int) -> "Inputs":
        return cls(motor_counts=_s32(regs[0], regs[1]), drum_counts=_s32(regs[2], regs[3]),
                   motor_rpm=_s16(regs[4]) * 0.1, drum_rpm=_s16(regs[5]) * 0.01,
                   load_N=_s32(regs[6], regs[7]), hook_mm=_s32(regs[8], regs[9]),
                   phase=regs[10], stop_source=regs[12],
                   sim_time_ms=(regs[14] << 16) | regs[15],
                   sample_index=(regs[16] << 16) | regs[17],
                   stop_latched=bool(bits[0]), owned=bool(bits[1]),
                   brakes_lifted=[bool(b) for b in bits[2:2 + n_brakes]])


@dataclass
class SoftPlc:
    """The scan cycle (see the module docstring)."""

    client: ModbusTcpClient
    unit: int = 1
    n_brakes: int = 2
    overspeed_rpm: float = 820.0
    hoist_limit_mm: float = 1e9
    brake_budget_s: float = 1.5
    brake_stop_rpm: float = 0.5        # drum slower than this: stopped
    owns_drive: bool = False
    tripped_by: str = ""
    brake_failure: bool = False
    scans: int = 0
    last: Inputs | None = None
    _heartbeat: int = 0
    _dropped_since_ms: int | None = None
    _takeover_written: bool = False    # brake failure: drive enable 0 written (then 1)
    log: list[str] = field(default_factory=list)

    def read(self) -> Inputs:
        regs = self.client.read_input_registers(0, count=IR_COUNT, device_id=self.unit)
        bits = self.client.read_discrete_inputs(0, count=DI_COUNT, device_id=self.unit)
        if regs.isError() or bits.isError():
            raise IOError(f"modbus read failed: {regs} {bits}")
        return Inputs.decode(regs.registers, bits.bits, self.n_brakes)

    def logic(self, x: Inputs) -> None:
        if not self.tripped_by:
            if abs(x.motor_rpm) > self.overspeed_rpm:
                self._trip(f"overspeed: {x.motor_rpm:.1f} rpm > {self.overspeed_rpm:g}", x)
            elif x.hook_mm > self.hoist_limit_mm:
                self._trip(f"hoist limit: hook at {x.hook_mm} mm > {self.hoist_limit_mm:g}", x)
        # brake monitor: every contact dropped, and the drum still turning after the budget
        if x.brakes_lifted and not any(x.brakes_lifted):
            if self._dropped_since_ms is None:
                self._dropped_since_ms = x.sim_time_ms
            waited_s = (x.sim_time_ms - self._dropped_since_ms) / 1e3
            if (not self.brake_failure and waited_s > self.brake_budget_s
                    and abs(x.drum_rpm) > self.brake_stop_rpm):
                self.brake_failure = True
                self.log.append(f"t = {x.sim_time_ms} ms: brake failure: drum at "
                                f"{x.drum_rpm:.2f} rpm {waited_s:.3f} s after every brake "
                                "dropped; drive hold")
        else:
            self._dropped_since_ms = None

    def _trip(self, why: str, x: Inputs) -> None:
        self.tripped_by = why
        self.log.append(f"t = {x.sim_time_ms} ms: trip: {why}")

    def write(self) -> None:
        self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        # stop channel, drive enable (brake failure: 0 for one scan, then 1: the takeover)
        enable = not (self.owns_drive and self.brake_failure and not self._takeover_written)
        if self.owns_drive and self.brake_failure and not enable:
            self._takeover_written = True
        coils = [not self.tripped_by, enable]
        self._ok(self.client.write_coils(0, coils, device_id=self.unit))
        regs = [self._heartbeat]
        if self.owns_drive and self.brake_failure:
            regs.append(0)                                  # taken over: hold, set-point 0
        self._ok(self.client.write_registers(0, regs, device_id=self.unit))

    @staticmethod
    def _ok(resp) -> None:
        if resp.isError():
            raise IOError(f"modbus write refused: {resp}")

    def scan(self) -> Inputs:
        """One cycle: read, logic, write."""
        x = self.read()
        self.logic(x)
        self.write()
        self.last = x
        self.scans += 1
        return x

    def acknowledge(self) -> None:
        """The operator's reset of a trip (the crane then needs a reset of the run too)."""
        self.tripped_by = ""
        self.brake_failure = False
        self._takeover_written = False

    def run(self, stop: threading.Event, period_s: float = 0.01) -> None:
        """Scan every ``period_s`` on the steady clock until ``stop`` is set."""
        next_t = time.monotonic()
        while not stop.is_set():
            self.scan()
            next_t += period_s
            delay = next_t - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            else:
                next_t = time.monotonic()   # late: start the next cycle now


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=1502)
    p.add_argument("--unit", type=int, default=1)
    p.add_argument("--overspeed-rpm", type=float, default=820.0)
    p.add_argument("--hoist-limit-mm", type=float, default=1e9)
    args = p.parse_args(argv)
    client = ModbusTcpClient(args.host, port=args.port, timeout=1)
    if not client.connect():
        print(f"soft_plc: cannot connect to {args.host}:{args.port}", file=sys.stderr)
        return 1
    plc = SoftPlc(client, unit=args.unit, overspeed_rpm=args.overspeed_rpm,
                  hoist_limit_mm=args.hoist_limit_mm)
    stop = threading.Event()
    try:
        seen = 0
        worker = threading.Thread(target=plc.run, args=(stop,), daemon=True)
        worker.start()
        while worker.is_alive():
            worker.join(0.2)
            for line in plc.log[seen:]:
                print(line)
            seen = len(plc.log)
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
