"""Tests of crane_brake_sim.recording.mcap_ros2 against an independent reader.

Files are real files in tmp_path; they are read back with ``mcap.reader.make_reader`` /
``mcap.stream_reader.StreamReader`` and decoded with ``mcap_ros2.decoder.DecoderFactory``
(mcap-ros2-support), which parses the schema text, so it also checks the definitions.
"""

import io
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
import yaml

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:  # the package is not installed in the venv
    sys.path.insert(0, str(REPO_ROOT))

from mcap.exceptions import EndOfFile, McapError  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap_ros2._dynamic import generate_dynamic  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from crane_brake_sim.recording import mcap_ros2 as mr  # noqa: E402
from crane_brake_sim.recording.mcap_ros2 import (  # noqa: E402
    Ros2McapWriter,
    message_definition,
    offered_qos_profiles_yaml,
)

SEP = "=" * 80
SHARE = Path(sys.prefix) / "share"

# Nested types in the order rosbag2 emits them: depth first; at each level the dependencies of
# one type in lexicographic order (rosbag2 holds them in a std::set).
EXPECTED_NESTED = {
    "std_msgs/msg/Bool": [],
    "geometry_msgs/msg/WrenchStamped": [
        "geometry_msgs/Wrench", "geometry_msgs/Vector3", "std_msgs/Header",
        "builtin_interfaces/Time"],
    "sensor_msgs/msg/JointState": ["std_msgs/Header", "builtin_interfaces/Time"],
    "diagnostic_msgs/msg/DiagnosticArray": [
        "diagnostic_msgs/DiagnosticStatus", "diagnostic_msgs/KeyValue", "std_msgs/Header",
        "builtin_interfaces/Time"],
}


def _msg_text(name: str) -> str:
    parts = name.split("/")
    return (SHARE / parts[0] / "msg" / f"{parts[-1]}.msg").read_text(encoding="utf-8")


def _sections(text: str):
    """Split a ros2msg definition into [(name or None, body)], checking the delimiters."""
    out = []
    chunks = text.split("\n" + SEP + "\n")
    out.append((None, chunks[0]))
    for chunk in chunks[1:]:
        first, _, body = chunk.partition("\n")
        assert first.startswith("MSG: "), first
        out.append((first[len("MSG: "):], body))
    return out


def _clear_caches():
    mr.message_definition.cache_clear()
    mr._load_spec.cache_clear()
    mr._interface_file.cache_clear()
    mr.type_description_hash.cache_clear()


@pytest.fixture
def no_ament(monkeypatch):
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    _clear_caches()
    yield
    _clear_caches()


# ----------------------------------------------------------------------------- definitions


@pytest.mark.parametrize("msg_type", sorted(EXPECTED_NESTED))
def test_message_definition_layout(msg_type, no_ament):
    text = message_definition(msg_type)
    lines = text.splitlines()
    # every line made of '=' is exactly 80 long and followed by a MSG: line
    sep_idx = [i for i, line in enumerate(lines) if line and set(line) == {"="}]
    assert all(lines[i] == SEP for i in sep_idx)
    names = [lines[i + 1] for i in sep_idx]
    assert all(n.startswith("MSG: ") for n in names)
    names = [n[len("MSG: "):] for n in names]
    assert names == EXPECTED_NESTED[msg_type]
    assert len(set(names)) == len(names)
    assert not any("/msg/" in n for n in names)

    sections = _sections(text)
    assert [s[0] for s in sections[1:]] == names
    # the root text first, then each nested type's own .msg text, unchanged
    assert sections[0][1] == _msg_text(msg_type)
    for name, body in sections[1:]:
        assert body == _msg_text(name)
    assert text.count(SEP) == len(names)


@pytest.mark.parametrize("msg_type", sorted(EXPECTED_NESTED))
def test_message_definition_parses_with_mcap_ros2(msg_type, no_ament):
    decoders = generate_dynamic(msg_type, message_definition(msg_type))
    assert msg_type in decoders
    for name in EXPECTED_NESTED[msg_type]:
        assert name in decoders


def test_message_definition_is_cached(no_ament):
    a = message_definition("sensor_msgs/msg/JointState")
    assert message_definition("sensor_msgs/msg/JointState") is a
    assert mr.message_definition.cache_info().hits >= 1


