"""What ``crane-brake-sim watch`` shows: a snapshot of the node's topics as text (no ROS).

:class:`WatchState` keeps the latest telemetry message of each topic as the rows it shows
(quantity, value, unit), the latest status as {entry: (level, message, [(key, value)])} and
message counts; :func:`render` turns it into the screen text. The ROS side
(:mod:`.node_tools`) only feeds it, so the layout is tested without a node.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

from .common import fmt_value, table

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
RATE_WINDOW_S = 1.0


def joint_state_rows(topic: str, names: Sequence[str], position: Sequence[float],
                     velocity: Sequence[float], effort: Sequence[float]) -> list[tuple]:
    """Rows of a sensor_msgs/JointState of the node (which fields mean what: docs/node.md)."""
    rows = []
    for j, name in enumerate(names):
        def at(seq):
            return float(seq[j]) if j < len(seq) else None
        if topic == "shaft_torques":
            rows.append((f"shaft torque {name}", at(effort), "N m"))
        elif topic == "brake_torques":
            rows.append((f"brake torque {name}", at(effort), "N m"))
            rows.append((f"drum speed {name}", at(velocity), "rad/s"))
        elif topic == "joint_states":
            if name == "hook":
                rows.append(("hook position", at(position), "m"))
                rows.append(("hook speed", at(velocity), "m/s"))
            else:
                rows.append((f"speed {name}", at(velocity), "rad/s"))
    return rows


@dataclass
class WatchState:
    namespace: str
    started: float = field(default_factory=time.monotonic)
    telemetry: dict[str, list[tuple]] = field(default_factory=dict)   # topic -> rows
    status: dict[str, tuple[int, str, list[tuple[str, str]]]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    first_at: dict[str, float] = field(default_factory=dict)   # topic -> first message
    last_status_at: float | None = None
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def count(self, topic: str) -> None:
        with self.lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self.first_at.setdefault(topic, time.monotonic())

    def set_telemetry(self, topic: str, rows: list[tuple]) -> None:
        with self.lock:
            self.telemetry[topic] = rows

    def set_status(self, entries: dict[str, tuple[int, str, list[tuple[str, str]]]]) -> None:
        with self.lock:
            self.status = entries
            self.last_status_at = time.monotonic()
            self.counts["status"] = self.counts.get("status", 0) + 1
            self.first_at.setdefault("status", self.last_status_at)

    def complete(self) -> bool:
        """A status and at least one telemetry topic have arrived."""
        with self.lock:
            return bool(self.status) and bool(self.telemetry)


TELEMETRY_ORDER = ("rope_force", "girder_moment", "shaft_torques", "brake_torques",
                   "joint_states")


def render(state: WatchState, now: float | None = None) -> str:
    now = time.monotonic() if now is None else now
    with state.lock:
        telemetry = {t: list(r) for t, r in state.telemetry.items()}
        status = dict(state.status)
        counts = dict(state.counts)
        first_at = dict(state.first_at)
        last_status = state.last_status_at

    def rate(topic: str) -> str:
        """Messages per second since the topic's first message (discovery left out); "-"
        until a second has passed (a first burst says nothing about the rate)."""
        n, t0 = counts.get(topic, 0), first_at.get(topic)
        if t0 is None or now - t0 < RATE_WINDOW_S:
            return "-"
        return f"{(n - 1) / (now - t0):.{0 if topic != 'status' else 1}f}"

    mechanism = next((v for k, v in status.items() if k.endswith("mechanism")), None)
    head = f"brake_sim_node in {state.namespace}"
    if mechanism:
        head += f": {mechanism[1]}"
    lines = [head, f"telemetry {rate('rope_force')} msg/s per topic, status "
                   f"{rate('status')}/s"
             + ("" if last_status is None else f", last status {now - last_status:.1f} s ago"),
             ""]
    rows = [r for t in TELEMETRY_ORDER for r in telemetry.get(t, [])]
    if rows:
        lines.append(table(("telemetry (latest)", "value", "unit"),
                           [(q, v, u) for q, v, u in rows], "lrl"))
    else:
        lines.append("telemetry: none received yet")
    for name, (level, message, values) in status.items():
        lines.append("")
        lines.append(f"{name} [{LEVELS.get(level, level)}] {message}".rstrip())
        lines.append(table(("key", "value"), [(k, _value_text(v)) for k, v in values], "ll"))
    return "\n".join(lines)


def _value_text(value: Any) -> str:
    """Status values arrive as text: integers as they are (stamps, counts), other numbers
    with 6 significant digits, the rest unchanged."""
    if value in ("", None):
        return "-"
    text = str(value)
    if text.lstrip("-").isdigit():
        return text
    try:
        return fmt_value(float(text))
    except ValueError:
        return text
