"""Where the runs of a study execute: one protocol, three backends (no ROS).

Every runner has ``map(base_values, items)``: ``items`` are ``(index, overrides)`` pairs, the
result is an iterator of ``(index, PointResult)`` in completion order, and ``workers`` says how
many runs go at once. Each backend ships the base parameters its own way, once:

* :class:`SerialRunner`       in this process (one worker, or a single run)
* :class:`ProcessPoolRunner`  a multiprocessing pool on this machine (the default), the base
  configuration built once per worker by the pool initializer
* :class:`DaskRunner`         a dask.distributed cluster: a scheduler address
  (``tcp://host:8786``) or ``"local"`` for a LocalCluster of worker processes; the base
  parameters are scattered to the workers once and every task refers to them

Leaving a runner's ``with`` block early (Ctrl-C, an error) stops its outstanding runs.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import sys
from typing import Any, Iterable, Mapping

from crane_brake_sim.process import prepare_process

from . import StudyError
from . import points as P

Item = tuple[int, Mapping[str, Any]]

LOCAL_SCHEDULER = "local"


def local_model_digest() -> str:
    """This process's model digest (what the workers' must equal)."""
    return P.model_digest()
CONNECT_TIMEOUT_S = 10.0
#: a Dask handshake is a small msgpack message; its 8-byte length prefix is far below this
MAX_HANDSHAKE_BYTES = 1 << 24


def probe_scheduler(address: str, timeout: float) -> None:
    """Refuse (StudyError) a TCP service that is not a Dask scheduler, within ``timeout``.

    A Dask scheduler sends its handshake as soon as it accepts a connection (a length prefix,
    then msgpack). ``distributed.Client`` waits for it without a limit once connected (a
    silent service hung for ever) and takes any 8 bytes for a length (an HTTP 400 reply
    became an allocation of 3.07 EiB). So look first: connect, read what arrives within the
    time left, and say what answered. Nothing listening, or a non-TCP address, is left to the
    Client (it retries until its own timeout and says so)."""
    import socket
    import struct
    import time

    scheme, sep, rest = address.rpartition("://")
    if sep and scheme != "tcp":
        return
    host, _, port_text = rest.rpartition(":")
    try:
        port = int(port_text)
    except ValueError:
        return
    host = host.strip("[]") or "127.0.0.1"
    deadline = time.monotonic() + timeout
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except OSError:
        return
    data, closed = b"", False
    with sock:
        while len(data) < 8:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            sock.settimeout(left)
            try:
                chunk = sock.recv(64)
            except OSError:  # a timeout, or a reset
                break
            if not chunk:
                closed = True
                break
            data += chunk
    if len(data) >= 8:
        (length,) = struct.unpack("<Q", data[:8])
        if 0 < length <= MAX_HANDSHAKE_BYTES:
            return
        raise StudyError(f"--scheduler {address}: not a Dask scheduler: the service there "
                         f"answered {data[:40]!r}, not a Dask handshake")
    if data or closed:
        raise StudyError(f"--scheduler {address}: not a Dask scheduler: the service there "
                         + (f"sent {data!r} and closed the connection" if data else
                            "closed the connection without a Dask handshake"))
    raise StudyError(f"--scheduler {address}: not a Dask scheduler: the service there accepted "
                     f"the connection but sent nothing within {timeout:g} s (a Dask scheduler "
                     "sends its handshake at once; is this the scheduler's port, 8786 by "
                     "default, and not e.g. an HTTP server such as its dashboard?)")


class SerialRunner:
    """Runs every point in this process, in order."""

    workers = 1
    description = "1 worker (this process)"

    def map(self, base_values: Mapping[str, Any], items: Iterable[Item]):
        base = P.cached_base(base_values)
        for index, overrides in items:
            yield index, P.run_point(base, overrides)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


# --------------------------------------------------------------------------- process pool

_POOL_BASE = None


def ignore_sigint() -> None:
    """Pool worker initializer: a Ctrl-C goes to the parent, which terminates the pool."""
    try:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ImportError, ValueError):  # pragma: no cover
        pass


def _pool_init(base_values: Mapping[str, Any]) -> None:
    global _POOL_BASE
    prepare_process()
    _POOL_BASE = P.cached_base(base_values)
    ignore_sigint()


def _pool_task(item: Item):
    index, overrides = item
    return index, P.run_point(_POOL_BASE, overrides)


def pool_context():
    """fork where numpy runs with one BLAS thread already (the console script:
    process.prepare_process) or is not loaded yet, else spawn: a spawned worker imports numpy
    afresh under the one-thread limit in its environment."""
    from crane_brake_sim import process

    numpy_follows_the_limit = process.limit_blas_threads() or process.BLAS_LIMITED
    if numpy_follows_the_limit and sys.platform.startswith("linux"):
        return mp.get_context("fork")
    return mp.get_context("spawn")


class ProcessPoolRunner:
    """A pool of ``jobs`` worker processes on this machine."""

    def __init__(self, jobs: int | None = None):
        self.workers = max(1, int(jobs or os.cpu_count() or 1))
        self.description = f"{self.workers} local worker process(es)"
        self._pool = None

    def map(self, base_values: Mapping[str, Any], items: Iterable[Item]):
        self._pool = pool_context().Pool(self.workers, initializer=_pool_init,
                                          initargs=(dict(base_values),))
        yield from self._pool.imap_unordered(_pool_task, items, chunksize=1)
        self._pool.close()
        self._pool.join()
        self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


# --------------------------------------------------------------------------- dask

def _dask_task(index: int, overrides: Mapping[str, Any], base_values: Mapping[str, Any],
               base_digest: str):
    prepare_process()  # (once per worker process; the worker's BLAS is its own affair)
    return index, P.run_point(P.cached_base(base_values, base_digest), overrides)


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise StudyError("--scheduler needs dask.distributed: pip install 'dask[distributed]' "
                         f"({exc})") from None
    return distributed


class DaskRunner:
    """Runs on a dask.distributed cluster.

    ``scheduler``: ``tcp://HOST:PORT`` of a running ``dask scheduler`` (its workers need this
    package installed), or ``"local"`` to start a LocalCluster of ``jobs`` single-threaded
    worker processes here and close it afterwards.
    """

    def __init__(self, scheduler: str, jobs: int | None = None):
        self.scheduler = scheduler
        self._jobs = jobs
        self._client = None
        self._cluster = None
        self._futures: list = []
        self.workers = 0
        self.description = ""

    def __enter__(self):
        distributed = _import_distributed()
        if self.scheduler == LOCAL_SCHEDULER:
            n = max(1, int(self._jobs or os.cpu_count() or 1))
            # one thread per worker: a run is pure Python/numpy and holds the GIL
            from crane_brake_sim.process import limit_blas_threads

            limit_blas_threads()  # the workers' environment (one BLAS thread each)
            self._cluster = distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
            self._client = distributed.Client(self._cluster)
            where = "LocalCluster"
        else:
            probe_scheduler(self.scheduler, CONNECT_TIMEOUT_S)
            try:
                self._client = distributed.Client(self.scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError, MemoryError) as exc:
                raise StudyError(f"--scheduler {self.scheduler}: no Dask scheduler answered "
                                 f"within {CONNECT_TIMEOUT_S:g} s "
                                 f"({' '.join(str(exc).split())[:200]})") from None
            where = self.scheduler
        threads = sum(self._client.nthreads().values())
        if threads == 0:
            self.__exit__(None, None, None)
            raise StudyError(f"--scheduler {self.scheduler}: the scheduler has no workers")
        self._check_workers_model()
        self.workers = threads
        self.description = f"{threads} Dask worker thread(s) at {where}"
        return self

    @property
    def client(self):
        """The dask.distributed Client (inside the ``with`` block)."""
        return self._client

    def _check_workers_model(self) -> None:
        """Every worker must run the same model code as this process, or the rows of a
        study (and a resumed table) would mix two models."""
        here = local_model_digest()
        try:
            theirs = self._client.run(P.model_digest)
        except Exception as exc:  # e.g. crane_brake_sim not importable on a worker
            self.__exit__(None, None, None)
            raise StudyError(f"--scheduler {self.scheduler}: the workers cannot run "
                             f"crane_brake_sim ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:200]}); install it there") from None
        other = sorted(w for w, d in theirs.items() if d != here)
        if other:
            self.__exit__(None, None, None)
            raise StudyError(f"--scheduler {self.scheduler}: worker(s) {', '.join(other)} run "
                             f"other model code (digest {theirs[other[0]]}, here {here}); "
                             "install the same crane_brake_sim on every worker")

    def map(self, base_values: Mapping[str, Any], items: Iterable[Item]):
        distributed = _import_distributed()
        digest = P.base_key(base_values)
        base_future = self._client.scatter(dict(base_values), broadcast=True, hash=False)
        items = list(items)
        self._futures = self._client.map(
            _dask_task, [i for i, _ in items], [dict(o) for _, o in items],
            base_values=base_future, base_digest=digest, pure=False)
        for future in distributed.as_completed(self._futures):
            try:
                yield future.result()
            except Exception as exc:  # the worker itself failed (not a model error)
                raise StudyError(f"Dask worker failed: {type(exc).__name__}: "
                                 f"{' '.join(str(exc).split())[:300]}", code=3) from None
            future.release()
        self._futures = []

    def __exit__(self, *exc) -> None:
        if self._client is not None:
            if self._futures:
                self._client.cancel(self._futures)
                self._futures = []
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_runner(scheduler: str | None, jobs: int | None, runs: int):
    """The runner for ``--scheduler`` / ``--jobs`` and ``runs`` points to do."""
    if scheduler:
        return DaskRunner(scheduler, jobs)
    jobs = max(1, int(jobs or os.cpu_count() or 1))
    if jobs == 1 or runs <= 1:
        return SerialRunner()
    return ProcessPoolRunner(min(jobs, runs))
