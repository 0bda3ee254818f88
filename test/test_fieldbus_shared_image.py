"""The input image the servers' process reads from shared memory is the gateway's image
(the one a read over the pipe returned), sample by sample of a real run through a stop."""
from __future__ import annotations

import multiprocessing
import struct

from crane_brake_sim.fieldbus.shared_image import SharedImage, input_names
from test_fieldbus_gateway import Bench, _run


def _shared(b) -> tuple[SharedImage, SharedImage]:
    names = input_names(b.gw.signals)
    writer = SharedImage.allocate(multiprocessing.get_context("spawn"), names)
    b.gw.shared_image = writer
    return writer, SharedImage(names, writer.memory)      # (the child's view of it)


def test_the_shared_image_is_the_gateways_image_at_every_block():
    b = Bench(owns="stop,brakes")
    writer, reader = _shared(b)
    assert reader.read() is None                          # nothing written yet
    run = _run()
    sim, shown = run.sim, 0
    while sim.time_s < 0.6 - 1e-12:
        t = sim.time_s + 0.007
        tel = sim.advance_to(t)
        if abs(t - 0.3) < 0.004 and sim.stop_time_s is None:
            sim.trigger_emergency_stop(t, source="test")  # (the contacts drop after it)
        if not len(tel):
            continue
        b.gw.on_samples(run, tel, 0, len(tel), run.sensors.measure(tel))
        got, want = reader.read(), b.gw.inputs
        assert got is not None and got.raw == want.raw
        assert (got.run, got.sample, got.model_time_s, got.published_mono_ns) == (
            want.run, want.sample, want.model_time_s, want.published_mono_ns)
        assert reader.read() is got                       # unchanged: the same object
        shown += 1
    assert shown > 50 and got.raw["stop_latched"] == 1
    assert got.raw["brake_1_lifted"] == 0 and got.raw["sample_index"] >= 600


def test_a_read_during_a_write_keeps_the_last_whole_image():
    b = Bench()
    writer, reader = _shared(b)
    run = _run()
    tel = run.sim.advance_to(0.01)
    b.gw.on_samples(run, tel, 0, len(tel), run.sensors.measure(tel))
    before = reader.read()
    seq = struct.unpack_from("<q", writer._buf, 0)[0]
    struct.pack_into("<q", writer._buf, 0, seq + 1)       # a writer in the middle of it
    assert reader.read() is before
    struct.pack_into("<q", writer._buf, 0, seq)
