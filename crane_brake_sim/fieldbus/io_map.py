"""The fieldbus I/O map: every signal a crane safety controller reads or writes, in one table.

This table is the only source of the map: the Modbus/TCP server (:mod:`.modbus_server`), the
OPC UA address space (:mod:`.opcua_server`), the gateway core (:mod:`.gateway`),
``crane-brake-sim io-map`` and ``docs/fieldbus-io-map.md`` are all made from it.

Conventions (those of a crane's wiring and of Modbus):

* ``direction``: ``in`` = to the controller (the controller's inputs: sensors, feedback,
  state), ``out`` = from the controller (its outputs: stop channel, brake releases, drive).
* Safe state 0: every output's safe value is 0 (a 0 on the stop channel stops, a 0 on a brake
  release drops that brake, a 0 on drive enable removes power).
* Modbus addresses are the 0-based PDU addresses (a PLC's "400001" is holding register 0).
  A 32-bit value takes two consecutive registers; the word order is a setting
  (``modbus.word_order``: ``big``, high word first, the default; or ``little``); the bytes of
  each register are big-endian as Modbus defines.
* Scaled values: engineering value = raw count x ``scale``; the range is in engineering units.
* Brake signals exist for brakes 1..N, the configured brakes in configuration order
  (at most :data:`MAX_BRAKES`; the addresses of brakes that are not configured are reserved:
  a request for them is exception 02, and the map of a PLC program does not move when a
  brake is added).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

MAX_BRAKES = 4

COIL = "coil"
DISCRETE_INPUT = "discrete_input"
INPUT_REGISTER = "input_register"
HOLDING_REGISTER = "holding_register"
TABLES = (DISCRETE_INPUT, INPUT_REGISTER, COIL, HOLDING_REGISTER)
#: Modbus function codes that read / write each table
READ_FUNCTIONS = {COIL: 1, DISCRETE_INPUT: 2, HOLDING_REGISTER: 3, INPUT_REGISTER: 4}
WRITE_FUNCTIONS = {COIL: (5, 15), HOLDING_REGISTER: (6, 16)}

#: register width of each type (bits take one coil / discrete input)
TYPE_REGISTERS = {"bool": 1, "int16": 1, "uint16": 1, "int32": 2, "uint32": 2}
TYPE_LIMITS = {"int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
               "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1), "bool": (0, 1)}

#: enumerations shown as numbers on the bus
PHASES = {"running": 0, "braking": 1, "held": 2}
OUTCOMES = {"": 0, "held": 1, "rope_slack": 2, "overload": 3, "runaway": 4, "load_dropped": 5,
            "drive_holding": 6, "drive_creeping": 7}
STOP_SOURCES = {"": 0, "topic": 1, "service": 2, "limit_switch": 3, "modbus": 4, "opcua": 5,
                "fieldbus_watchdog": 6, "fieldbus_drive_disabled": 7, "other": 15}

#: ownership choices (``fieldbus.owns``): which outputs the controller drives
OWNERSHIP = ("stop", "stop,brakes", "stop,brakes,drive")
SPEED_SETPOINT_MAX_RPM = 3000.0


@dataclass(frozen=True)
class Signal:
    """One signal of the map (see the module docstring)."""

    name: str
    direction: str          # "in" (to the controller) or "out" (from it)
    group: str              # OPC UA folder; a heading of the docs page
    type: str               # bool, int16, uint16, int32, uint32
    unit: str               # engineering unit ("" for counts, states, enumerations)
    scale: float            # engineering value per raw count
    low: float              # range, engineering units
    high: float
    table: str              # coil, discrete_input, input_register, holding_register
    address: int            # 0-based Modbus address (first register of a 32-bit value)
    description: str
    owner: str = ""         # outputs: the ownership part that includes it (stop, brakes, drive)
    brake: int = 0          # brake signals: 1-based brake index

    @property
    def registers(self) -> int:
        return TYPE_REGISTERS[self.type]

    @property
    def opcua_path(self) -> str:
        return f"Crane/{self.group}/{self.name}"

    @property
    def writable(self) -> bool:
        return self.direction == "out"

    def raw_of(self, value: float) -> int:
        """The raw bus value of an engineering value (rounded, clipped to the type)."""
        if self.type == "bool":
            return 1 if value else 0
        lo, hi = TYPE_LIMITS[self.type]
        raw = int(round(float(value) / self.scale))
        return min(max(raw, lo), hi)

    def value_of(self, raw: int) -> float:
        """The engineering value of a raw (signed or unsigned, as the type says) bus value."""
        if self.type == "bool":
            return bool(raw)
        return raw * self.scale if self.scale != 1 else raw

    def in_range(self, value: float) -> bool:
        return self.low <= value <= self.high

    def as_dict(self) -> dict:
        out = asdict(self)
        out["registers"] = self.registers
        out["opcua_path"] = self.opcua_path
        return out


def _brakes(names: tuple[str, ...]) -> list[Signal]:
    out = []
    for i, name in enumerate(names, start=1):
        out.append(Signal(
            f"brake_{i}_lifted", "in", "Brakes", "bool", "", 1, 0, 1, DISCRETE_INPUT, 1 + i,
            f"brake {i} ({name}) feedback contact: 1 = lifted (released), 0 = dropped; "
            "switches fieldbus.feedback_delay_ms after the armature", brake=i))
        out.append(Signal(
            f"brake_{i}_release", "out", "Commands", "bool", "", 1, 0, 1, COIL, 2 + i,
            f"brake {i} ({name}) release output: 1 = lift, 0 = drop (safe)",
            owner="brakes", brake=i))
    return out


def io_map(brake_names: tuple[str, ...] | list[str] = ("brake4", "brake6")) -> list[Signal]:
    """The map for a crane with these brakes (configuration order); ValueError beyond
    :data:`MAX_BRAKES`."""
    names = tuple(brake_names)
    if not names or len(names) > MAX_BRAKES:
        raise ValueError(f"the fieldbus map has room for 1..{MAX_BRAKES} brakes; the "
                         f"configuration has {len(names)} ({', '.join(names)})")
    i32, u16, u32, i16 = "int32", "uint16", "uint32", "int16"
    ir, di, co, hr = INPUT_REGISTER, DISCRETE_INPUT, COIL, HOLDING_REGISTER
    big = 2.0**31
    signals = [
        # ---- to the controller: sensors
        Signal("motor_encoder_counts", "in", "Sensors", i32, "counts", 1, -big, big - 1, ir, 0,
               "motor (J2) incremental encoder, counts since the run's start (wraps at 32 "
               "bits), sensors.motor_encoder.counts_per_rev per revolution, + hoisting"),
        Signal("drum_encoder_counts", "in", "Sensors", i32, "counts", 1, -big, big - 1, ir, 2,
               "drum (J5) encoder, counts since the run's start (wraps at 32 bits)"),
        Signal("motor_speed", "in", "Sensors", i16, "rpm", 0.1, -3276.8, 3276.7, ir, 4,
               "motor speed from the motor encoder, + hoisting"),
        Signal("drum_speed", "in", "Sensors", i16, "rpm", 0.01, -327.68, 327.67, ir, 5,
               "drum speed from the drum encoder, + hoisting"),
        Signal("load_cell", "in", "Sensors", i32, "N", 1, -big, big - 1, ir, 6,
               "rope force from the load cell (filtered as configured)"),
        Signal("hook_position", "in", "Sensors", i32, "mm", 1, -big, big - 1, ir, 8,
               "hook height relative to the run's start, + up"),
        # ---- to the controller: the run
        Signal("phase", "in", "Run", u16, "", 1, 0, 2, ir, 10,
               "0 running, 1 braking, 2 held"),
        Signal("outcome", "in", "Run", u16, "", 1, 0, 7, ir, 11,
               "0 none yet, 1 held, 2 rope_slack, 3 overload, 4 runaway, 5 load_dropped, "
               "6 drive_holding, 7 drive_creeping"),
        Signal("stop_source", "in", "Run", u16, "", 1, 0, 15, ir, 12,
               "0 none, 1 ROS topic, 2 ROS service, 3 limit switch, 4 Modbus, 5 OPC UA, "
               "6 fieldbus watchdog, 7 fieldbus drive disabled, 15 other"),
        Signal("run_index", "in", "Run", u16, "", 1, 0, 65535, ir, 13,
               "run number of the node (a reset starts the next; wraps at 16 bits)"),
        Signal("sim_time", "in", "Link", u32, "ms", 1, 0, 2.0**32 - 1, ir, 14,
               "model time of the sample shown, since the run's start"),
        Signal("sample_index", "in", "Link", u32, "", 1, 0, 2.0**32 - 1, ir, 16,
               "index of the sample shown within the run (stale data: it does not change)"),
        Signal("heartbeat_echo", "in", "Link", u16, "", 1, 0, 65535, ir, 18,
               "the last heartbeat the controller wrote"),
        Signal("stop_latched", "in", "Run", "bool", "", 1, 0, 1, di, 0,
               "1 = the run is stopped (any source); only a reset clears it"),
        Signal("outputs_owned", "in", "Link", "bool", "", 1, 0, 1, di, 1,
               "1 = the gateway acts on the controller's outputs (the heartbeat is alive); 0 "
               "before the first heartbeat and after a watchdog trip"),
        Signal("motor_encoder_ok", "in", "Sensors", "bool", "", 1, 0, 1, di, 6,
               "1 = the motor encoder delivers readings (0: dropout)"),
        Signal("drum_encoder_ok", "in", "Sensors", "bool", "", 1, 0, 1, di, 7,
               "1 = the drum encoder delivers readings"),
        Signal("load_cell_ok", "in", "Sensors", "bool", "", 1, 0, 1, di, 8,
               "1 = the load cell delivers readings"),
        Signal("hook_position_ok", "in", "Sensors", "bool", "", 1, 0, 1, di, 9,
               "1 = the hook position sensor delivers readings"),
        # ---- from the controller
        Signal("stop_channel", "out", "Commands", "bool", "", 1, 0, 1, co, 0,
               "emergency stop channel: 1 = healthy, 0 = stop (category as configured; "
               "safe)", owner="stop"),
        Signal("drive_enable", "out", "Commands", "bool", "", 1, 0, 1, co, 1,
               "drive enable: 1 = enabled, 0 = power removed (a stop, stop_source 7; safe); "
               "0 -> 1 after that: brake-failure takeover (the drive holds the load at 0 "
               "rpm, speed_setpoint up to drive.creep_speed_rpm)",
               owner="drive"),
        Signal("reset_request", "out", "Commands", "bool", "", 1, 0, 1, co, 2,
               "a rising edge (0 -> 1) starts a new run from steady motion (refused while "
               "the stop channel is 0)", owner="stop"),
        Signal("heartbeat", "out", "Commands", u16, "", 1, 0, 65535, hr, 0,
               "change it every cycle; unchanged for the watchdog time (modbus.watchdog_ms, "
               "opcua.watchdog_ms) or the connection closed: stop "
               "(fieldbus_watchdog)", owner="stop"),
        Signal("speed_setpoint", "out", "Commands", i16, "rpm", 0.1,
               -SPEED_SETPOINT_MAX_RPM, SPEED_SETPOINT_MAX_RPM, hr, 1,
               "drive speed set-point on the motor shaft, + hoisting (acts while "
               "drive_enable is 1)", owner="drive"),
    ]
    signals += _brakes(names)
    return sorted(signals, key=lambda s: (s.direction != "in", TABLES.index(s.table),
                                          s.address))


def by_name(signals: list[Signal]) -> dict[str, Signal]:
    return {s.name: s for s in signals}


def owned_parts(owns: str) -> set[str]:
    """The ownership parts of a ``fieldbus.owns`` value; ValueError naming the choices."""
    text = ",".join(p.strip() for p in str(owns).split(",") if p.strip())
    if text not in OWNERSHIP:
        raise ValueError(f"fieldbus.owns = {owns!r}: must be one of " + ", ".join(
            repr(o) for o in OWNERSHIP))
    return set(text.split(","))
