"""The heap setting the programs make: freed memory stays in the process."""
import resource
import subprocess
import sys

import numpy as np
import pytest

from crane_brake_sim import heap, process

glibc = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
opted_out = pytest.mark.skipif(heap.os.environ.get(heap.ENV_VARIABLE) == "0",
                               reason=f"{heap.ENV_VARIABLE}=0")


@glibc
@opted_out
def test_applied_by_prepare_process():
    process.prepare_process()
    assert process.HEAP_KEPT


@glibc
@opted_out
def test_repeated_large_allocations_do_not_fault():
    process.prepare_process()

    def churn():  # like a run: many MB-size arrays alive at once, then all freed
        for _ in range(5):
            blocks = [np.ones((4000, 40)) for _ in range(10)]
            del blocks
    churn()  # the first pass may grow the heap
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    churn()
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    assert faults < 300  # without the setting: about 5 x 10 x 312 pages


def test_opt_out(monkeypatch):
    monkeypatch.setenv(heap.ENV_VARIABLE, "0")
    assert heap.keep_freed_memory() is False


def test_blas_limit_before_numpy_and_user_choice_kept():
    code = ("import os, sys; from crane_brake_sim import process; process.prepare_process(); "
            "print(process.BLAS_LIMITED, os.environ['OPENBLAS_NUM_THREADS'], "
            "os.environ['OMP_NUM_THREADS'])")
    env = {k: v for k, v in __import__("os").environ.items()
           if k not in process.BLAS_THREAD_VARIABLES}
    env["OMP_NUM_THREADS"] = "2"  # the user's choice stays
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["True", "1", "2"]
