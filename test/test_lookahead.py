"""The look-ahead child process on its own (no ROS): how far ahead it computes, how soon the
first block comes after the hand-over."""
from __future__ import annotations

import time

import pytest

from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.simulator import BrakingSimulator
from crane_brake_sim.runtime import lookahead as LA
from crane_brake_sim.runtime.lookahead import LOOKAHEAD_S, LookaheadWorker


def test_chunk_never_takes_the_model_beyond_the_lookahead():
    for now in (0.0, 1.0, 123.456):
        for margin in (-1.0, -0.05, -0.001, 0.0, 0.001, 0.01, 0.049, 0.051, 0.07, 0.1, 0.5):
            chunk = LA._chunk_to_compute(now + margin, now)
            assert chunk >= 0
            assert chunk == 0 or margin + chunk <= LOOKAHEAD_S + 1e-12, (margin, chunk)
            if margin < LOOKAHEAD_S / 2:
                assert chunk > 0, margin        # refills below half the look-ahead
            else:
                assert chunk == 0, margin       # ... and waits above it
            assert chunk <= LA.MAX_CHUNK_S


@pytest.fixture
def worker():
    w = LookaheadWorker()
    w.start()
    yield w
    w.close()


def _stopped_sim():
    cfg = load_config(overrides={"rope_length_m": 30.0})
    sim = BrakingSimulator(cfg, sample_rate_hz=1000.0, start_time_s=0.0)
    sim.advance_to(0.5)
    assert sim.trigger_emergency_stop(0.5004, "test") is not None
    return sim


def test_child_stays_within_the_lookahead_and_answers_soon(worker):
    sim = _stopped_sim()
    end = time.monotonic() + 60.0
    while not worker.ready:  # the child has started and imported the model
        assert worker.poll() == [] and time.monotonic() < end, "the child did not start"
        time.sleep(0.01)
    mono0 = time.monotonic()
    now0 = sim.time_s
    assert worker.hand_over(1, sim, now0)
    first_block_s = None
    worst_ahead = -1.0
    computed = now0
    n_blocks = 0
    end = mono0 + 2.0
    while time.monotonic() < end:
        for msg in worker.poll():
            assert msg[0] == "block", msg
            _, run, tel, events, computed = msg
            assert run == 1
            n_blocks += 1
            now = now0 + (time.monotonic() - mono0)
            if first_block_s is None:
                first_block_s = time.monotonic() - mono0
            worst_ahead = max(worst_ahead, computed - now)
        time.sleep(0.005)
    assert not worker.error
    # the clock moved 2 s: the model kept up with it, and never ran away from it
    now = now0 + (time.monotonic() - mono0)
    assert computed > now - 0.1
    assert worst_ahead <= LOOKAHEAD_S + 0.01, worst_ahead
    assert n_blocks < 2.0 / LA.MIN_CHUNK_S
    # the child imported the model when it started (it said "ready" before any hand-over),
    # not when the first simulator came: the first block comes in a few ms, not after the
    # ~0.3 s of imports (loose bound: a busy machine can delay it)
    assert first_block_s is not None and first_block_s < 0.25, first_block_s


def _pending_bytes(conn) -> int:
    """Bytes the child has sent that the node has not read yet."""
    import array
    import fcntl
    import termios
    buf = array.array("i", [0])
    fcntl.ioctl(conn.fileno(), termios.FIONREAD, buf)
    return buf[0]


def test_a_new_run_reaches_a_child_whose_blocks_are_not_being_read(worker):
    """A live action re-sends the run while the child may be sending telemetry the node is
    not reading: neither end may wait for the other (both messages exceed a pipe's buffer)."""
    import threading

    sim = _stopped_sim()
    end = time.monotonic() + 120.0
    while not worker.ready:
        assert worker.poll() == [] and time.monotonic() < end, "the child did not start"
        time.sleep(0.01)
    assert worker.hand_over(1, sim, sim.time_s)
    worker.clock(1, sim.time_s + 30.0)  # far behind the clock: it computes and sends at once
    conn = worker._conn
    last, same = -1, 0
    while same < 20:   # blocks pile up unread until the pipe is full (or its sender queues them)
        pending = _pending_bytes(conn)
        same = same + 1 if pending == last and pending > 0 else 0
        last = pending
        assert time.monotonic() < end, "the child sent no blocks"
        time.sleep(0.05)
    sim.padding = bytes(8_000_000)      # a run far larger than any pipe buffer
    sent = []
    sender = threading.Thread(target=lambda: sent.append(worker.hand_over(2, sim, sim.time_s)),
                              daemon=True)
    sender.start()
    sender.join(120.0)
    if not sent:
        worker._proc.kill()             # (or the fixture's close would wait on it too)
    assert sent == [True], "the hand-over waited for ever on a child that did not read"
    runs = set()
    while 2 not in runs:                # the child computes the new run
        runs.update(msg[1] for msg in worker.poll() if msg[0] == "block")
        assert time.monotonic() < end + 120.0, "no block of the new run"
        time.sleep(0.01)
