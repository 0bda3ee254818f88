"""What a run came to, as the node's status says it: :class:`Outcome`, and :class:`SimState`
(what a :meth:`~crane_brake_sim.testing.CraneSim.step_until` condition sees)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from crane_brake_sim.testing.sim import CraneSim


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text not in (None, "") else None
    except ValueError:
        return None


@dataclass
class Outcome:
    """What a run came to, from the node's status (summary values to 6 significant digits;
    the positions and the geometry in full).

    ``final`` says whether the outcome can still change: ``held`` is provisional while a
    brake may slip again (the rope still swinging, a brake torque still rising) and final
    once the mechanism has stayed settled for the node's ``outcome_settle_s`` (every working
    brake stuck at its full capacity); ``runaway`` and ``load_dropped`` are final at once.
    ``final_reason`` says which. Final means: unless a later command acts on the crane.
    """

    phase: str
    held: bool
    stop_time_s: float | None
    stop_source: str
    braking_time_s: float | None
    braking_distance_m: float | None
    peak_rope_force_N: float | None
    dynamic_factor: float | None
    peak_shaft_torque_Nm: dict[str, float] = field(default_factory=dict)
    final_brake_torque_Nm: dict[str, float] = field(default_factory=dict)
    mcap_path: str = ""
    summary: dict[str, str] = field(default_factory=dict)   # every summary value on status
    outcome: str = ""          # held / drive_holding / drive_creeping / runaway /
                               # load_dropped / rope_slack / overload ("": none yet)
    final: bool = False        # the outcome will not change (see the class docstring)
    final_reason: str = ""
    stick_margin: float | None = None   # 1 - largest torque/capacity of a stuck brake, settled
    #: the true drum angle (rad, + hoisting, from the start of the run) and hook position
    #: (m, + up) at the stop and at the (last) held instant, exact from the model's events
    stop_drum_angle_rad: float | None = None
    held_drum_angle_rad: float | None = None
    stop_hook_position_m: float | None = None
    held_hook_position_m: float | None = None
    #: the geometry: hook travel = r x drum rotation, r = drum_radius_m / reeving
    drum_radius_m: float | None = None
    reeving: int | None = None
    hook_travel_per_drum_rad_m: float | None = None
    applied_actions: int = 0
    refused_actions: int = 0

    @classmethod
    def from_status(cls, status: dict[str, dict[str, str]]) -> "Outcome":
        mech = status.get("mechanism", {})
        rt = status.get("real-time", {})

        def per(prefix: str) -> dict[str, float]:
            return {k[len(prefix):]: float(v) for k, v in mech.items()
                    if k.startswith(prefix) and _number(v) is not None}

        def num(key: str) -> float | None:
            return _number(rt.get(key))

        phase = mech.get("phase", "")
        reeving = num("reeving")
        return cls(phase=phase, held=phase == "held",
                   stop_time_s=_number(mech.get("stop_time_s")),
                   stop_source=mech.get("stop_source", ""),
                   braking_time_s=_number(mech.get("braking_time_s")),
                   braking_distance_m=_number(mech.get("braking_distance_m")),
                   peak_rope_force_N=_number(mech.get("peak_rope_force_N")),
                   dynamic_factor=_number(mech.get("dynamic_factor")),
                   peak_shaft_torque_Nm=per("peak_shaft_torque_Nm."),
                   final_brake_torque_Nm=per("final_brake_torque_Nm."),
                   mcap_path=rt.get("mcap_file", ""), summary=dict(mech),
                   outcome=rt.get("outcome", "") or mech.get("outcome", ""),
                   final=rt.get("outcome_final", "") in ("true", "True"),
                   final_reason=rt.get("outcome_final_reason", ""),
                   stick_margin=num("stick_margin"),
                   stop_drum_angle_rad=num("stop_drum_angle_rad"),
                   held_drum_angle_rad=num("held_drum_angle_rad"),
                   stop_hook_position_m=num("stop_hook_position_m"),
                   held_hook_position_m=num("held_hook_position_m"),
                   drum_radius_m=num("drum_radius_m"),
                   reeving=int(reeving) if reeving is not None else None,
                   hook_travel_per_drum_rad_m=num("hook_travel_per_drum_rad_m"),
                   applied_actions=int(num("applied_actions") or 0),
                   refused_actions=int(num("refused_actions") or 0))


class SimState:
    """What a :meth:`CraneSim.step_until` condition sees: the time, phase, status, outcome
    and latest messages, as of the last step."""

    def __init__(self, sim: "CraneSim"):
        self._sim = sim
        self.time_s = sim.time_s
        self.time_ns = sim.time_ns
        self.status = sim.status()
        self.phase = self.status.get("mechanism", {}).get("phase", "")

    def latest(self, topic: str):
        return self._sim.latest(topic)

    @property
    def outcome(self) -> Outcome:
        return Outcome.from_status(self.status)
