"""The crane_sim test bench as a controller engineer meets it (issue 22).

Real lockstep nodes in their own processes, real rclpy peers, the MCAP file read back with the
independent reader. Each test names the item of the issue it is about.
"""
import json
import os

import pytest
from mcap.reader import make_reader
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from crane_brake_sim.ros.topics import FAST_ACK_PROFILE, PROFILE_ENV_VARS
from crane_brake_sim.testing import CraneSim
from crane_brake_sim.testing.timeouts import BASE_S, ENV_VAR, Timeouts

STEP_S = 0.01
SAMPLES_PER_STEP = 10       # 1 kHz


def run_record(path) -> dict:
    with open(path, "rb") as f:
        records = [m for m in make_reader(f).iter_metadata() if m.name == "crane_brake_sim.run"]
    return dict(records[-1].metadata)


def test_commands_refusals_dropout_and_final_outcome_on_one_run(tmp_path):
    """Items 1, 5, 6 and 8 on one run of the shipped crane."""
    with CraneSim(tmp_path, step_s=STEP_S) as sim:
        sim.step()
        rt = sim.status()["real-time"]
        assert rt["last_action"] == "" and rt["refused_actions"] == "0"      # item 8
        # item 6: commands that cannot act are refused with the reason, never applied
        sim.release_brake("brake4", True)          # lifted already (running)
        sim.speed_command(712.0)                   # the set-point in force
        sim.step()
        assert sim.refused_actions() == 2 and sim.applied_actions() == 0
        assert sim.status()["real-time"]["last_refused"].endswith(
            "unchanged: the set-point is 712 rpm already")
        # item 8: a live sensor fault; item 1: steps go on while the sensor publishes nothing
        sim.sensor_fault("drum_encoder", "dropout")
        sim.step(3)
        last = sim.latest("sensors/drum_encoder").header.stamp
        assert (last.sec, last.nanosec) == (0, 20_000_000)      # before the fault acted
        assert sim.latest("sensors/motor_encoder").header.stamp.nanosec == 50_000_000
        assert sim.last_reply.topic_stamps["sensors/drum_encoder"] == 20_000_000
        # item 8: the applied actions are readable through the client
        assert json.loads(sim.latest("applied_actions").data)["type"] == "SensorFault"
        assert [a["type"] for a in sim.actions()] == ["SensorFault"]
        sim.sensor_fault("no_such_sensor", "stuck")   # refused: the node names what is wrong
        sim.step()
        assert sim.refused_actions() == 3
        assert "sensor 'no_such_sensor' is not a sensor" in sim.status()["real-time"][
            "last_refused"]
        sim.stop()
        sim.step()
        sim.speed_command(0.0)                     # item 6: the drive is off after the stop
        sim.step()
        rt = sim.status()["real-time"]
        assert rt["refused_actions"] == "4"
        assert "no speed command after the category 0 stop" in rt["last_refused"]
        assert [a["type"] for a in sim.actions()] == ["SensorFault"]
        # item 5: the first held is provisional; the final outcome comes after settling
        assert sim.step_until(lambda s: s.phase == "held", max_s=3.0)
        first = sim.outcome()
        assert first.outcome == "held" and not first.final
        assert first.final_reason.startswith("provisional")
        out = sim.wait_final(max_s=5.0)
        assert out.final and out.outcome == "held"
        assert out.final_reason.startswith("settled for 0.5 s")
        assert 0.0 <= out.stick_margin < 1.0
        assert out.braking_time_s >= first.braking_time_s
        # item 8: positions at the stop and at held, and the geometry that relates them
        assert out.hook_travel_per_drum_rad_m == pytest.approx(0.411 / 3)
        assert (out.drum_radius_m, out.reeving) == (0.411, 3)
        travel = (out.held_drum_angle_rad - out.stop_drum_angle_rad) * out.hook_travel_per_drum_rad_m
        assert travel == pytest.approx(out.braking_distance_m, rel=1e-4)
        drum = sim.latest("joint_states")
        assert drum.position[drum.name.index("J5")] == pytest.approx(
            out.held_drum_angle_rad, abs=0.01)
        mcap = sim.mcap_files[0]
    record = run_record(mcap)           # item 6: refused commands are in the run record
    refused = json.loads(record["refused"])
    assert [(r["type"], r["source"]) for r in refused] == [
        ("BrakeRelease", "topic"), ("SpeedCommand", "topic"), ("message", "topic"),
        ("SpeedCommand", "topic")]
    assert refused[0]["reason"] == "unchanged: brake brake4 is lifted (released) already"
    assert all(r["reason"] for r in refused)
    assert record["outcome_final"] == "true"
    assert [a["type"] for a in json.loads(record["actions"])] == ["SensorFault"]


