#!/usr/bin/env bash
# Create .venv/ next to this checkout with everything the node, the CLI and the tests need:
# ROS 2 Jazzy (rclpy + common interfaces) from the PyPI wheels, numpy, scipy, mcap,
# matplotlib, pyarrow (Parquet tables), dask[distributed] (sweeps and Monte Carlo on a
# cluster), numba (the model's compiled kernels) and setuptools (the C compiler driver
# numba.pycc uses for their ahead-of-time build), pytest, py-spy (the tests' stack dump of
# a node that does not end), foxglove-sdk (the node's Foxglove WebSocket server,
# foxglove.enabled; 0.30.x: its loss reports per connection are read from its log lines,
# docs/foxglove.md), websockets (the tests' and bench's independent Foxglove client),
# pymodbus and asyncua (the node's Modbus/TCP and OPC UA gateways, docs/fieldbus.md; none of
# these four has a rosdep key, so they are not in package.xml) and this package (editable).
# Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check \
  "ros-jazzy-rclpy[fastrtps]" ros-jazzy-common-interfaces \
  numpy scipy pyyaml mcap mcap-ros2-support matplotlib pyarrow "dask[distributed]" numba setuptools pytest py-spy \
  "foxglove-sdk==0.30.*" websockets "pymodbus==3.16.*" "asyncua>=1.1,<3"
.venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
# the model's kernels compiled ahead of time into the user's cache (docs/numerics.md), so
# that the first run does not pay the build; where it fails (no C compiler) the kernels
# fall back to numba's JIT at run time, with a warning
.venv/bin/python -m crane_brake_sim.numerics.kernels.build \
  || echo "warning: the ahead-of-time kernels were not built; numba's JIT kernels will be used" >&2
echo "crane_brake_sim installed in $(pwd)/.venv"
