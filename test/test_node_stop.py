"""brake_sim_node end to end: emergency stop by topic and by service, reset, MCAP read-back.

The node runs in lockstep as a subprocess on a ROS domain of its own (discovery on localhost
only), so no sample may be missing whatever the load of the machine: the assertions are
equalities. The peers are real rclpy participants: this test process (the
:class:`~crane_brake_sim.testing.CraneSim` client: raw subscriptions to every telemetry topic,
the status, the services) and, for the topic stop, a separate safety-controller process
(test/ros_peers/stop_publisher.py). One node serves the whole module:

run 1  running -> emergency stop by topic -> braking -> held; torques equal the batch model's
       for the same stop instant; a repeated stop by service changes nothing and says so
reset  run 2 starts from steady motion; run 1's MCAP file is finished
run 2  emergency stop by service -> held; torques equal the batch model's
MCAP   run 1's file read back with the independent reader (mcap + mcap-ros2-support) decodes
       every message and holds byte for byte what the peer received; SIGINT finishes run 2's
"""
from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import numpy as np
import pytest

from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.recording import run_metadata as RM
from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.sim import module_fixtures
from crane_brake_sim.testing.harness import NS, Peer, run_peer_script

STOP_PUBLISHER = Path(__file__).resolve().parent / "ros_peers" / "stop_publisher.py"
ROPE_LENGTH_M = 30.0  # far from both limit switches: only our stops stop the crane
RATE_HZ = 1000.0
STOP_1_S = 0.3        # run 1 stops here (topic), run 2 at STOP_2_S (service)
STOP_2_S = 0.45


sim, node, peer = module_fixtures("node_stop", {"rope_length_m": ROPE_LENGTH_M})


@pytest.fixture(scope="module")
def state():
    return {}


def run_config():
    return load_config(overrides={"rope_length_m": ROPE_LENGTH_M, "publish_rate_hz": RATE_HZ})


def batch(stop_time_s: float, t_end_s: float):
    from crane_brake_sim.numerics.batch import simulate

    cfg = run_config().with_overrides({"simulation.pre_stop_s": 0.0})
    res = simulate(cfg, duration_s=t_end_s - stop_time_s + 0.01, sample_rate_hz=RATE_HZ,
                   stop_time_s=stop_time_s)
    return res.telemetry


def received_samples(peer: Peer, topic: str, origin_ns: int, end_ns: int | None = None):
    """{sample index k: decoded message} of one run (stamps origin + k ms); the stamps, in the
    order received, are strictly increasing (each sample once, time never going back)."""
    out = {}
    period_ns = int(1e9 / RATE_HZ)
    last_ns = None
    for _, msg in peer.decoded(topic):
        ns = M.stamp_ns(msg.header.stamp)
        if ns < origin_ns or (end_ns is not None and ns >= end_ns):
            continue
        k, rem = divmod(ns - origin_ns, period_ns)
        assert rem == 0, f"{topic}: stamp {ns} is not on the run's sample grid"
        assert last_ns is None or ns > last_ns, (
            f"{topic}: sample {k} received after the one stamped {last_ns} "
            f"({'again' if int(k) in out else 'out of order'})")
        last_ns = ns
        out[int(k)] = msg
    return out


