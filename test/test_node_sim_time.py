"""Simulated time: /clock in lockstep and sim mode, pause, reset to 0, replay, determinism.

Each test starts its own node (a ROS domain of its own). Lockstep and sim mode never lose or
skip a sample, so the assertions are equalities, whatever the load of the machine.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from crane_brake_sim.recording import run_metadata as run_meta
from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing import CraneSim
from crane_brake_sim.testing.harness import (NS, header_stamp_ns, matched_peer, reserve_domain,
                                             running_node)

RATE_HZ = 1000.0
PERIOD_NS = int(1e9 / RATE_HZ)
PARAMS = {"rope_length_m": 30.0}
WAIT_S = 120.0


def _telemetry_bytes(path) -> dict[str, list[bytes]]:
    from mcap.reader import make_reader

    out: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append(bytes(msg.data))
    return out


def _controller_script(sim: CraneSim) -> None:
    """A fixed test: 0.3 s of hoisting, the stop, held, 0.1 s more."""
    sim.run_for(0.3)
    sim.stop()
    assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    sim.run_for(0.1)


def test_lockstep_clock_pause_reset_and_replay(tmp_path):
    with CraneSim(tmp_path / "a", PARAMS, step_s=0.005) as sim:
        peer = sim.peer
        sim.step()
        peer.wait_until(lambda: peer.clock_ns == 5_000_000, WAIT_S, "/clock at the step")
        assert sim.step(3) == pytest.approx(0.02)
        peer.wait_until(lambda: peer.clock_ns == 20_000_000, WAIT_S, "/clock at the step")
        res = peer.call(__import__("std_srvs.srv", fromlist=["SetBool"]).SetBool,
                        f"{NS}/pause")
        assert not res.success and "lockstep" in res.message
        # the step length is live
        r = peer.set_parameter("lockstep_step_s", 0.001)
        assert r.successful and "lockstep_step_s" in r.reason
        assert sim.step() == pytest.approx(0.021)
        _controller_script(sim)
        first = sim.status()["real-time"]["mcap_file"]
        sim.reset()
        peer.wait_until(lambda: peer.clock_ns == 0, WAIT_S, "/clock back at 0 on reset")
        sim.step()
        assert sim.status()["real-time"]["run"] == "2"
    meta = run_meta.read_run_metadata(first)
    assert meta.run_extra["clock_mode"] == "lockstep"
    assert meta.stop_time_s == pytest.approx(0.321, abs=1e-12)  # 0.021 + run_for(0.3)
    # simulate --from reproduces the lockstep run to rounding (1e-13 of the torques: the
    # node computed it in chunks, the replay in one go)
    res = subprocess.run([sys.executable, "-m", "crane_brake_sim.cli", "simulate", "--from",
                          first, "--tolerance-torque", "1e-7", "--tolerance-force", "1e-6",
                          "--tolerance-moment", "1e-5"], capture_output=True, text=True,
                         timeout=WAIT_S)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "reproduced within the tolerance" in res.stdout


def test_the_same_controller_script_twice_gives_the_same_bytes(tmp_path):
    files, outcomes = [], []
    for name in ("first", "second"):
        with CraneSim(tmp_path / name, PARAMS) as sim:
            _controller_script(sim)
            files.append(sim.status()["real-time"]["mcap_file"])
            outcomes.append(sim.outcome())
            outcomes[-1].mcap_path = ""
    assert outcomes[0] == outcomes[1], "braking summary differs"
    assert outcomes[0].held
    a, b = (_telemetry_bytes(f) for f in files)
    for topic in M.TELEMETRY_TOPICS:
        assert a[f"{NS}/{topic}"] == b[f"{NS}/{topic}"], topic
    assert len(a[f"{NS}/rope_force"]) > 700


def test_sim_mode_as_fast_as_possible_pause_and_every_sample(tmp_path):
    from std_srvs.srv import SetBool

    domain = reserve_domain()
    try:
        with running_node(tmp_path, domain.domain_id,
                          {**PARAMS, "clock_mode": "sim", "real_time_factor": 0.0}) as node:
            with matched_peer(node) as peer:
                res = peer.call(SetBool, f"{NS}/pause", SetBool.Request(data=True))
                assert res.success and "paused at simulated t =" in res.message
                again = peer.call(SetBool, f"{NS}/pause", SetBool.Request(data=True))
                assert again.message == res.message, "simulated time moved while paused"
                assert not peer.trigger("step").success  # lockstep only
                r = peer.set_parameter("real_time_factor", 0.0)
                assert r.successful
                peer.call(SetBool, f"{NS}/pause", SetBool.Request(data=False))
                res = peer.trigger("trigger_emergency_stop", timeout=WAIT_S)
                assert res.success and "applied at t =" in res.message, res.message
                peer.wait_status(lambda s: s["mechanism"].get("phase") == "held", WAIT_S,
                                 "held")
                peer.wait_until(lambda: min(peer.last_stamp.values()) > 3e9, WAIT_S,
                                "3 s of simulated time received")
                received = {t: [header_stamp_ns(b) for _, b in peer.raw[t]]
                            for t in M.TELEMETRY_TOPICS}
            rc = node.stop()
        assert rc == 0, node.log()
    finally:
        domain.release()
    path = node.mcap_files()[0]
    recorded = _telemetry_bytes(path)
    assert run_meta.read_run_metadata(path).run_extra["clock_mode"] == "sim"
    for topic in M.TELEMETRY_TOPICS:
        stamps = np.array(received[topic], dtype=np.int64)
        # every sample from the first this reader got, once, in order: none skipped, none
        # lost (the node publishes from t = 0 at once; on a loaded machine the peer may match
        # only seconds of simulated time later, and a volatile writer keeps nothing for it)
        k0 = int(stamps[0] // PERIOD_NS)
        assert np.array_equal(stamps, (k0 + np.arange(len(stamps))) * PERIOD_NS), topic
        assert stamps[-1] > 3e9
        in_file = [header_stamp_ns(b) for b in recorded[f"{NS}/{topic}"]]
        # ... and the file has every sample from t = 0
        assert np.array_equal(in_file, np.arange(len(in_file)) * PERIOD_NS), topic
        assert in_file[k0:k0 + len(stamps)] == list(stamps)
