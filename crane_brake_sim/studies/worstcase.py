"""Worst case over an operating envelope (no ROS): differential evolution, then a local grid
around the optimum that confirms it (or finds a worse neighbour).

The envelope is a box: bounds per parameter (numbers, integers, and true/false keys as 0..1).
The objective is one summary column of a run (e.g. ``peak_rope_force_N``), maximised (or
minimised). A run that fails counts as +inf for the minimiser (it never becomes the worst
case; the failures are counted and reported). scipy's ``differential_evolution`` evaluates a
whole generation at once (``updating="deferred"``) through ``map_function``: a process pool
here, or a Dask client, so the generation runs in parallel. ``polish`` is off: the gradient
polish would spend serial finite-difference runs on a non-smooth objective (stick-slip
events make the peaks piecewise smooth); the confirmation grid does that job in parallel.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

from crane_brake_sim.model.parameters import ConfigError, field_for

from . import StudyError
from . import points as P


@dataclass(frozen=True)
class Bound:
    key: str
    low: float
    high: float
    kind: type          # float, int or bool (the schema's)

    def value(self, x: float) -> Any:
        if self.kind is bool:
            return bool(round(x))
        if self.kind is int:
            return int(round(x))
        return float(x)


def parse_bound(text: str) -> Bound:
    """``KEY=LOW:HIGH`` (true/false keys: ``KEY=false:true``)."""
    if "=" not in text or ":" not in text.split("=", 1)[1]:
        raise StudyError(f"--bound {text!r}: expected KEY=LOW:HIGH")
    key, rng = (s.strip() for s in text.split("=", 1))
    lo_text, hi_text = (s.strip() for s in rng.split(":", 1))
    try:
        f = field_for(key)
        lo, hi = f.coerce(lo_text), f.coerce(hi_text)
    except ConfigError as exc:
        raise StudyError(f"--bound {key}: {exc}") from None
    if f.kind is str:
        raise StudyError(f"--bound {key}: a text parameter has no range")
    lo_f, hi_f = float(lo), float(hi)
    if not lo_f < hi_f:
        raise StudyError(f"--bound {key}={rng}: LOW must be < HIGH")
    return Bound(key, lo_f, hi_f, f.kind)


@dataclass(frozen=True)
class Objective:
    """f(x) for the minimiser: -column (maximise) or +column of the run at x (picklable)."""

    bounds: tuple[Bound, ...]
    column: str
    maximize: bool
    base_values: dict = field(repr=False)
    base_digest: str = ""

    def overrides(self, x: Sequence[float]) -> dict[str, Any]:
        return {b.key: b.value(v) for b, v in zip(self.bounds, x)}

    def evaluate(self, x: Sequence[float]) -> tuple[float | None, str]:
        """(column value or None, error text) of the run at x."""
        base = P.cached_base(self.base_values, self.base_digest or None)
        result = P.run_point(base, self.overrides(x))
        value = result.row.get(self.column)
        if result.error or not isinstance(value, (int, float)) or isinstance(value, bool) \
                or not math.isfinite(value):
            return None, result.error or f"{self.column} has no value"
        return float(value), ""

    def __call__(self, x: Sequence[float]) -> float:
        value, _ = self.evaluate(x)
        if value is None:
            return math.inf
        return -value if self.maximize else value


def _evaluate(job: tuple[Objective, tuple[float, ...]]) -> tuple[float | None, str]:
    objective, x = job
    return objective.evaluate(x)


@dataclass
class WorstCase:
    column: str
    maximize: bool
    overrides: dict[str, Any]
    value: float
    runs: int                   # model runs of the search
    generations: int
    converged: bool
    message: str
    wall_s: float
    failed_runs: int
    confirmation: "Confirmation | None" = None


@dataclass
class Confirmation:
    points: int
    best_overrides: dict[str, Any]
    best_value: float
    search_value: float
    confirmed: bool             # no grid neighbour is worse than the optimum beyond tolerance
    relative_margin: float      # (best grid value - search value) / |search value|, signed
    wall_s: float


class _CountingObjective:
    """Counts the runs (and failures) the minimiser asks for, in the parent process."""

    def __init__(self, objective: Objective, map_function: Callable):
        self.objective = objective
        self.map_function = map_function
        self.runs = 0
        self.failed = 0

    def map(self, func, xs: Iterable) -> list[float]:
        xs = [tuple(float(v) for v in x) for x in xs]
        self.runs += len(xs)
        values = list(self.map_function(func, xs))
        self.failed += sum(1 for v in values if not math.isfinite(v))
        return values


def search(base, bounds: Sequence[Bound], column: str, *, maximize: bool = True,
           map_function: Callable = map, popsize: int = 10, maxiter: int = 40,
           tol: float = 1e-3, seed: int = 1, progress: Callable[[int, float], None] | None = None
           ) -> WorstCase:
    """Differential evolution over ``bounds`` for the worst ``column``."""
    from scipy.optimize import differential_evolution

    if not bounds:
        raise StudyError("no envelope: give --bound KEY=LOW:HIGH (one per parameter)")
    keys = [b.key for b in bounds]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise StudyError(f"--bound given twice for {', '.join(twice)}")
    objective = Objective(tuple(bounds), column, maximize, P.base_values_of(base),
                          P.base_key(P.base_values_of(base)))
    counting = _CountingObjective(objective, map_function)
    generations = 0

    def callback(intermediate_result):
        nonlocal generations
        generations += 1
        if progress:  # the population's best so far (no extra run)
            best = float(intermediate_result.fun)
            progress(counting.runs, -best if maximize else best)
        return False

    integrality = [b.kind is not float for b in bounds]
    t0 = time.perf_counter()
    res = differential_evolution(
        objective, [(b.low, b.high) for b in bounds], popsize=popsize, maxiter=maxiter,
        tol=tol, seed=seed, polish=False, updating="deferred", workers=counting.map,
        callback=callback,
        integrality=integrality if any(integrality) else None, init="sobol")
    wall = time.perf_counter() - t0
    if not math.isfinite(res.fun):
        raise StudyError(f"worstcase: every run failed or had no {column} (first: "
                         f"{objective.evaluate(res.x)[1]})", code=3)
    best = float(res.fun)
    return WorstCase(column, maximize, objective.overrides(res.x),
                     -best if maximize else best, counting.runs, generations,
                     bool(res.success), str(res.message), wall, counting.failed)


def neighbour_grid(bounds: Sequence[Bound], centre: Mapping[str, Any], step: float,
                   points_per_axis: int = 3) -> list[dict[str, Any]]:
    """The local grid around ``centre``: ``points_per_axis`` values per axis spaced ``step``
    of its range, clipped to the bounds (true/false axes: both values)."""
    axes = []
    half = (points_per_axis - 1) / 2
    for b in bounds:
        c = float(centre[b.key])
        if b.kind is bool:
            axes.append([False, True])
            continue
        h = step * (b.high - b.low)
        vals = sorted({min(b.high, max(b.low, c + (j - half) * h))
                       for j in range(points_per_axis)})
        axes.append([b.value(v) for v in vals])
    return [dict(zip([b.key for b in bounds], combo)) for combo in itertools.product(*axes)]


def confirm(base, worst: WorstCase, bounds: Sequence[Bound], *, map_function: Callable = map,
            step: float = 0.02, points_per_axis: int = 3, tolerance: float = 1e-3
            ) -> Confirmation:
    """Run the grid around the search's optimum; confirmed when no grid point is worse by
    more than ``tolerance`` (relative)."""
    objective = Objective(tuple(bounds), worst.column, worst.maximize, P.base_values_of(base),
                          P.base_key(P.base_values_of(base)))
    grid = neighbour_grid(bounds, worst.overrides, step, points_per_axis)
    xs = [tuple(float(p[b.key]) for b in bounds) for p in grid]
    t0 = time.perf_counter()
    results = list(map_function(_evaluate, [(objective, x) for x in xs]))
    wall = time.perf_counter() - t0
    sign = 1.0 if worst.maximize else -1.0
    scored = [(sign * v, p, v) for (v, _), p in zip(results, grid) if v is not None]
    if not scored:
        raise StudyError("worstcase: every run of the confirmation grid failed", code=3)
    _, best_p, best_v = max(scored, key=lambda s: s[0])
    margin = sign * (best_v - worst.value) / max(abs(worst.value), 1e-300)
    return Confirmation(len(grid), best_p, float(best_v), float(worst.value),
                        bool(margin <= tolerance), float(margin), wall)


def equivalent_grid_runs(bounds: Sequence[Bound], step: float) -> int:
    """Runs of a full grid over the envelope with the confirmation grid's spacing."""
    n = 1
    for b in bounds:
        n *= 2 if b.kind is bool else int(math.floor(1.0 / step + 1e-9)) + 1
    return n


def pool_map(jobs: int):
    """(map_function, close) of a process pool of ``jobs`` workers (the base configuration is
    built once per worker, on its first run)."""
    from .runner import ignore_sigint, pool_context

    pool = pool_context().Pool(jobs, initializer=ignore_sigint)
    return (lambda f, xs: pool.map(f, list(xs), chunksize=1)), pool


def dask_map(client):
    def map_function(f, xs):
        xs = list(xs)
        return client.gather(client.map(f, xs, pure=False))
    return map_function
