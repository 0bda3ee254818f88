"""``crane-brake-sim report FILE.mcap``: summary table and standard plots of a recorded run.

The file (the node's or ``simulate --out``'s) is decoded with the independent reader
(:mod:`crane_brake_sim.recording.mcap_reader`: ``mcap`` + ``mcap_ros2.decoder``). The peaks,
ranges, final values and friction work are computed from the decoded samples after the stop;
the braking time and distance come from the summary stored in the file (``braking_summary``
metadata, else the last ``status`` message) and are also estimated from the samples (to one
sample) as a check; the stored figures are shown next to the sample figures.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .common import (EXIT_OK, CliError, Outputs, fmt_value, info, json_text, summary_text,
                     table, warn)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "report", help="summary table and standard plots of a recorded run (MCAP)",
        description="Decode a recorded run (brake_sim_node or crane-brake-sim simulate --out), "
                    "print its summary table and write the standard plots: shaft torques, "
                    "brake torques with drum speed, rope force, girder moment.")
    p.add_argument("file", metavar="FILE.mcap")
    p.add_argument("--plot", metavar="DIR",
                   help="directory for the PNG plots (default: FILE without .mcap + '_plots')")
    p.add_argument("--no-plots", action="store_true", help="only print the summary")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run)


def _float(text: Any) -> float | None:
    if text is None:
        return None
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        return float(text)
    try:
        return float(str(text))
    except ValueError:
        return None


def stored_summary(rec) -> dict[str, str]:
    """The summary the producer stored: braking_summary metadata, else the last status."""
    s = rec.records.get("braking_summary")
    if s:
        return dict(s)
    return dict(rec.last_status())


def summary_from_samples(rec) -> dict[str, Any]:
    """The summary's figures, computed from the decoded samples (after the stop)."""
    meta = rec.metadata
    config = None
    if meta is not None:
        try:
            config = meta.config()
        except Exception:  # noqa: BLE001 - shown as a warning by the caller
            config = None
    stop = rec.stop_time_s
    t = rec.time_s
    # from the stop on: a sample at the stop instant itself (the steady motion's values, which
    # the model's summary includes as the braking's first instant); stamps are whole
    # nanoseconds, so allow for their rounding
    after = t >= stop - 0.6e-9 if stop is not None else np.ones(len(t), bool)
    if not after.any():
        after = np.ones(len(t), bool)
    ta = t[after]
    sh = rec.shaft_torque_Nm[after]
    bt = rec.brake_torque_Nm[after]
    bs = rec.brake_speed_rad_s[after]
    stored = stored_summary(rec)
    out: dict[str, Any] = {
        "stop_time_s": stop,
        "stop_source": (meta.stop_source if meta is not None else stored.get("stop_source")),
        "final_phase": stored.get("final_phase") or stored.get("phase"),
        "simulated_time_s": float(ta[-1] - (stop if stop is not None else ta[0])),
    }
    static = config.payload_mass_kg * config.gravity_m_s2 if config is not None else \
        _float(stored.get("static_rope_force_N"))
    out["static_rope_force_N"] = static
    out["peak_rope_force_N"] = float(rec.rope_force_N[after].max())
    out["min_rope_force_N"] = float(rec.rope_force_N[after].min())
    out["dynamic_factor"] = out["peak_rope_force_N"] / static if static else None
    out["peak_girder_moment_Nm"] = float(rec.girder_moment_Nm[after].max())
    out["min_girder_moment_Nm"] = float(rec.girder_moment_Nm[after].min())
    rev = stored.get("reversed_before_stop")
    out["reversed_before_stop"] = None if rev in (None, "") else rev == "true"
    # motion figures the samples cannot give exactly: as the producer stored them
    for key in ("drum_reversed_before_brakes_act", "backward_motion_before_held"):
        v = stored.get(key)
        if v not in (None, ""):
            out[key] = v == "true"
    for key in ("largest_backward_drum_speed_rad_s", "largest_backward_payload_speed_m_s",
                "braking_distance_rope_m", "braking_distance_payload_m"):
        if stored.get(key) not in (None, ""):
            out[key] = _float(stored.get(key))
    out["shafts"] = {name: {"peak_Nm": float(sh[:, j].max()), "min_Nm": float(sh[:, j].min()),
                            "range_Nm": float(sh[:, j].max() - sh[:, j].min()),
                            "final_Nm": float(sh[-1, j])}
                     for j, name in enumerate(rec.shaft_names)}
    failed = {b.name: b.failed for b in config.brakes} if config is not None else {}
    brakes = {}
    for j, name in enumerate(rec.brake_names):
        power = np.abs(bt[:, j] * bs[:, j])
        work = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(ta))) if len(ta) > 1 else 0.0
        trans = stored.get(f"stick_slip_transitions.{name}")
        brakes[name] = {
            "failed": failed.get(name, False),
            "final_torque_Nm": float(bt[-1, j]),
            "peak_torque_Nm": float(np.abs(bt[:, j]).max()),
            "friction_work_J": work,
            "peak_friction_power_W": float(power.max()),
            "stick_slip_transitions": int(trans) if trans not in (None, "") and
            str(trans).lstrip("-").isdigit() else None,
        }
    out["brakes"] = brakes
    # braking time / distance: estimated to one sample from the drum speeds (held: every
    # working brake's drum exactly at rest from then on)
    working = [j for j, name in enumerate(rec.brake_names) if not failed.get(name, False)]
    est_time = est_dist = None
    if working and len(ta) > 1:
        moving = np.any(bs[:, working] != 0.0, axis=1)
        if not moving[-1]:
            last_moving = np.nonzero(moving)[0]
            k_held = int(last_moving[-1] + 1) if last_moving.size else 0
            est_time = float(ta[k_held] - (stop if stop is not None else ta[0]))
            if config is not None and "J5" in rec.body_names:
                j5 = list(rec.body_names).index("J5")
                r = config.rope.drum_radius_m / config.rope.reeving
                theta = rec.body_angle_rad[after, j5]
                est_dist = float(abs(theta[k_held] - theta[0]) * r)
    out["braking_time_estimate_s"] = est_time
    out["braking_distance_estimate_m"] = est_dist
    out["braking_time_s"] = _float(stored.get("braking_time_s"))
    out["braking_distance_m"] = _float(stored.get("braking_distance_m"))
    if out["braking_time_s"] is None and not stored:
        out["braking_time_s"], out["braking_distance_m"] = est_time, est_dist
    # the flat keys of the model's summary, for --json
    out["peak_shaft_torque_Nm"] = {n: v["peak_Nm"] for n, v in out["shafts"].items()}
    out["min_shaft_torque_Nm"] = {n: v["min_Nm"] for n, v in out["shafts"].items()}
    out["shaft_torque_range_Nm"] = {n: v["range_Nm"] for n, v in out["shafts"].items()}
    out["final_brake_torque_Nm"] = {n: v["final_torque_Nm"] for n, v in brakes.items()}
    out["friction_work_J"] = {n: v["friction_work_J"] for n, v in brakes.items()}
    out["stick_slip_transitions"] = {n: v["stick_slip_transitions"] for n, v in brakes.items()}
    return out


