"""Compute a run's future after the emergency stop in a child process.

Once the stop is in, nothing from outside changes a run any more (a repeated stop is ignored,
parameters apply at the next reset), so the rest of the run can be computed ahead of the clock.
The model is much cheaper per simulated second in big steps than tick by tick (a call has a
fixed cost of about a millisecond), and computing it on a thread of the node would make the
publishing thread wait for the GIL after every publish. So the node pickles its
:class:`BrakingSimulator` at the hand-over (right after the stop was applied, or the limit
switch crossed) and sends it here; this process keeps the model up to ``LOOKAHEAD_S`` ahead
of the node clock (it computes a chunk once the margin is below half of that, and never beyond
it, so the node never queues more than ``LOOKAHEAD_S`` of samples) and streams the telemetry
blocks back. Continuing the very same object makes the result identical to computing it in
the node.

The child uses the shared ``CLOCK_MONOTONIC`` to follow the node's model time between the
node's clock updates. It ends on ``quit``, when the node's end of the pipe closes (the node
died), and ignores SIGINT (a Ctrl-C in the terminal goes to the node, which then quits it).

Both ends send messages larger than a pipe's buffer (a pickled simulator one way, telemetry
blocks the other), so the child never writes from its receiving loop: a writer thread sends
what it computed. Otherwise the node, blocked sending a new run after a live action, and the
child, blocked sending a block the node is not reading, would wait for each other for ever.
"""
from __future__ import annotations

import multiprocessing
import pickle
import queue
import signal
import threading
import time
from typing import Any

LOOKAHEAD_S = 0.1           # keep the model this far ahead of the clock
MIN_CHUNK_S = 0.002         # first chunks after the hand-over are small: samples come soon
MAX_CHUNK_S = 0.05


def _chunk_to_compute(computed: float, now: float) -> float:
    """Model time to compute next (0: nothing to do yet), keeping ``computed`` within
    ``LOOKAHEAD_S`` of ``now``: refill once the margin is below half of it, never beyond it."""
    margin = computed - now
    if margin >= LOOKAHEAD_S / 2:
        return 0.0
    if margin < 0:                     # behind the clock: catch up first, in bounded chunks
        return min(-margin + MIN_CHUNK_S, MAX_CHUNK_S)
    # small chunks right after the hand-over (the first samples are due soon), growing with
    # the margin; the chunk never takes the model more than LOOKAHEAD_S ahead
    return max(min(max(margin, MIN_CHUNK_S), MAX_CHUNK_S, LOOKAHEAD_S - margin), 0.0)


class _Sender:
    """Sends the child's messages from a thread of their own, so that the receiving loop never
    blocks on a full pipe (see the module docstring); :attr:`closed` once the node is gone."""

    def __init__(self, conn):
        self._conn = conn
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.closed = threading.Event()
        threading.Thread(target=self._run, name="lookahead-sender", daemon=True).start()

    def send(self, msg) -> None:
        self._queue.put(msg)

    def _run(self) -> None:
        while True:
            msg = self._queue.get()
            try:
                self._conn.send(msg)
            except (EOFError, OSError, ValueError):
                self.closed.set()
                return


