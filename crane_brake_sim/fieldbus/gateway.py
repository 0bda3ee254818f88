"""The gateway core, independent of any server library: the controller's outputs, the
watchdog, the input image, and the commands it hands to the simulation loop.

Threads: the servers (:mod:`.modbus_server`, :mod:`.opcua_server`) call :meth:`write` and
:meth:`connection_closed` from their own threads and read :attr:`inputs` (an immutable image,
replaced whole: a reader never sees half a sample). The simulation thread calls
:meth:`on_samples` for every published block (:class:`~crane_brake_sim.runtime.publishing.
Publisher` observers): it only notes the block (a reference, O(1): the simulation thread
shares the GIL with the servers' threads and has no time to spare at 1 kHz) and runs the
watchdog. The image is built when it is read (:attr:`inputs`, in the reader's thread: at the
client's cycle, not at the sample rate) from the blocks noted since the last read: the
newest sample, the brake contacts over every sample in between (they have a switching delay),
the last finite value of a sensor that has dropped out. So a read shows exactly what an image
built at each sample would show for the latest one. With the servers in a process of their
own (:mod:`.server_process`) a read cannot build it: the simulation thread builds it as it
notes each block and writes it to :attr:`shared_image` (:mod:`.shared_image`), and the
servers' writes arrive in :attr:`write_ring` (:mod:`.write_ring`), checked there, to be
applied by :meth:`drain_writes` in whichever thread of the node looks first: the command
queue's feeder, called by the clock before it takes a tick's commands and before any command
goes in.

A write carries ``received_ns``, the steady clock where the server's socket delivered it;
its commands carry it to the node's queue (``received_mono_ns``), which stamps them, in
``wall`` mode, with the node clock at that instant.

Commands go into the node's command queue exactly like the ROS ones (an
:class:`~crane_brake_sim.runtime.commands.EmergencyStop` with ``source`` ``modbus`` /
``opcua`` / ``fieldbus_watchdog`` / ``fieldbus_drive_disabled``, or an
:class:`~crane_brake_sim.runtime.commands.ApplyAction` with ``source`` the interface): the
queue stamps them with the node clock at receipt, so they apply at the receipt instant (wall,
sim) or at the start of the next step (lockstep), and they are recorded (run record,
``applied_actions``, MCAP, status) and replayed by ``simulate --from`` like every other.

Safe state 0. The gateway takes the controller's outputs over at its first heartbeat write
(``outputs_owned``); from then on each owned output acts when it changes (and once at the
take-over and at the start of each run, against the crane's state: brakes lifted, drive at
``motor_speed_rpm``). The watchdog trips when the heartbeat has not changed for
``watchdog_ms`` of the node clock (wall time in wall mode, simulated time in sim and
lockstep: deterministic between steps) or when the connection that wrote it closes: a stop
with ``stop_source`` ``fieldbus_watchdog``; the outputs are released until the next
heartbeat.
"""
from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from crane_brake_sim.fieldbus.contacts import BrakeContacts
from crane_brake_sim.fieldbus.io_map import (OUTCOMES, PHASES, STOP_SOURCES, Signal, by_name,
                                             owned_parts)
from crane_brake_sim.model.actions import BrakeRelease, DriveTakeover, SpeedCommand
from crane_brake_sim.model.telemetry import PHASE_NAMES
from crane_brake_sim.runtime.commands import ApplyAction, EmergencyStop

WATCHDOG_SOURCE = "fieldbus_watchdog"
DRIVE_DISABLED_SOURCE = "fieldbus_drive_disabled"
_TWO_PI = 2.0 * math.pi


class _TimedEvent(threading.Event):
    """A command's ``done`` that notes when the simulation thread set it (the instant the
    command was applied in the model): the gateway's receipt-to-applied latency."""

    set_ns = 0

    def set(self) -> None:
        self.set_ns = time.monotonic_ns()
        super().set()


LATENCY_WINDOW = 4096
#: blocks noted before the simulation thread folds them into the image itself (nobody reads:
#: the references would pile up); a reader folds them long before that at any usual cycle
MAX_PENDING = 256


