"""The kernels' constants the callers use, importable without numba (the compiled module
loads without it: kernels/__init__.py)."""
from __future__ import annotations

# the friction-state changes resolve_friction reports (simulator._resolve_modes records them)
SLIP, STICK, REVERSE = 1, 2, 3