def compare_with_batch(peer: Peer, origin_ns: int, stop_s: float, end_s: float):
    """Every sample of the run from 0 to ``end_s`` was received, once, equal to the batch
    model's for the same stop instant."""
    shafts = received_samples(peer, "shaft_torques", origin_ns)
    brakes = received_samples(peer, "brake_torques", origin_ns)
    rope = received_samples(peer, "rope_force", origin_ns)
    k_end = int(round(end_s * RATE_HZ))
    for got in (shafts, brakes, rope):
        assert sorted(got) == list(range(k_end + 1)), "samples missing or extra"
    tel = batch(stop_s, end_s)
    index = {int(round(t * RATE_HZ)): i for i, t in enumerate(tel.time_s)}
    after = [k for k in shafts if k / RATE_HZ > stop_s]
    s_scale = float(np.abs(tel.shaft_torque_Nm).max())
    b_scale = float(np.abs(tel.brake_torque_Nm).max())
    r_scale = float(np.abs(tel.rope_force_N).max())
    worst = 0.0
    for k, msg in shafts.items():
        i = index[k]
        assert list(msg.name) == list(tel.shaft_names)
        got = np.array(msg.effort)
        worst = max(worst, float(np.abs(got - tel.shaft_torque_Nm[i]).max()) / s_scale)
    for k, msg in brakes.items():
        i = index[k]
        assert list(msg.name) == list(tel.brake_names)
        np.testing.assert_allclose(msg.effort, tel.brake_torque_Nm[i], rtol=0,
                                   atol=1e-6 * b_scale)
        np.testing.assert_allclose(msg.velocity, tel.brake_speed_rad_s[i], rtol=1e-6, atol=1e-6)
    for k, msg in rope.items():
        assert msg.wrench.force.z == pytest.approx(tel.rope_force_N[index[k]], abs=1e-6 * r_scale)
    assert worst < 1e-6, f"shaft torques differ from the batch model by {worst:.3g} of the peak"
    # the braking really happened in what was published: torques well above the steady ones
    peak = max(abs(e) for k in after for e in shafts[k].effort)
    assert peak > 1.2 * max(abs(e) for k in shafts if k / RATE_HZ < stop_s
                            for e in shafts[k].effort)
    return tel


# --------------------------------------------------------------------------- run 1

def test_running_telemetry(sim, peer):
    sim.run_for(STOP_1_S)
    st = sim.status()
    assert st["mechanism"]["phase"] == "running"
    assert st["real-time"]["run"] == "1" and st["real-time"]["clock_mode"] == "lockstep"
    assert st["real-time"]["mcap_file"].endswith("_run001.mcap")
    cfg = run_config()
    _, js = peer.decoded("joint_states")[-1]
    names = list(js.name)
    assert names == ["J2", "J3", "J4", "J5", "J6", "hook"]
    motor = js.velocity[0]
    assert motor == pytest.approx(cfg.motor_speed_rpm * 2 * math.pi / 60, rel=1e-6)
    assert js.velocity[-1] > 0  # hoisting: hook moves up
    _, rope = peer.decoded("rope_force")[-1]
    assert rope.header.frame_id == M.FRAME_HOOK
    assert rope.wrench.force.z == pytest.approx(cfg.payload_mass_kg * cfg.gravity_m_s2, rel=1e-6)
    _, gm = peer.decoded("girder_moment")[-1]
    assert gm.header.frame_id == M.FRAME_GIRDER and gm.wrench.torque.x > 0
    _, bt = peer.decoded("brake_torques")[-1]
    assert list(bt.name) == ["brake4", "brake6"] and list(bt.effort) == [0.0, 0.0]


def test_stop_by_topic_runs_through_braking_to_held(sim, peer, node, state):
    st = sim.status()
    origin = int(st["real-time"]["run_origin_ns"])
    assert origin == 0  # simulated time starts at 0
    res = run_peer_script(STOP_PUBLISHER, sim.domain_id, "--topic", f"{NS}/emergency_stop")
    assert res.returncode == 0, res.stdout + res.stderr
    assert json.loads(res.stdout.strip().splitlines()[-1])["acked"] is True
    assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    st = sim.status()
    rt = st["real-time"]
    assert rt["stop.source"] == "topic"
    stop_s = float(rt["stop.model_time_s"])
    # lockstep: applied at the simulated instant it was taken in, the start of the next step
    assert stop_s == STOP_1_S
    assert float(rt["stop.requested_model_time_s"]) == stop_s
    assert int(rt["stop.stamp_ns"]) == int(rt["stop.received_ns"]) == round(stop_s * 1e9)
    assert float(rt["stop.latency_ms"]) >= 0
    phases = peer.phases(run=1)
    assert phases[:3] == ["running", "braking", "held"] and phases[-1] == "held", phases
    mech = st["mechanism"]
    assert 0.2 < float(mech["braking_time_s"]) < 5.0
    assert float(mech["braking_distance_m"]) > 0
    # held: every working brake stuck, its drum at rest, the torque within its capacity
    for name in ("brake4", "brake6"):
        brake = st[f"brake {name}"]
        assert brake["state"] == "stuck", (name, brake)
        assert float(brake["drum_speed_rad_s"]) == 0.0, (name, brake)
        assert 0 < abs(float(brake["torque_Nm"])) <= float(brake["capacity_Nm"]), (name, brake)
    # a little of the holding state, then compare everything with the batch model
    sim.step(200)
    state["run1"] = {"origin": origin, "stop_s": stop_s}
    compare_with_batch(peer, origin, stop_s, sim.time_s)