class GatewayError(ValueError):
    """A write the gateway refuses; ``code`` is the Modbus exception code (2 or 3)."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def check_output(sig: dict[str, Signal], name: str, value: float) -> Signal:
    """The output ``name`` of the map ``sig``, if ``value`` may be written to it; else
    GatewayError (2: not an output; 3: out of range). The node's gateway and the servers'
    process check with this one function."""
    signal = sig.get(name)
    if signal is None or signal.direction != "out":
        raise GatewayError(f"{name!r} is not an output of the I/O map", 2)
    if isinstance(value, float) and not math.isfinite(value):
        raise GatewayError(f"{name} = {value!r}: not a number", 3)
    if not signal.in_range(value):
        raise GatewayError(f"{name} = {value!r}: outside {signal.low:g} .. {signal.high:g} "
                           f"{signal.unit}".rstrip(), 3)
    return signal


def written(sig: dict[str, Signal], values: dict[str, float]) -> dict[str, float]:
    """The outputs as a write leaves them (a bool output as a bool)."""
    return {k: (bool(v) if sig[k].type == "bool" else v) for k, v in values.items()}


@dataclass(frozen=True)
class InputImage:
    """What the controller reads, for one published sample: raw bus values by signal name."""

    raw: dict[str, int]
    run: int = 0
    sample: int = -1
    model_time_s: float = 0.0
    published_mono_ns: int = 0      # steady clock when the sample was published (input age)


@dataclass
class GatewaySettings:
    owns: str = "stop"
    #: per interface (modbus.watchdog_ms, opcua.watchdog_ms)
    watchdog_ms: dict[str, float] = field(default_factory=lambda: {"modbus": 100.0,
                                                                   "opcua": 100.0})
    feedback_delay_ms: float = 20.0

    def check(self) -> "GatewaySettings":
        owned_parts(self.owns)
        for iface, ms in self.watchdog_ms.items():
            if not (math.isfinite(ms) and ms > 0):
                raise ValueError(f"{iface}.watchdog_ms = {ms!r}: must be > 0")
        if not (math.isfinite(self.feedback_delay_ms) and self.feedback_delay_ms >= 0):
            raise ValueError(f"fieldbus.feedback_delay_ms = {self.feedback_delay_ms!r}: "
                             "must be >= 0")
        return self


@dataclass
class _RunState:
    index: int = -1
    stop_sent: bool = False            # the stop channel's stop of this run went out
    drive_stop_sent: bool = False
    takeover_sent: bool = False        # drive_enable 0 -> 1 after its stop: DriveTakeover
    brakes: dict[str, bool] = field(default_factory=dict)   # release state the model has
    speed_rpm: float = 0.0             # set-point the model has


class FieldbusGateway:
    """See the module docstring."""

    def __init__(self, signals: list[Signal], brake_names, settings: GatewaySettings, *,
                 submit: Callable[[Any], Any], now_ns: Callable[[], int],
                 request_reset: Callable[[str], tuple[bool, str]], log,
                 motor_speed_rpm: float = 0.0, wall_clock: bool = False):
        self.signals = signals
        self.sig = by_name(signals)
        self.brake_names = tuple(brake_names)
        self.settings = settings.check()
        self.owned = owned_parts(settings.owns)
        self._submit = submit
        self._now_ns = now_ns
        self.wall_clock = bool(wall_clock)   # now_ns is the node's wall clock
        self._request_reset = request_reset
        self.log = log
        self._lock = threading.RLock()
        self.outputs: dict[str, float] = {s.name: 0 for s in signals if s.direction == "out"}
        self._inputs = InputImage(raw={s.name: 0 for s in signals if s.direction == "in"})
        self.armed = False
        self.controller: tuple[str, Any] | None = None   # (interface, connection) of the heartbeat
        self._heartbeat_ns = 0
        self._run = _RunState(speed_rpm=float(motor_speed_rpm),
                              brakes={b: True for b in self.brake_names})
        self._contacts: BrakeContacts | None = None
        self._contacts_run = -1
        self._last_raw = dict(self._inputs.raw)
        # blocks published since the image was last built: (run, tel, k0, k1, measured,
        # published_mono_ns, outcome, stop, stop_s, heartbeat, armed); appended by the
        # simulation thread only
        self._pending: collections.deque = collections.deque()
        self._image_lock = threading.Lock()
        # the servers' process reads the image from here (shared_image.py): built and
        # written as each block is noted; None: the image is built when it is read
        self.shared_image = None
        # the servers' process's writes wait here (write_ring.py); None: they come as calls
        self.write_ring = None
        self._sending = self._draining = False
        self.trips = 0
        self.last_trip = ""
        self.commands_sent = 0
        self.refused_writes = 0
        self.connections: dict[str, int] = {}   # interface -> open connections (servers)
        self.sent: collections.deque = collections.deque(maxlen=LATENCY_WINDOW)
        self._received_ns = 0        # the write being handled: when its server received it

    # ------------------------------------------------------------------ writes
    def check_write(self, name: str, value: float) -> Signal:
        """The signal, if ``value`` may be written to it; else GatewayError (2 or 3)."""
        return check_output(self.sig, name, value)

    def write(self, iface: str, conn: Any, values: dict[str, float],
              received_ns: int = 0) -> None:
        """Outputs written by a controller (engineering values), all or none: GatewayError
        if any is refused (nothing changes then). ``received_ns``: steady clock when the
        server received the write (its socket, in the servers' process); the commands carry
        it to the node's queue (0: received here)."""
        try:
            for name, value in values.items():
                self.check_write(name, value)
        except GatewayError:
            self.refused_writes += 1
            raise
        with self._lock:
            self._received_ns = int(received_ns or 0)
            try:
                self._apply_write(iface, conn, values)
            finally:
                self._received_ns = 0

    def drain_writes(self) -> None:
        """Apply the writes waiting in :attr:`write_ring` (the servers' process put them
        there, checked), in their order (:mod:`.write_ring`). Any thread; a call while the
        gateway sends a command (the queue's hook: :meth:`_send`) does nothing."""
        ring = self.write_ring
        if ring is None:
            return
        # (in this order: a drain in another thread has taken the ring before it is empty)
        if not ring.pending() and not self._draining:
            ring.mark_taken()
            return
        with self._lock:
            if self._draining or self._sending:
                return
            self._draining = True
            try:
                for iface, conn, values, received_ns in ring.take():
                    try:
                        self.write(iface, conn, values, received_ns)
                    except Exception as exc:  # noqa: BLE001 - (checked there already; the
                        # command that had the queue drain the ring must still go in)
                        self.log.error(f"fieldbus: a write of the servers' process failed "
                                       f"in the node: {exc!r}")
            finally:
                self._draining = False

    def _apply_write(self, iface: str, conn: Any, values: dict[str, float]) -> None:
        old = dict(self.outputs)
        self.outputs.update(written(self.sig, values))
        if "heartbeat" in values:
            self._on_heartbeat(iface, conn, old["heartbeat"], values["heartbeat"])
        if not self.armed:
            return
        if "reset_request" in values and values["reset_request"] and not old["reset_request"]:
            self._reset(iface)
        self._sync(iface, changed=set(values))

    def _on_heartbeat(self, iface: str, conn: Any, old, new) -> None:
        if not self.armed:
            self.armed = True
            self.controller = (iface, conn)
            self._heartbeat_ns = self._write_instant_ns()
            self.log.info(f"fieldbus: {iface} controller took the outputs over (owns "
                          f"{self.settings.owns}; watchdog {self._watchdog_ms():g} ms)")
            self._sync(iface, changed=None)
            return
        self.controller = (iface, conn)
        if new != old:
            self._heartbeat_ns = self._write_instant_ns()

    def _write_instant_ns(self) -> int:
        """The node clock when the write being handled was received: in wall mode the
        server's receipt on the node clock (as the queue stamps a command: the write may
        have waited in the ring for a tick), else now (sim, lockstep)."""
        now = self._now_ns()
        if self.wall_clock and self._received_ns:
            now -= max(time.monotonic_ns() - self._received_ns, 0)
        return now

    def _sync(self, iface: str, changed: set[str] | None) -> None:
        """Owned outputs that differ from what the model has -> commands (``changed`` None:
        all of them: the take-over, a new run)."""
        out, run = self.outputs, self._run

        def due(name: str) -> bool:
            return changed is None or name in changed
        if "stop" in self.owned and not out["stop_channel"] and not run.stop_sent:
            run.stop_sent = True
            self._send(EmergencyStop(source=iface))
        if "drive" in self.owned:
            if not out["drive_enable"] and not run.drive_stop_sent:
                run.drive_stop_sent = True
                self._send(EmergencyStop(source=DRIVE_DISABLED_SOURCE))
            if (out["drive_enable"] and due("drive_enable") and run.drive_stop_sent
                    and not run.takeover_sent):
                # the edge 0 -> 1 after the drive-disabled stop: brake-failure takeover (the
                # drive holds 0 rpm; a set-point up to drive.creep_speed_rpm then acts)
                run.takeover_sent = True
                run.speed_rpm = 0.0
                self._send(ApplyAction(action=DriveTakeover(), source=iface))
            rpm = float(out["speed_setpoint"])
            if out["drive_enable"] and (due("speed_setpoint") or due("drive_enable")) \
                    and rpm != run.speed_rpm:
                run.speed_rpm = rpm
                self._send(ApplyAction(action=SpeedCommand(rpm), source=iface))
        if "brakes" in self.owned:
            for i, brake in enumerate(self.brake_names, start=1):
                name = f"brake_{i}_release"
                want = bool(out[name])
                if due(name) and want != run.brakes.get(brake, True):
                    run.brakes[brake] = want
                    self._send(ApplyAction(action=BrakeRelease(brake, want), source=iface))

    def _send(self, cmd) -> None:
        self.commands_sent += 1
        cmd.done = _TimedEvent()
        received = self._received_ns          # (0 but in a write: e.g. the watchdog's stop)
        cmd.received_mono_ns = received
        self.sent.append((time.monotonic_ns(), cmd, getattr(cmd, "source", ""), received))
        # (the queue's hook drains the ring before a command: not in the middle of this one)
        sending, self._sending = self._sending, True
        try:
            self._submit(cmd)
        finally:
            self._sending = sending

    def apply_latencies_ms(self, source: str | None = None,
                           since: str = "gateway") -> list[float]:
        """Receipt to applied in the model, of the recent commands (of ``source``) that have
        been applied. ``since`` "gateway": the write reached the gateway (in the node);
        "server": the server received it (its socket; commands with that instant only)."""
        out = []
        for t0, cmd, src, received in list(self.sent):
            # (an action: when the model applied it; a stop: when the loop answered it)
            applied = getattr(cmd, "applied_mono_ns", 0) or cmd.done.set_ns
            if not cmd.done.set_ns or (source is not None and src != source):
                continue
            if since == "server":
                if received:
                    out.append((applied - received) / 1e6)
            else:
                out.append((applied - t0) / 1e6)
        return out

    def _reset(self, iface: str) -> None:
        if "stop" in self.owned and not self.outputs["stop_channel"]:
            self.log.warning(f"fieldbus: {iface} reset request refused: the stop channel is 0")
            return

        def work():
            ok, message = self._request_reset(iface)
            (self.log.info if ok else self.log.warning)(
                f"fieldbus: {iface} reset request: {message}")
        threading.Thread(target=work, name="fieldbus-reset", daemon=True).start()

    def connection_opened(self, iface: str) -> None:
        with self._lock:
            self.connections[iface] = self.connections.get(iface, 0) + 1

    def connection_closed(self, iface: str, conn: Any) -> None:
        """A server's connection closed; the controller's: the watchdog trips."""
        with self._lock:
            self.connections[iface] = max(self.connections.get(iface, 0) - 1, 0)
            if self.armed and self.controller == (iface, conn):
                self._trip(f"the {iface} controller's connection closed")

    # ------------------------------------------------------------------ watchdog
    def check_watchdog(self) -> None:
        with self._lock:
            if not self.armed:
                return
            quiet_ms = (self._now_ns() - self._heartbeat_ns) / 1e6
            limit = self._watchdog_ms()
            if quiet_ms > limit:
                self._trip(f"heartbeat unchanged for {quiet_ms:.1f} ms (watchdog {limit:g} ms)")

    def _watchdog_ms(self) -> float:
        iface = self.controller[0] if self.controller else ""
        return float(self.settings.watchdog_ms.get(iface, 100.0))

    def _trip(self, why: str) -> None:
        self.armed = False
        self.controller = None
        self.trips += 1
        self.last_trip = why
        self.log.warning(f"fieldbus watchdog: {why}: emergency stop ({WATCHDOG_SOURCE}); the "
                         "outputs are released until the next heartbeat")
        self._send(EmergencyStop(source=WATCHDOG_SOURCE))

    # ------------------------------------------------------------------ inputs
    def on_samples(self, run, tel, k0: int, k1: int, measured) -> None:
        """Simulation thread: samples k0..k1-1 of ``tel`` were published (``measured``: their
        sensor readings); noted for the next read of :attr:`inputs`; the watchdog looks."""
        if k1 <= k0:
            return
        if run.index != self._contacts_run:
            self._new_run(run)
        # (what the image shows of the run and of the controller as of this sample)
        self._pending.append((run, tel, k0, k1, measured, time.monotonic_ns(), run.outcome,
                              run.stop, run.stop_time_s(), self.outputs["heartbeat"],
                              self.armed))
        if self.shared_image is not None:
            # (the reader is in another process: it cannot build the image on its read)
            with self._image_lock:
                self._fold()
            self.shared_image.write(self._inputs)
        elif len(self._pending) >= MAX_PENDING and self._image_lock.acquire(blocking=False):
            try:             # (a reader holding the lock folds them itself)
                self._fold()
            finally:
                self._image_lock.release()
        self.check_watchdog()

    @property
    def inputs(self) -> InputImage:
        """The image of the latest published sample (built here from the blocks noted)."""
        if self._pending:
            with self._image_lock:
                self._fold()
        return self._inputs

    def _fold(self) -> None:
        """The noted blocks into the contacts and the image (under ``_image_lock``)."""
        pending = self._pending
        blocks = []
        while pending:
            blocks.append(pending.popleft())
        if not blocks:
            return
        for run, tel, k0, k1, *_, stop_s, _hb, _armed in blocks:
            self._contacts.update(tel, k0, k1, stop_s, run.actions)
        run, tel, _, k1, measured, mono_ns, outcome, stop, _, heartbeat, armed = blocks[-1]
        raw = self._image(run, tel, k1 - 1, outcome, stop, heartbeat, armed, blocks)
        self._inputs = InputImage(raw=raw, run=run.index, sample=raw["sample_index"],
                                  model_time_s=float(tel.time_s[k1 - 1]),
                                  published_mono_ns=mono_ns)

    def _new_run(self, run) -> None:
        from crane_brake_sim.sensors.sensor_set import _setting

        with self._image_lock:   # the old run's blocks with the old run's contacts
            self._fold()
        cfg = run.config
        by = {b.name: b for b in cfg.brakes}
        self._contacts = BrakeContacts(self.brake_names,
                                       [by[n].delay_s for n in self.brake_names],
                                       self.settings.feedback_delay_ms / 1e3)
        self._contacts_run = run.index
        self._cpr = tuple(int(_setting(cfg.values, f"sensors.{s}.counts_per_rev")) or 4096
                          for s in ("motor_encoder", "drum_encoder"))
        with self._lock:
            if self._run.index < 0:   # the node's first run: what a take-over sent holds
                self._run.index = run.index
                return
            self._run = _RunState(index=run.index, speed_rpm=float(cfg.motor_speed_rpm),
                                  brakes={b: True for b in self.brake_names})
            if self.armed:   # the controller's outputs act on the new run from its start
                self._sync(self.controller[0] if self.controller else "fieldbus", None)

    def _image(self, run, tel, k: int, outcome, stop, heartbeat, armed,
               blocks) -> dict[str, int]:
        sig = self.sig
        raw = dict(self._last_raw)

        def put(name: str, channel: str, factor: float, ok_name: str | None = None,
                wrap_cpr: int = 0) -> None:
            # the latest sample's reading; during a dropout the last finite one (as an image
            # built at every sample would keep it)
            value = _latest_finite(blocks, channel)
            ok = value is not None and value[1]
            if value is not None:
                v = value[0] * factor
                raw[name] = sig[name].raw_of(_wrapped(v * wrap_cpr / _TWO_PI)
                                             if wrap_cpr else v)
            if ok_name:
                raw[ok_name] = int(ok)
        motor_cpr, drum_cpr = self._cpr
        put("motor_encoder_counts", "motor_angle_rad", 1.0, "motor_encoder_ok", motor_cpr)
        put("motor_speed", "motor_speed_rad_s", 60.0 / _TWO_PI)
        put("drum_encoder_counts", "drum_angle_rad", 1.0, "drum_encoder_ok", drum_cpr)
        put("drum_speed", "drum_speed_rad_s", 60.0 / _TWO_PI)
        put("load_cell", "load_cell_N", 1.0, "load_cell_ok")
        put("hook_position", "hook_position_m", 1e3, "hook_position_ok")
        raw["phase"] = PHASES.get(PHASE_NAMES.get(int(tel.phase[k]), ""), 0)
        raw["outcome"] = OUTCOMES.get(outcome or "", 0)
        source = (stop or {}).get("source") or ""
        raw["stop_source"] = STOP_SOURCES.get(source, STOP_SOURCES["other"]) if source else 0
        raw["stop_latched"] = int(bool(source) or raw["phase"] != 0)
        raw["run_index"] = run.index & 0xFFFF
        t = float(tel.time_s[k])
        raw["sim_time"] = int(round(t * 1e3)) & 0xFFFFFFFF
        raw["sample_index"] = int(round(t * run.config.publish_rate_hz)) & 0xFFFFFFFF
        raw["heartbeat_echo"] = int(heartbeat) & 0xFFFF
        raw["outputs_owned"] = int(armed)
        for i, lifted in enumerate(self._contacts.lifted, start=1):
            raw[f"brake_{i}_lifted"] = int(lifted)
        self._last_raw = raw
        return raw

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        out = {"fieldbus.owns": self.settings.owns,
               "fieldbus.outputs_owned": self.armed,
               "fieldbus.controller": self.controller[0] if self.controller else "",
               "fieldbus.watchdog_trips": self.trips,
               "fieldbus.commands": self.commands_sent,
               "fieldbus.refused_writes": self.refused_writes}
        if self.last_trip:
            out["fieldbus.last_trip"] = self.last_trip
        for iface in ("modbus", "opcua"):
            for since, name in (("gateway", "apply_latency"),
                                ("server", "server_to_applied")):
                lat = sorted(self.apply_latencies_ms(iface, since))
                if lat:
                    p = f"fieldbus.{iface}_{name}"
                    out[p + "_p50_ms"] = lat[len(lat) // 2]
                    out[p + "_p99_ms"] = lat[min(len(lat) - 1, int(0.99 * len(lat)))]
                    out[p + "_max_ms"] = lat[-1]
                    out[p + "_n"] = len(lat)
        for iface, n in sorted(self.connections.items()):
            out[f"fieldbus.{iface}_connections"] = n
        return out


def _latest_finite(blocks, channel: str) -> tuple[float, bool] | None:
    """(value, the latest sample's own) of a measured channel: the newest sample's reading
    if it is finite, else the newest finite one of the blocks (None: none is)."""
    values = getattr(blocks[-1][4], channel)
    if len(values):                # (the usual case first: the newest reading is finite)
        value = float(values[-1])
        if math.isfinite(value):
            return value, True
    latest = True
    for block in reversed(blocks):
        values = np.asarray(getattr(block[4], channel), dtype=float)
        if len(values):
            if latest and math.isfinite(values[-1]):
                return float(values[-1]), True
            ok = np.flatnonzero(np.isfinite(values))
            if len(ok):
                return float(values[ok[-1]]), False
            latest = False
    return None


def _wrapped(counts: float) -> float:
    """Counts as a 32-bit counter shows them (wraps around)."""
    if not math.isfinite(counts):
        return counts
    c = int(round(counts))
    return float(((c + 2**31) % 2**32) - 2**31)
