"""Monte Carlo study files and their seeded draws (no ROS).

A study file (YAML; an example ships in ``config/studies/``)::

    scenario: ../scenarios/scenario_a.yaml   # optional, relative to the file
    set: {simulation.duration_s: 2.0}        # optional fixed overrides for every run
    runs: 1000                               # --runs overrides it
    seed: 20201125
    uncertain:                               # parameter key (or linked keys k1+k2): distribution
      brakes.brake4.delay_s: {distribution: normal, mean: 0.2, std: 0.02, min: 0.15, max: 0.25}
      brakes.brake4.ramp_s: {distribution: uniform, min: 0.08, max: 0.12}
      brakes.brake4.capacity_factor: {distribution: lognormal, median: 0.95, sigma: 0.05,
                                      max: 1.0}
      brakes.brake4.failed: {distribution: bernoulli, p: 0.01}
    limits:                                  # summary column: {max: X} and/or {min: X}
      peak_rope_force_N: {max: 360000}
    confidence: 0.95                         # of the exceedance probability intervals

Distributions: ``normal`` (mean, std), ``uniform`` (min, max), ``lognormal`` (median and
sigma of the log, or mu and sigma), each optionally truncated to [min, max]; ``bernoulli``
(p) for true/false keys. Truncation is exact (inverse CDF of the truncated distribution, one
uniform number per parameter and run), not rejection.

Run ``i`` draws from its own generator seeded with ``(seed, i)``: its values do not depend on
how many runs the study has or where they execute, so ``--runs`` can grow a finished study
and a resumed study draws exactly what it would have drawn.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from crane_brake_sim.model.parameters import ConfigError, field_for, flatten

from . import StudyError, read_study_yaml

DISTRIBUTIONS = {
    "normal": ({"mean", "std"}, {"min", "max"}),
    "uniform": ({"min", "max"}, set()),
    "lognormal": ({"sigma"}, {"median", "mu", "min", "max"}),
    "bernoulli": ({"p"}, set()),
}
TOP_LEVEL_KEYS = ("scenario", "set", "runs", "seed", "uncertain", "limits", "confidence")
MAX_RUNS = 10_000_000


@dataclass(frozen=True)
class Uncertain:
    """One uncertain parameter (or linked keys drawn once)."""

    keys: tuple[str, ...]
    distribution: str
    params: dict[str, float]        # as given (mean, std, median, sigma, mu, p, min, max)

    @property
    def name(self) -> str:
        return "+".join(self.keys)

    def bounds(self) -> tuple[float, float]:
        if self.distribution == "uniform":
            return self.params["min"], self.params["max"]
        return self.params.get("min", -math.inf), self.params.get("max", math.inf)

    def draw(self, u: float) -> Any:
        """The value at quantile ``u`` in (0, 1) of the (truncated) distribution."""
        d, p = self.distribution, self.params
        if d == "bernoulli":
            return bool(u < p["p"])
        if d == "uniform":
            return p["min"] + u * (p["max"] - p["min"])
        lo, hi = self.bounds()
        if d == "normal":
            mean, std = p["mean"], p["std"]
            z = _truncated_standard_normal(u, (lo - mean) / std, (hi - mean) / std)
            return mean + std * z
        mu = p["mu"] if "mu" in p else math.log(p["median"])
        sigma = p["sigma"]
        zlo = (math.log(lo) - mu) / sigma if lo > 0 else -math.inf
        zhi = (math.log(hi) - mu) / sigma if hi > 0 else -math.inf
        return math.exp(mu + sigma * _truncated_standard_normal(u, zlo, zhi))

    def mass_within_bounds(self) -> float:
        lo, hi = self.bounds()
        d, p = self.distribution, self.params
        if d in ("uniform", "bernoulli"):
            return 1.0
        if d == "normal":
            a, b = (lo - p["mean"]) / p["std"], (hi - p["mean"]) / p["std"]
        else:
            mu = p["mu"] if "mu" in p else math.log(p["median"])
            a = (math.log(lo) - mu) / p["sigma"] if lo > 0 else -math.inf
            b = (math.log(hi) - mu) / p["sigma"] if hi > 0 else -math.inf
        from scipy import special  # ~0.4 s to import: only when a study truncates a law

        return float(special.ndtr(b) - special.ndtr(a))


def _truncated_standard_normal(u: float, a: float, b: float) -> float:
    from scipy import special

    pa, pb = special.ndtr(a), special.ndtr(b)
    return float(special.ndtri(pa + u * (pb - pa)))


@dataclass(frozen=True)
class Limit:
    column: str
    maximum: float | None = None
    minimum: float | None = None

    def exceeded(self, value: Any) -> bool | None:
        """True beyond the limit; None when the run has no value (e.g. not held)."""
        if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        if self.maximum is not None and value > self.maximum:
            return True
        if self.minimum is not None and value < self.minimum:
            return True
        return False

    def describe(self) -> str:
        parts = []
        if self.maximum is not None:
            parts.append(f"> {self.maximum:g}")
        if self.minimum is not None:
            parts.append(f"< {self.minimum:g}")
        return f"{self.column} " + " or ".join(parts)


@dataclass(frozen=True)
class MonteCarloStudy:
    path: Path
    scenario: str | None
    fixed: dict[str, Any]
    runs: int
    seed: int
    uncertain: tuple[Uncertain, ...]
    limits: tuple[Limit, ...]
    confidence: float

    @property
    def keys(self) -> list[str]:
        return [k for u in self.uncertain for k in u.keys]

    def spec(self) -> dict[str, Any]:
        """What defines the draws (part of the table's base hash; the run count is not)."""
        return {"seed": self.seed, "uncertain": [[list(u.keys), u.distribution, u.params]
                                                 for u in self.uncertain]}

    def draws(self, index: int) -> dict[str, Any]:
        """The parameter values of run ``index`` (typed as the schema says)."""
        rng = np.random.default_rng([self.seed, index])
        u = rng.random(len(self.uncertain))
        # a uniform number of exactly 0 would be the -inf quantile: nudge into (0, 1)
        u = np.clip(u, 1e-300, 1.0 - 2.0 ** -53)
        out: dict[str, Any] = {}
        for var, ui in zip(self.uncertain, u):
            value = var.draw(float(ui))
            for key in var.keys:
                out[key] = value
        return out


# --------------------------------------------------------------------------- loading

def _number(where: str, value: Any, *, integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            integer and not float(value).is_integer()) or not math.isfinite(float(value)):
        kind = "an integer" if integer else "a finite number"
        raise StudyError(f"{where} = {value!r}: must be {kind}")
    return int(value) if integer else float(value)


def _uncertain(keys_text: str, spec: Any, where: str) -> Uncertain:
    keys = tuple(k.strip() for k in str(keys_text).split("+"))
    fields = []
    for key in keys:
        try:
            fields.append(field_for(key))
        except ConfigError as exc:
            raise StudyError(f"{where}: {exc}") from None
    if not isinstance(spec, Mapping) or "distribution" not in spec:
        raise StudyError(f"{where}.{keys_text}: must be a mapping with 'distribution' (one of "
                         f"{', '.join(DISTRIBUTIONS)}) and its parameters")
    dist = str(spec["distribution"])
    if dist not in DISTRIBUTIONS:
        raise StudyError(f"{where}.{keys_text}.distribution = {dist!r}: must be one of "
                         f"{', '.join(DISTRIBUTIONS)}")
    required, optional = DISTRIBUTIONS[dist]
    given = set(spec) - {"distribution"}
    missing, unknown = required - given, given - required - optional
    if missing or unknown:
        raise StudyError(f"{where}.{keys_text}: {dist} takes {', '.join(sorted(required))}"
                         + (f" (optional: {', '.join(sorted(optional))})" if optional else "")
                         + (f"; missing {', '.join(sorted(missing))}" if missing else "")
                         + (f"; unknown {', '.join(sorted(unknown))}" if unknown else ""))
    params = {k: _number(f"{where}.{keys_text}.{k}", spec[k]) for k in sorted(given)}
    kinds = {f.kind for f in fields}
    if dist == "bernoulli":
        if kinds != {bool}:
            raise StudyError(f"{where}.{keys_text}: bernoulli is for true/false keys")
        if not 0 <= params["p"] <= 1:
            raise StudyError(f"{where}.{keys_text}.p = {params['p']:g}: must be >= 0 and <= 1")
    elif kinds != {float}:
        raise StudyError(f"{where}.{keys_text}: {dist} needs number keys (bernoulli is for "
                         "true/false keys)")
    if dist == "lognormal" and ("median" in params) == ("mu" in params):
        raise StudyError(f"{where}.{keys_text}: lognormal takes median or mu (one of them)")
    for k in ("std", "sigma"):
        if k in params and params[k] <= 0:
            raise StudyError(f"{where}.{keys_text}.{k} = {params[k]:g}: must be > 0")
    if dist == "lognormal" and params.get("median", 1.0) <= 0:
        raise StudyError(f"{where}.{keys_text}.median = {params['median']:g}: must be > 0")
    var = Uncertain(keys, dist, params)
    lo, hi = var.bounds()
    if not lo < hi:
        raise StudyError(f"{where}.{keys_text}: min = {lo:g} must be < max = {hi:g}")
    if var.mass_within_bounds() < 1e-6:
        raise StudyError(f"{where}.{keys_text}: [min, max] = [{lo:g}, {hi:g}] holds almost "
                         f"none of the {dist} distribution")
    for f in fields:  # the whole support must be allowed by the schema
        if dist == "bernoulli":
            continue
        for bound, text in ((lo, "min"), (hi, "max")):
            if not math.isfinite(bound):
                limit = f.minimum if text == "min" else f.maximum
                if limit is not None:
                    raise StudyError(f"{where}.{keys_text}: {dist} without {text} can draw "
                                     f"values beyond what {f.key} allows ({f.allowed()}); "
                                     f"give {text}")
                continue
            try:
                f.coerce(bound)
            except ConfigError as exc:
                raise StudyError(f"{where}.{keys_text}.{text}: {exc}") from None
    return var


def _limit(column: Any, spec: Any, where: str) -> Limit:
    if not isinstance(spec, Mapping) or not spec or set(spec) - {"max", "min"}:
        raise StudyError(f"{where}.{column}: must be a mapping with max and/or min, e.g. "
                         "{max: 360000}")
    return Limit(str(column), *(None if spec.get(k) is None else
                                _number(f"{where}.{column}.{k}", spec[k])
                                for k in ("max", "min")))


def load_study(path: str | os.PathLike, runs: int | None = None) -> MonteCarloStudy:
    path = Path(path)
    tree = read_study_yaml(path)
    if not isinstance(tree, Mapping):
        raise StudyError(f"{path}: top level must be a mapping ({', '.join(TOP_LEVEL_KEYS)})")
    unknown = [str(k) for k in tree if k not in TOP_LEVEL_KEYS]
    if unknown:
        raise StudyError(f"{path}: unknown top-level keys {', '.join(unknown)} (allowed: "
                         f"{', '.join(TOP_LEVEL_KEYS)})")
    scenario = tree.get("scenario")
    if scenario is not None:
        scenario = str(scenario)
        if not Path(scenario).is_absolute():
            scenario = str((path.parent / scenario).resolve())
    fixed = tree.get("set") or {}
    if not isinstance(fixed, Mapping):
        raise StudyError(f"{path}: 'set' must be a mapping of keys to values")
    n = runs if runs is not None else tree.get("runs")
    if n is None:
        raise StudyError(f"{path}: no 'runs' (or give --runs N)")
    where_runs = "--runs" if runs is not None else f"{path}: runs"
    n = _number(where_runs, n, integer=True)
    if not 1 <= n <= MAX_RUNS:
        raise StudyError(f"{where_runs} = {n}: must be >= 1 and <= {MAX_RUNS}")
    seed = _number(f"{path}: seed", tree.get("seed", 0), integer=True)
    if seed < 0:
        raise StudyError(f"{path}: seed = {seed}: must be >= 0")
    spec = tree.get("uncertain")
    if not isinstance(spec, Mapping) or not spec:
        raise StudyError(f"{path}: 'uncertain' must map parameter keys to distributions")
    uncertain = tuple(_uncertain(k, v, f"{path}: uncertain") for k, v in spec.items())
    names = [k for u in uncertain for k in u.keys]
    twice = sorted({k for k in names if names.count(k) > 1})
    if twice:
        raise StudyError(f"{path}: uncertain key given twice: {', '.join(twice)}")
    fixed_flat = flatten(dict(fixed))
    both = sorted(set(fixed_flat) & set(names))
    if both:
        raise StudyError(f"{path}: {', '.join(both)} both fixed ('set') and uncertain")
    limits_spec = tree.get("limits") or {}
    if not isinstance(limits_spec, Mapping):
        raise StudyError(f"{path}: 'limits' must map summary columns to {{max: X}}")
    limits = tuple(_limit(k, v, f"{path}: limits") for k, v in limits_spec.items())
    confidence = _number(f"{path}: confidence", tree.get("confidence", 0.95))
    if not 0.5 <= confidence < 1:
        raise StudyError(f"{path}: confidence = {confidence:g}: must be >= 0.5 and < 1")
    return MonteCarloStudy(path, scenario, fixed_flat, n, seed, uncertain, limits, confidence)
