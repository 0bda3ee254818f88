"""Wall mode: the loop is woken for a command. The first command to an output in a sample
period acts when it comes (the model advanced to its instant, then applied); a later one in
the same period is held to the model's advance, and of those only the last acts (issue 25:
about two changes per output and sample). Checked against the loop taking every command
at the tick: the same samples, the same records, byte for byte (the model is not advanced to
a held command, which may yet be coalesced: it breaks its motion only where something acts).
The clock is a counter the test sets (no timing)."""
from __future__ import annotations

import logging
import threading

import pytest

from crane_brake_sim.model.actions import BrakeRelease, SpeedCommand
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.recording.cdr import SampleEncoder
from crane_brake_sim.runtime.clock import Tick, WallClock
from crane_brake_sim.runtime.commands import ApplyAction, CommandQueue, EmergencyStop
from crane_brake_sim.runtime.loop import SimulationLoop
from crane_brake_sim.runtime.run import prepare_run

RATE_HZ = 1000.0
P = 1_000_000                      # the sample period, ns
ORIGIN = 10**15                    # the run's origin on the test's node clock


class _Sink:
    """What the loop publishes, kept."""

    sample_topic_names = [f"topic{i}" for i in range(32)]
    status_topic_name = actions_topic_name = stop_topic_name = "x"

    def __init__(self):
        self.samples, self.actions = [], []

    def publish_sample(self, datas):
        self.samples.append(tuple(datas))

    def publish_action(self, data):
        self.actions.append(data)

    def publish_status(self, *args):
        return b""

    def publish_clock(self, ns):
        pass


def _encoder(config, sim_cls):
    tel = sim_cls(config, sample_rate_hz=config.publish_rate_hz,
                  start_time_s=0.0).advance_to(5.5 / config.publish_rate_hz)
    return SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)


class _Loop:
    """A SimulationLoop in wall mode on a clock the test reads out; ``early``: the loop
    woken for each command when it comes, else the commands taken with the next tick."""

    def __init__(self, early: bool):
        self.t_ns = ORIGIN
        self.clock = WallClock(P, read_ns=lambda: self.t_ns)
        self.queue = CommandQueue(self.clock)
        self.sink = _Sink()
        self.loop = SimulationLoop(clock=self.clock, queue=self.queue, sink=self.sink,
                                   log=logging.getLogger("test_early"),
                                   start_recording=lambda run: None,
                                   runtime_status=lambda *a: {}, on_fatal=pytest.fail,
                                   use_lookahead=False)
        config = load_config(overrides={"publish_rate_hz": RATE_HZ})
        self.loop._begin(prepare_run(config, 1, _encoder))
        assert self.loop.run.origin_ns == ORIGIN

    def advance(self, k: int) -> None:
        """The tick at sample k (a little after it), with the commands given."""
        self.t_ns = ORIGIN + k * P + 20_000
        self.loop._tick(Tick(self.t_ns, []))

    def command(self, at_ns: int, action=None, tick: bool = True, stop: bool = False):
        cmd = EmergencyStop(source="test") if stop else ApplyAction(action=action,
                                                                    source="modbus")
        cmd.t_ns = ORIGIN + at_ns
        cmd.done = threading.Event()
        if tick:     # the loop woken for it (wall mode): a tick that does not advance
            self.loop._tick(Tick(cmd.t_ns, [cmd], advanced=False))
        return cmd

    def tick_with(self, k: int, cmds) -> None:
        self.t_ns = ORIGIN + k * P + 20_000
        self.loop._tick(Tick(self.t_ns, list(cmds)))


def _pair(script):
    """Run ``script`` on a loop woken for each command and on one that takes them at the
    tick."""
    out = []
    for early in (True, False):
        b = _Loop(early)
        script(b, early)
        for k in range(8, 40):
            b.advance(k)
        out.append(b)
    return out


def _same(a: _Loop, b: _Loop) -> None:
    assert len(a.sink.samples) == len(b.sink.samples) > 30
    assert a.sink.samples == b.sink.samples          # the model's samples, byte for byte
    assert a.sink.actions == b.sink.actions          # applied_actions, coalesced included
    assert a.loop.run.actions == b.loop.run.actions


def test_a_command_acts_when_it_comes():
    seen = {}

    def script(b, early):
        for k in range(1, 6):
            b.advance(k)
        cmd = b.command(5 * P + 300_000, SpeedCommand(700.0), tick=early)
        seen[early] = (cmd.done.is_set(), cmd.applied_mono_ns > 0, b.loop.run.sim.time_s)
        b.tick_with(6, [] if early else [cmd])
        assert cmd.done.is_set() and cmd.ok and cmd.applied_mono_ns > 0
        assert b.loop.run.actions[-1]["t_s"] == pytest.approx(0.0053, abs=1e-12)
    a, b = _pair(script)
    assert seen[True] == (True, True, pytest.approx(0.0053, abs=1e-12))   # applied at once
    assert seen[False] == (False, False, pytest.approx(0.005020, abs=1e-12))
    _same(a, b)


