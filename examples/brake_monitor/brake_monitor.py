#!/usr/bin/env python3
"""An example crane safety controller: a brake monitor on the drum encoder.

``BrakeMonitor`` reads the two encoders a hoist has (``sensors/motor_encoder``: J2, the motor;
``sensors/drum_encoder``: J5, the rope drum, behind the gearbox and the brakes) and

* trips the emergency stop (``emergency_stop``, std_msgs/Bool) when asked to
  (:meth:`request_stop`, e.g. from a stop button), on motor overspeed, or when the drum
  encoder fails: *stuck* (the drum angle stands still for ``mismatch_s`` while the motor
  encoder says the drum turns faster than ``encoder_mismatch_rad_s``) or *lost* (no drum
  reading for ``encoder_timeout_s`` of motor-encoder time: a dropout);
* after the stop watches the drum: the hook travel since the stop (r x drum rotation,
  r = drum_radius_m / reeving) against ``distance_budget_m``, the time since the stop
  against ``time_budget_s``. The brakes have *held* when the drum has stood still
  (|speed| < ``standstill_rad_s``) for ``standstill_s``; past a budget first, or with the
  motor beyond ``overspeed_rpm`` and faster than at the stop (the load driving it), it declares
  *brake failure* and, as a second channel, has the drive take over (``motor/drive_takeover``,
  std_msgs/Bool true: the drive is enabled again and holds the load at zero speed with its
  own torque limit); it keeps watching the drum, and records when the drive has held it
  still for ``standstill_s`` (``drive_held_ns``).

All its times are the samples' stamps (simulated time on a lockstep bench), never the wall
clock, so its verdicts are the same on any machine. Run it beside a node:

    python examples/brake_monitor/brake_monitor.py --ros-args -p distance_budget_m:=0.1

and see ``test_brake_monitor.py`` for its tests on the ``crane_sim`` fixture.
"""
from __future__ import annotations

import math
import sys

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

COMMANDS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
SAMPLES = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)

