"""The node as a Foxglove WebSocket server (issue 24), tested with an independent client.

The client (:mod:`crane_brake_sim.testing.foxglove_client`, the ``websockets`` library) speaks
the foxglove.websocket.v1 protocol; the CDR is decoded with mcap-ros2-support's decoder from
the schema the server advertises. One lockstep node serves the module: lockstep loses no
sample, so live and file must agree byte for byte, whatever the machine's load.
"""
from __future__ import annotations

import json
import socket
import struct
import threading

import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from crane_brake_sim.foxglove import commands as C
from crane_brake_sim.recording import run_metadata as run_meta
from crane_brake_sim.recording.mcap_ros2 import message_definition
from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.foxglove_client import FoxgloveClient
from crane_brake_sim.testing.harness import NodeProcess, reserve_domain, wait_for
from crane_brake_sim.testing.sim import module_fixtures

WAIT_S = 120.0
STOP = "/crane/emergency_stop"
RELEASE4 = "/crane/brakes/brake4/release"
PARAMS = {"rope_length_m": 30.0, "foxglove.enabled": True, "foxglove.port": 0}

sim, _node, _peer = module_fixtures("foxglove", PARAMS, first_step=True)


def _url(sim) -> str:
    return sim.status()["real-time"]["foxglove_url"]


def _client(sim, **kw) -> FoxgloveClient:
    c = FoxgloveClient(_url(sim), **kw)
    c.wait(lambda: c.server_info and len(c.channels) >= 11, WAIT_S, "the channels")
    return c


def _file_messages(path):
    """{topic: [(log time, bytes)]} and {topic: (schema name, encoding, definition)}."""
    out, schemas = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, ch, msg in reader.iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((msg.log_time, bytes(msg.data)))
            schemas[ch.topic] = (schema.name, schema.encoding, schema.data.decode())
    return out, schemas


def _decoder(channel):
    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())
    return DecoderFactory().decoder_for(channel["encoding"], schema)


# --------------------------------------------------------------------------- no node
def test_client_messages_decode_and_refuse():
    assert C.decode_bool("cdr", C.bool_cdr(True)) is True
    assert C.decode_bool("cdr", b"\x00\x01\x00\x00\x00\x00\x00\x00") is False   # padded
    assert C.decode_bool("json", b'{"data": true}') is True
    assert C.decode_float64("cdr", b"\x00\x01\x00\x00" + struct.pack("<d", -712.5)) == -712.5
    for enc, data in (("cdr", b"\x01"), ("cdr", b"\x00\x01\x00\x00\x07"), ("json", b"[1]"),
                      ("json", b'{"data": 1}'), ("json", b"\xff")):
        with pytest.raises(C.Refused):
            C.decode_bool(enc, data)
    with pytest.raises(C.Refused):
        C.decode_float64("json", b'{"data": NaN}')
    table = C.targets(STOP, {"brake4": RELEASE4}, "/crane/motor/speed_command")
    assert C.check_advertised(table, STOP, "cdr", "std_msgs/Bool").type_name == C.BOOL
    for topic, enc, schema in ((STOP, "protobuf", ""), (STOP, "cdr", "std_msgs/msg/String"),
                               ("/crane/status", "cdr", "")):
        with pytest.raises(C.Refused):
            C.check_advertised(table, topic, enc, schema)


# --------------------------------------------------------------------------- the node
def test_channels_services_and_the_same_bytes_as_the_mcap_file(sim):
    c = _client(sim)
    try:
        info = c.server_info
        assert {"clientPublish", "services", "time"} <= set(info["capabilities"])
        assert "cdr" in info["supportedEncodings"]
        topics = c.topics()
        published = {f"/crane/{t}" for t in [*M.TELEMETRY_TOPICS, M.STATUS_TOPIC,
                                              M.APPLIED_ACTIONS_TOPIC]}
        assert set(topics) == published                  # every published topic, no other
        for topic, ch in topics.items():
            assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg"), topic
            assert ch["schema"] == message_definition(ch["schemaName"]), topic
        assert {"/crane/trigger_emergency_stop", "/crane/reset", "/crane/step"} <= set(c.services)
        c.subscribe(sorted(topics))
        wait_for(lambda: sim.step() is not None
                 and _status(sim).get("foxglove_subscribed_clients") == "1",
                 WAIT_S, "the subscription on status")
        first_ns = sim.time_ns
        sim.run_for(0.2)
        # the stop from Foxglove: a client-publish channel, std_msgs/Bool in CDR
        stop_ch = c.advertise(STOP, "std_msgs/msg/Bool")
        release_ch = c.advertise(RELEASE4, "std_msgs/msg/Bool", encoding="json")
        c.publish(stop_ch, C.bool_cdr(True))
        assert sim.step_until(lambda s: s.status["real-time"].get("stop.source") == "foxglove",
                              max_s=5.0)
        assert sim.step_until(lambda s: s.phase == "held", max_s=5.0)   # it holds the load
        actions = sim.applied_actions()
        c.publish(release_ch, json.dumps({"data": False}).encode())
        assert sim.step_until(lambda s: int(s.status["real-time"]["applied_actions"]) > actions,
                              max_s=1.0)
        sim.run_for(0.05)
        last_ns = sim.time_ns
        c.wait(lambda: c.times and c.times[-1] == last_ns, WAIT_S, "the server time")
        path = sim.status()["real-time"]["mcap_file"]
        enc, reply = c.call("/crane/reset", b"\x00\x01\x00\x00\x00")   # Trigger request
        assert enc == "cdr" and reply[4] == 1, reply       # success: true
        wait_for(lambda: sim.step() and sim.status()["real-time"]["run"] == "2", WAIT_S,
                 "run 2")
        recorded, schemas = _file_messages(path)
        for topic, ch in topics.items():
            assert schemas[topic] == (ch["schemaName"], "ros2msg", ch["schema"]), topic
            full = recorded[topic]
            c.wait(lambda: c.received(topic) and c.received(topic)[-1][0] >= full[-1][0]
                   or c.count(topic) >= len(full), WAIT_S, f"{topic} up to the file's end")
            live = _first_run(c.received(topic))
            after = [m[0] for m in full if m[0] >= first_ns]
            assert live and live[0][0] <= max(first_ns + int(0.05e9), after[0]), topic
            want = full[full.index(live[0]):]
            assert live == want, topic       # the same bytes, the same stamps, none lost
        # decoded independently: the values of the file (and the held load)
        decode = _decoder(topics["/crane/rope_force"])
        live_force = [decode(d).wrench.force.z for _, d in c.received("/crane/rope_force")
                      if first_ns <= _ < last_ns]
        assert live_force and live_force[-1] == pytest.approx(
            decode(recorded["/crane/rope_force"][-1][1]).wrench.force.z, rel=1e-3)
        meta = run_meta.read_run_metadata(path)
        assert meta.stop_source == "foxglove"
        acts = [json.loads(_decoder(topics["/crane/applied_actions"])(d).data)
                for _, d in recorded["/crane/applied_actions"]]
        assert [a["source"] for a in acts][-1:] == ["foxglove"], acts
        assert STOP in recorded                              # the stop message, recorded
    finally:
        c.close()


def _first_run(messages):
    """The messages before simulated time went back to 0 (run 2 after the reset)."""
    for i in range(1, len(messages)):
        if messages[i][0] < messages[i - 1][0]:
            return messages[:i]
    return messages


def _status(sim) -> dict:
    return sim.status().get("real-time", {})
