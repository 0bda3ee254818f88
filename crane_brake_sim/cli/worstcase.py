"""``crane-brake-sim worstcase``: the worst case of one summary quantity over an operating
envelope (differential evolution, runs in parallel), confirmed by a local grid around it.

    crane-brake-sim worstcase --bound motor_speed_rpm=-712:712 --bound payload_mass_kg=8000:32816 \
        --bound rope_length_m=2:43 --bound trolley_position_m=0.245:11.305 \
        --bound brakes.brake4.delay_s+brakes.brake6.delay_s=0.15:0.25 --maximize peak_rope_force_N

The search itself is :mod:`crane_brake_sim.studies.worstcase`; this module reads the
arguments, picks the parallel map (a local process pool, or Dask with ``--scheduler``) and
prints the outcome.
"""
from __future__ import annotations

import os
from typing import Any

from crane_brake_sim.studies import worstcase as W
from crane_brake_sim.studies.table import unit_of

from .common import EXIT_OK, CliError, Outputs, fmt_value, info, json_text, table

DEFAULT_QUANTITY = "peak_rope_force_N"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "worstcase", help="search an operating envelope for the worst case of a quantity",
        description="Differential evolution over the envelope given by --bound (runs in "
                    "parallel), then a local grid around the optimum to confirm it.")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO.yaml",
                   help="base scenario (default: the shipped crane_32t.yaml)")
    p.add_argument("--bound", action="append", default=[], metavar="KEY=LOW:HIGH",
                   help="one envelope axis (repeatable); true/false keys: KEY=false:true")
    p.add_argument("--maximize", metavar="COLUMN",
                   help=f"summary column to maximise (default {DEFAULT_QUANTITY})")
    p.add_argument("--minimize", metavar="COLUMN", help="summary column to minimise instead")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed override for every run")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help="simulated time after the stop of every run")
    p.add_argument("--jobs", "-j", type=int, default=None,
                   help=f"worker processes (default: os.cpu_count() = {os.cpu_count()})")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786|local",
                   help="evaluate each generation on a dask.distributed cluster")
    p.add_argument("--popsize", type=int, default=10,
                   help="population per envelope dimension (scipy's popsize, default 10)")
    p.add_argument("--maxiter", type=int, default=40, help="maximum generations (default 40)")
    p.add_argument("--tol", type=float, default=1e-3,
                   help="relative tolerance: the search stops when the spread of the "
                        "population's values is below it, and the confirmation grid may beat "
                        "the optimum by at most this much (default 0.001)")
    p.add_argument("--seed", type=int, default=1, help="seed of the search (default 1)")
    p.add_argument("--confirm-step", type=float, default=0.02, metavar="FRACTION",
                   help="spacing of the confirmation grid as a fraction of each range "
                        "(default 0.02)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def _check(args) -> tuple[str, bool]:
    if args.maximize and args.minimize:
        raise CliError("--maximize and --minimize: give one")
    for name in ("jobs", "popsize", "maxiter"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise CliError(f"--{name} {v}: must be >= 1")
    if args.scheduler is not None and not args.scheduler.strip():
        raise CliError("--scheduler '': empty; allowed: tcp://HOST:PORT of a Dask scheduler, "
                       "or 'local' (leave the option out to run on local processes)")
    if not 0 < args.tol < 1:
        raise CliError(f"--tol {args.tol:g}: must be > 0 and < 1")
    if not 0 < args.confirm_step <= 0.5:
        raise CliError(f"--confirm-step {args.confirm_step:g}: must be > 0 and <= 0.5")
    return (args.minimize or args.maximize or DEFAULT_QUANTITY), not args.minimize


def _bounds(args) -> list[W.Bound]:
    bounds = []
    for text in args.bound:
        key, _, rest = text.partition("=")
        keys = key.split("+")
        if len(keys) > 1:  # linked keys take one value: the first is the axis, the rest follow
            raise CliError(f"--bound {key}: linked keys are not supported here; bound each key")
        bounds.append(W.parse_bound(text))
    if not bounds:
        raise CliError("no envelope: give --bound KEY=LOW:HIGH (one per parameter)")
    return bounds


def _check_quantity(base, bounds, column: str, option: str) -> None:
    """One run at the envelope's centre: the quantity must be a numeric summary column (found
    now, not after a whole search of runs without it)."""
    from crane_brake_sim.studies.points import run_point

    centre = {b.key: b.value((b.low + b.high) / 2) for b in bounds}
    probe = run_point(base, centre)
    if probe.error:
        return  # the centre may fail where the rest does not; the search will tell
    numeric = sorted(k for k, v in probe.row.items()
                     if isinstance(v, (int, float)) and not isinstance(v, bool))
    if column not in probe.row or column not in numeric:
        raise CliError(f"{option} {column}: not a numeric summary column (columns: "
                       f"{', '.join(numeric)})")


def run(args) -> int:
    from .common import load_run_config

    from .paths import check_distinct

    column, maximize = _check(args)
    check_distinct([("scenario", args.scenario)], [("--json", args.json)])
    if args.json:
        Outputs().check_file(args.json, "--json")
    bounds = _bounds(args)
    base = load_run_config(args.scenario, args.set, args.duration)
    _check_quantity(base, bounds, column, "--minimize" if args.minimize else "--maximize")
    jobs = max(1, int(args.jobs or os.cpu_count() or 1))
    with ParallelMap(args.scheduler, jobs) as (map_function, where):
        info(f"worstcase: {'maximising' if maximize else 'minimising'} {column} over "
             f"{', '.join(f'{b.key} [{b.low:g}, {b.high:g}]' for b in bounds)} on {where}",
             args.quiet)

        def progress(runs: int, best: float) -> None:
            info(f"  {runs} runs, worst so far {fmt_value(best)} {unit_of(column)}", args.quiet)

        try:
            worst = W.search(base, bounds, column, maximize=maximize, map_function=map_function,
                             popsize=args.popsize, maxiter=args.maxiter, tol=args.tol,
                             seed=args.seed, progress=progress)
            info(f"worstcase: confirming on a local grid ({args.confirm_step:g} of each range)",
                 args.quiet)
            worst.confirmation = W.confirm(base, worst, bounds, map_function=map_function,
                                           step=args.confirm_step, tolerance=args.tol)
        except KeyboardInterrupt:
            raise CliError("interrupted", 130) from None
    print(result_text(worst, bounds, args.confirm_step, args.tol))
    if args.json:
        with Outputs() as outs:
            path = outs.check_file(args.json, "--json")
            outs.file(path).write_text(json_text(result_dict(worst, bounds, args.confirm_step)),
                                       encoding="utf-8")
    return EXIT_OK


class ParallelMap:
    """``with ParallelMap(scheduler, jobs) as (map_function, description)``: where the
    generations run (a Dask cluster, a local process pool, or this process)."""

    def __init__(self, scheduler: str | None, jobs: int):
        self.scheduler, self.jobs = scheduler, jobs
        self._close = None

    def __enter__(self):
        if self.scheduler:
            from crane_brake_sim.studies.runner import DaskRunner

            runner = DaskRunner(self.scheduler, self.jobs).__enter__()
            self._close = lambda: runner.__exit__(None, None, None)
            return W.dask_map(runner.client), runner.description
        if self.jobs == 1:
            return map, "1 worker (this process)"
        map_function, pool = W.pool_map(self.jobs)
        self._close = lambda: (pool.terminate(), pool.join())
        return map_function, f"{self.jobs} local worker process(es)"

    def __exit__(self, *exc) -> None:
        if self._close:
            self._close()


def result_dict(worst: W.WorstCase, bounds, step: float) -> dict[str, Any]:
    c = worst.confirmation
    return {"quantity": worst.column, "unit": unit_of(worst.column),
            "maximize": worst.maximize, "worst_case": worst.overrides, "value": worst.value,
            "search": {"runs": worst.runs, "generations": worst.generations,
                       "converged": worst.converged, "message": worst.message,
                       "failed_runs": worst.failed_runs, "wall_s": worst.wall_s},
            "envelope": {b.key: [b.low, b.high] for b in bounds},
            "confirmation": None if c is None else {
                "runs": c.points, "step": step, "confirmed": c.confirmed,
                "best_value": c.best_value, "best_point": c.best_overrides,
                "relative_margin": c.relative_margin, "wall_s": c.wall_s},
            "equivalent_grid_runs": W.equivalent_grid_runs(bounds, step)}


def result_text(worst: W.WorstCase, bounds, step: float, tol: float) -> str:
    unit = unit_of(worst.column)
    word = "maximum" if worst.maximize else "minimum"
    lines = [f"worst case: {word} {worst.column} = {fmt_value(worst.value)} {unit}".rstrip(),
             f"search: {worst.runs} runs in {worst.generations} generations, "
             f"{worst.wall_s:.1f} s ({'converged' if worst.converged else worst.message})"
             + (f", {worst.failed_runs} failed runs" if worst.failed_runs else ""), ""]
    rows = [(b.key, worst.overrides[b.key], f"[{b.low:g}, {b.high:g}]",
             "at bound" if b.kind is float and worst.overrides[b.key] in (b.low, b.high) else "")
            for b in bounds]
    lines.append(table(("parameter", "worst case", "envelope", ""), rows, "lrll"))
    c = worst.confirmation
    if c is not None:
        lines.append("")
        around = f"{c.points} grid points around it (+-{step:g} of each range)"
        if c.relative_margin <= 0:
            lines.append(f"confirmed: none of the {around} is worse")
        elif c.confirmed:
            lines.append(f"confirmed within {tol:g}: the worst of the {around} is "
                         f"{c.relative_margin:.2e} (relative) worse: {fmt_value(c.best_value)} "
                         f"{unit}".rstrip())
        else:
            lines.append(f"NOT confirmed: a grid neighbour is worse by {c.relative_margin:.3%}: "
                         f"{fmt_value(c.best_value)} {unit} at "
                         + ", ".join(f"{k}={fmt_value(v)}" for k, v in c.best_overrides.items())
                         + "; run again with a larger --popsize / --maxiter or a smaller --tol")
        lines.append(f"an equivalent full grid at that spacing: "
                     f"{W.equivalent_grid_runs(bounds, step):,} runs")
    return "\n".join(lines)
