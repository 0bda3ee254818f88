"""The node as a Foxglove WebSocket server (issue 24), tested with an independent client.

The client (:mod:`crane_brake_sim.testing.foxglove_client`, the ``websockets`` library) speaks
the foxglove.websocket.v1 protocol; the CDR is decoded with mcap-ros2-support's decoder from
the schema the server advertises. One lockstep node serves the module: lockstep loses no
sample, so live and file must agree byte for byte, whatever the machine's load.
"""
from __future__ import annotations

import json
import logging
import socket
import struct
import threading
import time

import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from crane_brake_sim.foxglove import clients as K
from crane_brake_sim.foxglove import commands as C
from crane_brake_sim.model.actions import DriveTakeover
from crane_brake_sim.recording import run_metadata as run_meta
from crane_brake_sim.recording.mcap_ros2 import message_definition
from crane_brake_sim.ros import messages as M
from crane_brake_sim.testing.foxglove_client import FoxgloveClient
from crane_brake_sim.testing.harness import NodeProcess, reserve_domain, wait_for
from crane_brake_sim.testing.sim import module_fixtures
from crane_brake_sim.testing.timeouts import Timeouts

WAIT_S = 120.0
STOP = "/crane/emergency_stop"
RELEASE4 = "/crane/brakes/brake4/release"
PARAMS = {"rope_length_m": 30.0, "foxglove.enabled": True, "foxglove.port": 0}

sim, _node, _peer = module_fixtures("foxglove", PARAMS, first_step=True)


def _url(sim) -> str:
    return sim.status()["real-time"]["foxglove_url"]


def _client(sim, **kw) -> FoxgloveClient:
    c = FoxgloveClient(_url(sim), **kw)
    c.wait(lambda: c.server_info and len(c.channels) >= 12, WAIT_S, "the channels")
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
    table = C.targets(STOP, {"brake4": RELEASE4}, "/crane/motor/speed_command",
                      "/crane/motor/drive_takeover")
    assert C.check_advertised(table, STOP, "cdr", "std_msgs/Bool").type_name == C.BOOL
    takeover = C.check_advertised(table, "/crane/motor/drive_takeover", "json", "std_msgs/Bool")
    cmd = takeover.command("cdr", C.bool_cdr(True))
    assert cmd.action == DriveTakeover() and cmd.source == "foxglove"
    with pytest.raises(C.Refused, match="only a stop switches the drive off"):
        takeover.command("json", b'{"data": false}')
    for topic, enc, schema in ((STOP, "protobuf", ""), (STOP, "cdr", "std_msgs/msg/String"),
                               ("/crane/status", "cdr", "")):
        with pytest.raises(C.Refused):
            C.check_advertised(table, topic, enc, schema)


def _sdk_record(message: str, level=logging.INFO, name=K.SDK_LOGGER + ".server"):
    return logging.LogRecord(name, level, "server.rs", 1, message, None, None)


def test_client_book_counts_offers_per_client_and_loss_reports_per_connection():
    counts = [0, 0, 0]
    warnings = []
    book = K.ClientBook({7: 0, 8: 1, 9: 2}, counts, warnings.append)
    assert book.status() == {"foxglove_loss_reports": "unknown"}   # no line from the SDK yet
    book.sdk_log(_sdk_record("Started server on 127.0.0.1:8765"))
    book.sdk_log(_sdk_record("Registered client 127.0.0.1:5001"))
    book.sdk_log(_sdk_record("Registered client 127.0.0.1:5002"))
    book.subscribed(1, 7, +1)
    book.subscribed(2, 8, +1)
    counts[0] += 5
    counts[1] += 3
    book.sdk_log(_sdk_record("outbox for client 127.0.0.1:5002 full"))
    book.sdk_log(_sdk_record("outbox for client 127.0.0.1:5999 full"))   # not registered
    st = book.status()
    assert st["foxglove_loss_reports"] == 2
    assert (st["foxglove_client.1.channels"], st["foxglove_client.1.offered"]) == (1, 5)
    assert (st["foxglove_client.2.channels"], st["foxglove_client.2.offered"]) == (1, 3)
    assert (st["foxglove_connection.1"], st["foxglove_connection.1.loss_reports"]) \
        == ("127.0.0.1:5001", 0)
    assert (st["foxglove_connection.2"], st["foxglove_connection.2.loss_reports"]) \
        == ("127.0.0.1:5002", 1)
    assert len(warnings) == 2 and "connection 2 (127.0.0.1:5002)" in warnings[0]
    book.sdk_log(_sdk_record("Invalid message from 127.0.0.1:5001: x", logging.ERROR))
    assert warnings[-1] == "foxglove-sdk: Invalid message from 127.0.0.1:5001: x"
    book.subscribed(1, 9, +1)       # a second channel, counted from its subscription on
    counts[2] += 4
    counts[0] += 1
    book.subscribed(1, 7, -1)       # left: what it was offered there stays counted
    counts[0] += 100
    assert book.status()["foxglove_client.1.offered"] == 10
    book.subscribed(1, 9, -1)
    book.subscribed(2, 8, -1)
    book.sdk_log(_sdk_record("Unregistered client 127.0.0.1:5001"))
    book.sdk_log(_sdk_record("Unregistered client 127.0.0.1:5002"))
    assert book.status() == {"foxglove_loss_reports": 2} and book.subscribed_clients() == 0


