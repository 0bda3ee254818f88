"""A minimal ``foxglove.websocket.v1`` client (the ``websockets`` library), for tests and bench.

It speaks the protocol as Foxglove does, independently of the SDK the node serves it with:
the JSON ops (``serverInfo``, ``advertise``, ``advertiseServices``, ``status``, ``subscribe``,
client ``advertise``) and the binary ones (server Message Data 0x01 with subscription id and
log time, Time 0x02, Service Call Response 0x03; client Message Data 0x01 and Service Call
Request 0x02). A reader thread keeps every message received, per topic, with its log time.
"""
from __future__ import annotations

import json
import socket
import struct
import threading
from typing import Any, Callable

from websockets.sync.client import connect

from crane_brake_sim.testing.timeouts import wait_on_condition

#: the foxglove.websocket.v1 protocol, under the name the SDK's server accepts (its handshake
#: takes only ``foxglove.sdk.v1``, the same protocol renamed); offered with the old name too,
#: as the Foxglove app does
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveClient:
    def __init__(self, url: str, *, open_timeout: float = 60.0, read: bool = True,
                 max_queue: int | None = 4096, rcvbuf: int = 0):
        self.url = url
        sock = None
        if rcvbuf:   # a small receive buffer: a paused client pushes back on the server soon
            host, port = url.removeprefix("ws://").rsplit(":", 1)
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            sock.settimeout(open_timeout)
            sock.connect((host, int(port)))
        self._running = threading.Event()
        self._running.set()
        self.ws = connect(url, sock=sock, subprotocols=SUBPROTOCOLS, open_timeout=open_timeout,
                          max_size=None, max_queue=max_queue, compression=None,
                          proxy=None)   # loopback: never through a proxy from the environment
        # held open until close(): entering says so (websockets >= 17.1 warns otherwise)
        self.ws.__enter__()
        self.cond = threading.Condition()
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[int, dict[str, Any]] = {}          # id -> advertised channel
        self.services: dict[str, dict[str, Any]] = {}          # name -> advertised service
        self.statuses: list[dict[str, Any]] = []
        self.messages: dict[str, list[tuple[int, bytes]]] = {}  # topic -> [(log time, data)]
        self.times: list[int] = []
        self.closed_reason = ""
        self._subs: dict[int, str] = {}                        # subscription id -> topic
        self._next_sub = 1
        self._next_client_channel = 1
        self._responses: dict[int, tuple[str, bytes]] = {}
        self._next_call = 1
        self._reader = None
        if read:
            self._reader = threading.Thread(target=self._read, daemon=True, name="fg-client")
            self._reader.start()

    # ------------------------------------------------------------------ reading
    def _read(self) -> None:
        try:
            for frame in self.ws:
                self._running.wait()
                if isinstance(frame, str):
                    self._on_json(json.loads(frame))
                else:
                    self._on_binary(frame)
        except Exception as exc:  # noqa: BLE001 - connection closed: recorded
            self.closed_reason = repr(exc)
        with self.cond:
            self.closed_reason = self.closed_reason or "closed"
            self.cond.notify_all()

    def _on_json(self, msg: dict[str, Any]) -> None:
        with self.cond:
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch
            elif op == "unadvertise":
                for cid in msg["channelIds"]:
                    self.channels.pop(cid, None)
            elif op == "advertiseServices":
                for srv in msg["services"]:
                    self.services[srv["name"]] = srv
            elif op == "status":
                self.statuses.append(msg)
            elif op == "serviceCallFailure":
                self._responses[msg["callId"]] = ("failure", msg["message"].encode())
            self.cond.notify_all()

    def _on_binary(self, data: bytes) -> None:
        op = data[0]
        with self.cond:
            if op == 1:
                sub, log_time = struct.unpack_from("<IQ", data, 1)
                topic = self._subs.get(sub)
                if topic is not None:
                    self.messages.setdefault(topic, []).append((log_time, bytes(data[13:])))
            elif op == 2:
                self.times.append(struct.unpack_from("<Q", data, 1)[0])
            elif op == 3:
                _, call_id, n = struct.unpack_from("<III", data, 1)
                enc = data[13:13 + n].decode()
                self._responses[call_id] = (enc, bytes(data[13 + n:]))
            self.cond.notify_all()

    def wait(self, pred: Callable[[], Any], timeout: float, what: str):
        return wait_on_condition(self.cond, pred, timeout, what,
                                 lambda: self.closed_reason or "connected")

    # ------------------------------------------------------------------ helpers
    def topics(self) -> dict[str, dict[str, Any]]:
        with self.cond:
            return {ch["topic"]: ch for ch in self.channels.values()}

    def count(self, topic: str) -> int:
        with self.cond:
            return len(self.messages.get(topic, ()))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        with self.cond:
            return list(self.messages.get(topic, ()))

    def subscribe(self, topics) -> None:
        by_topic = self.topics()
        subs = []
        with self.cond:
            for topic in topics:
                sub = self._next_sub
                self._next_sub += 1
                self._subs[sub] = topic
                subs.append({"id": sub, "channelId": by_topic[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def advertise(self, topic: str, schema_name: str, encoding: str = "cdr") -> int:
        cid = self._next_client_channel
        self._next_client_channel += 1
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": cid, "topic": topic, "encoding": encoding, "schemaName": schema_name}]}))
        return cid

    def publish(self, client_channel: int, payload: bytes) -> None:
        self.ws.send(b"\x01" + struct.pack("<I", client_channel) + payload)

    def call(self, name: str, payload: bytes, timeout: float = 60.0,
             encoding: str = "cdr") -> tuple[str, bytes]:
        self.wait(lambda: name in self.services, timeout, f"service {name}")
        with self.cond:
            call_id = self._next_call
            self._next_call += 1
            service_id = self.services[name]["id"]
        enc = encoding.encode()
        self.ws.send(b"\x02" + struct.pack("<III", service_id, call_id, len(enc)) + enc
                     + payload)
        return self.wait(lambda: self._responses.get(call_id), timeout, f"{name} response")

    def pause(self) -> None:
        """Stop reading (a stalled client: the socket fills, the server's queue for it
        overflows); :meth:`resume` reads on."""
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    def abort(self) -> None:
        """Drop the TCP connection without a WebSocket close (a client that vanishes)."""
        try:
            self.ws.socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.ws.socket.close()

    def close(self) -> None:
        self._running.set()
        try:
            self.ws.close()
        except Exception:  # noqa: BLE001
            pass
        if self._reader is not None:
            self._reader.join(timeout=10)
