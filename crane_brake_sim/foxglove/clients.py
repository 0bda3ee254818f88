"""Per-client figures of the Foxglove server: what the node knows of each subscribed client.

The SDK (foxglove-sdk 0.30) keeps a bounded queue per client and, when it is full, drops the
client's oldest message; its Python API gives no drop count (``send_lossy`` returns one, which
the SDK discards). What the node can know, it counts here, per client:

* **subscribed channels** and **since when** (its first subscription; the SDK does not name the
  client on connection);
* **messages offered**: handed to the SDK on the channels it is subscribed to, from each
  subscription on (per-channel counters the simulation thread bumps; summed here on demand);
* **loss reports**: the SDK logs ``outbox for client <address> full`` (Rust ``tracing``,
  bridged into Python's :mod:`logging` by pyo3-log) when it had to drop a message of that
  client, **at most once every 30 s over all clients** (a process-wide throttle). So a report
  says "this client lost messages"; it is not how many, and while one client's report holds the
  throttle, another client's losses go unreported. The address is matched to the client id
  through the SDK's debug line ``Client <address> subscribed to channel ...``, which it logs on
  the same OS thread right before calling ``on_subscribe``. A client whose address was not
  learned (the SDK's logging not reaching Python, e.g. ``FOXGLOVE_LOG_LEVEL`` set below
  ``debug``) shows its loss reports as ``unknown``, never 0.
"""
from __future__ import annotations

import logging
import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

#: the SDK's Rust modules, as pyo3-log names their Python loggers
SDK_CLIENT_LOGGER = "foxglove.websocket.connected_client"
SUBSCRIBED_LINE = re.compile(r"^Client (\S+) subscribed to channel \d+ with subscription id \d+$")
OUTBOX_FULL_LINE = re.compile(r"^outbox for client (\S+) full$")
UNKNOWN = "unknown"


@dataclass
class _Client:
    since: float                                   # monotonic, first subscription
    address: str | None = None
    at_subscribe: dict[int, int] = field(default_factory=dict)   # channel id -> count then
    offered_before: int = 0                        # from channels it has left
    loss_reports: int = 0


class ClientBook:
    """Subscriptions, offers and loss reports per client (any thread; see the module doc).

    ``channel_index`` maps the SDK's channel id to the index of its counter in ``counts``,
    the list the simulation thread increments (one ``+= 1`` per message handed to the SDK)."""

    def __init__(self, channel_index: dict[int, int], counts: list[int],
                 warn: Callable[[str], None]):
        self._index = channel_index
        self._counts = counts
        self._warn = warn
        self._lock = threading.Lock()
        self._clients: dict[int, _Client] = {}
        self._last_address: dict[int, str] = {}      # OS thread -> address it just logged
        self._reports: dict[str, int] = {}           # address -> reports (clients gone too)
        self.loss_reports = 0                        # every report, any client

    # ------------------------------------------------------------------ the SDK's callbacks
    def subscribed(self, client_id: int, channel_id: int, delta: int) -> None:
        address = self._last_address.pop(threading.get_ident(), None) if delta > 0 else None
        count = self._count(channel_id)
        with self._lock:
            client = self._clients.get(client_id)
            if delta > 0:
                if client is None:
                    client = self._clients[client_id] = _Client(since=time.monotonic())
                if address is not None and client.address is None:
                    client.address = address
                    client.loss_reports = self._reports.get(address, 0)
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
        m = SUBSCRIBED_LINE.match(message)
        if m:   # on_subscribe follows on this thread
            self._last_address[threading.get_ident()] = m.group(1)
            return
        m = OUTBOX_FULL_LINE.match(message)
        if m:
            self._loss_reported(m.group(1))
        elif record.levelno >= logging.WARNING:
            self._warn(f"foxglove-sdk: {message}")

    def _loss_reported(self, address: str) -> None:
        with self._lock:
            self.loss_reports += 1
            self._reports[address] = self._reports.get(address, 0) + 1
            ids = [cid for cid, c in self._clients.items() if c.address == address]
            for cid in ids:
                self._clients[cid].loss_reports += 1
        who = f"client {ids[0]} ({address})" if ids else f"client {address}"
        self._warn(f"foxglove: {who} falls behind: the SDK drops its oldest queued messages "
                   "(it says so at most every 30 s)")

    # ------------------------------------------------------------------ status
    def _count(self, channel_id: int) -> int:
        i = self._index.get(channel_id)
        return 0 if i is None else self._counts[i]

    def status(self) -> dict[str, Any]:
        """``foxglove_client.<id>`` (its address) and ``foxglove_client.<id>.<figure>`` keys
        for every subscribed client."""
        now = time.monotonic()
        out: dict[str, Any] = {}
        with self._lock:
            clients = sorted(self._clients.items())
            for cid, c in clients:
                offered = c.offered_before + sum(self._count(ch) - start
                                                 for ch, start in c.at_subscribe.items())
                key = f"foxglove_client.{cid}"
                out[key] = c.address or UNKNOWN
                out[f"{key}.channels"] = len(c.at_subscribe)
                out[f"{key}.subscribed_s"] = round(now - c.since, 1)
                out[f"{key}.offered"] = offered
                out[f"{key}.loss_reports"] = c.loss_reports if c.address else UNKNOWN
        return out


class SdkLogHandler(logging.Handler):
    """Hands the SDK's client log records to a :class:`ClientBook`."""

    def __init__(self, book: ClientBook):
        super().__init__(logging.DEBUG)
        self.book = book

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.book.sdk_log(record)
        except Exception:  # noqa: BLE001 - a log line never breaks the SDK's thread
            self.handleError(record)


def attach(book: ClientBook) -> SdkLogHandler:
    """Listen to the SDK's client log lines (before the server starts: pyo3-log caches the
    loggers' levels at their first record). Their debug lines stop here (not propagated: a
    root handler would print them); warnings and errors go to the node's log (the book)."""
    handler = SdkLogHandler(book)
    logger = logging.getLogger(SDK_CLIENT_LOGGER)
    logger.setLevel(logging.DEBUG)
    logger.propagate = False
    logger.addHandler(handler)
    return handler


def detach(handler: SdkLogHandler) -> None:
    logger = logging.getLogger(SDK_CLIENT_LOGGER)
    logger.removeHandler(handler)
    if not logger.handlers:
        logger.propagate = True
