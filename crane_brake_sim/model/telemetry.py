"""Sampled outputs of the braking model: what the node publishes and the CLI records.

A :class:`Telemetry` block holds K samples; array shapes are given per field
(S shafts, B brakes, R rotating bodies). Torques and speeds of high-speed-side bodies
are on their own shafts (the drum-referred model values divided, or for speeds
multiplied, by the gear ratio); J5 (reducer + rope drum) is reported on the drum axis.
Signs: positive rotation is the hoisting direction; a brake torque is the torque the
brake applies to its drum.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Mapping

import numpy as np

_ARRAY_FIELDS: dict = {}  # Telemetry class -> its array fields' names (array_fields)

# brake_state codes
BRAKE_OPEN = 0      # capacity still zero (before t_bs) or no stop yet
BRAKE_SLIPPING = 1
BRAKE_STUCK = 2
BRAKE_FAILED = 3
BRAKE_STATE_NAMES = {BRAKE_OPEN: "open", BRAKE_SLIPPING: "slipping", BRAKE_STUCK: "stuck",
                     BRAKE_FAILED: "failed"}

# phase codes
PHASE_RUNNING = 0   # steady hoisting/lowering, before the stop
PHASE_BRAKING = 1   # after the stop, mechanism not yet held
PHASE_HELD = 2      # every working brake stuck
PHASE_NAMES = {PHASE_RUNNING: "running", PHASE_BRAKING: "braking", PHASE_HELD: "held"}


#: the quantities whose exact extrema the simulator locates between samples, as
#: (Telemetry field, column or None); the summary's peaks, minima and their instants
EXTREMA_FIELDS = ("shaft_torque_Nm", "rope_force_N", "girder_moment_Nm", "brake_torque_Nm",
                  "friction_power_W", "drum_speed_rad_s", "hook_velocity_m_s")


@dataclass
class ExactExtrema:
    """Extrema of the reported quantities located exactly between the samples.

    The model's solution is known in closed form between events, so each segment's largest
    and smallest value of every quantity in :data:`EXTREMA_FIELDS` (at a zero of its time
    derivative inside the segment, or at a segment end: an event or the stop instant) is
    found to round-off, whatever the sample rate. Each extremum is attributed to the first
    sample at or after its instant, so that cutting a block into samples (the node
    publishing tick by tick) keeps every extremum with the samples it lies between.
    ``column`` indexes the flattened quantity columns (:meth:`column_names`).
    """

    sample: np.ndarray   # (n,) int, index of the sample the extremum belongs to
    column: np.ndarray   # (n,) int
    value: np.ndarray    # (n,)
    time_s: np.ndarray   # (n,)

    @classmethod
    def empty(cls) -> "ExactExtrema":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return int(self.sample.size)

    def take(self, index, n_samples: int) -> "ExactExtrema":
        """The extrema of the samples ``index`` selects (slice, int array or mask), renumbered."""
        new_of_old = np.full(n_samples, -1, np.int64)
        new_of_old[np.arange(n_samples)[index]] = np.arange(np.arange(n_samples)[index].size)
        k = new_of_old[self.sample] if len(self) else np.zeros(0, np.int64)
        keep = k >= 0
        return ExactExtrema(k[keep], self.column[keep], self.value[keep], self.time_s[keep])

    @staticmethod
    def column_names(shaft_names, brake_names) -> list[tuple[str, int | None]]:
        """(Telemetry field, column) of each quantity column, in the order of ``column``;
        ``drum_speed_rad_s`` is the J5 column of ``body_speed_rad_s``."""
        cols: list[tuple[str, int | None]] = [("shaft_torque_Nm", j) for j in range(len(shaft_names))]
        cols += [("rope_force_N", None), ("girder_moment_Nm", None)]
        cols += [("brake_torque_Nm", j) for j in range(len(brake_names))]
        cols += [("friction_power_W", j) for j in range(len(brake_names))]
        cols += [("drum_speed_rad_s", None), ("hook_velocity_m_s", None)]
        return cols


@dataclass
class Telemetry:
    """K output samples. ``time_s`` is the simulation clock (the stop is at ``stop_time_s``)."""

    shaft_names: tuple[str, ...]          # ("ts2", "ts3", "ts4", "ts5") by default
    brake_names: tuple[str, ...]          # ("brake4", "brake6") by default
    body_names: tuple[str, ...]           # ("J2", ..., "J6")
    time_s: np.ndarray                    # (K,)
    phase: np.ndarray                     # (K,) int8, PHASE_*
    shaft_torque_Nm: np.ndarray           # (K, S) k_i (theta_i - theta_i+1) / i_g
    brake_torque_Nm: np.ndarray           # (K, B) torque applied by the brake, high-speed side
    brake_capacity_Nm: np.ndarray         # (K, B) current capacity, high-speed side
    brake_angle_rad: np.ndarray           # (K, B) brake drum angle on its own shaft
    brake_speed_rad_s: np.ndarray         # (K, B) brake drum speed on its own shaft (slip speed)
    brake_state: np.ndarray               # (K, B) int8, BRAKE_*
    friction_power_W: np.ndarray          # (K, B) |M_b * omega|
    friction_work_J: np.ndarray           # (K, B) cumulative since the stop
    rope_force_N: np.ndarray              # (K,) total rope tension T (all falls)
    relative_rope_force: np.ndarray       # (K,) T / (m_Q g)
    girder_moment_Nm: np.ndarray          # (K,) bending moment of ONE girder under wheel O4 from trolley, payload
                                          #      and vibration (self-weight excluded), sagging +
    motor_speed_rpm: np.ndarray           # (K,) J2 on its own shaft
    hook_position_m: np.ndarray           # (K,) payload height relative to its position at t = 0 of the run
    hook_velocity_m_s: np.ndarray         # (K,)
    rope_length_m: np.ndarray             # (K,) free hanging length l
    resistance_torque_Nm: np.ndarray      # (K,) resistance torque applied to J5 (drum axis)
    body_angle_rad: np.ndarray            # (K, R) each rotating body on its own shaft
    body_speed_rad_s: np.ndarray          # (K, R)
    stop_time_s: float | None = None      # simulation time of the emergency stop (None: not yet)
    extrema: ExactExtrema | None = None   # exact extrema between the samples (model runs only)

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @classmethod
    def array_fields(cls) -> list[str]:
        """The names of the per-sample arrays, in field order (a new list each call)."""
        names = _ARRAY_FIELDS.get(cls)
        if names is None:  # (dataclasses.fields is slow: the node asks every tick)
            names = _ARRAY_FIELDS[cls] = tuple(
                f.name for f in fields(cls) if f.name not in
                ("shaft_names", "brake_names", "body_names", "stop_time_s", "extrema"))
        return list(names)

    @classmethod
    def concatenate(cls, blocks: "list[Telemetry]") -> "Telemetry":
        """Join blocks in time order (all from the same simulator); one block is returned
        as it is, not copied."""
        if not blocks:
            raise ValueError("no telemetry blocks")
        if len(blocks) == 1:
            return blocks[0]
        first = blocks[-1]
        kwargs = {name: np.concatenate([getattr(b, name) for b in blocks])
                  for name in cls.array_fields()}
        return cls(shaft_names=first.shaft_names, brake_names=first.brake_names,
                   body_names=first.body_names, stop_time_s=first.stop_time_s,
                   extrema=cls._joined_extrema(blocks), **kwargs)

    @staticmethod
    def _joined_extrema(blocks) -> "ExactExtrema | None":
        parts, offset = [], 0
        for b in blocks:
            if b.extrema is not None and len(b.extrema):
                e = b.extrema
                parts.append(ExactExtrema(e.sample + offset, e.column, e.value, e.time_s))
            offset += len(b)
        if not parts:
            return None if all(b.extrema is None for b in blocks) else ExactExtrema.empty()
        return ExactExtrema(*(np.concatenate([getattr(p, f) for p in parts])
                              for f in ("sample", "column", "value", "time_s")))

    def take(self, index) -> "Telemetry":
        """Subset of samples (index: slice, int array or boolean mask)."""
        kwargs = {name: getattr(self, name)[index] for name in self.array_fields()}
        extrema = None if self.extrema is None else self.extrema.take(index, len(self))
        return Telemetry(shaft_names=self.shaft_names, brake_names=self.brake_names,
                         body_names=self.body_names, stop_time_s=self.stop_time_s,
                         extrema=extrema, **kwargs)


@dataclass(frozen=True)
class Event:
    """A discrete event of the simulation, located in time."""

    time_s: float
    kind: str      # "stop", "stick", "slip", "reverse", "slack", "loose", "taut", "capacity", "held",
                   # "limit_switch", "rope_refresh", "chatter", "brake_release", "brake_fault"
                   # (data["action"]: the action applied), "outcome" (subject: the outcome,
                   # "" when a held outcome is revoked), "load_dropped"
    subject: str   # body, "brakes", "rope", "mechanism"; for "stop" / "limit_switch" the
                   # stop's source ("topic", "service", "batch", "limit_switch", ...)
    detail: str = ""
    # exact values at the event where the summary needs them: for the stop and "held",
    # {"rope_length_m": free rope length, "hook_position_m": payload height}; for
    # "backward" / "forward" (the drum turning against / with n0 again), {}
    data: Mapping[str, float] | None = field(default=None, compare=False)
