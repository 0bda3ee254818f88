"""Telemetry -> ROS messages (crane_brake_sim.ros.messages) and config -> parameter descriptors.

No ROS graph: the pure functions the node and the CLI share, checked on a real batch run.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from crane_brake_sim.model.parameters import SCHEMA, field_for, load_config  # noqa: E402
from crane_brake_sim.model.summary import SummaryAccumulator  # noqa: E402
from crane_brake_sim.ros import messages as M  # noqa: E402
from crane_brake_sim.ros.param_bridge import descriptor_for, ros_value  # noqa: E402


@pytest.fixture(scope="module")
def run():
    from crane_brake_sim.numerics.batch import simulate

    cfg = load_config(overrides={"rope_length_m": 10.0})
    res = simulate(cfg.with_overrides({"simulation.pre_stop_s": 0.1}), duration_s=1.0,
                   sample_rate_hz=1000.0)
    return cfg, res


def test_sample_messages(run):
    cfg, res = run
    tel = res.telemetry
    k = int(np.argmax(np.abs(tel.shaft_torque_Nm[:, 1])))
    origin = 1_700_000_000_123_000_000
    ns = M.sample_stamp_ns(origin, tel.time_s[k])
    msgs = M.sample_messages(tel, k, ns)
    assert list(msgs) == list(M.SAMPLE_TOPICS)
    for topic, msg in msgs.items():
        assert isinstance(msg, M.TOPICS[topic][0])
        assert M.stamp_ns(msg.header.stamp) == ns
        assert msg.header.frame_id
        # the bytes round-trip through rclpy's serialization
        back = deserialize_message(serialize_message(msg), M.TOPICS[topic][0])
        assert back == msg
    st = msgs["shaft_torques"]
    assert list(st.name) == ["ts2", "ts3", "ts4", "ts5"]
    np.testing.assert_array_equal(st.effort, tel.shaft_torque_Nm[k])
    bt = msgs["brake_torques"]
    assert list(bt.name) == [b.name for b in cfg.brakes]
    np.testing.assert_array_equal(bt.effort, tel.brake_torque_Nm[k])
    np.testing.assert_array_equal(bt.velocity, tel.brake_speed_rad_s[k])
    np.testing.assert_array_equal(bt.position, tel.brake_angle_rad[k])
    assert msgs["rope_force"].wrench.force.z == tel.rope_force_N[k]
    assert msgs["girder_moment"].wrench.torque.x == tel.girder_moment_Nm[k]
    js = msgs["joint_states"]
    assert list(js.name) == [*tel.body_names, "hook"]
    assert js.position[-1] == tel.hook_position_m[k] and js.velocity[-1] == tel.hook_velocity_m_s[k]
    np.testing.assert_array_equal(js.velocity[:-1], tel.body_speed_rad_s[k])


def test_stamp_helpers():
    t = M.stamp(1_234_567_890_123)
    assert (t.sec, t.nanosec) == (1234, 567_890_123) and M.stamp_ns(t) == 1_234_567_890_123
    assert M.sample_stamp_ns(10, 0.001) == 1_000_010


def test_status_message(run):
    cfg, res = run
    tel = res.telemetry
    acc = SummaryAccumulator(cfg)
    acc.update(tel, res.events)
    k = len(tel) - 1
    arr = M.status(tel, k, 5, summary=acc.as_dict(),
                   runtime={"level": 1, "message": "3 missed ticks", "missed_ticks": 3,
                            "mcap_file": "/tmp/x.mcap"})
    vals = M.status_values(arr)
    mech = vals["brake_sim_node: mechanism"]
    assert mech["phase"] == "held"
    assert float(mech["braking_time_s"]) == pytest.approx(res.summary["braking_time_s"], rel=1e-5)
    assert float(mech["rope_force_N"]) == pytest.approx(tel.rope_force_N[k], rel=1e-5)
    assert "peak_shaft_torque_Nm.ts3" in mech
    b4 = vals["brake_sim_node: brake brake4"]
    assert b4["state"] in ("stuck", "slipping") and "friction_work_J" in b4
    rt = vals["brake_sim_node: real-time"]
    assert rt == {"missed_ticks": "3", "mcap_file": "/tmp/x.mcap"}
    assert arr.status[-1].level == b"\x01" and arr.status[-1].message == "3 missed ticks"
    assert deserialize_message(serialize_message(arr), type(arr)) == arr


def test_descriptors_follow_the_schema():
    cfg = load_config()
    for key, value in cfg.values.items():
        d = descriptor_for(key)
        assert d.name == key and d.description and d.additional_constraints.startswith("must be")
        assert type(ros_value(key, value)) is field_for(key).kind
    d = descriptor_for("payload_mass_kg")
    f = SCHEMA["payload_mass_kg"]
    assert d.floating_point_range[0].from_value == f.minimum
    assert d.floating_point_range[0].to_value == f.maximum
    assert "kg" in d.description and "applies at next reset" in d.description
    assert "applies at once" in descriptor_for("status_rate_hz").description
    assert descriptor_for("brakes.brake4.delay_s").floating_point_range[0].to_value == 60


def test_fast_cdr_encoder_matches_rclpy(run):
    from crane_brake_sim.recording.cdr import SampleEncoder
    from crane_brake_sim.ros.encoder_check import encoder_mismatch

    cfg, res = run
    tel = res.telemetry  # steady motion, braking with stick-slip, held
    enc = SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)
    assert encoder_mismatch(enc, tel) == ""
    origin = 1_797_000_000_000_000_000
    blocks = enc.encode_block(tel, origin, 10, 20)
    assert len(blocks) == 10
    for k, (ns, datas) in zip(range(10, 20), blocks):
        assert ns == M.sample_stamp_ns(origin, tel.time_s[k])
        for topic, data in zip(M.SAMPLE_TOPICS, datas):
            assert deserialize_message(data, M.TOPICS[topic][0]) == M.sample_messages(
                tel, k, ns)[topic]


def test_mcap_ros2_decodes_fast_cdr(tmp_path, run):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from crane_brake_sim.recording.mcap_ros2 import Ros2McapWriter
    from crane_brake_sim.recording.cdr import SampleEncoder

    cfg, res = run
    tel = res.telemetry
    enc = SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)
    path = tmp_path / "x.mcap"
    with Ros2McapWriter(path) as w:
        for topic in M.SAMPLE_TOPICS:
            w.add_topic(f"/crane/{topic}", M.TOPICS[topic][1])
        for ns, datas in enc.encode_block(tel, 10**18):
            for topic, data in zip(M.SAMPLE_TOPICS, datas):
                w.write(f"/crane/{topic}", data, ns, ns)
    n = 0
    with open(path, "rb") as f:
        for _, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            k = int(np.argmin(np.abs(tel.time_s - (msg.log_time - 10**18) / 1e9)))
            if ch.topic == "/crane/shaft_torques":
                assert list(dec.effort) == tel.shaft_torque_Nm[k].tolist()
            elif ch.topic == "/crane/joint_states":
                assert list(dec.velocity) == [*tel.body_speed_rad_s[k].tolist(),
                                              tel.hook_velocity_m_s[k]]
            n += 1
    assert n == 5 * len(tel)
