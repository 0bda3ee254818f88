"""Shared pieces of the ``crane-brake-sim`` commands: errors, configuration, atomic outputs,
summary tables."""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from crane_brake_sim.files import is_special_file
# the summary as flat rows lives with the model (the studies use it too); re-exported here
from crane_brake_sim.model.summary_rows import extend_summary, flatten_summary  # noqa: F401

PROG = "crane-brake-sim"

EXIT_OK = 0
EXIT_MISMATCH = 1      # simulate --from: the re-run differs beyond the tolerance
EXIT_ERROR = 2         # bad input: unknown/invalid parameter, unreadable or foreign file, ...
EXIT_MODEL = 3         # the model failed (e.g. chattering) or a sweep run failed
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """A user-facing error: printed as one line ``crane-brake-sim: error: ...``."""

    def __init__(self, message: str, code: int = EXIT_ERROR):
        super().__init__(message)
        self.code = code


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def warn(message: str) -> None:
    print(f"{PROG}: warning: {one_line(message)}", file=sys.stderr)


def info(message: str, quiet: bool = False) -> None:
    if not quiet:
        print(message, file=sys.stderr)


# --------------------------------------------------------------------------- configuration

def load_run_config(scenario: str | None, sets: Sequence[str] = (), duration: float | None = None,
                    extra: Mapping[str, Any] | None = None):
    """Config from an optional scenario file, ``--set`` items and ``--duration``.

    Raises CliError with the ConfigError text (which names the key, value and what is allowed),
    and if the run's outputs cannot fit in memory (:func:`check_run_memory`).
    """
    from crane_brake_sim.model.parameters import ConfigError, load_config, parse_overrides

    try:
        overrides = parse_overrides(sets)
        if duration is not None:
            try:
                overrides["simulation.duration_s"] = float(duration)
            except (TypeError, ValueError):
                raise ConfigError(f"--duration {duration!r}: must be a number of seconds") from None
        overrides.update(extra or {})
        files = [scenario] if scenario else []
        if scenario and not Path(scenario).is_file():
            raise ConfigError(f"{scenario}: no such scenario file")
        config = load_config(*files, overrides=overrides)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    check_run_memory(config)
    return config


# A batch run keeps every output sample in memory (the Telemetry arrays) and, at its peak,
# about three times that (the blocks of the simulator and their concatenation, the summary's
# temporaries). Measured: 0.78 kB per sample with the default drivetrain (2 brakes), at
# 2 and 20 s, 1 and 40 girder modes alike; the issue saw 13.8 GB for 18 million samples.
PEAK_COPIES = 3.0
FLOAT_FIELDS_PER_SAMPLE = 9      # time, rope force (2), girder moment, motor speed, hook (2),
                                 # rope length, resistance torque
FLOAT_FIELDS_PER_BRAKE = 6       # torque, capacity, angle, speed, friction power and work
MEMORY_SHARE = 0.8               # of the memory available now that one run may plan to use


def run_samples(config) -> int:
    """Output samples of a batch run: steady motion before the stop plus the braking time."""
    sim = config.simulation
    return int(math.ceil((sim.pre_stop_s + sim.duration_s) * sim.sample_rate_hz)) + 1


def estimated_run_memory_bytes(config) -> int:
    """Peak memory a batch run of ``config`` needs for its outputs (model and summary)."""
    bodies = len(config.drivetrain.inertia_kgm2)   # J2..J6, and J1 if configured
    shafts = bodies - 1                              # one between each pair of neighbours
    brakes = len(config.brakes)
    per_sample = (8 * (FLOAT_FIELDS_PER_SAMPLE + shafts + FLOAT_FIELDS_PER_BRAKE * brakes
                       + 2 * bodies) + 1 + brakes)  # + int8 phase and brake states
    return int(PEAK_COPIES * per_sample * run_samples(config))


