"""``crane-brake-sim montecarlo STUDY.yaml``: N runs with uncertain parameters, a runs table
(Parquet by default) and a report.

The study file (:mod:`crane_brake_sim.studies.sampling`) names the uncertain parameters and
their distributions, the seed, the run count and the limits; the runs go through the same
engine as ``sweep`` (local processes, or Dask with ``--scheduler``), resume the same way and
write one row per run: ``run``, the drawn values, the summary. The report gives percentiles
of the braking time and distance, the peak rope force and the shaft torques, and the
probability of exceeding each limit with its confidence interval; ``--report DIR`` also
writes ``report.json`` and a histogram and an empirical CDF per quantity.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from crane_brake_sim.studies import sampling
from crane_brake_sim.studies.engine import StudyPoint, run_study, study_hash
from crane_brake_sim.studies.points import base_values_of
from crane_brake_sim.studies.table import STATUS_COLUMN, typed_rows, unit_of

from .common import (EXIT_MODEL, EXIT_OK, CliError, Outputs, fmt_value, info, json_text,
                     load_run_config, table, warn)
from .study_args import (add_runner_arguments, check_runner_arguments, check_study_size,
                         finished_message, study_reporters)

RUN_COLUMN = "run"
REPORTED = ("braking_time_s", "braking_distance_m", "peak_rope_force_N", "dynamic_factor",
            "max_abs_shaft_torque_Nm")
SHAFT_PREFIXES = ("peak_shaft_torque_Nm.", "min_shaft_torque_Nm.")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "montecarlo", help="Monte Carlo study: uncertain parameters, runs table, report",
        description="Draw the uncertain parameters of STUDY.yaml for N runs (seeded), run them "
                    "in parallel (locally or on Dask) into a resumable table and report "
                    "percentiles and limit exceedance probabilities.")
    p.add_argument("study", metavar="STUDY.yaml")
    p.add_argument("--runs", type=int, metavar="N", help="number of runs (default: the study's)")
    p.add_argument("--out", metavar="RUNS.parquet",
                   help="runs table, Parquet or CSV by its suffix (default: STUDY.parquet in "
                        "the current directory)")
    add_runner_arguments(p)
    p.add_argument("--fresh", action="store_true", help="discard an existing table")
    p.add_argument("--report", metavar="DIR",
                   help="write report.json and the histogram / CDF plots into DIR")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def study_points(study: sampling.MonteCarloStudy) -> list[StudyPoint]:
    points = []
    for i in range(study.runs):
        values = study.draws(i)
        points.append(StudyPoint(columns={RUN_COLUMN: i, **values}, overrides=values))
    return points


def reported_columns(header: Sequence[str], limits: Sequence[sampling.Limit]) -> list[str]:
    cols = [c for c in REPORTED if c in header]
    cols += [c for c in header if c.startswith(SHAFT_PREFIXES)]
    cols += [lim.column for lim in limits if lim.column not in cols]
    return cols


def build_report(study, rows: Sequence[Mapping[str, Any]], header: Sequence[str]) -> dict:
    from crane_brake_sim.studies import statistics  # scipy.stats: ~1 s to import

    ok = [r for r in rows if r.get(STATUS_COLUMN) == "ok"]
    unknown = [lim.column for lim in study.limits if lim.column not in header]
    if unknown and ok:
        raise CliError(f"{study.path}: limits on unknown summary column(s) "
                       f"{', '.join(unknown)} (columns: {', '.join(header)})")
    dists = [d for d in (statistics.describe(c, ok) for c in reported_columns(header,
                                                                               study.limits)) if d]
    exceed = [statistics.exceedance(lim, ok, study.confidence) for lim in study.limits]
    return {"study": str(study.path), "runs": len(rows), "ok": len(ok),
            "failed": len(rows) - len(ok), "seed": study.seed,
            "uncertain": {u.name: {"distribution": u.distribution, **u.params}
                          for u in study.uncertain},
            "distributions": [d.as_dict() for d in dists],
            "exceedance": [e.as_dict() for e in exceed]}


def report_text(report: Mapping[str, Any]) -> str:
    out = [f"{report['ok']} of {report['runs']} runs ok"
           + (f", {report['failed']} failed" if report["failed"] else "")]
    rows = [(d["column"], unit_of(d["column"]), d["n"], d["mean"], d["p5"], d["p50"], d["p95"],
             d["p99"], d["max"]) for d in report["distributions"]]
    if rows:
        out += ["", table(("quantity", "unit", "n", "mean", "p5", "p50", "p95", "p99", "max"),
                          rows, "llrrrrrrr")]
    ex = report["exceedance"]
    if ex:
        conf = ex[0]["confidence"]
        out += ["", table(("limit", "exceeded", "runs", "probability",
                           f"{conf:.0%} interval", "no value"),
                          [(e["limit"], e["exceeded"], e["n"], fmt_value(e["probability"], 3),
                            f"[{fmt_value(e['lower'], 3)}, {fmt_value(e['upper'], 3)}]",
                            e["no_value"]) for e in ex], "lrrrll")]
    return "\n".join(out)


def run(args) -> int:
    from crane_brake_sim.studies.table import partial_path

    from . import study_plots
    from .paths import check_distinct, in_directory

    study = sampling.load_study(args.study, runs=args.runs)
    check_runner_arguments(args)
    check_study_size(study.runs, f"{len(study.uncertain)} uncertain parameter(s) of "
                     f"{Path(args.study).name}", args)
    base = load_run_config(study.scenario, (), None, extra=_fixed(study))
    out = Path(args.out) if args.out else Path(Path(args.study).stem + ".parquet")
    check_distinct([("STUDY", args.study), ("the study's scenario", study.scenario)],
                   [("--out", out), ("the partial table", partial_path(out)),
                    *in_directory("--report", args.report, ("report.json",))])
    if args.report:  # before the runs, not after them
        Outputs.check_directory(args.report, "--report")
    points = study_points(study)
    _check_bounds(base, study)
    _check_limit_columns(base, study, points)
    res = run_study(base, points, out, bhash=study_hash(base_values_of(base), study.keys, study.spec()),
                    parameter_columns=study.keys,
                    description={"kind": "montecarlo", "study": str(study.path),
                                 "seed": study.seed},
                    scheduler=args.scheduler, jobs=args.jobs, fresh=args.fresh,
                    validate=False, label="montecarlo",
                    **study_reporters("montecarlo", args.quiet),
                    points_label=f"{len(study.uncertain)} uncertain parameter(s) of "
                                 f"{study.path.name}")
    if res.failed:
        warn(f"{res.failed} run(s) failed (rows with {STATUS_COLUMN} = error; run again to "
             f"retry); first: {res.first_error}")
    _, typed = typed_rows(res.header, res.rows, study.keys)
    print(finished_message("montecarlo", res))
    report = build_report(study, typed, res.header)
    print()
    print(report_text(report))
    if args.report:
        with Outputs() as outs:
            d = outs.directory(args.report, "--report")
            (outs.file(d / "report.json")).write_text(json_text(report), encoding="utf-8")
            from crane_brake_sim.studies.statistics import numeric

            ok = [r for r in typed if r.get(STATUS_COLUMN) == "ok"]
            columns = {c["column"]: numeric(r.get(c["column"]) for r in ok)
                       for c in report["distributions"]}
            study_plots.distribution_plots(columns, study.limits, d, outs,
                                           title=Path(args.study).stem)
        for f in outs.done:
            info(f"wrote {f}", args.quiet)
    return EXIT_MODEL if res.failed else EXIT_OK


def _fixed(study) -> dict:
    from crane_brake_sim.model.parameters import ConfigError, coerce_values

    try:
        return coerce_values(study.fixed)
    except ConfigError as exc:
        raise CliError(f"{study.path}: set: {exc}") from None


def _check_limit_columns(base, study, points: Sequence[StudyPoint]) -> None:
    """A limit on a column the runs do not have is refused before the first run, not after
    all of them: one run of the first point gives the columns (as worstcase checks its
    quantity). If that run fails, the report's own check after the runs still applies."""
    if not study.limits or not points:
        return
    from crane_brake_sim.studies.points import run_point
    from crane_brake_sim.studies.table import TAIL_COLUMNS

    probe = run_point(base, points[0].overrides)
    if probe.error:
        return
    known = {*probe.row, *points[0].columns, STATUS_COLUMN, *TAIL_COLUMNS}
    unknown = [lim.column for lim in study.limits if lim.column not in known]
    if unknown:
        numeric = sorted(k for k, v in probe.row.items()
                         if isinstance(v, (int, float)) and not isinstance(v, bool))
        raise CliError(f"{study.path}: limits on unknown summary column(s) "
                       f"{', '.join(unknown)}; allowed: {', '.join(numeric)}")


def _check_bounds(base, study) -> None:
    """Each uncertain parameter at its bounds is a configuration the model accepts (the
    schema's range was checked on loading; this adds the cross-checks, e.g. the trolley
    within the span). A draw between the bounds the model still rejects is a failed run."""
    from crane_brake_sim.model.parameters import ConfigError

    for var in study.uncertain:
        if var.distribution == "bernoulli":
            continue
        for bound in var.bounds():
            if not math.isfinite(bound):
                continue
            try:
                base.with_overrides({k: bound for k in var.keys})
            except ConfigError as exc:
                raise CliError(f"{study.path}: uncertain.{var.name} at {bound:g}: {exc}") \
                    from None
