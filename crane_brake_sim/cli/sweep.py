"""``crane-brake-sim sweep``: a grid of runs in parallel into a resumable table, plots.

The grid syntax, grid files and table format are those of :mod:`crane_brake_sim.studies`
(grid.py, table.py); the runs go through :func:`crane_brake_sim.studies.engine.run_study` on
local processes (default) or a Dask cluster (``--scheduler tcp://HOST:8786`` or ``local``).
This module only reads the arguments, prints the outcome and draws the plots.

Table: one row per run: the grid keys, ``run_status`` (ok/error), the summary scalars (nested
per-shaft/per-brake values as ``key.name``), ``wall_time_s``, ``base_hash`` (the fixed
settings) and ``error``; CSV, or Parquet when ``--out`` ends in ``.parquet`` (typed columns,
units in the column metadata). Running the same command again resumes: rows already in the
partial table (or in ``OUT``, e.g. when the grid was extended) are kept and not re-run; failed
rows are retried.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from crane_brake_sim.studies.engine import StudyPoint, run_study, study_hash
from crane_brake_sim.studies.points import base_values_of
from crane_brake_sim.studies.grid import (Axis, expand, grid_keys, load_grid_file,
                                          parse_grid_arg)
from crane_brake_sim.studies.table import STATUS_COLUMN, typed_rows

from .common import (EXIT_MODEL, EXIT_OK, CliError, Outputs, fmt_value, info, table, warn)
from .study_args import (add_runner_arguments, check_runner_arguments, check_study_size,
                         finished_message, study_reporters)

MAX_HISTORY_RUNS = 8


def sweep_points(axes: Sequence[Axis]) -> list[StudyPoint]:
    return [StudyPoint(columns=p, overrides=p) for p in expand(axes)]


def run_sweep(base, axes: Sequence[Axis], out, *, jobs: int | None = None,
              scheduler: str | None = None, quiet: bool = False, progress_stream=None,
              fresh: bool = False):
    """The grid's runs not yet in the table ``out``; returns the engine's StudyResult."""
    keys = grid_keys(axes)
    return run_study(base, sweep_points(axes), out, bhash=study_hash(base_values_of(base), keys),
                     parameter_columns=keys, description={"kind": "sweep"},
                     scheduler=scheduler, jobs=jobs, fresh=fresh, label="sweep",
                     **study_reporters("sweep", quiet, progress_stream))


# --------------------------------------------------------------------------- command

def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep", help="run a parameter grid in parallel (locally or on Dask) into a resumable "
                 "CSV or Parquet table (+ plots)",
        description="Run a grid of scenarios in parallel (one process per core) and write one "
                    "table row per run: the grid keys and the summary scalars. Interrupted "
                    "sweeps resume where they stopped when run again.")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO.yaml",
                   help="base scenario (default: the shipped crane_32t.yaml)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=VALUES",
                   help="an axis: KEY=v1,v2,... or KEY=start:stop:count; linked keys "
                        "K1+K2=values (repeatable)")
    p.add_argument("--grid-file", metavar="GRID.yaml", help="axes (and scenario, set) from YAML")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed override for every run")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help="simulated time after the stop of every run")
    p.add_argument("--out", default="sweep.csv", metavar="TABLE.csv|TABLE.parquet",
                   help="results table, CSV or Parquet by its suffix (default sweep.csv)")
    add_runner_arguments(p)
    p.add_argument("--fresh", action="store_true", help="discard an existing table and start over")
    p.add_argument("--plot", metavar="DIR",
                   help="write PNG plots of the table into DIR (and, for grids of at most "
                        f"{MAX_HISTORY_RUNS} runs, the overlaid histories)")
    p.add_argument("--x", metavar="KEY", help="--plot: grid key on the x axis")
    p.add_argument("--panels", metavar="KEY", help="--plot: grid key that splits the panels")
    p.add_argument("--y", action="append", metavar="COLUMN",
                   help="--plot: summary column(s) to plot (default: peak rope force, girder "
                        "moment, max |shaft torque|, braking time and distance, friction power)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def worst_cases(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> list[tuple]:
    cols = [("peak rope force", "peak_rope_force_N", "N"),
            ("peak girder moment", "peak_girder_moment_Nm", "N m"),
            ("max |shaft torque|", "max_abs_shaft_torque_Nm", "N m"),
            ("peak friction power", "max_peak_friction_power_W", "W"),
            ("braking time", "braking_time_s", "s"),
            ("braking distance", "braking_distance_m", "m")]
    out = []
    ok = [r for r in rows if r.get(STATUS_COLUMN) == "ok"]
    for label, col, unit in cols:
        cand = [r for r in ok if isinstance(r.get(col), (int, float))
                and not isinstance(r.get(col), bool)]
        if not cand:
            continue
        r = max(cand, key=lambda r: r[col])
        where = ", ".join(f"{k}={_where_value(r.get(k))}" for k in keys)
        out.append((label, fmt_value(r[col]), unit, where))
    return out


def _where_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def resolve_axes(args) -> tuple[list[Axis], str | None, dict]:
    axes: list[Axis] = []
    scenario, fixed = args.scenario, {}
    if args.grid_file:
        faxes, fscen, fixed = load_grid_file(args.grid_file)
        axes.extend(faxes)
        if fscen and args.scenario and Path(fscen).resolve() != Path(args.scenario).resolve():
            raise CliError(f"scenario given twice: {args.scenario} and {fscen} (grid file)")
        scenario = scenario or fscen
    axes.extend(parse_grid_arg(g) for g in args.grid)
    if not axes:
        raise CliError("no grid: give --grid KEY=VALUES and/or --grid-file GRID.yaml")
    names = grid_keys(axes)
    dup = sorted({k for k in names if names.count(k) > 1})
    if dup:
        raise CliError(f"grid key given twice: {', '.join(dup)}")
    return axes, scenario, fixed


def run(args) -> int:
    from .common import load_run_config

    from crane_brake_sim.studies.table import partial_path

    from .paths import check_distinct

    axes, scenario, fixed = resolve_axes(args)
    check_runner_arguments(args)
    check_study_size(math.prod(len(a.values) for a in axes),
                     " x ".join(f"{len(a.values):,} {a.name}" for a in axes), args)
    check_distinct([("scenario", scenario), ("--grid-file", args.grid_file)],
                   [("--out", args.out), ("the partial table", partial_path(Path(args.out)))])
    if args.plot:  # before the runs, not after them
        Outputs.check_directory(args.plot, "--plot")
    base = load_run_config(scenario, args.set, args.duration, extra=_fixed_overrides(fixed))
    check_runner_arguments(args)
    res = run_sweep(base, axes, args.out, jobs=args.jobs, scheduler=args.scheduler,
                    quiet=args.quiet, fresh=args.fresh)
    if res.failed:
        warn(f"{res.failed} run(s) failed (rows with {STATUS_COLUMN} = error; run again to "
             f"retry); first: {res.first_error}")
    keys, typed = typed_rows(res.header, res.rows)
    per_run = [float(r["wall_time_s"]) for r in res.rows if r.get("wall_time_s")]
    print(finished_message("sweep", res))
    if per_run:
        print(f"model time per run: mean {np.mean(per_run):.3f} s, max {np.max(per_run):.3f} s")
    wc = worst_cases(typed, keys)
    if wc:
        print()
        print(table(("worst case", "value", "unit", "at"), wc, "lrll"))
    if args.plot:
        files = write_plots(args, base, axes, keys, typed)
        for f in files:
            info(f"wrote {f}", args.quiet)
    return EXIT_MODEL if res.failed else EXIT_OK


def _fixed_overrides(fixed: Mapping[str, Any]) -> dict:
    from crane_brake_sim.model.parameters import ConfigError, coerce_values

    try:
        return coerce_values(fixed)
    except ConfigError as exc:
        raise CliError(f"--grid-file set: {exc}") from None


def write_plots(args, base, axes: Sequence[Axis], keys: Sequence[str], typed: Sequence[dict]):
    from . import plots

    # linked keys plot as one axis
    axis_names = [a.keys[0] for a in axes]
    x = _axis_key(args.x, axes) if args.x else None
    panels = _axis_key(args.panels, axes) if args.panels else None
    with Outputs() as outs:
        d = outs.directory(args.plot, "--plot")
        stem = Path(args.out).stem
        try:
            files = plots.table_plots(typed, axis_names, d, outs, columns=args.y, x=x,
                                      panels=panels, prefix=stem)
        except ValueError as exc:
            raise CliError(f"--plot: {exc}") from None
        points = expand(axes)
        if len(points) <= MAX_HISTORY_RUNS:
            files += history_figures(base, axes, points, d, outs, prefix=f"{stem}_histories")
    return files


def _axis_key(name: str, axes: Sequence[Axis]) -> str:
    for a in axes:
        if name in a.keys or name == a.name:
            return a.keys[0]
    raise CliError(f"--plot: {name!r} is not a grid key (grid keys: "
                   f"{', '.join(a.name for a in axes)})")


def history_figures(base, axes: Sequence[Axis], points, outdir, outs, prefix: str):
    """Re-run each (cheap) grid point and overlay the histories (Figures 9-11, 13)."""
    from crane_brake_sim.numerics.batch import simulate
    from crane_brake_sim.numerics.simulator import SimulationError

    from . import plots

    runs = []
    for p in points:
        label = plots.label_of({a.name: p[a.keys[0]] for a in axes if len(a.values) > 1})
        try:
            runs.append((label, simulate(base.with_overrides(p)).telemetry))
        except SimulationError as exc:
            warn(f"history of {label}: {exc}")
    if not runs:
        return []
    return plots.history_plots(runs, outdir, outs, prefix=prefix,
                               static_rope_force_N=None)
