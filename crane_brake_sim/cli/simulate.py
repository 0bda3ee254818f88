"""``crane-brake-sim simulate``: one scenario faster than real time, or ``--from`` a recording.

Without ``--from``: load the scenario (default: the shipped crane_32t.yaml: hoisting the
rated load at n_e; config/scenarios/scenario_a.yaml is the paper's scenario A), apply
``--set``/``--duration``, run the batch model (steady motion for ``simulation.pre_stop_s``,
the stop at t = 0, then until the mechanism is held plus ``--settle`` seconds, at most
``--max-duration``; ``--duration`` or ``--set simulation.duration_s=...`` fixes the time
after the stop instead), print the summary table and write the requested outputs (MCAP
with the node's topics, CSV, JSON, PNG).

With ``--from FILE.mcap``: read the parameters and the stop instant from the file's run
metadata, re-run the model on the recorded sample grid (the node's rule: samples at
``start_time_s + k / sample_rate_hz``, stop applied at the recorded model time), and compare
every recorded channel with the re-run.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from crane_brake_sim.numerics.run_length import MAX_DURATION_S, SETTLE_S

from .common import (EXIT_MISMATCH, EXIT_MODEL, EXIT_OK, CliError, Outputs, Progress,
                     describe_config, extend_summary, flatten_summary, fmt_value, info,
                     json_text, load_run_config, operating_point, summary_text, table,
                     tolerance_value, warn)

#: default replay tolerances (max |recorded - re-run| per sample)
TOL_TORQUE_NM = 1.0      # shaft and brake torques, high-speed side, N m
TOL_FORCE_N = 1.0        # rope force, N
TOL_MOMENT_NM = 1.0      # girder moment, N m


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate", help="run one scenario (or re-run a recording with --from)",
        description="Run one emergency-stop scenario faster than real time and print its "
                    "summary; optionally write MCAP (the node's topics), CSV, JSON and plots. "
                    "With --from FILE.mcap, re-run a recorded run from the parameters and stop "
                    "instant stored in it and report how far the recorded histories are from "
                    "the re-run (exit status 1 if beyond the tolerance).")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO.yaml",
                   help="scenario file (layered on the shipped crane_32t.yaml unless it names "
                        "a base with 'extends:'); default: crane_32t.yaml itself (hoisting the "
                        "rated load at n_e from l0 = 10 m; scenarios/scenario_a.yaml is the "
                        "paper's scenario A)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter (same names as the node's parameters), e.g. "
                        "--set motor_speed_rpm=-712 --set brakes.brake4.failed=true")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help="fixed simulated time after the stop, however it came (sets "
                        "simulation.duration_s; default: run until held, see --settle)")
    p.add_argument("--settle", type=float, default=SETTLE_S, metavar="SECONDS",
                   help=f"without --duration: simulated time after the mechanism is held "
                        f"(default {SETTLE_S:g} s)")
    p.add_argument("--max-duration", type=float, default=MAX_DURATION_S, metavar="SECONDS",
                   help=f"without --duration: the run ends this long after the stop if the "
                        f"mechanism is not held by then (default {MAX_DURATION_S:g} s)")
    p.add_argument("--out", metavar="RUN.mcap", help="write the run as MCAP (node's topics)")
    p.add_argument("--wall-clock-stamps", action="store_true",
                   help="--out: stamp the messages from the wall clock at the run's start (as "
                        "the node's wall mode does); default: simulated time from 0 at the "
                        "run's start (as its sim and lockstep modes), so that identical runs "
                        "write identical files")
    p.add_argument("--csv", metavar="DIR",
                   help="write telemetry.csv, events.csv and summary.csv into DIR")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plot", metavar="DIR", help="write the standard plots (PNG) into DIR")
    p.add_argument("--from", dest="from_file", metavar="FILE.mcap",
                   help="re-run the recorded run in FILE.mcap and compare")
    p.add_argument("--tolerance-torque", type=tolerance_value, default=TOL_TORQUE_NM,
                   metavar="N_M",
                   help=f"--from: tolerance on shaft and brake torques (default "
                        f"{TOL_TORQUE_NM:g} N m)")
    p.add_argument("--tolerance-force", type=tolerance_value, default=TOL_FORCE_N, metavar="N",
                   help=f"--from: tolerance on the rope force (default {TOL_FORCE_N:g} N)")
    p.add_argument("--tolerance-moment", type=tolerance_value, default=TOL_MOMENT_NM,
                   metavar="N_M",
                   help=f"--from: tolerance on the girder moment (default {TOL_MOMENT_NM:g} N m)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages on stderr")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- helpers

CSV_FILES = ("telemetry.csv", "events.csv", "summary.csv")


def _check_outputs(args, outs: Outputs) -> None:
    from .paths import check_distinct, in_directory

    inputs = [("--from", args.from_file)] if args.from_file else [("scenario", args.scenario)]
    check_distinct(inputs, [("--out", args.out), ("--json", args.json),
                            *in_directory("--csv", args.csv, CSV_FILES)])
    if args.out:
        outs.check_file(args.out, "--out")
    if args.json:
        outs.check_file(args.json, "--json")
    for opt in ("csv", "plot"):
        path = getattr(args, opt)
        if path:
            outs.check_directory(path, f"--{opt}")


def _fixed_duration(args) -> bool:
    """--duration or --set simulation.duration_s=... fix the simulated time after the stop."""
    return args.duration is not None or any(
        item.split("=", 1)[0].strip() == "simulation.duration_s" for item in args.set)


def _check_until_held(args) -> None:
    for opt, value in (("--settle", args.settle), ("--max-duration", args.max_duration)):
        if not (value >= 0.0 and np.isfinite(value)) or (opt == "--max-duration" and value == 0):
            raise CliError(f"{opt} {value:g}: must be a number of seconds "
                           + (">= 0" if opt == "--settle" else "> 0"))


def _run_model(config, quiet: bool, until_held: bool = False, settle_s: float = SETTLE_S,
               max_duration_s: float = MAX_DURATION_S):
    from crane_brake_sim.numerics.batch import simulate
    from crane_brake_sim.numerics.simulator import SimulationError

    after = (f"until held + {settle_s:g} s (at most {max_duration_s:g} s) after" if until_held
             else f"{config.simulation.duration_s:g} s after")
    info(f"simulating {config.simulation.pre_stop_s:g} s before and {after} the emergency "
         f"stop at {config.simulation.sample_rate_hz:g} Hz ...", quiet)
    t0 = time.perf_counter()
    try:
        result = simulate(config, until_held=until_held, settle_s=settle_s,
                          max_duration_s=max_duration_s)
    except SimulationError as exc:
        raise CliError(f"the model failed: {exc}", EXIT_MODEL) from None
    wall = time.perf_counter() - t0
    simulated = _simulated_span(result)
    info(f"done in {wall:.2f} s ({simulated / wall if wall > 0 else float('inf'):.0f}x faster "
         "than real time)", quiet)
    return result, wall


def _simulated_span(result) -> float:
    """Simulated time of the whole run (steady motion and after the stop)."""
    t = result.telemetry.time_s
    return float(t[-1] - t[0]) if len(t) else 0.0


def _event_log(events) -> list[dict]:
    return [{"time_s": e.time_s, "kind": e.kind, "subject": e.subject, "detail": e.detail}
            for e in events]


def _write_outputs(args, outs: Outputs, result, summary: dict, *, config_file: str,
                   sample_rate_hz: float, start_time_s: float, json_data: dict,
                   extra_run: dict | None = None, plot_runs=None,
                   stop_source: str | None = None) -> None:
    """Write --out/--csv/--plot/--json under temporary names (renamed by ``outs``)."""
    from . import export

    if args.out:
        tmp = outs.file(args.out)
        bar = Progress(len(result.telemetry), f"writing {Path(args.out).name}", quiet=args.quiet)
        # the run's start stamped at 0, or at the system clock's now (--wall-clock-stamps)
        origin_ns = export.fixed_origin_ns(start_time_s)
        if getattr(args, "wall_clock_stamps", False):
            origin_ns += export.wall_clock_origin_ns()
        facts = export.write_mcap(tmp, result, sample_rate_hz=sample_rate_hz,
                                  start_time_s=start_time_s, config_file=config_file,
                                  origin_ns=origin_ns,
                                  summary=summary, extra_run=extra_run,
                                  stop_source=stop_source, progress=bar.update)
        json_data.setdefault("outputs", {})["mcap"] = {"path": str(args.out), **facts}
    if args.csv:
        d = outs.directory(args.csv, "--csv")
        telemetry_csv, events_csv, summary_csv = (d / name for name in CSV_FILES)
        export.write_telemetry_csv(outs.file(telemetry_csv), result.telemetry)
        export.write_events_csv(outs.file(events_csv), result.events)
        export.write_summary_csv(outs.file(summary_csv), flatten_summary(summary))
        json_data.setdefault("outputs", {})["csv"] = str(d)
    if args.plot:
        from . import plots

        d = outs.directory(args.plot, "--plot")
        static = result.config.payload_mass_kg * result.config.gravity_m_s2
        if plot_runs is None:
            files = plots.run_plots(result.telemetry, d, outs, static_rope_force_N=static)
        else:
            files = plots.history_plots(plot_runs, d, outs, prefix="replay",
                                        static_rope_force_N=static)
        json_data.setdefault("outputs", {})["plots"] = [str(f) for f in files]
    if args.json:
        tmp = outs.file(args.json)
        tmp.write_text(json_text(json_data), encoding="utf-8")


# --------------------------------------------------------------------------- simulate

def run(args) -> int:
    if args.from_file:
        return replay(args)
    config = load_run_config(args.scenario, args.set, args.duration)
    until_held = not _fixed_duration(args)
    if until_held:
        _check_until_held(args)
    outs = Outputs()
    _check_outputs(args, outs)
    info(describe_config(config), args.quiet)
    result, wall = _run_model(config, args.quiet, until_held, args.settle, args.max_duration)
    summary = extend_summary(result.summary, config)
    if summary.get("final_phase") != "held":
        warn(f"the mechanism is not held at the end of the run (phase "
             f"{summary.get('final_phase')}); "
             + (f"not held within --max-duration {args.max_duration:g} s" if until_held
                else "a longer --duration (or none: run until held) shows the whole stop"))
    title = f"scenario: {args.scenario or 'shipped default (crane_32t.yaml)'}"
    print(summary_text(summary, title))
    from crane_brake_sim.model.parameters import default_config_file

    simulated = _simulated_span(result)
    data: dict[str, Any] = dict(summary)
    data.update({
        "scenario": args.scenario or str(default_config_file()),
        "overrides": {s.split("=", 1)[0].strip(): s.split("=", 1)[1].strip()
                      for s in args.set if "=" in s},
        "operating_point": operating_point(config),
        "sample_rate_hz": config.simulation.sample_rate_hz,
        "samples": len(result.telemetry),
        "wall_time_s": wall,
        "realtime_factor": simulated / wall if wall > 0 else None,
        "event_log": _event_log(result.events),
    })
    with outs:
        _write_outputs(args, outs, result, summary, config_file=args.scenario or "",
                       sample_rate_hz=config.simulation.sample_rate_hz,
                       start_time_s=-config.simulation.pre_stop_s, json_data=data,
                       extra_run={"scenario": args.scenario or ""})
    for path in outs.done:
        info(f"wrote {path}", args.quiet)
    return EXIT_OK


# --------------------------------------------------------------------------- replay

def _check_span(rec, start: float, rate: float) -> None:
    """The re-run simulates from the run's start to the last recorded sample: refuse unless
    that is the recorded span (the first sample at the start, give or take START_SLACK_S).
    A clock origin that does not belong to the stamps (e.g. 0) would make it simulate decades
    of steady motion."""
    from crane_brake_sim.recording.mcap_reader import START_SLACK_S

    first, last = float(rec.time_s[0]), float(rec.time_s[-1])
    if first < start - 0.5 / rate or first - start > START_SLACK_S:
        raise CliError(
            f"{rec.path}: cannot re-run: the recorded samples span {last - first:.6g} s "
            f"(t = {first:.9g} .. {last:.9g} s of model time) but re-running them means "
            f"simulating {last - start:.6g} s from the run's start t = {start:g} s; the "
            f"recorded clock origin (origin_ns = {rec.origin_ns}) does not match the stamps")


def _recorded_inputs(rec, meta) -> list:
    """(model time, apply(sim, t)) of the recorded stop and of every recorded action that acts
    on the model (the ``applied_actions`` topic; sensor faults change only the sensor topics,
    which the re-run does not compare), in time order."""
    from crane_brake_sim.model.actions import SensorFault, action_of_record

    inputs = []
    if meta.stop_time_s is not None and not meta.stopped_by_limit_switch:
        source = meta.stop_source or "replay"
        inputs.append((float(meta.stop_time_s), 0,
                       lambda sim, t: sim.trigger_emergency_stop(t, source=source)))
    for i, record in enumerate(getattr(rec, "actions", []) or []):
        if record.get("coalesced"):  # superseded within its sample: the node did not apply it
            continue
        action = action_of_record(record)
        if isinstance(action, SensorFault):
            continue
        inputs.append((float(record["t_s"]), 1 + i,
                       lambda sim, t, a=action: sim.apply(a, t)))
    inputs.sort(key=lambda x: (x[0], x[1]))
    return [(t, f) for t, _, f in inputs]


def rerun_recording(rec):
    """Re-run a RecordedRun from its metadata: (SimulationResult, sample index per recorded
    sample). Raises CliError."""
    from crane_brake_sim.model.parameters import ConfigError
    from crane_brake_sim.model.summary import summarize
    from crane_brake_sim.model.telemetry import Telemetry
    from crane_brake_sim.numerics.batch import SimulationResult
    from crane_brake_sim.numerics.simulator import BrakingSimulator, SimulationError

    meta = rec.metadata
    try:
        config = meta.config()
    except ConfigError as exc:
        raise CliError(f"{rec.path}: recorded parameters are not valid: {exc}") from None
    rate, start = float(meta.sample_rate_hz), float(meta.start_time_s)
    _check_span(rec, start, rate)
    try:
        sim = BrakingSimulator(config, sample_rate_hz=rate, start_time_s=start)
        blocks = []
        for t_s, apply in _recorded_inputs(rec, meta):
            # as the node did: the model up to the instant, then the stop or the action
            blocks.append(sim.advance_to(t_s))
            apply(sim, t_s)
        t_end = float(rec.time_s[-1])
        blocks.append(sim.advance_to(t_end + 0.25 / rate))
    except SimulationError as exc:
        raise CliError(f"the model failed in the re-run: {exc}", EXIT_MODEL) from None
    except (ValueError, TypeError) as exc:
        raise CliError(f"{rec.path}: a recorded action cannot be applied again: {exc}") from None
    tel = Telemetry.concatenate([b for b in blocks if len(b)] or blocks)
    k = np.rint((rec.time_s - start) * rate).astype(np.int64)
    bad = (k < 0) | (k >= len(tel))
    if not bad.any():
        bad = np.abs(tel.time_s[k] - rec.time_s) > 1e-6
    if bad.any():
        i = int(np.argmax(bad))
        raise CliError(f"{rec.path}: recorded sample at t = {rec.time_s[i]:.9f} s is not on the "
                       f"recorded sample grid (start {start:g} s, {rate:g} Hz)")
    events = sim.events
    result = SimulationResult(tel, events, summarize(tel, events, config), config)
    return result, k


def compare(rec, tel, k, tol_torque: float, tol_force: float, tol_moment: float) -> list[dict]:
    """Max |recorded - re-run| of each recorded channel."""
    rows = []

    def add(name, unit, recorded, rerun, tol):
        d = np.abs(np.asarray(recorded, float) - np.asarray(rerun, float))
        if np.isnan(d).any():
            d = np.where(np.isnan(d), np.inf, d)
        i = int(np.argmax(d)) if d.size else 0
        m = float(d[i]) if d.size else 0.0
        rows.append({"channel": name, "unit": unit, "max_abs_diff": m,
                     "at_time_s": float(rec.time_s[i]) if d.size else None,
                     "tolerance": tol, "ok": (m <= tol) if tol is not None else None})

    if tuple(rec.shaft_names) != tuple(tel.shaft_names):
        raise CliError(f"{rec.path}: recorded shafts {rec.shaft_names} differ from the model's "
                       f"{tel.shaft_names}")
    if tuple(rec.brake_names) != tuple(tel.brake_names):
        raise CliError(f"{rec.path}: recorded brakes {rec.brake_names} differ from the model's "
                       f"{tel.brake_names}")
    for j, name in enumerate(rec.shaft_names):
        add(f"shaft torque {name}", "N m", rec.shaft_torque_Nm[:, j], tel.shaft_torque_Nm[k, j],
            tol_torque)
    for j, name in enumerate(rec.brake_names):
        add(f"brake torque {name}", "N m", rec.brake_torque_Nm[:, j], tel.brake_torque_Nm[k, j],
            tol_torque)
    add("rope force", "N", rec.rope_force_N, tel.rope_force_N[k], tol_force)
    add("girder moment", "N m", rec.girder_moment_Nm, tel.girder_moment_Nm[k], tol_moment)
    for j, name in enumerate(rec.brake_names):
        add(f"drum speed {name}", "rad/s", rec.brake_speed_rad_s[:, j],
            tel.brake_speed_rad_s[k, j], None)
    return rows


def replay(args) -> int:
    from crane_brake_sim.recording.mcap_reader import RecordingError, read_run

    if args.scenario or args.set or args.duration is not None:
        raise CliError("--from re-runs the recorded parameters; it takes no scenario, --set or "
                       "--duration")
    outs = Outputs()
    _check_outputs(args, outs)
    try:
        rec = read_run(args.from_file, with_status=False)
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    if rec.metadata is None:
        raise CliError(f"{args.from_file}: cannot re-run: {rec.metadata_error}")
    if rec.damage:  # the lost chunks may hold actions the re-run would miss
        raise CliError(f"{args.from_file}: cannot re-run: {rec.damage}")
    for w in rec.warnings:
        warn(w)
    meta = rec.metadata
    info(f"re-running {args.from_file}: {len(rec)} samples, t = {rec.time_s[0]:.6f} .. "
         f"{rec.time_s[-1]:.6f} s at {meta.sample_rate_hz:g} Hz, stop "
         + (f"at t = {meta.stop_time_s!r} s ({meta.stop_source})" if meta.stop_time_s is not None
            else "none recorded")
         + f"; recorded by {meta.producer or '?'} {meta.package_version}", args.quiet)
    t0 = time.perf_counter()
    result, k = rerun_recording(rec)
    wall = time.perf_counter() - t0
    tel = result.telemetry
    rows = compare(rec, tel, k, args.tolerance_torque, args.tolerance_force,
                   args.tolerance_moment)
    ok = all(r["ok"] is not False for r in rows)
    print(f"replay of {args.from_file}: {len(rec)} recorded samples, re-run in {wall:.2f} s")
    stop_rerun = tel.stop_time_s
    print(f"stop: recorded t = {fmt_value(meta.stop_time_s, 12)} s ({meta.stop_source or '?'}), "
          f"re-run t = {fmt_value(stop_rerun, 12)} s")
    print(table(("channel", "unit", "max |recorded - re-run|", "at t (s)", "tolerance", "result"),
                [(r["channel"], r["unit"], f"{r['max_abs_diff']:.3g}",
                  fmt_value(r["at_time_s"]), "-" if r["tolerance"] is None else
                  f"{r['tolerance']:g}", "-" if r["ok"] is None else ("ok" if r["ok"] else
                                                                     "DIFFERS"))
                 for r in rows], "llrrrl"))
    tol_text = (f"torques {args.tolerance_torque:g} N m, rope force {args.tolerance_force:g} N, "
                f"girder moment {args.tolerance_moment:g} N m")
    if ok:
        print(f"reproduced within the tolerance ({tol_text})")
    else:
        bad = [r["channel"] for r in rows if r["ok"] is False]
        print(f"NOT reproduced: {', '.join(bad)} beyond the tolerance ({tol_text})")
    summary = extend_summary(result.summary, result.config)
    data = {
        "replay": {"file": str(args.from_file), "samples": len(rec),
                   "recorded_stop_time_s": meta.stop_time_s, "rerun_stop_time_s": stop_rerun,
                   "stop_source": meta.stop_source, "sample_rate_hz": meta.sample_rate_hz,
                   "producer": meta.producer, "metadata_layout": meta.layout,
                   "within_tolerance": ok, "channels": rows, "warnings": rec.warnings},
        **summary,
        "event_log": _event_log(result.events),
    }
    with outs:
        _write_outputs(args, outs, result, summary, config_file=meta.config_file,
                       sample_rate_hz=meta.sample_rate_hz, start_time_s=meta.start_time_s,
                       json_data=data, extra_run={"replay_of": str(args.from_file)},
                       plot_runs=[("recorded", rec), ("re-run", tel)],
                       stop_source=meta.stop_source or None)
    for path in outs.done:
        info(f"wrote {path}", args.quiet)
    return EXIT_OK if ok else EXIT_MISMATCH