def test_short_type_name_accepted(no_ament):
    assert message_definition("std_msgs/Bool") == _msg_text("std_msgs/Bool")


def test_unknown_type_raises(no_ament):
    with pytest.raises(mr.DefinitionNotFoundError):
        message_definition("std_msgs/msg/NoSuchType")
    with pytest.raises(ValueError):
        message_definition("not a type")


def test_field_type_parsing():
    text = textwrap.dedent("""\
        # comment line with std_msgs/Bogus words
          # indented comment
        int8 FOO=1
        string NAME="x # not a comment start"
        string<=10 bounded_string
        string<=10[<=3] bounded_strings
        wstring wide
        float64[] dyn
        float64[3] fixed
        Point[<=5] bounded_points   # bare name gets the package
        geometry_msgs/Vector3[] vectors
        Header header
        std_msgs/Header header2
        uint8 with_default 7
        int32[] with_defaults [1, 2, 3]
        other_pkg/msg/Thing three_part
        Point again
        """)
    deps = mr._field_dependencies(text, "geometry_msgs")
    assert deps == sorted({
        "geometry_msgs/Point", "geometry_msgs/Vector3", "std_msgs/Header",
        "other_pkg/msg/Thing"})
    with pytest.raises(ValueError):
        mr._field_dependencies("3bad field\n", "p")


def _fake_prefix(root: Path) -> Path:
    """An install prefix with an ament index and a package fake_msgs (not in sys.prefix)."""
    (root / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (root / "share/ament_index/resource_index/packages/fake_msgs").write_text("")
    msg = root / "share/fake_msgs/msg"
    msg.mkdir(parents=True)
    (msg / "Outer.msg").write_text(textwrap.dedent("""\
        # outer
        int8 MODE_A=1
        Inner[<=3] inners
        geometry_msgs/Point[2] points
        Header header
        string<=8 label "dflt"
        """))
    (msg / "Inner.msg").write_text("float64 x 1.5\ngeometry_msgs/Point p\n")
    return root


def test_ament_index_and_share_fallback(tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path / "prefix")
    # fake_msgs is only reachable through the ament index; geometry_msgs and std_msgs are not in
    # that prefix, so they come from the <sys.prefix>/share fallback
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    _clear_caches()
    try:
        text = message_definition("fake_msgs/msg/Outer")
    finally:
        _clear_caches()
    sections = _sections(text)
    assert [s[0] for s in sections[1:]] == [
        "fake_msgs/Inner", "geometry_msgs/Point", "std_msgs/Header", "builtin_interfaces/Time"]
    assert sections[0][1] == (prefix / "share/fake_msgs/msg/Outer.msg").read_text()
    assert sections[1][1] == "float64 x 1.5\ngeometry_msgs/Point p\n"
    # mcap-ros2-support understands it (bounded arrays, bounded strings, constants, defaults)
    assert "fake_msgs/msg/Outer" in generate_dynamic("fake_msgs/msg/Outer", text)


def test_ament_index_world_matches_plain_venv(monkeypatch):
    """With AMENT_PREFIX_PATH pointing at the venv, the result is the same as without it."""
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)
    _clear_caches()
    try:
        with_ament = message_definition("diagnostic_msgs/msg/DiagnosticArray")
        monkeypatch.delenv("AMENT_PREFIX_PATH")
        _clear_caches()
        without = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    finally:
        _clear_caches()
    assert with_ament == without


# ----------------------------------------------------------------------------- QoS text


def test_qos_yaml_format():
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)

    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=5,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
        deadline=Duration(seconds=1, nanoseconds=500_000_000),
        liveliness=LivelinessPolicy.AUTOMATIC)
    assert offered_qos_profiles_yaml(qos) == textwrap.dedent("""\
        - history: keep_last
          depth: 5
          reliability: best_effort
          durability: transient_local
          deadline:
            sec: 1
            nsec: 500000000
          lifespan:
            sec: 0
            nsec: 0
          liveliness: automatic
          liveliness_lease_duration:
            sec: 0
            nsec: 0
          avoid_ros_namespace_conventions: false""")
    default = yaml.safe_load(offered_qos_profiles_yaml(None))
    assert default == [{
        "history": "keep_last", "depth": 10, "reliability": "reliable",
        "durability": "volatile", "deadline": {"sec": 0, "nsec": 0},
        "lifespan": {"sec": 0, "nsec": 0}, "liveliness": "system_default",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0},
        "avoid_ros_namespace_conventions": False}]
    infinite = QoSProfile(depth=1, deadline=Duration(nanoseconds=2**63 - 1))
    parsed = yaml.safe_load(offered_qos_profiles_yaml([infinite, qos]))
    assert len(parsed) == 2
    assert parsed[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}


