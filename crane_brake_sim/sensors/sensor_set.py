"""The crane's sensors as a safety controller sees them, from the ``sensors.*`` config keys.

================  =====================  ==============================================
sensor            measures               settings (``sensors.<sensor>.<key>``)
================  =====================  ==============================================
motor_encoder     J2 angle and speed     counts_per_rev, speed_window_s, delay_s
drum_encoder      J5 (drum) angle, speed counts_per_rev, speed_window_s, delay_s
load_cell         rope force, N          resolution_N, noise_N, lag_s, delay_s
hook_position     hook height, m         resolution_m, noise_m, lag_s, delay_s
================  =====================  ==============================================

``sensors.seed`` seeds the noise: the same seed gives the same measurements. All values are
stamped with the sample instant they are published at (a delayed value is an older reading).
Faults during a run (stuck, dropout, bias) act on the delivered readings: :mod:`.faults`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crane_brake_sim.sensors.conditioning import ChainSettings, MeasurementChain
from crane_brake_sim.sensors.encoder import Encoder, EncoderSettings
from crane_brake_sim.sensors.faults import SensorFaults

MOTOR_BODY = "J2"
DRUM_BODY = "J5"


def _setting(values, key: str):
    from crane_brake_sim.model.parameters import SCHEMA

    return values.get(key, SCHEMA[key].default)


@dataclass
class Measurements:
    """A block of sensor readings, one row per sample."""

    time_s: np.ndarray
    motor_angle_rad: np.ndarray
    motor_speed_rad_s: np.ndarray
    drum_angle_rad: np.ndarray
    drum_speed_rad_s: np.ndarray
    load_cell_N: np.ndarray
    hook_position_m: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)


class _ShaftEncoder:
    """An encoder followed by its fieldbus delay (angle and speed delayed alike)."""

    def __init__(self, values, name: str, rate: float, rng: np.random.Generator):
        p = f"sensors.{name}."
        self.encoder = Encoder(EncoderSettings(int(_setting(values, p + "counts_per_rev")),
                                               float(_setting(values, p + "speed_window_s"))),
                               rate)
        delay = ChainSettings(delay_s=float(_setting(values, p + "delay_s")))
        self._angle = MeasurementChain(delay, rate, rng)
        self._speed = MeasurementChain(delay, rate, rng)

    def apply(self, angle, speed):
        a, s = self.encoder.apply(angle, speed)
        return self._angle.apply(a), self._speed.apply(s)


class SensorSet:
    """The four sensors of a run (see the module docstring); feed blocks in time order."""

    def __init__(self, config, sample_rate_hz: float):
        values = config.values
        rng = np.random.default_rng(int(_setting(values, "sensors.seed")))
        # one generator per chain, spawned in a fixed order: a sensor's noise does not
        # depend on which other sensors draw noise
        rngs = rng.spawn(4)
        self.motor = _ShaftEncoder(values, "motor_encoder", sample_rate_hz, rngs[0])
        self.drum = _ShaftEncoder(values, "drum_encoder", sample_rate_hz, rngs[1])

        def chain(name: str, unit: str, r):
            p = f"sensors.{name}."
            return MeasurementChain(ChainSettings(
                resolution=float(_setting(values, p + f"resolution_{unit}")),
                noise=float(_setting(values, p + f"noise_{unit}")),
                lag_s=float(_setting(values, p + "lag_s")),
                delay_s=float(_setting(values, p + "delay_s"))), sample_rate_hz, r)

        self.load_cell = chain("load_cell", "N", rngs[2])
        self.hook = chain("hook_position", "m", rngs[3])
        self._bodies: tuple[int, int] | None = None
        self.faults = SensorFaults()

    def apply(self, fault, t_s: float) -> None:
        """A :class:`~crane_brake_sim.model.actions.SensorFault` from the sample at or after
        ``t_s`` on (see :mod:`crane_brake_sim.sensors.faults`); ValueError if invalid."""
        self.faults.apply(fault, t_s)

    def measure(self, tel, k0: int = 0, k1: int | None = None) -> Measurements:
        """The readings of samples k0..k1-1 of a telemetry block (the next ones in time)."""
        if self._bodies is None:
            names = list(tel.body_names)
            self._bodies = (names.index(MOTOR_BODY), names.index(DRUM_BODY))
        m, d = self._bodies
        sl = slice(k0, len(tel) if k1 is None else k1)
        t = tel.time_s[sl]
        f = self.faults.filter
        motor = f("motor_encoder", t, list(self.motor.apply(tel.body_angle_rad[sl, m],
                                                            tel.body_speed_rad_s[sl, m])))
        drum = f("drum_encoder", t, list(self.drum.apply(tel.body_angle_rad[sl, d],
                                                         tel.body_speed_rad_s[sl, d])))
        load, = f("load_cell", t, [self.load_cell.apply(tel.rope_force_N[sl])])
        hook, = f("hook_position", t, [self.hook.apply(tel.hook_position_m[sl])])
        return Measurements(time_s=t, motor_angle_rad=motor[0], motor_speed_rad_s=motor[1],
                            drum_angle_rad=drum[0], drum_speed_rad_s=drum[1],
                            load_cell_N=load, hook_position_m=hook)

    @property
    def speed_resolution_rad_s(self) -> tuple[float, float]:
        """One count per window of the motor and the drum encoder."""
        return (self.motor.encoder.speed_resolution_rad_s,
                self.drum.encoder.speed_resolution_rad_s)