def available_memory_bytes() -> int | None:
    """Memory available to a new allocation now (Linux MemAvailable), else physical memory;
    None if the system does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, OSError, ValueError):
        return None


def check_run_memory(config, available: int | None = None) -> None:
    """Refuse (CliError) a batch run whose outputs cannot fit in memory, before running it:
    limits that are each allowed (``simulation.duration_s`` up to 3600 s,
    ``simulation.sample_rate_hz`` up to 1 MHz) combine into runs of terabytes."""
    available = available_memory_bytes() if available is None else available
    need = estimated_run_memory_bytes(config)
    if available is None or need <= MEMORY_SHARE * available:
        return
    sim = config.simulation
    raise CliError(
        f"the run needs about {_bytes_text(need)} of memory ({run_samples(config):,} samples: "
        f"simulation.pre_stop_s + simulation.duration_s = {sim.pre_stop_s + sim.duration_s:g} s "
        f"at simulation.sample_rate_hz = {sim.sample_rate_hz:g}), more than the "
        f"{_bytes_text(MEMORY_SHARE * available)} it may use ({MEMORY_SHARE:.0%} of "
        f"{_bytes_text(available)} available); allowed: a shorter --duration or a lower "
        "simulation.sample_rate_hz")


def _bytes_text(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 1e3:.3g} kB"


def tolerance_value(text: str) -> float:
    """argparse type of the ``--tolerance-*`` options: a finite number >= 0 (a negative or NaN
    tolerance would make every comparison fail or pass, whatever the run)."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number >= 0") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number >= 0")
    return value


def operating_point(config) -> dict[str, Any]:
    return {
        "motor_speed_rpm": config.motor_speed_rpm,
        "payload_mass_kg": config.payload_mass_kg,
        "trolley_position_m": config.trolley_position_m,
        "rope_length_m": config.rope_length_m,
        "brakes": {b.name: {"body": b.body, "capacity_Nm": b.capacity_Nm, "delay_s": b.delay_s,
                            "ramp_s": b.ramp_s, "failed": b.failed,
                            "capacity_factor": b.capacity_factor} for b in config.brakes},
    }


def describe_config(config) -> str:
    brakes = ", ".join(
        f"{b.name} ({b.body}) " + ("FAILED" if b.failed else
                                   f"{b.effective_capacity_Nm:g} N m, t_bs {b.delay_s:g} s, "
                                   f"t_ba {b.ramp_s:g} s")
        for b in config.brakes)
    ne = config.drivetrain.rated_speed_rpm
    return (f"n0 = {config.motor_speed_rpm:g} rpm ({config.motor_speed_rpm / ne:+.3g} n_e), "
            f"payload {config.payload_mass_kg:g} kg, trolley at {config.trolley_position_m:g} m, "
            f"rope {config.rope_length_m:g} m; brakes: {brakes}")


# --------------------------------------------------------------------------- summary

