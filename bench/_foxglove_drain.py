"""A Foxglove client that costs next to nothing: subscribe to every channel, then read and
count bytes without parsing frames (for bench/node_timing.py --foxglove: the node's cost, not
a Python client's). Usage: ``python _foxglove_drain.py ws://127.0.0.1:PORT CHANNELS``; runs
until its standard input closes, then prints the bytes received."""
from __future__ import annotations

import base64
import json
import os
import socket
import struct
import sys
import threading


def _frame(sock_file) -> tuple[int, bytes]:
    b0, b1 = sock_file.read(2)
    n = b1 & 0x7F
    if n == 126:
        n = struct.unpack(">H", sock_file.read(2))[0]
    elif n == 127:
        n = struct.unpack(">Q", sock_file.read(8))[0]
    return b0 & 0x0F, sock_file.read(n)


def _masked_text(payload: bytes) -> bytes:
    mask = os.urandom(4)
    n = len(payload)
    head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else
                            bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                            bytes([0x80 | 127]) + struct.pack(">Q", n))
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def main() -> int:
    url, want = sys.argv[1], int(sys.argv[2])
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    sock = socket.create_connection((host, int(port)), timeout=60)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n"
                  "\r\n").encode())
    f = sock.makefile("rb")
    status = f.readline()
    if b" 101 " not in status:
        raise SystemExit(f"handshake refused: {status!r}")
    while f.readline() not in (b"\r\n", b""):
        pass
    channels = {}
    while len(channels) < want:
        op, data = _frame(f)
        if op == 1:
            msg = json.loads(data)
            if msg.get("op") == "advertise":
                channels.update({ch["id"]: ch["topic"] for ch in msg["channels"]})
    subs = [{"id": i + 1, "channelId": cid} for i, cid in enumerate(sorted(channels))]
    sock.sendall(_masked_text(json.dumps({"op": "subscribe", "subscriptions": subs}).encode()))
    print("subscribed", flush=True)
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    total = 0   # (what the reader above still buffers is not counted: a few frames)
    sock.settimeout(0.5)
    while not done.is_set():
        try:
            chunk = sock.recv(1 << 20)
        except socket.timeout:
            continue
        if not chunk:
            break
        total += len(chunk)
    print(total, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