def _worker_main(conn) -> None:  # pragma: no cover - runs in the child process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from crane_brake_sim.process import prepare_process

    prepare_process()  # the node's settings (a spawned process has its environment only)
    # import the model now, while the node is still running steadily: unpickling the first
    # simulator would otherwise import it (numpy, scipy, the model: ~0.3 s) right after the
    # stop, and the first samples of the braking would be published that much late
    try:
        import crane_brake_sim.numerics.simulator  # noqa: F401
        from crane_brake_sim.numerics import kernels
        kernels.warm_up()  # (the compiled kernels too: numerics/kernels.py)
    except Exception:  # noqa: BLE001 - unpickling reports it then
        pass
    sender = _Sender(conn)
    sender.send(("ready", None))
    run_id = None
    sim = None
    now_s = 0.0           # node model time at ...
    now_mono = 0          # ... this monotonic instant
    computed = 0.0

    def model_now() -> float:
        return now_s + (time.monotonic_ns() - now_mono) * 1e-9

    while not sender.closed.is_set():
        chunk = 0.0
        if sim is None:
            wait = 0.5   # (to notice a closed sender)
        else:
            chunk = _chunk_to_compute(computed, model_now())
            # nothing to compute: sleep until the margin is down to half the look-ahead
            # (at most 20 ms, to see messages), then evaluate it again
            wait = 0.0 if chunk > 0 else min(max(computed - model_now() - LOOKAHEAD_S / 2,
                                                 0.0), 0.02)
        try:
            ready = conn.poll(wait)
        except (EOFError, OSError):
            return
        if ready:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            kind = msg[0]
            if kind == "quit":
                return
            if kind == "run":
                _, run_id, blob, now_s, now_mono = msg
                sim = pickle.loads(blob)
                computed = float(sim.time_s)
            elif kind == "now" and msg[1] == run_id:
                _, _, now_s, now_mono = msg
            elif kind == "cancel" and msg[1] == run_id:
                run_id, sim = None, None
            continue
        if sim is None or chunk <= 0:
            continue  # a poll timeout: the margin is evaluated again at the top
        try:
            tel = sim.advance_to(computed + chunk)
            events = sim.pop_events()
        except Exception as exc:  # noqa: BLE001 - e.g. chattering: reported by the node
            sender.send(("error", run_id, f"model failed at t = {sim.time_s:.6f} s: {exc}"))
            run_id, sim = None, None
            continue
        computed = float(sim.time_s)
        sender.send(("block", run_id, tel, events, computed))


class LookaheadWorker:
    """The node's handle on the child process (used from the simulation thread only)."""

    def __init__(self):
        self._proc = None
        self._conn = None
        self.error = ""
        self.ready = False   # the child has imported the model (seen by poll())

    def start(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe(duplex=True)
        proc = ctx.Process(target=_worker_main, args=(child,), name="brake-sim-lookahead",
                           daemon=True)
        proc.start()
        child.close()
        self._proc, self._conn = proc, parent

    @property
    def available(self) -> bool:
        return self._proc is not None and self._proc.is_alive() and not self.error

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def hand_over(self, run_id: Any, sim: Any, now_s: float) -> bool:
        """Send the simulator (or its pickle) to compute ahead as run ``run_id``."""
        try:
            blob = sim if isinstance(sim, bytes) else pickle.dumps(
                sim, protocol=pickle.HIGHEST_PROTOCOL)
            self._conn.send(("run", run_id, blob, now_s, time.monotonic_ns()))
            return True
        except Exception as exc:  # noqa: BLE001 - the node computes it itself then
            self.error = f"hand-over failed: {exc!r}"
            return False

    def clock(self, run_id: int, now_s: float) -> None:
        self._send(("now", run_id, now_s, time.monotonic_ns()))

    def cancel(self, run_id: int) -> None:
        self._send(("cancel", run_id))

    def poll(self) -> list:
        """Messages that have arrived: ("block", run, tel, events, computed_s) / ("error", ...)
        (the child's ("ready", None) only sets :attr:`ready`)."""
        out = []
        conn = self._conn
        if conn is None:
            return out
        try:
            while conn.poll():
                msg = conn.recv()
                if msg[0] == "ready":
                    self.ready = True
                else:
                    out.append(msg)
        except (EOFError, OSError) as exc:
            self.error = f"look-ahead process gone: {exc!r}"
        return out

    def _send(self, msg) -> None:
        if self._conn is None:
            return
        try:
            self._conn.send(msg)
        except (EOFError, OSError) as exc:
            self.error = f"look-ahead process gone: {exc!r}"

    def close(self, timeout: float = 2.0) -> None:
        if self._proc is None:
            return
        try:
            self._conn.send(("quit",))
        except (EOFError, OSError):
            pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(1.0)
        try:
            self._conn.close()
        except OSError:
            pass
        self._proc = None
        self._conn = None