#: defaults for the shipped crane (config/crane_32t.yaml)
DEFAULTS = {
    "gear_ratio": 81.7,              # motor turns per drum turn
    "drum_radius_m": 0.411,
    "reeving": 3,
    "overspeed_rpm": 850.0,          # motor
    "distance_budget_m": 0.10,       # hook travel after the stop
    "time_budget_s": 1.5,            # from the stop to held
    "standstill_rad_s": 0.01,        # drum
    "standstill_s": 0.2,
    "encoder_mismatch_rad_s": 0.5,   # drum speed from the motor encoder / gear ratio ...
    "mismatch_s": 0.05,              # ... with the drum angle standing still this long
    "encoder_timeout_s": 0.05,       # no drum reading for this long (motor-encoder time)
}


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class BrakeMonitor(Node):
    """Brake monitor of a hoist (see the module docstring)."""

    def __init__(self, *, namespace: str = "/crane", **overrides):
        kwargs = {k: overrides.pop(k) for k in ("context", "parameter_overrides")
                  if k in overrides}
        super().__init__("brake_monitor", namespace=namespace, **kwargs)
        self.p = {name: self.declare_parameter(name, overrides.pop(name, default)).value
                  for name, default in DEFAULTS.items()}
        if overrides:
            raise TypeError(f"unknown settings: {', '.join(overrides)}")
        self.r = self.p["drum_radius_m"] / self.p["reeving"]   # hook travel per drum radian
        self._stop = self.create_publisher(Bool, "emergency_stop", COMMANDS)
        self._speed = self.create_publisher(Float64, "motor/speed_command", COMMANDS)
        self._takeover = self.create_publisher(Bool, "motor/drive_takeover", COMMANDS)
        self.create_subscription(JointState, "sensors/motor_encoder", self._on_motor, SAMPLES)
        self.create_subscription(JointState, "sensors/drum_encoder", self._on_drum, SAMPLES)
        self.tripped_by = ""            # why it stopped the hoist ("" = not yet)
        self.stop_ns = -1               # stamp of the sample it tripped on
        self.verdict = ""               # "", "held", "brake_failed"
        self.verdict_reason = ""
        self.verdict_ns = -1
        self.distance_m = 0.0           # hook travel since the stop (drum encoder)
        self.drive_held_ns = -1         # brake failure: the drive has held the drum still
        self._stop_angle: float | None = None
        self._still_since = -1
        self._drum_angle: float | None = None
        self._drum_moved_ns = -1        # stamp of the last drum reading that moved
        self._motor_speed = 0.0         # motor encoder, rad/s
        self._last_drum_ns = -1
        self._stop_requested = False
        self._stop_rpm = 0.0            # |motor speed| when it tripped

    # ------------------------------------------------------------------ inputs
    def request_stop(self) -> None:
        """The stop button: trips on the next motor-encoder sample."""
        self._stop_requested = True

    def _on_motor(self, msg: JointState) -> None:
        t = stamp_ns(msg)
        self._motor_speed = msg.velocity[0]
        rpm = self._motor_speed * 60.0 / (2.0 * math.pi)
        if self.tripped_by:
            if not self.verdict and abs(rpm) > max(self.p["overspeed_rpm"], self._stop_rpm):
                # the motor beyond overspeed and faster than at the stop: no brake acts (the
                # load drives it; a stop tripped by overspeed slows down from there)
                self._decide("brake_failed", t, f"overspeed after the stop: motor at "
                             f"{rpm:.1f} rpm")
            return
        if self._stop_requested:
            self._trip("stop requested", t)
        elif abs(rpm) > self.p["overspeed_rpm"]:
            self._trip(f"overspeed: motor at {rpm:.1f} rpm", t)
        elif self._last_drum_ns >= 0 and t - self._last_drum_ns > \
                self.p["encoder_timeout_s"] * 1e9 + 1:
            self._trip(f"drum encoder lost: no reading since {self._last_drum_ns} ns", t)

    def _on_drum(self, msg: JointState) -> None:
        t = stamp_ns(msg)
        self._last_drum_ns = t
        angle, speed = msg.position[0], msg.velocity[0]
        if angle != self._drum_angle or self._drum_moved_ns < 0:
            self._drum_angle, self._drum_moved_ns = angle, t
        if not self.tripped_by:
            expected = abs(self._motor_speed) / self.p["gear_ratio"]
            if (expected > self.p["encoder_mismatch_rad_s"]
                    and t - self._drum_moved_ns >= self.p["mismatch_s"] * 1e9):
                self._trip(f"drum encoder stuck: angle {angle:.5f} rad since "
                           f"{self._drum_moved_ns} ns while the motor turns the drum at "
                           f"{expected:.3f} rad/s", t)
            return
        if self.verdict == "held" or self.drive_held_ns >= 0:
            return
        if self._stop_angle is None:
            self._stop_angle = angle
        self.distance_m = abs(angle - self._stop_angle) * self.r
        if abs(speed) < self.p["standstill_rad_s"]:
            if self._still_since < 0:
                self._still_since = t
            if t - self._still_since >= self.p["standstill_s"] * 1e9:
                if self.verdict == "brake_failed":   # the drive took over and holds it
                    self.drive_held_ns = t
                    self.get_logger().info(f"the drive holds the load: hook travel "
                                           f"{self.distance_m:.3f} m after the stop")
                else:
                    self._decide("held", t)
                return
        else:
            self._still_since = -1
        if self.verdict:
            return
        if self.distance_m > self.p["distance_budget_m"]:
            self._decide("brake_failed", t)
        elif t - self.stop_ns > self.p["time_budget_s"] * 1e9:
            self._decide("brake_failed", t, f"not held {self.p['time_budget_s']:g} s after "
                         "the stop")

    # ------------------------------------------------------------------ outputs
    def _trip(self, why: str, t: int) -> None:
        self.tripped_by, self.stop_ns = why, t
        self._stop_rpm = abs(self._motor_speed) * 60.0 / (2.0 * math.pi)
        self._stop.publish(Bool(data=True))
        self.get_logger().warning(f"emergency stop: {why}")

    def _decide(self, verdict: str, t: int, reason: str = "") -> None:
        self.verdict, self.verdict_ns = verdict, t
        self.verdict_reason = reason or (f"hook travel {self.distance_m:.3f} m after the stop"
                                         if verdict == "brake_failed" else "drum still")
        if verdict == "brake_failed":
            # second channel: the drive takes over (brake-failure takeover: enabled again
            # after the stop, it holds the load at zero speed with its own torque limit)
            self._still_since = -1
            self._takeover.publish(Bool(data=True))
            self.get_logger().error(f"brake failure ({self.verdict_reason}); the drive takes "
                                    "over")

    def lower_at_creep(self, rpm: float) -> None:
        """After the takeover: lower (rpm < 0) or hoist at creep speed, 0 holds again (the
        drive refuses more than its drive.creep_speed_rpm)."""
        self._speed.publish(Float64(data=float(rpm)))


def main() -> int:
    rclpy.init()
    node = BrakeMonitor()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
