"""The rope on the integrated motion: taut or slack, and the band of its elastic length.

The rope stiffness k_w / (l + 2 l_d) depends on the free length l, which the drum changes.
The elastic length is kept in bands of relative width ``simulation.rope_length_tolerance``
around its length at the stop, L_stop (1 + tol)^bucket: each band is a system of its own,
and the refresh event functions (drum angles where the length leaves the band) move it to
the next band, keeping the strain, so the tension and the hook position stay continuous.
A slack rope carries no tension and waits for its elongation (SLACK_LOOSE) or its tension
(SLACK_STRETCHED) to come back (events.py, modes.ModeData's event functions).
"""
from __future__ import annotations

import numpy as np

from .events import SLACK_LOOSE, SLACK_STRETCHED

#: the event kinds that are the rope's (RopeState.at_event)
ROPE_EVENT_KINDS = frozenset(("slack", "taut_elongation", "taut_tension", "loose",
                              "refresh_shorter", "refresh_longer"))


class RopeState:
    """The rope of one braking (from the model leaving the analytic steady motion on)."""

    def __init__(self, L_stop: float, theta5_stop: float, tol: float, r: float):
        self.L_stop = L_stop            # elastic length l + 2 l_d at the stop (or start)
        self.theta5_stop = theta5_stop  # drum angle there
        self.tol = tol
        self.r = r
        self.taut = True
        self.slack_watch = ""  # while slack: SLACK_STRETCHED or SLACK_LOOSE
        self._rows_of: dict = {}  # (taut, band) -> rows()
        self._set_bucket(0)

    def _set_bucket(self, bucket: int) -> None:
        """The band L_stop (1 + tol)^bucket, and what is asked of it every segment (its
        length, the drum angles where the length leaves it, the free lengths it spans),
        computed here once a band (they were a few property calls per segment)."""
        self.bucket = bucket
        L_e = self.band_length = self.length(bucket)
        self._band_angles = (self.theta5_for_length(L_e * (1 + self.tol) ** -0.5),
                             self.theta5_for_length(L_e * (1 + self.tol) ** 0.5))
        self._free_lengths: dict = {}  # l_d -> free_lengths_in_band(l_d)

    def length(self, bucket: int) -> float:
        """The elastic length of band ``bucket``."""
        return self.L_stop * (1.0 + self.tol) ** bucket

    def theta5_for_length(self, L_e: float) -> float:
        return self.theta5_stop + (self.L_stop - L_e) / self.r

    def current_length(self, theta5: float) -> float:
        return self.L_stop - self.r * (theta5 - self.theta5_stop)

    def band_angles(self) -> tuple[float, float]:
        """The drum angles where the elastic length leaves the band (shorter, longer)."""
        return self._band_angles

    def free_lengths_in_band(self, l_d: float) -> tuple[float, float]:
        """The free rope lengths the band spans (a little wider: round-off)."""
        lengths = self._free_lengths.get(l_d)
        if lengths is None:
            L_b, band = self.band_length, (1.0 + self.tol) ** 0.5 * (1 + 1e-9)
            lengths = self._free_lengths[l_d] = (L_b / band - 2.0 * l_d, L_b * band - 2.0 * l_d)
        return lengths

    def key(self) -> tuple:
        """The rope's part of a mode key: taut, its band (0 while slack), what a slack
        rope waits for ("" while taut)."""
        return (self.taut, self.bucket if self.taut else 0, "" if self.taut else self.slack_watch)

    def refresh(self, step: int, x: np.ndarray, idelta: int) -> float:
        """Move the elastic length to the next band (``step`` +-1), keeping the strain (the
        tension) and the hook position continuous: delta = eps (l + 2 l_d), in x. Returns
        the change of delta (the hook position's constant follows it)."""
        old = self.band_length
        self._set_bucket(self.bucket + step)
        new = self.band_length
        d_old = x[idelta]
        x[idelta] = d_old * new / old
        return x[idelta] - d_old

    def set_slack(self, delta: float) -> None:
        """The rope went slack, its elongation ``delta``."""
        self.taut = False
        self.slack_watch = SLACK_STRETCHED if delta > 0.0 else SLACK_LOOSE

    def set_loose(self) -> None:
        """The slack rope's elongation reached zero: taut again only by straightening."""
        self.slack_watch = SLACK_LOOSE

    def set_taut(self, theta5: float) -> None:
        self.taut = True
        self.slack_watch = ""
        L = self.current_length(theta5)
        self._set_bucket(int(np.round(np.log(L / self.L_stop) / np.log1p(self.tol))))

    def at_event(self, kind: str, x: np.ndarray, idelta: int, theta5: float):
        """The rope's part of an event of kind ``kind`` at the segment's end (x, theta5
        there; x changed in place where the elongation is reset): (the change of the hook
        position's constant, the event to record as (kind, subject, detail) or None)."""
        if kind == "slack":
            self.set_slack(x[idelta])
            return 0.0, ("slack", "rope", "")
        if kind == "taut_elongation":
            # a loose rope straightens: the elongation is back at zero from below, the
            # elastic tension starts at zero, the viscous part c_w eps' > 0 (the landing)
            x[idelta] = 0.0
            self.set_taut(theta5)
            return 0.0, ("taut", "rope", "")
        if kind == "taut_tension":
            # a slack but still stretched rope (it went slack by its damping pulling below
            # zero): taut again where k_w eps + c_w eps' comes back to zero, the tension
            # continuous
            self.set_taut(theta5)
            return 0.0, ("taut", "rope", "")
        if kind == "loose":
            # the stretched slack rope's elongation reaches zero: it is loose from here on
            # and can only become taut by straightening again
            x[idelta] = 0.0
            self.set_loose()
            return 0.0, ("loose", "rope", "slack rope's elongation at zero")
        # refresh_shorter / refresh_longer: the next band
        return self.refresh(-1 if kind == "refresh_shorter" else 1, x, idelta), None

    def rows(self, mdl) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rope tension row as the rope is now (taut or slack, its band), the bodies'
        torque rows with it (CraneModel.body_torque_rows) and the resistance's capacity
        row; kept per rope state (read-only: shared by the callers)."""
        key = (self.taut, self.bucket if self.taut else 0)
        rows = self._rows_of.get(key)
        if rows is None:
            T_row = mdl.tension_row(self.band_length) if self.taut else np.zeros(mdl.size)
            rows = (T_row, mdl.body_torque_rows(T_row), mdl.resistance_capacity_row(T_row))
            for r in rows:
                r.setflags(write=False)
            self._rows_of[key] = rows
        return rows