# ----------------------------------------------------------------------------- round trip


def _make_messages():
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool

    msgs = {"/brake_engaged": [], "/wrench": [], "/joint_states": [], "/diagnostics": []}
    for i in range(5):
        stamp = Time(sec=1_700_000_000 + i, nanosec=1000 * i + 7)
        msgs["/brake_engaged"].append(Bool(data=bool(i % 2)))
        w = WrenchStamped()
        w.header.stamp = stamp
        w.header.frame_id = f"drum_{i}"
        w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = 1.0 * i, -2.5, 3.25e6
        w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = 0.125, -i / 3.0, 1e-9
        msgs["/wrench"].append(w)
        js = JointState()
        js.header.stamp = stamp
        js.header.frame_id = "crane"
        js.name = ["J4", "J6", f"hoist_{i}"]
        js.position = [0.1 * i, -0.2, 3.0]
        js.velocity = [1.5, float(i), -7.25]
        js.effort = [] if i == 0 else [1e3, -2e3, 0.5]
        msgs["/joint_states"].append(js)
        da = DiagnosticArray()
        da.header.stamp = stamp
        da.status = [
            DiagnosticStatus(level=DiagnosticStatus.WARN, name="brake_b1",
                             message=f"slip {i}", hardware_id="hw-1",
                             values=[KeyValue(key="torque", value=str(100 + i)),
                                     KeyValue(key="mode", value="stuck")]),
            DiagnosticStatus(level=DiagnosticStatus.OK, name="brake_b2", message="",
                             hardware_id="", values=[]),
        ]
        msgs["/diagnostics"].append(da)
    return msgs