def _check_rows(s: Mapping[str, Any], stored: Mapping[str, str]) -> list[tuple]:
    pairs = [("braking time (s)", s.get("braking_time_estimate_s"), "braking_time_s"),
             ("braking distance (m)", s.get("braking_distance_estimate_m"), "braking_distance_m"),
             ("peak rope force (N)", s.get("peak_rope_force_N"), "peak_rope_force_N"),
             ("peak girder moment (N m)", s.get("peak_girder_moment_Nm"), "peak_girder_moment_Nm")]
    for name, v in (s.get("shafts") or {}).items():
        pairs.append((f"peak torque {name} (N m)", v["peak_Nm"], f"peak_shaft_torque_Nm.{name}"))
    for name, v in (s.get("brakes") or {}).items():
        pairs.append((f"friction work {name} (J)", v["friction_work_J"], f"friction_work_J.{name}"))
    return [(label, fmt_value(mine), fmt_value(_float(stored.get(key))))
            for label, mine, key in pairs if stored.get(key) not in (None, "")]


def run(args) -> int:
    from crane_brake_sim.recording.mcap_reader import RecordingError, read_run

    from .paths import check_distinct

    outs = Outputs()
    check_distinct([("FILE", args.file)], [("--json", args.json)])
    if args.plot and not args.no_plots:
        outs.check_directory(args.plot, "--plot")
    if args.json:
        outs.check_file(args.json, "--json")
    try:
        rec = read_run(args.file)
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    for w in rec.warnings:
        warn(w)
    if rec.metadata is None:
        warn(f"{args.file}: {rec.metadata_error}; figures that need the parameters are missing")
    s = summary_from_samples(rec)
    meta = rec.metadata
    producer = f"{meta.producer or '?'} {meta.package_version}".strip() if meta else "unknown"
    head = (f"recording: {args.file} ({len(rec)} samples, t = {rec.time_s[0]:.4f} .. "
            f"{rec.time_s[-1]:.4f} s, namespace {rec.namespace or '/'}, recorded by {producer}; "
            f"decoded with {rec.decoder})")
    print(summary_text(s, head))
    stored = stored_summary(rec)
    check = _check_rows(s, stored)
    if check:
        print()
        src = "braking_summary metadata" if rec.records.get("braking_summary") else "last status"
        print(table(("check", "from the samples", f"stored ({src})"), check))
    data = {"file": str(args.file), "samples": len(rec), "namespace": rec.namespace,
            "producer": producer, "topics": rec.message_counts, "frames": rec.frames,
            "warnings": rec.warnings, "damage": rec.damage or None, **s,
            "stored_summary": stored}
    with outs:
        if not args.no_plots:
            from . import plots

            d = Path(args.plot) if args.plot else Path(args.file).with_suffix("")
            if not args.plot:
                d = d.with_name(d.name + "_plots")
            d = outs.directory(d, "--plot")
            files = plots.run_plots(rec, d, outs, static_rope_force_N=s.get("static_rope_force_N"),
                                    title="")
            data["plots"] = [str(f) for f in files]
        if args.json:
            outs.file(args.json).write_text(json_text(data), encoding="utf-8")
    for path in outs.done:
        info(f"wrote {path}", args.quiet)
    if rec.damage:  # the figures above are from what could be read; the file itself is bad
        raise CliError(f"{args.file}: {rec.damage}; the summary above is from the samples that "
                       "could be read")
    return EXIT_OK