def fmt_value(value: Any, digits: int = 6) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if value != 0 and (abs(value) >= 1e7 or abs(value) < 1e-3):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}g}"
    return str(value)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]], align: str | None = None) -> str:
    """A plain-text table; ``align``: one of "l"/"r" per column (default: first l, rest r)."""
    cells = [[str(h) for h in headers]] + [[c if isinstance(c, str) else fmt_value(c) for c in r]
                                           for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    align = align or ("l" + "r" * (len(headers) - 1))
    lines = []
    for n, r in enumerate(cells):
        parts = [c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(r, widths, align)]
        lines.append("  ".join(parts).rstrip())
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def summary_text(s: Mapping[str, Any], title: str = "") -> str:
    """The human-readable summary table of one run (simulate, report)."""
    out = []
    if title:
        out.append(title)
    static = s.get("static_rope_force_N")
    stop = s.get("stop_time_s")
    simulated = fmt_value(s.get("simulated_time_s"))
    phase = s.get("final_phase") or "-"
    if stop is None:  # e.g. a node recording ended before any stop
        out.append(f"no emergency stop; {simulated} s simulated; final phase {phase}")
    else:
        out.append(f"emergency stop at t = {fmt_value(stop)} s ({s.get('stop_source') or '?'}); "
                   f"{simulated} s simulated after it; final phase {phase}")
    out.append("")
    braking = s.get("braking_time_s")
    after = (lambda t: None if t is None or stop is None else t - stop)
    outcome = s.get("outcome")
    rows = [
        ("outcome", outcome or "undecided", "") if "outcome" in s else None,
        ("  at t after the stop", after(s.get("outcome_time_s")), "s") if outcome else None,
        ("braking time (stop to held)", braking, "s") if braking is not None
        or s.get("final_phase") in (None, "held") else ("braking time", "not held", ""),
        ("braking distance, rope paid out on the drum",
         s.get("braking_distance_rope_m", s.get("braking_distance_m")), "m"),
        ("braking distance, payload displacement", s.get("braking_distance_payload_m"), "m"),
        ("peak rope force", s.get("peak_rope_force_N"), "N"),
        ("  at t after the stop", after(s.get("peak_rope_force_time_s")), "s"),
        ("static rope force", static, "N"),
        ("dynamic factor (peak/static)", s.get("dynamic_factor"), ""),
        ("peak girder moment", s.get("peak_girder_moment_Nm"), "N m"),
        ("  at t after the stop", after(s.get("peak_girder_moment_time_s")), "s"),
        ("drum reversed before the brakes act", s.get("drum_reversed_before_brakes_act"), ""),
        ("drum turned backwards before held", s.get("backward_motion_before_held"), ""),
        ("largest backward drum speed (drum axis)", s.get("largest_backward_drum_speed_rad_s"),
         "rad/s"),
        ("largest backward payload speed", s.get("largest_backward_payload_speed_m_s"), "m/s"),
    ]
    if "drum_reversed_before_brakes_act" not in s:  # e.g. a recording without the figures
        rows.append(("reversed before the stop", s.get("reversed_before_stop"), ""))
    rows = [r for r in rows if r is not None]  # (the outcome rows where the summary has one)
    out.append(table(("quantity", "value", "unit"), rows, "lrl"))
    shafts = s.get("shafts") or {}
    if shafts:
        out.append("")
        out.append(table(("shaft torque (high-speed side)", "peak N m", "at t s", "min N m",
                          "at t s", "range N m", "final N m"),
                         [(name, v.get("peak_Nm"), after(v.get("peak_time_s")), v.get("min_Nm"),
                           after(v.get("min_time_s")), v.get("range_Nm"), v.get("final_Nm"))
                          for name, v in shafts.items()]))
    brakes = s.get("brakes") or {}
    if brakes:
        out.append("")
        out.append(table(("brake", "final torque N m", "peak torque N m", "friction work J",
                          "peak power W", "stick/slip transitions"),
                         [(name + (" (failed)" if v.get("failed") else ""),
                           v.get("final_torque_Nm"), v.get("peak_torque_Nm"),
                           v.get("friction_work_J"), v.get("peak_friction_power_W"),
                           v.get("stick_slip_transitions")) for name, v in brakes.items()]))
    return "\n".join(out)


# --------------------------------------------------------------------------- JSON

def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):  # numpy scalar
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def json_text(data: Mapping[str, Any]) -> str:
    return json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n"


# --------------------------------------------------------------------------- atomic outputs