def test_repeated_stop_is_harmless_and_reported(sim, peer, state):
    before = peer.count("rope_force")
    res = peer.trigger("trigger_emergency_stop")
    assert res.success
    assert "changed nothing" in res.message and "already stopped" in res.message
    # longer than the look-ahead (0.1 s): nothing of run 1 was computed and published again
    sim.step(300)
    st = sim.status()
    assert st["real-time"]["repeated_stops"] == "1"
    assert "changed nothing" in st["real-time"]["last_stop_report"]
    assert float(st["real-time"]["stop.model_time_s"]) == state["run1"]["stop_s"]
    assert st["mechanism"]["phase"] == "held"
    assert peer.count("rope_force") == before + 300
    compare_with_batch(peer, state["run1"]["origin"], state["run1"]["stop_s"], sim.time_s)
    state["run1"]["end_s"] = sim.time_s


# --------------------------------------------------------------------------- reset, run 2

def test_reset_starts_new_run(sim, peer, node, state):
    run1_file = sim.status()["real-time"]["mcap_file"]
    n1 = {t: peer.count(t) for t in M.TELEMETRY_TOPICS}
    state["run1"]["received"] = {t: list(peer.raw[t]) for t in M.TELEMETRY_TOPICS}
    res = sim.reset()
    assert "run 2 started" in res and "run 1 finished" in res
    assert peer.clock_ns <= 0 or peer.wait_until(lambda: peer.clock_ns == 0, 10, "/clock 0")
    sim.step()
    st = sim.status()
    assert st["real-time"]["run"] == "2" and st["mechanism"]["phase"] == "running"
    assert st["real-time"]["mcap_file"].endswith("_run002.mcap")
    assert int(st["real-time"]["run_origin_ns"]) == 0
    state["run1"]["file"] = run1_file
    state["run2"] = {"origin": 0, "first": {t: n1[t] for t in M.TELEMETRY_TOPICS}}
    # run 2 starts again from steady motion: rope force back at m g
    rope = sim.latest("rope_force")
    cfg = run_config()
    assert rope.wrench.force.z == pytest.approx(cfg.payload_mass_kg * cfg.gravity_m_s2, rel=1e-6)


def test_stop_by_service(sim, peer, state):
    sim.run_for(STOP_2_S - sim.time_s)
    res = sim.stop()
    assert "applied at t =" in res and f"{STOP_2_S:.6f}" in res, res
    assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)
    rt = sim.status()["real-time"]
    assert rt["stop.source"] == "service"
    stop_s = float(rt["stop.model_time_s"])
    assert stop_s == STOP_2_S
    assert int(rt["stop.stamp_ns"]) == int(rt["stop.received_ns"])
    sim.step(200)
    state["run2"]["stop_s"] = stop_s
    state["run2"]["end_s"] = sim.time_s
    # run 2's samples only: drop what run 1 left in the peer's store
    run2 = Peer.__new__(Peer)
    run2.raw = {t: peer.raw[t][state["run2"]["first"][t]:] for t in M.TELEMETRY_TOPICS}
    compare_with_batch(run2, 0, stop_s, sim.time_s)
    phases = peer.phases(run=2)  # (held, slipping again, held is the model's)
    assert phases[:3] == ["running", "braking", "held"] and phases[-1] == "held", phases


# --------------------------------------------------------------------------- MCAP

