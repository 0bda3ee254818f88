"""The run's time grids: the output samples start + k dt and the event grid start + h j.

The event grid splits each sample interval evenly so that no spacing exceeds
``simulation.event_step_s`` (h = dt / sub): every sample is a grid point, the event
functions are sampled on the grid, and a segment's instants are the grid points inside it
and its end. Grid times tau since a segment's start are computed from small numbers (not
as grid - t0), so that they are evenly spaced to round-off whatever the clock reads.
"""
from __future__ import annotations

import math

import numpy as np


class EventGrid:
    """The sample and event grids of a run from ``start_time_s``."""

    def __init__(self, start_time_s: float, sample_rate_hz: float, event_step_s: float):
        self.start = start_time_s
        self.rate = sample_rate_hz
        self.event_step = event_step_s

    def last_sample(self, t: float) -> int:
        """The number of the last sample at or before t (to 1e-9 of an interval)."""
        return int(np.floor((t - self.start) / (1.0 / self.rate) + 1e-9))

    def sample_time(self, k: np.ndarray) -> np.ndarray:
        return self.start + k * (1.0 / self.rate)

    def origin(self, t0: float) -> tuple[float, float, int, int]:
        """The event grid start + h j of a segment from t0: (start, h, the index j of its
        first point after t0, sub). h = the sample interval / sub, h <= event_step_s."""
        dt = 1.0 / self.rate
        sub = max(1, math.ceil(dt / self.event_step - 1e-9))
        h = dt / sub
        start = self.start
        return start, h, math.floor((t0 - start) / h + 1e-9) + 1, sub


def end_tau(start: float, h: float, j_seg: int, t0: float, t_to: float) -> float:
    """tau of a chunk's end t_to: on the event grid (to 1e-9 of a step) as the grid's
    other points, h (j - j_seg) + (start + h j_seg - t0), so that a sample there has the
    same value whether a chunk ends at it or runs past it (a replay that advances further
    reproduces the recording exactly); off the grid t_to - t0."""
    x = (t_to - start) / h
    j = round(x)
    if abs(x - j) <= 1e-9:
        return h * (j - j_seg) + ((start + h * j_seg) - t0)
    return t_to - t0


class SampleCounter:
    """The run's samples taken so far: ``next`` is the number of the first sample not yet
    given to a block."""

    __slots__ = ("grid", "next")

    def __init__(self, grid: EventGrid):
        self.grid = grid
        self.next = 0

    def take(self, t_to: float) -> np.ndarray:
        """The instants of the samples not yet taken up to t_to; marks them as taken."""
        k_last = self.grid.last_sample(t_to)
        if k_last < self.next:
            return np.empty(0)
        k = np.arange(self.next, k_last + 1)
        self.next = k_last + 1
        return self.grid.sample_time(k)