class Outputs:
    """Output files written under temporary names and renamed only when everything succeeded.

    ``with Outputs() as out: tmp = out.file(final)`` -- write ``tmp``; on leaving the block
    without an exception every temporary file is renamed to its final name (``os.replace``,
    atomic on one file system); on an exception (or Ctrl-C) the temporary files are removed
    and directories this object created are removed again if empty. So a file under its final
    name is always complete.
    """

    def __init__(self):
        self._pending: list[tuple[Path, Path]] = []
        self._created_dirs: list[Path] = []
        self.done: list[Path] = []

    def check_file(self, final: str | os.PathLike, what: str) -> Path:
        """Fail early if ``final`` cannot be written (its directory is missing)."""
        final = Path(final)
        if final.is_dir():
            raise CliError(f"{what} {final}: is a directory")
        parent = final.parent if str(final.parent) else Path(".")
        if not parent.is_dir():
            raise CliError(f"{what} {final}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK):
            raise CliError(f"{what} {final}: directory {parent} is not writable")
        return final

    @staticmethod
    def check_directory(path: str | os.PathLike, what: str) -> Path:
        """Fail early if the output directory ``path`` cannot be used: it is created if
        missing, but its parent must exist, the rule of every file output too (as ``mkdir``
        without ``-p``: a mistyped parent is an error, not a new tree)."""
        path = Path(path)
        if path.exists():
            if not path.is_dir():
                raise CliError(f"{what} {path}: exists and is not a directory")
            return path
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise CliError(f"{what} {path}: directory {parent} does not exist (an output "
                           "directory is created, its parent is not)")
        return path

    def directory(self, path: str | os.PathLike, what: str) -> Path:
        path = self.check_directory(path, what)
        if path.is_dir():
            return path
        try:
            path.mkdir()
        except OSError as exc:
            raise CliError(f"{what} {path}: cannot create ({exc.strerror or exc})") from None
        self._created_dirs.append(path)
        return path

    def file(self, final: str | os.PathLike) -> Path:
        """The path to write ``final`` to: a temporary name next to it, or ``final`` itself
        if it is an existing special file (``/dev/stdout``, a FIFO, ``/dev/full``), which a
        rename would replace instead of writing to it."""
        final = Path(final)
        if is_special_file(final):
            tmp = final
        else:
            tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}-{len(self._pending)}")
        self._pending.append((tmp, final))
        return tmp

    def commit(self) -> None:
        for tmp, final in self._pending:
            if tmp == final:
                self.done.append(final)
            elif tmp.exists():
                os.replace(tmp, final)
                self.done.append(final)
        self._pending = []

    def abort(self) -> None:
        for tmp, final in self._pending:
            if tmp == final:  # a special file: nothing of ours to remove
                continue
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
            except OSError:
                pass
        self._pending = []
        for d in reversed(self._created_dirs):
            try:
                d.rmdir()
            except OSError:
                pass
        self._created_dirs = []

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            failed = self._file_of(exc) if isinstance(exc, OSError) else None
            self.abort()
            if failed is not None:  # e.g. disk full: name the output, not the temporary file
                raise CliError(f"{failed}: cannot write ({exc.strerror or exc}); nothing was "
                               "written under the final names") from None

    def _file_of(self, exc: OSError) -> Path | None:
        """The final name of the output whose writing raised ``exc``: the one named in the
        error, else the one registered last (outputs are registered just before they are
        written, one at a time)."""
        for tmp, final in reversed(self._pending):
            if exc.filename is not None and os.fspath(exc.filename) in (str(tmp), str(final)):
                return final
        return self._pending[-1][1] if self._pending and exc.filename is None else None


# --------------------------------------------------------------------------- progress

class Progress:
    """A plain-text progress bar on stderr (a single rewritten line on a terminal, else a
    line every ``interval_s`` seconds and at the end)."""

    def __init__(self, total: int, label: str, *, stream=None, quiet: bool = False,
                 interval_s: float = 5.0, width: int = 30):
        import time as _time

        self._time = _time
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s
        self.width = width
        self.start = _time.perf_counter()
        self._last = -1e9 if self.tty else self.start  # a log gets its first line after a while
        self.done = 0

    def elapsed(self) -> float:
        return self._time.perf_counter() - self.start

    def update(self, done: int, total: int | None = None, note: str = "") -> None:
        if total is not None:
            self.total = total
        self.done = done
        if self.quiet:
            return
        now = self._time.perf_counter()
        final = done >= self.total
        if not final and now - self._last < (0.1 if self.tty else self.interval_s):
            return
        self._last = now
        frac = done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        el = now - self.start
        eta = el / done * (self.total - done) if done and not final else 0.0
        text = (f"{self.label} [{bar}] {done}/{self.total} {frac:4.0%} {el:6.1f} s"
                + (f", ETA {eta:.0f} s" if done and not final else "")
                + (f" {note}" if note else ""))
        if self.tty:
            self.stream.write("\r" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
