"""A measurement chain for one scalar signal: lag, noise, quantization, transport delay.

In the order a real sensor applies them: the sensing element follows the true value with a
first-order lag (time constant ``lag_s``; exact for a signal held over each sample period:
y_k = a y_k-1 + (1 - a) x_k, a = exp(-dt / lag_s)); the electronics add white noise (standard
deviation ``noise``, drawn from the chain's own seeded generator, one draw per sample); the
converter quantizes to ``resolution`` (rounding to the nearest step); the fieldbus delivers it
``delay_s`` later (a whole number of samples). Each stage is off when its setting is 0. Before
the first sample the sensor is taken as settled on it (the run starts in steady motion).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

#: samples: up to this, the lag is computed without lfilter (MeasurementChain._lag)
_SHORT_BLOCK = 8


@dataclass(frozen=True)
class ChainSettings:
    resolution: float = 0.0     # quantization step (0: none)
    noise: float = 0.0          # standard deviation of the added white noise (0: none)
    lag_s: float = 0.0          # first-order time constant, s (0: none)
    delay_s: float = 0.0        # transport delay, s (0: none)


class MeasurementChain:
    """Stateful: feed consecutive blocks of samples with :meth:`apply`."""

    def __init__(self, settings: ChainSettings, sample_rate_hz: float,
                 rng: np.random.Generator):
        self.settings = settings
        dt = 1.0 / sample_rate_hz
        self._a = math.exp(-dt / settings.lag_s) if settings.lag_s > 0 else 0.0
        self._lag_state: float | None = None
        self._delay = int(round(settings.delay_s * sample_rate_hz))
        self._history = np.empty(0)          # the last ``delay`` conditioned values
        self._rng = rng

    def _lag(self, x: np.ndarray) -> np.ndarray:
        """The first-order lag of the block: scipy's lfilter, or for a few finite samples
        (the node's ticks) its recursion in Python, the same operations in the same order
        (bit for bit the same values: test_sensors; lfilter's call costs ~15 us a tick)."""
        a = self._a
        if x.size > _SHORT_BLOCK or not np.isfinite(x).all():
            y, _ = lfilter([1.0 - a], [1.0, -a], x, zi=[a * self._lag_state])
            return y
        b0, z = 1.0 - a, a * self._lag_state
        out = []
        for xi in x.tolist():
            yi = b0 * xi + z
            out.append(yi)
            z = a * yi
        return np.array(out)

    def apply(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if not x.size:
            return x.copy()
        s = self.settings
        y = x
        if self._a:
            if self._lag_state is None:
                self._lag_state = float(x[0])
            y = self._lag(x)
            self._lag_state = float(y[-1])
        if s.noise:
            y = y + self._rng.normal(0.0, s.noise, size=y.shape)
        if s.resolution:
            y = np.round(y / s.resolution) * s.resolution
        if self._delay:
            if not self._history.size:       # settled on the first value before the run
                self._history = np.full(self._delay, y[0])
            joined = np.concatenate([self._history, y])
            self._history = joined[-self._delay:]
            y = joined[:len(y)]
        return np.array(y, dtype=float, copy=True)