TOPIC_TYPES = {
    "/brake_engaged": "std_msgs/msg/Bool",
    "/wrench": "geometry_msgs/msg/WrenchStamped",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def _byte_value(b):
    return b[0] if isinstance(b, (bytes, bytearray)) else int(b)


def _assert_same(topic, orig, dec):
    if topic == "/brake_engaged":
        assert dec.data == orig.data
        return
    assert dec.header.stamp.sec == orig.header.stamp.sec
    assert dec.header.stamp.nanosec == orig.header.stamp.nanosec
    assert dec.header.frame_id == orig.header.frame_id
    if topic == "/wrench":
        for part in ("force", "torque"):
            for axis in "xyz":
                assert getattr(getattr(dec.wrench, part), axis) == \
                    getattr(getattr(orig.wrench, part), axis)
    elif topic == "/joint_states":
        assert list(dec.name) == list(orig.name)
        assert list(dec.position) == list(orig.position)
        assert list(dec.velocity) == list(orig.velocity)
        assert list(dec.effort) == list(orig.effort)
    elif topic == "/diagnostics":
        assert len(dec.status) == len(orig.status)
        for ds, os_ in zip(dec.status, orig.status):
            assert _byte_value(ds.level) == _byte_value(os_.level)
            assert (ds.name, ds.message, ds.hardware_id) == \
                (os_.name, os_.message, os_.hardware_id)
            assert [(kv.key, kv.value) for kv in ds.values] == \
                [(kv.key, kv.value) for kv in os_.values]
    else:  # pragma: no cover
        raise AssertionError(topic)


def _times(topic_index, i):
    log = 1_000_000_000 * (10 + i) + 1000 * topic_index
    return log, log - 250_000 - topic_index  # publish time: sent a little earlier


@pytest.mark.parametrize("compression,chunk_size", [("zstd", 256 * 1024), ("none", 512)])
def test_round_trip(tmp_path, compression, chunk_size, no_ament):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message

    path = tmp_path / "run.mcap"
    msgs = _make_messages()
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with Ros2McapWriter(path, chunk_size=chunk_size, compression=compression,
                        serialize=serialize_message) as w:
        for topic, msg_type in TOPIC_TYPES.items():
            w.add_topic(topic, msg_type, qos=latched if topic == "/diagnostics" else None)
        # same topic and type again: same channel; a second type on a topic is refused
        assert w.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped") == \
            w.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
        with pytest.raises(ValueError):
            w.add_topic("/wrench", "std_msgs/msg/Bool")
        w.add_metadata("crane_brake_sim", {"scenario": "emergency_stop", "seed": "42"})
        for i in range(5):
            for k, topic in enumerate(TOPIC_TYPES):
                msg = msgs[topic][i]
                log, pub = _times(k, i)
                # half the JointState messages go in pre-serialized
                if topic == "/joint_states" and i % 2:
                    msg = serialize_message(msg)
                w.write(topic, msg, log_time_ns=log, publish_time_ns=pub)
            if i == 2:
                w.flush()
        with pytest.raises(TypeError):
            w.write("/wrench", msgs["/brake_engaged"][0], 1, 1)
        with pytest.raises(KeyError):
            w.write("/unknown", b"\x00\x01\x00\x00", 1, 1)
        w.add_metadata("late", {"k": "v"})
    w.close()  # idempotent
    assert w.closed

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        assert "crane_brake_sim" in header.library

        summary = reader.get_summary()
        assert summary is not None
        stats = summary.statistics
        assert stats.message_count == 20
        assert stats.schema_count == 4 and stats.channel_count == 4
        assert sorted(stats.channel_message_counts.values()) == [5, 5, 5, 5]
        assert stats.metadata_count == 2
        assert stats.message_start_time == _times(0, 0)[0]
        assert stats.message_end_time == _times(3, 4)[0]
        assert len(summary.chunk_indexes) == stats.chunk_count >= 2  # flush() cut a chunk
        assert {ci.compression for ci in summary.chunk_indexes} == \
            {"zstd" if compression == "zstd" else ""}
        if chunk_size == 512:
            assert stats.chunk_count > 5

        by_name = {s.name: s for s in summary.schemas.values()}
        assert set(by_name) == set(TOPIC_TYPES.values())
        for name, schema in by_name.items():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == message_definition(name)
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert summary.schemas[ch.schema_id].name == TOPIC_TYPES[ch.topic]
            profiles = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert isinstance(profiles, list) and len(profiles) == 1
            assert list(profiles[0]) == [
                "history", "depth", "reliability", "durability", "deadline", "lifespan",
                "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
            if ch.topic == "/diagnostics":
                assert profiles[0]["durability"] == "transient_local"
                assert profiles[0]["depth"] == 1
            else:
                assert profiles[0]["reliability"] == "reliable"
                assert profiles[0]["durability"] == "volatile"
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")

        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata == {"crane_brake_sim": {"scenario": "emergency_stop", "seed": "42"},
                            "late": {"k": "v"}}

        seen = {t: 0 for t in TOPIC_TYPES}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False):
            topic = channel.topic
            i = seen[topic]
            k = list(TOPIC_TYPES).index(topic)
            assert (message.log_time, message.publish_time) == _times(k, i)
            assert message.sequence == i + 1
            _assert_same(topic, msgs[topic][i], decoded)
            seen[topic] += 1
        assert seen == {t: 5 for t in TOPIC_TYPES}


def test_close_without_messages_is_valid(tmp_path, no_ament):
    path = tmp_path / "empty.mcap"
    w = Ros2McapWriter(path)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    w.flush()  # no messages: nothing to cut
    w.close()
    with pytest.raises(ValueError):
        w.write("/joint_states", b"", 0, 0)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 0
        assert [c.topic for c in summary.channels.values()] == ["/joint_states"]


def test_bad_compression(tmp_path):
    with pytest.raises(ValueError):
        Ros2McapWriter(tmp_path / "x.mcap", compression="brotli")


def test_module_does_not_import_rclpy_at_import_time():
    code = ("import sys; sys.path.insert(0, %r); "
            "import crane_brake_sim.recording.mcap_ros2; "
            "print('rclpy' in sys.modules)") % str(REPO_ROOT)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "False"


# ----------------------------------------------------------------------------- SIGKILL

CHILD = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
from crane_brake_sim.recording.mcap_ros2 import Ros2McapWriter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

path, mode = sys.argv[2], sys.argv[3]

def js(i):
    m = JointState()
    m.header.stamp.sec = 100 + i
    m.header.frame_id = "crane"
    m.name = ["J4", "J6"]
    m.position = [float(i), -float(i)]
    return m

w = Ros2McapWriter(path, chunk_size=4096 if mode == "auto" else 1 << 20, compression="zstd",
                   serialize=serialize_message)
w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
w.add_metadata("run", {"mode": mode})
n = 0
if mode == "flush":
    for batch in (40, 25):
        for _ in range(batch):
            w.write("/joint_states", js(n), 10 * n + 5, 10 * n)
            n += 1
        w.flush()
    flushed = n
    for _ in range(30):  # these stay in the open chunk, in memory
        w.write("/joint_states", js(n), 10 * n + 5, 10 * n)
        n += 1
else:  # "auto": no flush() call at all; chunks are cut because they fill up
    for _ in range(300):
        w.write("/joint_states", js(n), 10 * n + 5, 10 * n)
        n += 1
    flushed = -1
print("ready", flushed, n, flush=True)
time.sleep(120)
"""


class _NonSeekable(io.RawIOBase):
    def __init__(self, f):
        self._f = f

    def readable(self):
        return True

    def seekable(self):
        return False

    def readinto(self, b):
        return self._f.readinto(b)


def _run_and_kill(tmp_path, mode):
    path = tmp_path / f"killed_{mode}.mcap"
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    proc = subprocess.Popen([sys.executable, str(script), str(REPO_ROOT), str(path), mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    timer = threading.Timer(120, proc.kill)
    timer.start()
    try:
        line = proc.stdout.readline()
    finally:
        timer.cancel()
    if not line.startswith("ready"):
        proc.kill()
        raise AssertionError(f"child failed: {line!r} {proc.stderr.read()}")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    proc.stdout.close()
    proc.stderr.close()
    _, flushed, written = line.split()
    return path, int(flushed), int(written)


def _linear_scan(path, emit_chunks=False):
    """All records of a truncated file, up to where it ends (chunks opened unless emit_chunks)."""
    records = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=emit_chunks).records:
                records.append(record)
        except (EndOfFile, McapError):
            pass
    return records


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_after_flush_keeps_flushed_messages(tmp_path):
    path, flushed, written = _run_and_kill(tmp_path, "flush")
    assert (flushed, written) == (65, 95)
    records = _linear_scan(path)
    assert not any(isinstance(r, Footer) for r in records)  # really unfinished
    assert sum(isinstance(r, Chunk) for r in _linear_scan(path, emit_chunks=True)) == 2
    messages = [r for r in records if isinstance(r, Message)]
    assert [m.sequence for m in messages] == list(range(1, flushed + 1))

    # the reader from the mcap package, in linear-scan mode, decodes them too
    with open(path, "rb") as f:
        reader = make_reader(_NonSeekable(f), decoder_factories=[DecoderFactory()])
        decoded = []
        try:
            for schema, channel, message, msg in reader.iter_decoded_messages(
                    log_time_order=False):
                decoded.append((channel.topic, message.log_time, message.publish_time, msg))
        except (EndOfFile, McapError):
            pass
    assert len(decoded) == flushed
    for i, (topic, log, pub, msg) in enumerate(decoded):
        assert topic == "/joint_states"
        assert (log, pub) == (10 * i + 5, 10 * i)
        assert msg.header.stamp.sec == 100 + i
        assert list(msg.name) == ["J4", "J6"]
        assert list(msg.position) == [float(i), -float(i)]


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_keeps_chunks_that_filled_up(tmp_path):
    path, _, written = _run_and_kill(tmp_path, "auto")
    records = _linear_scan(path)
    assert isinstance(records[0], Header) and records[0].profile == "ros2"
    assert any(isinstance(r, Schema) for r in records)
    assert any(isinstance(r, Channel) for r in records)
    n_chunks = sum(isinstance(r, Chunk) for r in _linear_scan(path, emit_chunks=True))
    messages = [r for r in records if isinstance(r, Message)]
    assert n_chunks >= 5
    # a prefix of what was written: every full chunk, only the open one is lost
    assert 0 < len(messages) < written
    assert [m.sequence for m in messages] == list(range(1, len(messages) + 1))
    assert written - len(messages) < len(messages) / n_chunks + 1
