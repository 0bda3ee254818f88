"""crane_brake_sim: emergency braking of an overhead crane hoist (Niu & Ouyang 2020).

model/      configuration, crane matrices, telemetry and summary (no ROS)
numerics/   exact modal solution and the event-driven stick-slip simulator (no ROS)
sensors/    what a safety controller's sensors read: encoders, load cell, hook position (no ROS)
recording/  MCAP in the ros2 profile (writer, reader, run metadata, CDR encoder) (no ROS)
runtime/    the node's engine: clock modes, commands, runs, the simulation loop (no ROS)
studies/    sweeps, Monte Carlo and worst-case searches over many runs (no ROS)
ros/        the brake_sim_node bridge: parameters, topics, services, messages
testing/    the pytest plugin for controller tests (crane_sim fixtures, CraneSim client)
cli/        the crane-brake-sim command-line tool
process.py  BLAS threads and heap settings, made by the programs (CLI, node, workers)
heap.py     keeps freed heap memory in the process (process.py applies it)

Importing the package imports nothing and changes nothing (no environment variables, no
allocator settings): the pytest plugin imports it in every pytest run of its environment.
"""

__version__ = "0.3.0"
