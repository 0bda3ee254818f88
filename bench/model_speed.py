"""Benchmark: real-time factor of the braking model and accuracy of its peaks.

Runs scenarios A and B (n = 10 girder modes, 5 kHz output, the configured duration) and
reports simulated seconds per CPU second on one core, cold (the process's caches of the
crane's modes and model cleared before every run: a run from nothing) and warm (the same
crane run again, its modes and model kept from the run before), then compares the peaks of T_s3,
T_s4 and the rope force with a tight-tolerance solve_ivp Radau reference computed here
(bench/reference.py). Prints the figures and writes them to bench/results/model_speed.json.

    .venv/bin/python bench/model_speed.py [--repeat 21] [--rtol 1e-9] [--jit]

The model runs its kernels compiled ahead of time (crane_brake_sim/numerics/kernels/, the
default); --jit measures numba's JIT kernels of the same source instead
(CRANE_BRAKE_SIM_KERNELS=jit, writes bench/results/model_speed_jit.json) unless --out says
otherwise.

The package keeps freed heap memory in the process (crane_brake_sim/heap.py); run with
CRANE_BRAKE_SIM_KEEP_HEAP=0 to measure without (each repeated run then page-faults).
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, as the target says (set before numpy loads)
for _how in ("jit",):  # (before the package decides on its kernels)
    if f"--{_how}" in __import__("sys").argv:
        os.environ["CRANE_BRAKE_SIM_KERNELS"] = _how

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from crane_brake_sim import process  # noqa: E402
from crane_brake_sim.model.parameters import config_dir, load_config  # noqa: E402
from crane_brake_sim.numerics import kernels  # noqa: E402
from crane_brake_sim.numerics.batch import simulate  # noqa: E402
from crane_brake_sim.numerics.simulator import clear_mode_cache  # noqa: E402
from reference import reference_run  # noqa: E402


def peaks(ts, F):
    return {"ts3_max_Nm": float(ts[:, 1].max()), "ts3_min_Nm": float(ts[:, 1].min()),
            "ts4_max_Nm": float(ts[:, 2].max()), "ts4_min_Nm": float(ts[:, 2].min()),
            "rope_force_max_N": float(F.max())}


def main(argv=None):
    process.prepare_process()  # the heap setting the programs make (BLAS threads: above)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=21)
    ap.add_argument("--rtol", type=float, default=1e-9)
    ap.add_argument("--reference-duration", type=float, default=1.0,
                    help="simulated seconds of the Radau reference (the peaks occur before)")
    ap.add_argument("--jit", action="store_true",
                    help="numba's JIT kernels, not those compiled ahead of time")
    ap.add_argument("--out", default=None,
                    help="default bench/results/model_speed.json (model_speed_jit.json)")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = str(HERE / "results" / ("model_speed_jit.json" if args.jit else
                                           "model_speed.json"))
    kernels.warm_up()
    from importlib.metadata import version
    results = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
               "numpy": np.__version__, "heap_kept": process.HEAP_KEPT,
               "kernels": (f"numba {version('numba')} {kernels.kind()}"),
               "load_average_at_start": list(os.getloadavg()),
               "scenarios": {}}
    print(f"model code: {results['kernels']}")
    names = ("scenario_a", "scenario_b")
    configs = {name: load_config(config_dir() / "scenarios" / f"{name}.yaml") for name in names}
    durations = (1.0, 2.0, 4.0)
    cpu = {name: [] for name in names}
    cpu_warm = {name: [] for name in names}
    cpu_by_duration = {(name, d): [] for name in names for d in durations}
    warm_by_duration = {(name, d): [] for name in names for d in durations}
    last = {}
    for cfg in configs.values():
        simulate(cfg)  # warm imports and caches of the process, not of the run
    # round robin over every measurement, so that the VM's slow spells hit all of them alike
    for _ in range(args.repeat):
        for name, cfg in configs.items():
            clear_mode_cache()
            t0 = time.process_time()
            last[name] = simulate(cfg)
            cpu[name].append(time.process_time() - t0)
            t0 = time.process_time()
            simulate(cfg)  # warm: the modes of the run just before are kept
            cpu_warm[name].append(time.process_time() - t0)
            for d in durations:
                clear_mode_cache()
                t0 = time.process_time()
                simulate(cfg, duration_s=d)
                cpu_by_duration[(name, d)].append(time.process_time() - t0)
                t0 = time.process_time()
                simulate(cfg, duration_s=d)  # warm: the modes of the run just before
                warm_by_duration[(name, d)].append(time.process_time() - t0)
    for name, cfg in configs.items():
        res = last[name]
        dur = cfg.simulation.duration_s
        tel = res.telemetry
        keep = (tel.time_s > 0) & (tel.time_s <= args.reference_duration + 1e-12)
        t0 = time.process_time()
        t_ref, ts_ref, F_ref = reference_run(cfg, args.reference_duration, tel.time_s[keep],
                                             rtol=args.rtol)
        ref_cpu = time.process_time() - t0
        fast = peaks(tel.shaft_torque_Nm[keep], tel.rope_force_N[keep])
        ref = peaks(ts_ref, F_ref)
        err = {k: abs(fast[k] - ref[k]) / abs(ref[k]) for k in fast}
        row = {
            "simulated_s": dur, "samples": len(tel), "events": len(res.events),
            "repeats": len(cpu[name]),
            "cpu_s_median": float(np.median(cpu[name])), "cpu_s_min": float(np.min(cpu[name])),
            "real_time_factor_median": dur / float(np.median(cpu[name])),
            "real_time_factor_best": dur / float(np.min(cpu[name])),
            "warm_cpu_s_median": float(np.median(cpu_warm[name])),
            "warm_real_time_factor_median": dur / float(np.median(cpu_warm[name])),
            "reference": {"method": "solve_ivp Radau", "rtol": args.rtol,
                          "simulated_s": args.reference_duration, "cpu_s": ref_cpu,
                          "real_time_factor": args.reference_duration / ref_cpu},
            "peaks": fast, "reference_peaks": ref, "relative_peak_error": err,
            "max_abs_trace_error": {
                "shaft_torque_Nm": float(np.abs(tel.shaft_torque_Nm[keep] - ts_ref).max()),
                "rope_force_N": float(np.abs(tel.rope_force_N[keep] - F_ref).max())},
        }
        # the held phase is cheap: how the factor depends on the simulated time
        by_duration = {f"{d:g}": d / float(np.median(cpu_by_duration[(name, d)])) for d in durations}
        row["real_time_factor_by_duration_s"] = by_duration
        warm_by = {f"{d:g}": d / float(np.median(warm_by_duration[(name, d)])) for d in durations}
        row["warm_real_time_factor_by_duration_s"] = warm_by
        results["scenarios"][name] = row
        print(f"{name}: {dur:g} s simulated, {len(tel)} samples, {len(res.events)} events")
        print(f"  CPU per run: median {row['cpu_s_median'] * 1e3:.1f} ms, best {row['cpu_s_min'] * 1e3:.1f} ms"
              f" -> real-time factor {row['real_time_factor_median']:.0f}x (best {row['real_time_factor_best']:.0f}x)")
        print(f"  warm (the crane's modes kept from the run before): median "
              f"{row['warm_cpu_s_median'] * 1e3:.1f} ms -> {row['warm_real_time_factor_median']:.0f}x")
        print("  real-time factor by simulated time after the stop, cold: "
              + ", ".join(f"{d} s: {f:.0f}x" for d, f in by_duration.items())
              + "; warm: " + ", ".join(f"{d} s: {f:.0f}x" for d, f in warm_by.items()))
        print(f"  Radau reference (rtol {args.rtol:g}): {ref_cpu:.1f} s CPU for {args.reference_duration:g} s")
        for k in fast:
            print(f"  {k:18s} {fast[k]:14.3f}  ref {ref[k]:14.3f}  rel. error {err[k]:.2e}")
        print(f"  max |difference| of the sampled histories: shaft torque "
              f"{row['max_abs_trace_error']['shaft_torque_Nm']:.3f} N m, rope force "
              f"{row['max_abs_trace_error']['rope_force_N']:.1f} N")
    results["load_average_at_end"] = list(os.getloadavg())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"written {out}")


if __name__ == "__main__":
    main()
