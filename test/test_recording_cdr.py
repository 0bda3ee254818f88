"""One CDR encoder for the node and the CLI (issue 10, item 9).

``crane-brake-sim simulate --out`` used to serialize rclpy message objects, whose padding is
whatever was in Fast CDR's buffer (8 trailing bytes on every ``shaft_torques`` message, 4 on
``joint_states``, different from run to run). Now it encodes through
:mod:`crane_brake_sim.recording.cdr`, the node's encoder: the file is read back with the
independent reader (``mcap`` + ``mcap-ros2-support``) and every message is compared with the
node's encoder, with rclpy's deserialization of it and with rclpy's bytes outside the padding.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message

from crane_brake_sim.cli import export
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.recording import node_interface as NI
from crane_brake_sim.recording.cdr import SampleEncoder, encode_bool, encode_status
from crane_brake_sim.recording.mcap_ros2 import offered_qos_profiles_yaml
from crane_brake_sim.ros import messages as M
from crane_brake_sim.ros import topics as T
from crane_brake_sim.ros.encoder_check import encoder_mismatch

REPO = Path(__file__).resolve().parents[1]
ORIGIN_NS = 1_797_000_000_000_000_000


@pytest.fixture(scope="module")
def result():
    # lowering with one brake failed: stick-slip, a failed brake (WARN status), 0.6 s of samples
    cfg = load_config(overrides={"motor_speed_rpm": -712.0, "brakes.brake6.failed": True,
                                 "simulation.pre_stop_s": 0.05})
    return simulate(cfg, duration_s=0.6, sample_rate_hz=1000.0)


def _write(path: Path, result) -> Path:
    export.write_mcap(path, result, sample_rate_hz=1000.0, start_time_s=-0.05,
                      origin_ns=ORIGIN_NS)
    return path


def _messages(path: Path) -> list[tuple[str, int, bytes, object]]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(ch.topic, msg.log_time, bytes(msg.data), dec)
                for _, ch, msg, dec in reader.iter_decoded_messages()]


def test_cli_mcap_holds_the_node_encoders_bytes(tmp_path, result):
    tel = result.telemetry
    got = _messages(_write(tmp_path / "a.mcap", result))
    encoder = SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)
    expected = {}
    for ns, datas in encoder.encode_block(tel, ORIGIN_NS):
        for topic, data in zip(NI.SAMPLE_TOPICS, datas):
            expected[(NI.topic_name(topic), ns)] = data
    samples = [(topic, t, data) for topic, t, data, _ in got if (topic, t) in expected]
    assert len(samples) == len(expected) == 5 * len(tel)
    for topic, t, data in samples:
        assert data == expected[(topic, t)], topic


def test_cli_mcap_messages_are_rclpys_messages_without_slack(tmp_path, result):
    tel = result.telemetry
    got = _messages(_write(tmp_path / "a.mcap", result))
    by_stamp = {NI.sample_stamp_ns(ORIGIN_NS, t): k for k, t in enumerate(tel.time_s)}
    checked = {topic: 0 for topic in NI.SAMPLE_TOPICS}
    for topic, t, data, decoded in got:
        relative = topic.rsplit("/", 1)[1]
        if relative not in checked:
            continue
        k = by_stamp[t]
        msg = M.sample_messages(tel, k, t)[relative]
        assert deserialize_message(data, type(msg)) == msg
        # rclpy's buffer may be longer (alignment slack for an empty trailing float64
        # sequence, never written): that slack is what the issue saw as trailing garbage
        assert len(data) <= len(serialize_message(msg))
        if relative == "shaft_torques":
            assert list(decoded.effort) == tel.shaft_torque_Nm[k].tolist()
        if relative == "joint_states":
            assert list(decoded.position)[-1] == tel.hook_position_m[k]
        checked[relative] += 1
    assert all(n == len(tel) for n in checked.values()), checked
    # and outside the (zeroed) alignment padding they are rclpy's bytes
    encoder = SampleEncoder(tel.shaft_names, tel.brake_names, tel.body_names)
    assert encoder_mismatch(encoder, tel) == ""


def test_two_cli_runs_write_identical_messages(tmp_path, result):
    a = _messages(_write(tmp_path / "a.mcap", result))
    b = _messages(_write(tmp_path / "b.mcap", result))
    assert [(t, s, d) for t, s, d, _ in a] == [(t, s, d) for t, s, d, _ in b]


def test_status_and_stop_messages_decode_to_the_nodes_messages(tmp_path, result):
    tel = result.telemetry
    got = _messages(_write(tmp_path / "a.mcap", result))
    statuses = [(t, d, dec) for tp, t, d, dec in got if tp == NI.topic_name(NI.STATUS_TOPIC)]
    assert len(statuses) >= 6
    by_stamp = {NI.sample_stamp_ns(ORIGIN_NS, t): k for k, t in enumerate(tel.time_s)}
    levels = set()
    for t, data, decoded in statuses:
        msg = deserialize_message(data, M.TOPICS[NI.STATUS_TOPIC][0])
        k = by_stamp[t]
        assert msg.header.stamp == M.stamp(t)
        assert [s.name for s in msg.status] == [s.name for s in decoded.status]
        assert msg.status[0].name == "brake_sim_node: mechanism"
        assert dict((kv.key, kv.value) for kv in msg.status[0].values)["time_s"] == \
            M._fmt(float(tel.time_s[k]))
        levels.update(s.level for s in msg.status)
    assert levels == {b"\x00", b"\x01"}  # brake6 failed: WARN
    stops = [(t, d) for tp, t, d, _ in got if tp == NI.topic_name(NI.EMERGENCY_STOP_TOPIC)]
    assert stops == [(NI.sample_stamp_ns(ORIGIN_NS, tel.stop_time_s), encode_bool(True))]


def test_status_encoder_matches_rclpy_outside_padding(result):
    tel = result.telemetry
    runtime = {"level": 2, "message": "recording failed", "mcap_file": "", "run": 3}
    for k in (0, len(tel) // 2, len(tel) - 1):
        msg = M.status(tel, k, ORIGIN_NS + k, summary={"peak": {"a": 1.5}, "n": 3},
                       runtime=runtime)
        data = encode_status(ORIGIN_NS + k, NI.status_entries(
            tel, k, summary={"peak": {"a": 1.5}, "n": 3}, runtime=runtime))
        assert deserialize_message(data, type(msg)) == msg
        assert len(data) <= len(serialize_message(msg))
    from std_msgs.msg import Bool

    for value in (True, False):
        assert deserialize_message(encode_bool(value), Bool).data is value


def test_one_stamp_rule_and_one_set_of_qos_values():
    assert M.sample_stamp_ns is NI.sample_stamp_ns
    assert NI.sample_stamp_ns(10, 0.0015) == 10 + 1_500_000
    assert NI.sample_stamp_ns(0, -0.05) == -50_000_000
    ros_qos = T.qos_profiles()
    plain = NI.qos_values()
    assert set(ros_qos) == set(plain)
    for topic in plain:
        assert offered_qos_profiles_yaml(plain[topic]) == offered_qos_profiles_yaml(
            ros_qos[topic]), topic
    assert T.DEFAULT_NAMESPACE == NI.DEFAULT_NAMESPACE
    assert {t: name for t, (_, name) in M.TOPICS.items()} == NI.TOPIC_TYPES


def test_simulate_out_needs_no_rclpy(tmp_path):
    script = (
        "import sys\n"
        "from crane_brake_sim.cli.main import main\n"
        f"rc = main(['simulate', '--duration', '0.2', '--set', 'simulation.pre_stop_s=0.02', "
        f"'--out', {str(tmp_path / 'x.mcap')!r}, '-q'])\n"
        "assert rc == 0, rc\n"
        "loaded = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'rosidl_runtime_py', 'sensor_msgs', 'std_msgs', 'diagnostic_msgs'))\n"
        "print('ROS modules:', loaded)\n"
        "sys.exit(1 if loaded else 0)\n")
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "x.mcap").stat().st_size > 10_000