# --------------------------------------------------------------------------- the node
def test_channels_services_and_the_same_bytes_as_the_mcap_file(sim):
    c = _client(sim)
    try:
        info = c.server_info
        assert {"clientPublish", "services", "time"} <= set(info["capabilities"])
        assert "cdr" in info["supportedEncodings"]
        topics = c.topics()
        recorded = {f"/crane/{t}" for t in [*M.TELEMETRY_TOPICS, M.STATUS_TOPIC,
                                             M.APPLIED_ACTIONS_TOPIC, M.EMERGENCY_STOP_TOPIC]}
        assert set(topics) == recorded                  # the MCAP file's topics, no other
        for topic, ch in topics.items():
            assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg"), topic
            assert ch["schema"] == message_definition(ch["schemaName"]), topic
        # the services come in a message of their own, which may follow the channels
        wanted = {"/crane/trigger_emergency_stop", "/crane/reset", "/crane/step"}
        c.wait(lambda: wanted <= set(c.services), WAIT_S, f"the services {sorted(wanted)}")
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
        # brake 4 lifted again (it dropped with the stop: a drop now would change nothing and be
        # refused, not applied)
        c.publish(release_ch, json.dumps({"data": True}).encode())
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
            c.wait(lambda: full[-1] in c.received(topic), WAIT_S,
                   f"{topic} up to the file's end")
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
        assert recorded[STOP] == _first_run(c.received(STOP))   # the stop, live and in the file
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


def test_garbage_frames_and_refused_channels_leave_the_node_running(sim):
    c = _client(sim)
    try:
        c.ws.send("not json")
        c.ws.send('{"op": "nope"}')
        c.ws.send(b"\xff\x00garbage")
        c.ws.send(b"\x01\x00")                                # message data, too short
        c.publish(4242, C.bool_cdr(True))                     # never advertised
        bad = c.advertise("/crane/status", "diagnostic_msgs/msg/DiagnosticArray")
        c.publish(bad, b"\x00\x01\x00\x00junk")
        release = c.advertise(RELEASE4, "std_msgs/msg/Bool")
        c.publish(release, b"\x00\x01\x00\x00\x07")          # not a Bool
        c.wait(lambda: any("takes no messages" in s.get("message", "") for s in c.statuses),
               WAIT_S, "the server's word on the refused channel")
        # subscriptions to a channel it already has, while the simulation publishes on it (the
        # SDK answers them holding the client's lock the publishing thread takes)
        c.subscribe(["/crane/shaft_torques"])
        dup = threading.Thread(target=lambda: [c.subscribe(["/crane/shaft_torques"])
                                               for _ in range(50)])
        dup.start()
        sim.step(20)
        dup.join(WAIT_S)
        c.wait(lambda: any("already subscribed" in s.get("message", "") for s in c.statuses),
               WAIT_S, "the server's word on the repeated subscription")
    finally:
        c.close()
    with socket.create_connection(("127.0.0.1", int(_url(sim).rsplit(":", 1)[1])), 30) as raw:
        raw.sendall(b"\x16\x03\x01 not http at all\r\n\r\n" + bytes(range(256)))
    stop_before = _status(sim).get("stop.source")
    rt = wait_for(lambda: sim.step() is not None and int(_status(sim).get(
        "foxglove_refused", 0)) >= 2 and _status(sim), WAIT_S, "the refusals on status")
    assert rt.get("stop.source") == stop_before               # nothing acted on the run
    c = _client(sim)                                          # and the server still serves
    c.close()


