"""Per-client figures of the Foxglove server: what the node can know of each client.

The SDK (foxglove-sdk 0.30) keeps a bounded queue per client and, when it is full, drops the
client's oldest message; it gives no drop count (its ``send_lossy`` returns one, which the
server discards; no callback or method of the Python API says so). What the node can know it
keeps here, in two tables, because the SDK names a client by its id in the listener's
callbacks and by its address in its log lines, and never by both at once:

* **per client id** (from ``on_subscribe`` / ``on_unsubscribe``): its subscribed channels,
  since when (its first subscription), and the **messages offered**: handed to the SDK on
  its channels, from each subscription on (per-channel counters the simulation thread bumps,
  summed here on demand);
* **per connection, by address** (from the SDK's ``info`` log lines, Rust ``tracing`` bridged
  into Python's :mod:`logging` by pyo3-log): ``Registered client <address>`` (connected
  since), ``Unregistered client <address>`` (gone), and ``outbox for client <address> full``,
  which the SDK logs when it had to drop a message of that client, **at most once every 30 s
  over all clients** (one throttle for the process): a **loss report**. It says "this client
  lost messages"; it is not how many, and while one client's report holds the throttle,
  another client's losses go unreported.

Only ``info`` and above is taken from the SDK: its ``debug`` lines (one names both address and
subscription) are logged from its threads while holding a client's lock that the simulation
thread takes with the GIL held (``Channel.log``), so turning them on could deadlock the node.
The SDK's ``Started server`` line proves its log lines reach this handler; without it (e.g.
``FOXGLOVE_LOG_LEVEL`` set to ``warn``) the loss reports read ``unknown``, never 0.
"""
from __future__ import annotations

import logging
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

#: the SDK's Rust module ``foxglove::websocket`` and its children, as pyo3-log names them
SDK_LOGGER = "foxglove.websocket"
STARTED_LINE = re.compile(r"^Started server on ")
REGISTERED_LINE = re.compile(r"^Registered client (\S+)$")
UNREGISTERED_LINE = re.compile(r"^Unregistered client (\S+)$")
OUTBOX_FULL_LINE = re.compile(r"^outbox for client (\S+) full$")
UNKNOWN = "unknown"


@dataclass
class _Client:
    since: float                                                # monotonic, first subscription
    at_subscribe: dict[int, int] = field(default_factory=dict)  # channel id -> its count then
    offered_before: int = 0                                     # on channels it has left


@dataclass
class _Connection:
    number: int
    address: str
    since: float                                                # monotonic, registered
    loss_reports: int = 0


class ClientBook:
    """Subscriptions and offers per client id, connections and loss reports per address
    (any thread; see the module doc).

    ``channel_index`` maps the SDK's channel id to the index of its counter in ``counts``,
    the list the simulation thread increments (one ``+= 1`` per message handed to the SDK)."""

    def __init__(self, channel_index: dict[int, int], counts: list[int],
                 warn: Callable[[str], None]):
        self._index = channel_index
        self._counts = counts
        self._warn = warn
        self._lock = threading.Lock()
        self._clients: dict[int, _Client] = {}
        self._connections: dict[str, _Connection] = {}
        self._next_connection = 1
        self.reporting = False        # the SDK's log lines reach us (its "Started server")
        self.loss_reports = 0         # every report, any connection, gone ones too

    # ------------------------------------------------------------------ the SDK's callbacks
    def subscribed(self, client_id: int, channel_id: int, delta: int) -> None:
        count = self._count(channel_id)
        with self._lock:
            client = self._clients.get(client_id)
            if delta > 0:
                if client is None:
                    client = self._clients[client_id] = _Client(since=time.monotonic())
                client.at_subscribe.setdefault(channel_id, count)
            elif client is not None:
                start = client.at_subscribe.pop(channel_id, None)
                if start is not None:
                    client.offered_before += count - start
                if not client.at_subscribe:
                    del self._clients[client_id]   # gone (or left every channel)

    def subscribed_clients(self) -> int:
        with self._lock:
            return len(self._clients)

    # ------------------------------------------------------------------ the SDK's log lines
    def sdk_log(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if m := OUTBOX_FULL_LINE.match(message):
            self._loss_reported(m.group(1))
        elif m := REGISTERED_LINE.match(message):
            with self._lock:
                self._connections[m.group(1)] = _Connection(
                    self._next_connection, m.group(1), time.monotonic())
                self._next_connection += 1
        elif m := UNREGISTERED_LINE.match(message):
            with self._lock:
                self._connections.pop(m.group(1), None)
        elif STARTED_LINE.match(message):
            self.reporting = True
        elif record.levelno >= logging.WARNING:
            self._warn(f"foxglove-sdk: {message}")

    def _loss_reported(self, address: str) -> None:
        with self._lock:
            self.loss_reports += 1
            conn = self._connections.get(address)
            if conn is not None:
                conn.loss_reports += 1
        who = f"connection {conn.number} ({address})" if conn else f"client {address}"
        self._warn(f"foxglove: {who} falls behind: the SDK drops its oldest queued messages "
                   "(it says so at most every 30 s)")

    # ------------------------------------------------------------------ status
    def _count(self, channel_id: int) -> int:
        i = self._index.get(channel_id)
        return 0 if i is None else self._counts[i]

    def status(self) -> dict[str, Any]:
        """``foxglove_client.<id>.<figure>`` for every subscribed client,
        ``foxglove_connection.<n>`` (its address) and ``foxglove_connection.<n>.<figure>`` for
        every connection, ``foxglove_loss_reports``."""
        now = time.monotonic()
        out: dict[str, Any] = {"foxglove_loss_reports":
                               self.loss_reports if self.reporting else UNKNOWN}
        with self._lock:
            for cid, c in sorted(self._clients.items()):
                key = f"foxglove_client.{cid}"
                out[f"{key}.channels"] = len(c.at_subscribe)
                out[f"{key}.subscribed_s"] = round(now - c.since, 1)
                out[f"{key}.offered"] = c.offered_before + sum(
                    self._count(ch) - start for ch, start in c.at_subscribe.items())
            for conn in sorted(self._connections.values(), key=lambda c: c.number):
                key = f"foxglove_connection.{conn.number}"
                out[key] = conn.address
                out[f"{key}.connected_s"] = round(now - conn.since, 1)
                out[f"{key}.loss_reports"] = conn.loss_reports
        return out


class SdkLogHandler(logging.Handler):
    """Hands the SDK's log records to a :class:`ClientBook`."""

    def __init__(self, book: ClientBook):
        super().__init__(logging.INFO)
        self.book = book

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.book.sdk_log(record)
        except Exception:  # noqa: BLE001 - a log line never breaks the SDK's thread
            self.handleError(record)


def attach(book: ClientBook) -> SdkLogHandler:
    """Listen to the SDK's ``info`` lines and above (before the server starts: pyo3-log caches
    the loggers' levels at their first record). They stop here (not propagated: a root handler
    would print every connection); its warnings and errors go to the node's log (the book)."""
    handler = SdkLogHandler(book)
    logger = logging.getLogger(SDK_LOGGER)
    logger.setLevel(logging.INFO)   # never DEBUG: see the module doc (a deadlock)
    logger.propagate = False
    logger.addHandler(handler)
    return handler


def detach(handler: SdkLogHandler) -> None:
    logger = logging.getLogger(SDK_LOGGER)
    logger.removeHandler(handler)
    if not logger.handlers:
        logger.propagate = True