def test_an_attached_node_is_matched_both_ways_and_sees_the_first_step(tmp_path):
    """Item 3: the controller's endpoints are matched on the node's side before the first
    sample, so it sees every sample of the first step, and its commands are not lost."""
    with CraneSim(tmp_path, step_s=STEP_S) as sim:
        from rclpy.node import Node

        ctl = Node("controller", namespace="/crane", context=sim.context)
        stamps = []
        ctl.create_subscription(JointState, "sensors/motor_encoder",
                                lambda m: stamps.append(m.header.stamp.nanosec),
                                QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                           reliability=ReliabilityPolicy.RELIABLE))
        stop = ctl.create_publisher(Bool, "emergency_stop", QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        # its own topics are not the crane's: attach does not wait for them to match
        ctl.create_publisher(Bool, "controller/heartbeat", 10)
        ctl.create_subscription(Bool, "/elsewhere", lambda m: None, 10)
        att = sim.attach(ctl)
        assert set(att.publishers) == {"/crane/emergency_stop"}
        assert set(att.subscriptions) == {"/crane/sensors/motor_encoder"}
        ep = sim.endpoints()
        assert ep["publishers"]["/crane/sensors/motor_encoder"] >= 2   # client + controller
        assert ep["subscriptions"]["/crane/emergency_stop"] >= 1
        sim.step()
        assert stamps == [k * 1_000_000 for k in range(SAMPLES_PER_STEP + 1)]
        stop.publish(Bool(data=True))              # no wait for the acknowledgement here:
        sim.step()                                 # the step waits for it
        assert sim.outcome().stop_time_s == pytest.approx(STEP_S)
        assert sim.outcome().stop_source == "topic"
        sim.detach(ctl)
        ctl.destroy_node()


def test_the_fast_ack_profile_is_used_here_and_by_the_node(tmp_path):
    """Item 2 (the figures are in bench/command_latency.py): the test process and the node
    it starts read the bundled profile with short heartbeats."""
    assert FAST_ACK_PROFILE.is_file()
    assert "<heartbeatPeriod>" in FAST_ACK_PROFILE.read_text()
    assert os.environ.get(PROFILE_ENV_VARS[0]) == str(FAST_ACK_PROFILE)
    with CraneSim(tmp_path) as sim:
        env = (open(f"/proc/{sim.node.proc.pid}/environ", "rb").read().split(b"\0"))
        assert f"{PROFILE_ENV_VARS[0]}={FAST_ACK_PROFILE}".encode() in env


def test_a_sensor_fault_message_is_checked():
    from crane_brake_sim.model.actions import SensorFault
    from crane_brake_sim.sensors.faults import sensor_fault_of_json

    assert sensor_fault_of_json('{"sensor": "load_cell", "mode": "bias", "value": 5}') == \
        SensorFault("load_cell", "bias", 5.0)
    for bad, why in (("{", "not JSON"), ('{"sensor": "load_cell"}', "must be an object"),
                     ('{"sensor": "load_cell", "mode": "melt"}', "mode 'melt'"),
                     ('{"sensor": "load_cell", "mode": "bias", "value": "x"}', "a number")):
        with pytest.raises(ValueError, match=why):
            sensor_fault_of_json(bad)


def test_every_wait_scales_with_one_setting(monkeypatch):
    """Item 4: the marker key or CRANE_SIM_TIMEOUT_SCALE multiplies every limit."""
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert Timeouts.resolve().scale == 1.0
    assert BASE_S["start"] >= 300 and BASE_S["service"] >= 120   # a machine loaded 5x over
    monkeypatch.setenv(ENV_VAR, "3")
    t = Timeouts.resolve()
    assert all(getattr(t, name) == 3 * base for name, base in BASE_S.items())
    assert Timeouts.resolve(0.5).scale == 0.5             # the marker's key wins
    for bad in ("0", "-1", "nan", "fast"):
        monkeypatch.setenv(ENV_VAR, bad)
        with pytest.raises(ValueError, match=ENV_VAR):
            Timeouts.resolve()


def test_the_scale_reaches_the_start_up_wait(tmp_path, monkeypatch):
    """Item 4: a start-up wait that runs out names the setting (a scale so small that the
    node cannot be up in time)."""
    monkeypatch.setenv(ENV_VAR, "1e-6")
    with pytest.raises(RuntimeError, match="timeout_scale = 1e-06"):
        CraneSim(tmp_path)


@pytest.mark.crane_sim(timeout_scale=7.0, step_s=STEP_S)
def test_the_marker_key_sets_the_scale(crane_sim):
    assert crane_sim.timeouts.scale == 7.0
    assert crane_sim.peer.call_timeout_s == 7.0 * BASE_S["service"]
    # the node waits as long for its simulation thread as the client for a step
    assert crane_sim.peer.get_parameters(["reply_timeout_s"]) == {
        "reply_timeout_s": 7.0 * BASE_S["step"]}
    assert crane_sim.step() == pytest.approx(STEP_S)