def read_mcap(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        messages = [(ch.topic, sch.name, msg, dec)
                    for sch, ch, msg, dec in reader.iter_decoded_messages(log_time_order=False)]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return header, summary, messages, metadata


def test_run1_mcap_matches_what_the_peer_received(state):
    r1 = state["run1"]
    header, summary, messages, metadata = read_mcap(r1["file"])
    assert header.profile == "ros2"
    assert summary is not None and summary.statistics is not None, "file not finished"
    topics = {f"{NS}/{t}" for t in M.TELEMETRY_TOPICS} | {
        f"{NS}/status", f"{NS}/emergency_stop", f"{NS}/{M.APPLIED_ACTIONS_TOPIC}"}
    assert {ch.topic for ch in summary.channels.values()} == topics
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert "offered_qos_profiles" in ch.metadata
        assert summary.schemas[ch.schema_id].encoding == "ros2msg"
    assert summary.statistics.message_count == len(messages)
    by_topic: dict[str, list] = {}
    for topic, schema, msg, dec in messages:
        assert dec is not None  # every message decodes with the schema in the file
        by_topic.setdefault(topic, []).append((msg, dec))
    period = int(1e9 / RATE_HZ)
    for t in M.TELEMETRY_TOPICS:
        entries = by_topic[f"{NS}/{t}"]
        stamps = []
        for msg, dec in entries:
            ns = M.stamp_ns(dec.header.stamp)
            assert msg.log_time == ns and msg.publish_time == ns
            stamps.append(ns)
        assert stamps[0] == r1["origin"]
        assert np.all(np.diff(stamps) == period), f"{t}: gaps or repeats in the recording"
        # the file holds exactly what the peer received from run 1, byte for byte, in order
        got = [b for _, b in r1["received"][t]]
        assert [bytes(msg.data) for msg, _ in entries] == got, f"{t}: file != received"
    # decoded values are the published ones
    rope = [dec.wrench.force.z for _, dec in by_topic[f"{NS}/rope_force"]]
    assert max(rope) > min(rope) > 0
    stops = by_topic[f"{NS}/emergency_stop"]
    assert len(stops) == 1 and stops[0][1].data is True
    assert stops[0][0].log_time == round(r1["stop_s"] * 1e9)
    assert len(by_topic[f"{NS}/status"]) > 5
    params = json.loads(metadata[RM.PARAMETERS_RECORD]["parameters"])
    assert float(params["rope_length_m"]) == ROPE_LENGTH_M
    assert params["motor_speed_rpm"] == 712.0
    s = metadata["braking_summary"]
    assert float(s["braking_time_s"]) > 0.2 and float(s["stop_time_s"]) == pytest.approx(
        r1["stop_s"], abs=1e-5)
    assert metadata[RM.RUN_RECORD]["finished_by"] == "reset"
    assert metadata[RM.RUN_RECORD]["clock_mode"] == "lockstep"
    assert metadata[RM.PARAMETERS_RECORD]["clock_mode"] == "lockstep"
    # the package's run metadata layout: exact parameters, stop instant and clock origin
    meta = RM.read_run_metadata(r1["file"])
    assert meta.producer == "brake_sim_node" and meta.warnings == []
    recorded_config = run_config().with_overrides({"record_dir": str(Path(r1["file"]).parent)})
    assert meta.parameters == dict(recorded_config.values)
    assert meta.stop_time_s == r1["stop_s"] and meta.stop_source == "topic"
    assert s["stop_source"] == meta.stop_source  # the summary names the same source
    assert meta.origin_ns == r1["origin"]
    assert meta.sample_rate_hz == RATE_HZ and meta.start_time_s == 0.0


def test_sigint_finishes_the_current_run(sim, node, peer, state):
    run2_file = peer.status_value("real-time", "mcap_file")
    rc = sim.close()
    assert rc == 0, node.log()
    header, summary, messages, metadata = read_mcap(run2_file)
    assert summary is not None and summary.statistics.message_count == len(messages) > 1000
    n_samples = int(round(state["run2"]["end_s"] * RATE_HZ)) + 1
    counts = {t: sum(1 for topic, *_ in messages if topic == f"{NS}/{t}")
              for t in M.TELEMETRY_TOPICS}
    assert counts == {t: n_samples for t in M.TELEMETRY_TOPICS}
    assert metadata[RM.RUN_RECORD]["finished_by"] == "shutdown"
    assert metadata[RM.RUN_RECORD]["stop_time_s"] == repr(state["run2"]["stop_s"])
    assert float(metadata["braking_summary"]["braking_time_s"]) > 0.2
    assert len(node.mcap_files()) == 2
