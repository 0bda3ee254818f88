"""The heap setting applied at import: freed memory stays in the process."""
import resource

import numpy as np
import pytest

import crane_brake_sim
from crane_brake_sim import heap


opted_out = pytest.mark.skipif(not crane_brake_sim.HEAP_KEPT and
                               heap.os.environ.get(heap.ENV_VARIABLE) == "0",
                               reason=f"{heap.ENV_VARIABLE}=0")


@opted_out
def test_applied_at_import_on_glibc():
    if heap.ctypes.util.find_library("c") is None:
        pytest.skip("no C library to configure")
    assert crane_brake_sim.HEAP_KEPT


@opted_out
def test_repeated_large_allocations_do_not_fault():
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
