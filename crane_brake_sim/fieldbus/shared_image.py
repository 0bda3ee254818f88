"""The input image in shared memory, for the servers' process (``fieldbus.server_process``).

The node writes each new image (the gateway, as it notes a published block); a server's read
in the child takes it from here and never waits on the node (its pipe, its GIL): before, a
read asked the node over the pipe, whose thread had to wait for the simulation thread's tick.

One writer, any readers: a sequence lock. The writer makes the count odd, writes, makes it
even; a reader copies the image between two reads of the count and keeps it if the count was
even and unchanged (else it copies again: the writer takes microseconds). The memory is a
``multiprocessing`` RawArray, given to the child when it is started.
"""
from __future__ import annotations

import operator
import struct

from crane_brake_sim.fieldbus.gateway import InputImage

_SEQ = struct.Struct("<q")
_HEAD = "<qqqd"          # run, sample, published_mono_ns, model_time_s; then the raw values
RETRIES = 1000


def input_names(signals) -> list[str]:
    """The inputs of the I/O map, in its order (both processes build the same map)."""
    return [s.name for s in signals if s.direction == "in"]


class SharedImage:
    """An :class:`InputImage` of the signals ``names`` (in that order) in shared memory."""

    def __init__(self, names, memory):
        self.names = tuple(names)
        self._body = struct.Struct(_HEAD + "q" * len(self.names))
        self._values = operator.itemgetter(*self.names)     # (the raw values: ints)
        self.memory = memory
        self._buf = memoryview(memory).cast("B")
        self._seq = -1
        self._image: InputImage | None = None

    @classmethod
    def allocate(cls, ctx, names) -> "SharedImage":
        """New shared memory for ``names`` (``ctx``: a multiprocessing context)."""
        size = _SEQ.size + struct.calcsize(_HEAD + "q" * len(tuple(names)))
        return cls(names, ctx.RawArray("B", size))

    def write(self, image: InputImage) -> None:
        """The writer (one thread of the node at a time)."""
        buf = self._buf
        seq = _SEQ.unpack_from(buf, 0)[0]
        raw = image.raw
        _SEQ.pack_into(buf, 0, seq + 1)                   # odd: being written
        self._body.pack_into(buf, _SEQ.size, image.run, image.sample,
                             image.published_mono_ns, image.model_time_s,
                             *self._values(raw))
        _SEQ.pack_into(buf, 0, seq + 2)

    def read(self) -> InputImage | None:
        """The latest image written (None: none yet); the same object while none is new."""
        buf = self._buf
        for _ in range(RETRIES):
            seq = _SEQ.unpack_from(buf, 0)[0]
            if seq == self._seq:
                return self._image
            if seq & 1:
                continue
            values = self._body.unpack_from(buf, _SEQ.size)
            if _SEQ.unpack_from(buf, 0)[0] != seq:
                continue
            if seq == 0:
                return None
            run, sample, mono_ns, model_time_s = values[:4]
            self._image = InputImage(raw=dict(zip(self.names, values[4:])), run=run,
                                     sample=sample, model_time_s=model_time_s,
                                     published_mono_ns=mono_ns)
            self._seq = seq
            return self._image
        return self._image                      # (the writer stalled mid-write: the last)
