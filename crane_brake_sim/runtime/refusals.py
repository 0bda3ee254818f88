"""Commands that cannot act: why, before the model is asked (no ROS).

A command that would change nothing is refused with its reason and counted as refused (status
``refused_actions``, ``last_refused``; the run record's ``refused``), never listed as applied
(``applied_actions`` lists what acted on the crane):

* a speed command after a stop: the drive takes no set-point after the emergency stop (or a
  limit switch stop) until a reset, or until a drive takeover (``DriveTakeover``), and then
  none beyond ``drive.creep_speed_rpm``;
* a drive takeover before the stop (the drive is on), or a second one;
* a speed command equal to the set-point in force;
* a brake release output switched to the state it is in (lifting a lifted brake, dropping a
  dropped one).

Brake and sensor faults are never refused here: they change the crane's condition.
:class:`CommandState` keeps what a refusal needs: the drive's set-point and each brake's
release output, as the applied commands and the stop left them.
"""
from __future__ import annotations

from crane_brake_sim.model.actions import BrakeRelease, DriveTakeover, SpeedCommand


class CommandState:
    """The drive's set-point and the brakes' release outputs of one run."""

    def __init__(self, config):
        self.setpoint_rpm = float(config.motor_speed_rpm)
        self.released = {b.name: True for b in config.brakes}   # running: every brake lifted
        self.stop_category = _stop_category(config)
        self.stopped_at_s: float | None = None
        self.stop_source = ""
        self.taken_over = False       # a DriveTakeover acted (the drive takes creep commands)
        self.creep_speed_rpm = _creep_speed(config)

    def on_stop(self, t_s: float, source: str) -> None:
        """The stop (or a limit switch): category 0 drops every brake at once."""
        if self.stopped_at_s is None:
            self.stopped_at_s, self.stop_source = float(t_s), source
            if self.stop_category == 0:
                self.released = {name: False for name in self.released}

    def on_brakes_dropped(self) -> None:
        """Category 1: the drive dropped the brakes when it had slowed down."""
        self.released = {name: False for name in self.released}

    def refusal(self, action) -> str:
        """Why ``action`` cannot act now ("" if it can)."""
        if isinstance(action, DriveTakeover):
            if self.taken_over:
                return "repeat: the drive has taken over already"
            if self.stopped_at_s is None:
                return "the drive is on (running): a takeover acts after a stop"
        elif isinstance(action, SpeedCommand):
            if self.stopped_at_s is not None and not self.taken_over:
                return (f"the drive takes no speed command after the category "
                        f"{self.stop_category} stop ({self.stop_source or 'stop'} at t = "
                        f"{self.stopped_at_s:.6f} s) until a reset or a drive takeover")
            if self.taken_over and abs(float(action.rpm)) > self.creep_speed_rpm:
                return (f"{float(action.rpm):g} rpm is beyond the takeover's creep speed "
                        f"(drive.creep_speed_rpm = {self.creep_speed_rpm:g})")
            if float(action.rpm) == self.setpoint_rpm:
                return f"unchanged: the set-point is {self.setpoint_rpm:g} rpm already"
        elif isinstance(action, BrakeRelease):
            state = self.released.get(action.brake)
            if state is not None and state == bool(action.released):
                return (f"unchanged: brake {action.brake} is "
                        f"{'lifted (released)' if state else 'dropped'} already")
        return ""

    def on_applied(self, action) -> None:
        if isinstance(action, DriveTakeover):
            self.taken_over, self.setpoint_rpm = True, 0.0   # it holds zero speed
        elif isinstance(action, SpeedCommand):
            self.setpoint_rpm = float(action.rpm)
        elif isinstance(action, BrakeRelease) and action.brake in self.released:
            self.released[action.brake] = bool(action.released)


def _stop_category(config) -> int:
    from crane_brake_sim.model.parameters import stop_category

    return int(stop_category(config))


def _creep_speed(config) -> float:
    from crane_brake_sim.model.parameters import drive_settings

    return float(drive_settings(config).creep_speed_rpm)
