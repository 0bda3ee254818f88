"""What can still be read of a finished MCAP file that is damaged inside (no ROS).

A file whose writer was killed ends early: the stream reader reads it up to the cut and that is
all there is. A *finished* file (summary section and footer at the end) that fails in the
middle is another matter: the stream reader stops at the damaged chunk and everything after
it, often most of the file, would be dropped without a word. :func:`salvage` reads such a file
chunk by chunk through its chunk index, skips the chunks that cannot be read (CRC or
decompression error, a bad record) and counts what the summary's statistics say is missing,
so the caller can say how much was lost.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import BinaryIO


@dataclass
class Salvage:
    schemas: dict = field(default_factory=dict)         # id -> Schema
    channels: dict = field(default_factory=dict)        # id -> Channel
    raw: dict = field(default_factory=dict)             # channel id -> [(log_time, data)]
    metadata: list = field(default_factory=list)        # (name, {key: value})
    chunks: int = 0
    bad_chunks: list[int] = field(default_factory=list)  # byte offsets of unreadable chunks
    expected: dict[int, int] = field(default_factory=dict)  # channel id -> messages written

    def lost(self, channel_id: int) -> int:
        return max(0, self.expected.get(channel_id, 0) - len(self.raw.get(channel_id, [])))


def salvage(f: BinaryIO) -> Salvage | None:
    """The readable chunks of a finished file; None if it has no readable summary (a file cut
    by a kill, or one whose index is itself damaged: the stream read is then all there is)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import SeekingReader
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import breakup_chunk

    try:
        f.seek(0, io.SEEK_SET)
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
    except Exception:  # noqa: BLE001 - no footer, bad summary: nothing to go by
        return None
    if summary is None or not summary.chunk_indexes or summary.statistics is None:
        return None
    out = Salvage(schemas=dict(summary.schemas), channels=dict(summary.channels),
                  chunks=len(summary.chunk_indexes),
                  expected=dict(summary.statistics.channel_message_counts))
    for index in summary.chunk_indexes:
        try:
            f.seek(index.chunk_start_offset + 1 + 8, io.SEEK_SET)
            chunk = Chunk.read(ReadDataStream(f))
            records = breakup_chunk(chunk, validate_crc=True)
        except Exception:  # noqa: BLE001 - CRC, decompression or record error: skip the chunk
            out.bad_chunks.append(index.chunk_start_offset)
            continue
        for record in records:
            if isinstance(record, Message):
                out.raw.setdefault(record.channel_id, []).append((record.log_time, record.data))
            elif isinstance(record, Channel):
                out.channels.setdefault(record.id, record)
            elif isinstance(record, Schema):
                out.schemas.setdefault(record.id, record)
    try:
        out.metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
    except Exception:  # noqa: BLE001 - metadata records damaged: the run metadata is missing
        out.metadata = []
    for records in out.raw.values():
        records.sort(key=lambda item: item[0])
    return out