def test_later_commands_to_the_output_in_the_sample_wait_and_the_last_of_them_acts():
    """Speed 700 at 5.3 ms acts at once, brake4 dropped at 5.5 ms acts at once (another
    output), speed 650 at 5.7 ms waits and is coalesced by speed 600 at 5.8 ms, which acts at
    the advance."""
    def script(b, early):
        for k in range(1, 6):
            b.advance(k)
        cmds = [b.command(5 * P + 300_000, SpeedCommand(700.0), tick=early),
                b.command(5 * P + 500_000, BrakeRelease("brake4", False), tick=early),
                b.command(5 * P + 700_000, SpeedCommand(650.0), tick=early),
                b.command(5 * P + 800_000, SpeedCommand(600.0), tick=early)]
        if early:
            assert [c.done.is_set() for c in cmds] == [True, True, True, False]
            assert b.loop.run.sim.time_s == pytest.approx(0.0055, abs=1e-12)
        b.tick_with(6, [] if early else cmds)
        acts = b.loop.run.actions
        assert [a.get("rpm", a.get("released")) for a in acts] == [700.0, False, 600.0]
        assert [a["t_s"] for a in acts] == pytest.approx([0.0053, 0.0055, 0.0058], abs=1e-12)
        assert b.loop.run.stats.coalesced_commands == 1
    _same(*_pair(script))


def test_while_a_command_waits_every_command_to_an_output_waits_behind_it():
    """Speed 700 at 5.2 ms acts at once, speed 650 at 5.4 ms waits, brake4 dropped at
    5.6 ms (another output, nothing acted on it yet) waits too: the commands act in the
    order they came, the model never past a waiting one."""
    def script(b, early):
        for k in range(1, 6):
            b.advance(k)
        cmds = [b.command(5 * P + 200_000, SpeedCommand(700.0), tick=early),
                b.command(5 * P + 400_000, SpeedCommand(650.0), tick=early),
                b.command(5 * P + 600_000, BrakeRelease("brake4", False), tick=early)]
        if early:
            assert [c.done.is_set() for c in cmds] == [True, False, False]
            assert b.loop.run.sim.time_s == pytest.approx(0.0052, abs=1e-12)
        b.tick_with(6, [] if early else cmds)
        acts = b.loop.run.actions
        assert [a.get("rpm", a.get("released")) for a in acts] == [700.0, 650.0, False]
        assert [a["t_s"] for a in acts] == pytest.approx([0.0052, 0.0054, 0.0056], abs=1e-12)
        assert b.loop.run.stats.coalesced_commands == 0
    _same(*_pair(script))


def test_a_stop_between_applies_the_held_command_first():
    """Speed 700 at 5.2 ms, a stop at 5.4 ms, speed 650 at 5.6 ms: the first acts before
    the stop, the second after it (commands act in the order they came); none is
    coalesced."""
    def script(b, early):
        for k in range(1, 6):
            b.advance(k)
        cmds = [b.command(5 * P + 200_000, SpeedCommand(700.0), tick=early),
                b.command(5 * P + 400_000, stop=True, tick=early),
                b.command(5 * P + 600_000, SpeedCommand(650.0), tick=early)]
        b.tick_with(6, [] if early else cmds)
        assert b.loop.run.stats.coalesced_commands == 0
        assert b.loop.run.stop["source"] == "test"
    _same(*_pair(script))


def test_commands_in_different_samples_each_act():
    def script(b, early):
        for k in range(1, 6):
            b.advance(k)
        first = b.command(5 * P + 900_000, SpeedCommand(700.0), tick=early)
        b.tick_with(6, [] if early else [first])
        second = b.command(6 * P + 100_000, SpeedCommand(650.0), tick=early)
        b.tick_with(7, [] if early else [second])
        assert [a["rpm"] for a in b.loop.run.actions] == [700.0, 650.0]
    _same(*_pair(script))


def test_after_the_stop_commands_to_an_output_wait_for_the_period_and_the_last_acts():
    """After the stop an action re-computes the run's future from its instant: the commands
    to one output wait for the end of their sample period and only the last of them acts
    (one change per output and sample)."""
    def script(b, early):
        for k in range(1, 6):
            b.advance(k)
        b.command(5 * P + 100_000, stop=True, tick=True)
        b.tick_with(6, [])
        cmds = [b.command(6 * P + 300_000, BrakeRelease("brake4", False), tick=early),
                b.command(6 * P + 700_000, BrakeRelease("brake4", True), tick=early)]
        if early:
            assert [c.done.is_set() for c in cmds] == [True, False]   # coalesced; held
        b.tick_with(7, [] if early else cmds)
        acts = [a for a in b.loop.run.actions if a.get("type") == "BrakeRelease"]
        assert [(a["released"], a["t_s"]) for a in acts] == [(True, pytest.approx(0.0067))]
        assert b.loop.run.stats.coalesced_commands == 1
    _same(*_pair(script))
