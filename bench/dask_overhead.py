#!/usr/bin/env python3
"""What the Dask path costs per run, against local worker processes, on this machine.

The same sweep (``--runs`` points of a rope-length x speed grid, 1 s simulated at 1 kHz) runs
through the study engine on: local processes (the default), a LocalCluster (``--scheduler
local``) and a real ``dask scheduler`` with ``--workers`` ``dask worker`` processes started
here on 127.0.0.1. Each backend has the same number of workers (``--workers``, default 2).
The backends take turns (``--repeats`` rounds, median reported) so that the slow spells of
this shared machine hit them alike. Reported per backend: wall time per run, and the
difference to local processes (the cost of the scheduler round trips and serialization;
start-up of the clusters excluded, timed separately). Writes
``bench/results/dask_overhead.json``.
"""
from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from crane_brake_sim.process import prepare_process  # noqa: E402

prepare_process()  # as the CLI: one BLAS thread before numpy loads, heap kept

import numpy as np  # noqa: E402

import _results  # noqa: E402
from crane_brake_sim.cli.common import load_run_config  # noqa: E402
from crane_brake_sim.studies.engine import run_study, study_hash  # noqa: E402
from crane_brake_sim.studies.runner import DaskRunner, ProcessPoolRunner  # noqa: E402
from crane_brake_sim.cli.sweep import sweep_points  # noqa: E402
from crane_brake_sim.studies.grid import make_axis  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed_study(base, axes, runner, tmp: Path, name: str) -> float:
    points = sweep_points(axes)
    keys = [k for a in axes for k in a.keys]
    t0 = time.perf_counter()
    res = run_study(base, points, tmp / f"{name}.csv", bhash=study_hash(base.values, keys),
                    parameter_columns=keys, runner=runner, fresh=True,
                    label=name)
    wall = time.perf_counter() - t0
    assert res.failed == 0 and len(res.rows) == len(points)
    return wall


def start_cluster(workers: int, tmp: Path):
    dask = str(Path(sys.executable).with_name("dask"))
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=open(tmp / "scheduler.log", "w"),
                              stderr=subprocess.STDOUT)]
    for n in range(workers):
        procs.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1",
                                       "--no-dashboard", "--host", "127.0.0.1"],
                                      stdout=open(tmp / f"worker{n}.log", "w"),
                                      stderr=subprocess.STDOUT))
    from distributed import Client

    with Client(address, timeout=60) as c:
        c.wait_for_workers(workers, timeout=120)
    return address, procs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=400, help="grid size (speeds x 20 ropes)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    base = load_run_config(None, ["simulation.sample_rate_hz=1000"], 1.0)
    speeds = max(1, args.runs // 20)
    axes = [make_axis("motor_speed_rpm", f"-712:712:{speeds}"),
            make_axis("rope_length_m", "2:43:20")]
    runs = speeds * 20
    walls: dict[str, list[float]] = {"local_processes": [], "local_cluster": [],
                                     "dask_scheduler": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        from distributed import LocalCluster

        t0 = time.perf_counter()
        address, procs = start_cluster(args.workers, tmp)
        startup = time.perf_counter() - t0
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        local_cluster_startup = time.perf_counter() - t0
        backends = {"local_processes": lambda: ProcessPoolRunner(args.workers),
                    "local_cluster": lambda: DaskRunner(cluster.scheduler_address),
                    "dask_scheduler": lambda: DaskRunner(address)}
        try:
            # warm-up: imports, page cache and the workers' base configuration, not timed
            for name, make in backends.items():
                timed_study(base, [axes[0], make_axis("rope_length_m", "2:43:2")], make(), tmp,
                            f"warmup_{name}")
            # round robin, so that the machine's slow spells (2 shared cores) hit all alike
            for repeat in range(args.repeats):
                for name, make in backends.items():
                    walls[name].append(timed_study(base, axes, make(), tmp, f"{name}{repeat}"))
                    print(f"  {name} repeat {repeat + 1}: {walls[name][-1]:.2f} s")
        finally:
            cluster.close()
            for p in procs[::-1]:
                p.terminate()
            for p in procs[::-1]:
                p.wait(timeout=30)
    results = {name: float(np.median(w)) for name, w in walls.items()}
    local = results["local_processes"]
    figures = {name: {"wall_s": round(w, 2), "per_run_ms": round(w / runs * 1e3, 2),
                      "extra_per_run_ms": round((w - local) / runs * 1e3, 2)}
               for name, w in results.items()}
    for name, f in figures.items():
        print(f"{name:16s} {f['wall_s']:7.2f} s  {f['per_run_ms']:6.2f} ms/run  "
              f"{f['extra_per_run_ms']:+6.2f} ms/run vs local processes")
    print(f"cluster start-up (not in the figures): scheduler + {args.workers} workers "
          f"{startup:.1f} s, LocalCluster {local_cluster_startup:.1f} s")
    _results.write("dask_overhead", {
        "benchmark": "dask_overhead", "runs": runs, "workers": args.workers,
        "simulated_time_per_run_s": 1.0, "sample_rate_hz": 1000.0, "repeats": args.repeats,
        "backends": figures, "walls_s": {k: [round(x, 2) for x in v] for k, v in walls.items()},
        "scheduler_startup_s": round(startup, 2),
        "local_cluster_startup_s": round(local_cluster_startup, 2),
        "note": "median of the round-robin repeats; extra_per_run_ms: (backend wall - local "
                "processes wall) / runs; cluster start-up excluded (timed separately), "
                "connecting the client included"})
    return 0


if __name__ == "__main__":
    sys.exit(main())
