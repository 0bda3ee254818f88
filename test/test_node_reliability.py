"""brake_sim_node under concurrency, floods and a recording that cannot be written.

Every probe has a bounded time and asserts what must hold whatever the load: lockstep makes the
counts exact. Covered (issue 10): ``--help`` prints the usage and starts nothing; 50
simultaneous service calls are all answered; a flood of emergency stops is counted on status
and throttled in the log, and adds no status messages; a ``record_dir`` that cannot be written
is an ERROR on status and in the reset reply, every run, while telemetry continues.
"""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing import CraneSim
from crane_brake_sim.testing.sim import module_fixtures
from crane_brake_sim.testing.harness import NS, Peer

WAIT_S = 120.0


def test_help_prints_the_usage_and_starts_nothing(tmp_path):
    res = subprocess.run([sys.executable, "-m", "crane_brake_sim.ros.node", "--help"],
                         capture_output=True, text=True, timeout=WAIT_S, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    for word in ("clock_mode", "emergency_stop", "trigger_emergency_stop", "step", "pause",
                 "record_dir", "motor_speed_rpm", "runNNN.mcap"):
        assert word in res.stdout, word
    assert list(tmp_path.iterdir()) == []   # no run, no recording


sim, _node, _peer = module_fixtures("node_reliability", {"rope_length_m": 30.0},
                                   first_step=True)


def _concurrent(domain_id: int, n: int, service: str, before=None) -> list:
    """``n`` clients, spread over 5 rclpy nodes, call ``service`` at once.

    Each client first makes one call on its own and waits for the answer: a DDS service
    answer is lost if the server has not yet discovered the client's reply reader (on a busy
    machine discovery takes seconds), and that is not what is tested here. ``before()`` runs
    between the warm-up and the simultaneous calls."""
    from std_srvs.srv import Trigger

    peers = [Peer(domain_id, f"caller_{i}", keep=False) for i in range(5)]
    try:
        clients = [peers[i % 5].client(Trigger, f"{NS}/{service}") for i in range(n)]
        end = time.monotonic() + WAIT_S
        while not all(c.service_is_ready() for c in clients):
            assert time.monotonic() < end, "service not discovered"
            time.sleep(0.02)
        for c in clients:
            _answers([c.call_async(Trigger.Request())], retry=c)
        if before is not None:
            before()
        return _answers([c.call_async(Trigger.Request()) for c in clients])
    finally:
        for p in peers:
            p.close()


def _answers(futures, retry=None) -> list:
    done = threading.Semaphore(0)
    for f in futures:
        f.add_done_callback(lambda _: done.release())
    for _ in futures:
        if not done.acquire(timeout=WAIT_S / 4 if retry is not None else WAIT_S):
            if retry is None:
                raise AssertionError("a call was never answered")
            # warm-up: discovery not done yet, call again
            from std_srvs.srv import Trigger

            return _answers([retry.call_async(Trigger.Request())])
    return [f.result() for f in futures]


def test_fifty_simultaneous_stops_are_all_answered(sim):
    def new_run():
        sim.reset()
        sim.step()
    replies = _concurrent(sim.domain_id, 50, "trigger_emergency_stop", before=new_run)
    assert all(r.success for r in replies)
    assert sum("applied at t =" in r.message for r in replies) == 1
    assert sum("changed nothing" in r.message for r in replies) == 49
    sim.step()
    rt = sim.status()["real-time"]
    assert rt["stop_requests"] == "50" and rt["repeated_stops"] == "49"


def test_fifty_simultaneous_resets_are_all_answered(sim):
    first = int(sim.status()["real-time"]["run"]) + 1 + 50   # after the 50 warm-up resets
    replies = _concurrent(sim.domain_id, 50, "reset")
    assert all(r.success for r in replies), [r.message for r in replies if not r.success]
    runs = sorted(int(r.message.split()[1]) for r in replies)
    assert runs == list(range(first, first + 50))   # each started its own run, none lost
    sim.reset_client_view()
    sim.step()
    assert sim.status()["real-time"]["run"] == str(first + 49)


def test_a_stop_flood_is_counted_not_logged_or_published_each(sim):
    from std_msgs.msg import Bool

    from crane_brake_sim.ros.topics import STOP_QOS
    from crane_brake_sim.testing.sim import publish_and_wait_acked

    if sim.status()["mechanism"]["phase"] == "running":
        sim.stop()
    assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    sim.run_for(0.5)
    pub = sim.peer.node.create_publisher(Bool, f"{NS}/{M.EMERGENCY_STOP_TOPIC}", STOP_QOS)
    sim.peer.wait_until(lambda: pub.get_subscription_count() >= 1, WAIT_S, "the subscription")
    before = int(sim.status()["real-time"]["repeated_stops"])
    for _ in range(500):
        pub.publish(Bool(data=True))
    publish_and_wait_acked(pub, True)
    n_status = len(sim.peer.status_stamps)
    sim.run_for(1.0)
    rt = sim.status()["real-time"]
    # (the stop subscription keeps the last 10: a flood may lose repeats, harmless, as one
    # stop is all it takes; those that came in are counted)
    assert before < int(rt["repeated_stops"]) <= before + 501
    # 1 s at status_rate_hz 10: ten periodic status messages, none for the flood
    assert len(sim.peer.status_stamps) - n_status == 10
    log = sim.node.log()
    assert log.count("changed nothing") <= 5, "repeated stops are logged once a second at most"


def test_unwritable_record_dir_is_an_error_every_run(sim, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    r = sim.set_parameters({"record_dir": str(blocker / "runs")})
    assert r.successful
    for _ in range(2):                    # every run, until it works again
        res = sim.peer.trigger("reset", timeout=WAIT_S)
        assert not res.success and "recording failed" in res.message, res.message
        assert "run " in res.message and "started" in res.message  # the run did start
        sim.reset_client_view()
        sim.step(101)                     # telemetry continues; a status comes with it
        rt = sim.status()["real-time"]
        assert rt["_level"] == "2" and "recording failed" in rt["_message"], rt
        assert rt["mcap_file"] == ""
    r = sim.set_parameters({"record_dir": str(tmp_path / "ok")})
    res = sim.peer.trigger("reset", timeout=WAIT_S)
    assert res.success, res.message
    sim.reset_client_view()
    sim.step(101)
    rt = sim.status()["real-time"]
    assert rt["_level"] == "0" and rt["mcap_file"].startswith(str(tmp_path / "ok"))


def _file_contents(path):
    from mcap.reader import make_reader

    stamps: dict[str, list[int]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            stamps.setdefault(ch.topic, []).append(msg.log_time)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return summary, stamps, meta


def test_recordings_split_by_duration_and_size_each_file_complete(tmp_path):
    from crane_brake_sim.recording import run_metadata as run_meta

    with CraneSim(tmp_path / "split", {"rope_length_m": 30.0,
                                       "record_max_duration_s": 0.5}) as sim:
        sim.run_for(0.3)
        sim.stop()
        sim.run_for(1.0)                   # 1.3 s: three files of at most 0.5 s
        end_s = sim.time_s
        r = sim.set_parameters({"record_max_duration_s": 0.0, "record_max_size_mb": 0.15})
        assert r.successful
        sim.reset()
        sim.run_for(3.0)
    files = sorted(p for p in sim.mcap_files)
    run1 = [p for p in files if "_run001" in p.name]
    run2 = [p for p in files if "_run002" in p.name]
    assert [p.name.split("_run001")[1] for p in run1] == [".mcap", "_1.mcap", "_2.mcap"]
    assert len(run2) >= 2
    for part, paths, total_s in ((1, run1, end_s), (2, run2, 3.0)):
        joined: dict[str, list[int]] = {}
        for i, path in enumerate(sorted(paths, key=lambda p: (len(p.name), p.name))):
            summary, stamps, meta = _file_contents(path)
            assert summary is not None and summary.statistics.message_count > 0, path
            assert run_meta.PARAMETERS_RECORD in meta and "braking_summary" in meta, path
            assert meta[run_meta.RUN_RECORD]["file_index"] == str(i)
            for topic in M.TELEMETRY_TOPICS:
                joined.setdefault(topic, []).extend(stamps[f"{NS}/{topic}"])
            if part == 1:
                span = (max(stamps[f"{NS}/rope_force"]) - min(stamps[f"{NS}/rope_force"]))
                assert span <= 0.5e9
        expected = list(range(0, int(round(total_s * 1000)) * 1_000_000 + 1, 1_000_000))
        for topic in M.TELEMETRY_TOPICS:   # every sample once, across the files, none torn
            assert joined[topic] == expected, (part, topic)
    assert run_meta.read_run_metadata(run1[-1]).stop_time_s == 0.3  # the stop in each file


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_signalled_node_leaves_a_readable_file(tmp_path, sig):
    """SIGTERM: the file is finished, every sample on all topics or none. kill -9: the file
    is readable up to its last flushed chunk (about a second), by the package's reader."""
    import signal as signals

    from crane_brake_sim.recording.mcap_reader import read_run
    from crane_brake_sim.testing.harness import matched_peer, reserve_domain, running_node

    domain = reserve_domain()
    try:
        with running_node(tmp_path, domain.domain_id, {"rope_length_m": 30.0}) as node:
            with matched_peer(node) as peer:
                peer.wait_until(lambda: peer.count("rope_force") > 1500, WAIT_S,
                                "1.5 s of telemetry")
            rc = node.stop(getattr(signals, sig))
    finally:
        domain.release()
    path = node.mcap_files()[0]
    rec = read_run(path, with_status=False)
    assert len(rec) > 500
    if sig == "SIGTERM":
        assert rc == 0, node.log()
        _, stamps, meta = _file_contents(path)
        counts = {t: len(stamps[f"{NS}/{t}"]) for t in M.TELEMETRY_TOPICS}
        assert len(set(counts.values())) == 1, f"a torn last sample: {counts}"
        assert meta["crane_brake_sim.run"]["finished_by"] == "shutdown"
    else:
        assert rc == -9


_SIGTERM_SCRIPT = """
import os, signal, threading, time
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions, get_current_signal_handlers_options
from crane_brake_sim.ros.node import install_signal_handlers

install_signal_handlers()          # as main() does, before rclpy.init
rclpy.init()
assert get_current_signal_handlers_options() == SignalHandlerOptions.ALL
executor = SingleThreadedExecutor()
try:
    threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGTERM)).start()
    executor.spin()
    print("spin returned")
except KeyboardInterrupt:
    print("KeyboardInterrupt")
finally:
    while rclpy.ok():   # rclpy's handler thread shuts the context down too: let it, first
        time.sleep(0.01)
    executor.shutdown()
    rclpy.try_shutdown()
"""


def test_sigterm_ends_the_spin_by_keyboard_interrupt_whatever_rclpy_does_first():
    """rclpy's SIGTERM handler wakes the executor and then, from another thread, shuts the
    context down; an executor that wakes before the shutdown finds the context up and waits
    again, with no timeout, for ever (a node under load that did not exit on SIGTERM). The
    node's handler makes SIGTERM a KeyboardInterrupt in the main thread, as SIGINT is: the
    spin ends by it whenever the signal comes, whichever of the two rclpy does first (the
    context shutdown alone ends it without KeyboardInterrupt)."""
    from crane_brake_sim.testing.harness import reserve_domain, ros_env

    domain = reserve_domain()
    try:
        res = subprocess.run([sys.executable, "-c", _SIGTERM_SCRIPT], capture_output=True,
                             text=True, timeout=WAIT_S, env=ros_env(domain.domain_id))
    finally:
        domain.release()
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["KeyboardInterrupt"], (res.stdout, res.stderr)


def test_a_signal_while_the_sim_clock_publishes_flat_out_is_a_clean_shutdown(tmp_path):
    """In sim mode at factor 0 the simulation thread publishes all the time, so a SIGINT
    shuts the context down under its publishes: that is the shutdown (exit 0), not a fatal
    error, and a lossless publish does not retry forever on a dead context."""
    from crane_brake_sim.testing.harness import NodeProcess, reserve_domain

    for attempt in range(3):   # the window is narrow: several tries
        domain = reserve_domain()
        node = NodeProcess(tmp_path / f"n{attempt}", domain.domain_id,
                           {"clock_mode": "sim", "real_time_factor": 0.0, "record": False})
        try:
            deadline = time.monotonic() + WAIT_S
            while "brake_sim_node up" not in node.log():
                assert time.monotonic() < deadline and node.proc.poll() is None, node.log()
                time.sleep(0.05)
            time.sleep(0.3)
            rc = node.stop()
        finally:
            node.stop()
            domain.release()
        log = node.log()
        assert rc == 0, log
        assert "simulation thread failed" not in log, log
