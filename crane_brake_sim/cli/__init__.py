"""The ``crane-brake-sim`` command-line tool (see :mod:`crane_brake_sim.cli.main`).

``main()`` makes the process settings (one BLAS thread, heap kept: crane_brake_sim/process.py)
before a command imports numpy, and imports only the chosen command's module.
"""
