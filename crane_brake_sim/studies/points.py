"""One model run as one table row: what every study backend runs (no ROS, picklable).

``run_point(base, overrides)`` runs the model for ``base`` with ``overrides`` applied and
returns a :class:`PointResult` (the flat summary, the wall time, the error text). A failed run
is a result, not an exception, so one bad point does not stop a study.

A worker gets what it needs as plain data (the base parameters as a flat dict, see
:func:`base_values_of`, and the point's overrides): a few kB for a process pool or a Dask
cluster. The base configuration is built once per worker process and base (``_BASE_CACHE``), not once
per run: building and validating it costs more than a short run's summary.
"""
from __future__ import annotations

import hashlib
import json
import time
from functools import lru_cache
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Mapping

from crane_brake_sim.model.parameters import build_config
# the table row of a run is the one `simulate` prints and `sweep` always wrote
from crane_brake_sim.model.summary_rows import extend_summary, flatten_summary


@dataclass(frozen=True)
class PointResult:
    row: dict[str, Any]       # flat summary scalars (empty when the run failed)
    wall_time_s: float
    error: str = ""           # "ExceptionType: message" of a failed run


def run_point(base, overrides: Mapping[str, Any]) -> PointResult:
    """Run the model for ``base`` (a Config) with ``overrides``; never raises for the model."""
    from crane_brake_sim.numerics import batch  # ~0.4 s of scipy: only where runs happen

    t0 = time.perf_counter()
    try:
        config = base.with_overrides(dict(overrides))
        result = batch.simulate(config)
        row = flatten_summary(extend_summary(result.summary, config))
        return PointResult(row, time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a failed run is recorded in the table
        return PointResult({}, time.perf_counter() - t0,
                           f"{type(exc).__name__}: {' '.join(str(exc).split())}")


FAULTS_KEY = "faults"   # not a flat config key: the scenario's faults: schedule, as YAML gives it


def base_values_of(config) -> dict[str, Any]:
    """What a worker needs to rebuild ``config``: its flat values and its fault schedule."""
    values = dict(config.values)
    if config.faults:
        values[FAULTS_KEY] = config.raw_faults
    return values


def base_key(base_values: Mapping[str, Any]) -> str:
    """A short stable digest of a flat parameter map (identifies a base configuration)."""
    text = json.dumps(dict(sorted(base_values.items())), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_BASE_CACHE: dict[str, Any] = {}


def cached_base(base_values: Mapping[str, Any], key: str | None = None):
    """The Config of ``base_values``, built once per process."""
    key = key or base_key(base_values)
    config = _BASE_CACHE.get(key)
    if config is None:
        if len(_BASE_CACHE) > 8:  # a long-lived Dask worker serving many studies
            _BASE_CACHE.clear()
        values = dict(base_values)
        faults = values.pop(FAULTS_KEY, None)
        config = _BASE_CACHE[key] = build_config(values, faults=faults)
    return config


@lru_cache(maxsize=1)
def model_digest() -> str:
    """Digest of the code a run's result depends on (model/, numerics/, this module): two
    processes with the same digest compute the same rows. The package version alone does not
    tell (a checkout between releases)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted([*root.glob("model/*.py"), *root.glob("numerics/*.py"),
                        Path(__file__).resolve()]):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]