def test_twenty_clients_at_once_and_one_that_vanishes_mid_run(sim):
    clients, errors = [], []

    def connect():
        try:
            c = _client(sim)
            c.subscribe(["/crane/shaft_torques", "/crane/status"])
            clients.append(c)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=connect) for _ in range(20)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(WAIT_S)
    try:
        assert not errors and len(clients) == 20, errors
        wait_for(lambda: sim.step() is not None
                 and _status(sim).get("foxglove_subscribed_clients") == "20", WAIT_S,
                 "20 subscribed clients")
        clients[0].abort()                                     # gone, no close handshake
        start = sim.time_ns
        sim.step(20)
        for c in clients[1:]:
            c.wait(lambda: any(ns >= sim.time_ns for ns, _ in c.received(
                "/crane/shaft_torques")[-5:]), WAIT_S, "the samples up to now")
            got = [ns for ns, _ in c.received("/crane/shaft_torques") if ns > start]
            assert len(got) == 20                              # every sample, in order
    finally:
        for c in clients:
            c.close()
    wait_for(lambda: sim.step() is not None
             and _status(sim).get("foxglove_subscribed_clients") == "0", WAIT_S,
             "the clients gone from status")


def test_a_stalled_client_loses_only_its_own_messages(tmp_path):
    from crane_brake_sim.testing import CraneSim

    # the healthy client shares this process (and its GIL) with the ROS peer: room for a few
    # steps of lag (1100 messages a step), far less than what the stalled one is sent
    params = {**PARAMS, "foxglove.queue_messages": 6000}
    with CraneSim(tmp_path, params, step_s=0.1) as s:
        s.step()
        healthy, stalled = _client(s), _client(s, rcvbuf=4096, max_queue=1)
        try:
            topics = sorted(healthy.topics())
            healthy.subscribe(topics)
            stalled.subscribe(topics)
            wait_for(lambda: s.step() is not None
                     and _status(s).get("foxglove_subscribed_clients") == "2", WAIT_S,
                     "both subscribed")
            stalled.pause()
            start = s.time_ns
            s.step(80)                        # 8 s: 8000 samples, 88000 messages
            end = s.time_ns
            healthy.wait(lambda: any(ns >= end for ns, _ in healthy.received(
                "/crane/shaft_torques")[-3:]), WAIT_S, "the healthy client's samples")
            got = [ns for ns, _ in healthy.received("/crane/shaft_torques") if ns > start]
            assert len(got) == 8000 and got == sorted(got)     # it lost nothing
            # on status: the SDK reported the stalled connection's losses, not the other's
            conns = {_address(c): c for c in (healthy, stalled)}
            st = wait_for(lambda: s.step() is not None and int(_connections(
                _status(s), conns).get(stalled, {}).get("loss_reports", "0")) >= 1
                and _status(s), Timeouts.resolve().service,
                "the stalled connection's loss report on status")
            by_conn = _connections(st, conns)
            assert by_conn[healthy]["loss_reports"] == "0"
            assert int(st["foxglove_loss_reports"]) >= 1
            # both subscribed before the 80 steps: each offered at least what the healthy one
            # got of them (it lost nothing)
            sent = sum(1 for t in topics for ns, _ in healthy.received(t) if ns > start)
            assert sent >= 8000 * 9
            offered = {k: v for k, v in st.items() if k.startswith("foxglove_client.")
                       and k.endswith(".offered")}
            assert len(offered) == 2 and all(int(v) >= sent for v in offered.values())
            assert [v for k, v in st.items() if k.startswith("foxglove_client.")
                    and k.endswith(".channels")] == [str(len(topics))] * 2
            stalled.resume()
            stalled.wait(lambda: any(ns >= end for ns, _ in stalled.received(
                "/crane/shaft_torques")[-3:]), WAIT_S, "the stalled client catching up")
            lost = [ns for ns, _ in stalled.received("/crane/shaft_torques") if ns > start]
            assert len(lost) < 8000 and lost == sorted(lost)   # its own oldest, dropped
            assert s.step() > end * 1e-9                        # and the node runs on
        finally:
            healthy.close()
            stalled.close()


