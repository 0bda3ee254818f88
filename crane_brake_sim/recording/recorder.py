"""One run of the node -> one MCAP file.

The simulation thread writes each message's CDR bytes (the very bytes it publishes) straight
into :class:`~crane_brake_sim.recording.mcap_ros2.Ros2McapWriter` (a few microseconds per message;
a chunk is compressed and handed to the OS when it is full) and calls :meth:`RunRecorder.tick`
once per tick, which flushes the chunk in progress about once per ``flush_period_s``: a killed
process leaves a file readable up to the last flush. Writing on the simulation thread rather
than on a writer thread of its own is deliberate: a second CPU-bound Python thread makes the
simulation thread wait for the GIL after every publish (the convoy effect), which costs far
more than the writes. :meth:`close` adds the closing metadata and finishes the file (summary
section with statistics, indexes, footer); it is idempotent. :meth:`discard` closes the file
and removes it (a recording that could not be set up is not left behind, header only).
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Mapping

from crane_brake_sim.recording.mcap_ros2 import Ros2McapWriter

DEFAULT_CHUNK_SIZE = 128 * 1024


class RunRecorder:
    def __init__(self, path: str | os.PathLike, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period_s: float = 1.0):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        existed = self.path.exists()
        try:
            self._writer = Ros2McapWriter(self.path, chunk_size=chunk_size)
        except BaseException:
            if not existed:  # opened, then the header could not be written: remove it
                self.path.unlink(missing_ok=True)
            raise
        self._flush_period_ns = int(flush_period_s * 1e9)
        self._next_flush_ns = time.monotonic_ns() + self._flush_period_ns
        self._closed = False
        self.error: BaseException | None = None

    def add_topic(self, topic: str, msg_type: str, qos: Any = None) -> None:
        self._writer.add_topic(topic, msg_type, qos)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        if self._closed or self.error is not None:
            return
        try:
            self._writer.write(topic, data, log_time_ns, publish_time_ns)
        except Exception as exc:  # noqa: BLE001 - e.g. disk full: reported on status
            self.error = exc

    def write_sample(self, topics, datas, stamp_ns: int) -> None:
        """All topics of one sample instant (log and publish time = its stamp), in one call."""
        if self._closed or self.error is not None:
            return
        write = self._writer.write
        try:
            for topic, data in zip(topics, datas):
                if data is not None:  # None: a sensor in dropout
                    write(topic, data, stamp_ns, stamp_ns)
        except Exception as exc:  # noqa: BLE001 - e.g. disk full: reported on status
            self.error = exc

    def tick(self, mono_ns: int) -> None:
        """Flush the chunk in progress if the flush period has passed."""
        if mono_ns >= self._next_flush_ns and not self._closed and self.error is None:
            self._next_flush_ns = mono_ns + self._flush_period_ns
            try:
                self._writer.flush()
            except Exception as exc:  # noqa: BLE001
                self.error = exc

    def size_estimate(self) -> int:
        """Bytes the file holds once the buffered chunk is written (an upper bound)."""
        return self._writer.size_estimate()

    @property
    def messages_written(self) -> int:
        return self._writer.message_count

    @property
    def closed(self) -> bool:
        return self._closed

    def discard(self) -> None:
        """Close the file and remove it (setting the recording up failed); never raises."""
        self._closed = True
        try:
            self._writer.close()
        except Exception:  # noqa: BLE001 - the file goes anyway
            pass
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass

    def close(self, metadata: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        """Write the metadata records and finish the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            for name, data in (metadata or {}).items():
                self.add_metadata(name, data)
        finally:
            self._writer.close()
