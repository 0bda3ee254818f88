"""crane_brake_sim: emergency braking of an overhead crane hoist (Niu & Ouyang 2020).

model/      configuration, crane matrices, telemetry and summary (no ROS)
numerics/   exact modal solution and the event-driven stick-slip simulator (no ROS)
sensors/    what a safety controller's sensors read: encoders, load cell, hook position (no ROS)
recording/  MCAP in the ros2 profile (writer, reader, run metadata, CDR encoder) (no ROS)
runtime/    the node's engine: clock modes, commands, runs, the simulation loop (no ROS)
ros/        the brake_sim_node bridge: parameters, topics, services, messages
testing/    the pytest plugin for controller tests (crane_sim fixtures, CraneSim client)
cli/        the crane-brake-sim command-line tool
heap.py     keeps freed heap memory in the process (applied on import, like the BLAS limit)
"""
import os as _os
import sys as _sys

# The model multiplies many small matrices (tens of rows), for which a multi-threaded BLAS
# only costs: on a 2-core machine one OpenBLAS thread runs a scenario about 4x faster than
# the default pool, and sweep workers must not compete with each other's threads. So unless
# the user chose otherwise, BLAS is limited to one thread; effective when this package is
# imported before numpy (BLAS_LIMITED says whether it was).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
for _var in BLAS_THREAD_VARIABLES:
    _os.environ.setdefault(_var, "1")
BLAS_LIMITED = "numpy" not in _sys.modules

from .heap import keep_freed_memory as _keep_freed_memory  # noqa: E402

HEAP_KEPT = _keep_freed_memory()  # see heap.py: repeated runs do not page-fault

__version__ = "0.2.0"
