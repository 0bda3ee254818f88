"""The suite runs the model in-process the way the programs do (crane_brake_sim.process):
one BLAS thread and freed heap kept, set before any test module imports numpy.

The compiled kernels are compiled (or loaded from numba's cache) once at the start of the
session: on a fresh checkout that takes a minute or more, and it should not fall on whichever
node subprocess happens to start first (its start-up waits would pay for it)."""
from crane_brake_sim.process import prepare_process

prepare_process()


def pytest_sessionstart(session):
    from crane_brake_sim.numerics import kernels

    kernels.warm_up()