def _address(client) -> str:
    host, port = client.ws.socket.getsockname()[:2]
    return f"{host}:{port}"


def _connections(status: dict, clients: dict) -> dict:
    """{client: {"connected_s": ..., "loss_reports": ...}} from status, each client found by
    its address (``foxglove_connection.<n>``)."""
    out = {}
    for key, value in status.items():
        if key.startswith("foxglove_connection.") and value in clients:
            out[clients[value]] = {field: status.get(f"{key}.{field}")
                                   for field in ("connected_s", "loss_reports")}
    return out


def test_a_taken_port_fails_at_start_naming_it(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        domain = reserve_domain()
        try:
            node = NodeProcess(tmp_path, domain.domain_id,
                               {"foxglove.enabled": True, "foxglove.port": port})
            node.proc.wait(WAIT_S)
            log = node.log()
            assert node.stop() == 2, log
            assert f"foxglove.port = {port}" in log, log
        finally:
            domain.release()


def test_the_layouts_stop_button_publishes_what_the_node_takes():
    from crane_brake_sim.model.parameters import config_dir

    layout = json.loads((config_dir() / "foxglove_layout.json").read_text())
    button = layout["configById"]["Publish!estop"]
    table = C.targets(STOP, {"brake4": RELEASE4}, "/crane/motor/speed_command")
    target = C.check_advertised(table, button["topicName"], "json", button["datatype"])
    assert isinstance(target.command("json", button["value"].encode()), C.EmergencyStop)
    assert "Publish!estop" in json.dumps(layout["layout"])


@pytest.mark.parametrize("clock_mode", ["wall", "sim"])
def test_wall_and_sim_clock_the_same_stamps_live_as_in_the_file(tmp_path, clock_mode):
    """Every message a client gets is in the MCAP file with the same log time and bytes (in
    wall mode the node clock, in sim the simulated time, advertised as the server's time)."""
    from crane_brake_sim.testing.harness import matched_peer, running_node

    domain = reserve_domain()
    params = {**PARAMS, "clock_mode": clock_mode}
    try:
        with running_node(tmp_path, domain.domain_id, params) as node, \
                matched_peer(node) as peer:
            url = wait_for(lambda: peer.status_value("real-time", "foxglove_url"), WAIT_S,
                           "the Foxglove url on status")
            c = FoxgloveClient(url)
            try:
                c.wait(lambda: len(c.channels) >= 12, WAIT_S, "the channels")
                assert ("time" in c.server_info["capabilities"]) == (clock_mode == "sim")
                c.subscribe(["/crane/rope_force", "/crane/status"])
                c.wait(lambda: c.count("/crane/rope_force") >= 300
                       and c.count("/crane/status") >= 3, WAIT_S, "messages")
                stamps = [ns for ns, _ in c.received("/crane/rope_force")]
                if clock_mode == "sim":    # simulated time from 0, and the server's time
                    c.wait(lambda: c.times and c.times[-1] >= stamps[0], WAIT_S,
                           "the server time")
                    assert stamps[-1] < 3600e9 and c.times == sorted(c.times)
                else:                      # the node clock: the system clock
                    assert abs(stamps[-1] - time.time_ns()) < 600e9 and not c.times
            finally:
                c.close()
            live = {t: c.received(t) for t in ("/crane/rope_force", "/crane/status")}
            assert node.stop() == 0
        recorded, _ = _file_messages(node.mcap_files()[0])
        for topic, messages in live.items():
            in_file = set(recorded[topic])
            assert messages and all(m in in_file for m in messages), topic
    finally:
        domain.release()
