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

#: samples: up to this, a block is conditioned on Python floats (MeasurementChain._apply_short)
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
        self._history: list = []             # the last ``delay`` conditioned values
        self._rng = rng

    def apply(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if not x.size:
            return x.copy()
        if not (self._a or self.settings.noise or self.settings.resolution or self._delay):
            return x.copy()  # (an ideal chain)
        if x.size <= _SHORT_BLOCK and np.isfinite(x).all():
            return np.array(self._apply_short(x.tolist()))
        s = self.settings
        y = x
        if self._a:
            if self._lag_state is None:
                self._lag_state = float(x[0])
            y, _ = lfilter([1.0 - self._a], [1.0, -self._a], x, zi=[self._a * self._lag_state])
            self._lag_state = float(y[-1])
        if s.noise:
            y = y + self._rng.normal(0.0, s.noise, size=y.shape)
        if s.resolution:
            y = np.round(y / s.resolution) * s.resolution
        if self._delay:
            joined = np.concatenate([np.array(self._delay_history(float(y[0]))), y])
            self._history = joined[-self._delay:].tolist()
            y = joined[:len(y)]
        return np.array(y, dtype=float, copy=True)

    def _apply_short(self, values: list) -> list:
        """:meth:`apply` of a few finite samples (the node's ticks: one) on Python floats:
        the same operations in the same order, so the same bits (test_sensors), where the
        numpy calls on a one-sample block cost about 10 us a chain and tick."""
        s, a = self.settings, self._a
        if a:
            if self._lag_state is None:
                self._lag_state = values[0]
            b0, z = 1.0 - a, a * self._lag_state
            lagged = []
            for xi in values:  # (lfilter's direct form: y = b0 x + z, z = a y)
                yi = b0 * xi + z
                lagged.append(yi)
                z = a * yi
            values = lagged
            self._lag_state = values[-1]
        if s.noise:  # (the generator's draws as for the whole block)
            noise = self._rng.normal(0.0, s.noise, size=len(values)).tolist()
            values = [v + n for v, n in zip(values, noise)]
        if s.resolution:
            values = [_round_to(v, s.resolution) for v in values]
        if self._delay:
            joined = self._delay_history(values[0]) + values
            self._history = joined[-self._delay:]
            values = joined[:len(values)]
        return values

    def _delay_history(self, first: float) -> list:
        """The last ``delay`` conditioned values (settled on the first value before the run)."""
        if not self._history:
            self._history = [first] * self._delay
        return self._history


def _round_to(v: float, step: float) -> float:
    """np.round(v / step) * step of one finite float: round half to even as np.rint, and
    a zero keeps the sign of v / step, as rint's does."""
    q = v / step
    n = round(q)
    return n * step if n else math.copysign(0.0, q) * step
