"""Run metadata of a recorded run: the parameters and the emergency-stop instant.

One layout for every producer (``brake_sim_node`` and ``crane-brake-sim simulate``), so that
``crane-brake-sim simulate --from FILE.mcap`` can re-run any recording. Two MCAP Metadata
records (string keys and values, as MCAP requires):

``crane_brake_sim.parameters`` -- written when the run starts (a killed process still has it)::

    format           "crane_brake_sim.parameters/1"
    parameters       JSON object text: every flat configuration key -> its value (the
                     ``Config.values`` map: numbers, booleans, strings), floats written
                     exactly (shortest repr, so they read back bit for bit)
    package_version  crane_brake_sim version that produced the file
    config_file      the YAML file(s) the configuration came from ("" if none)
    producer         "brake_sim_node" / "crane-brake-sim simulate" / ...
    (any further keys: free-form strings)

``crane_brake_sim.run`` -- the node writes one when the run starts (clock origin and sample
grid, no stop yet: a node killed before the stop leaves a file whose samples still have their
model times), again when the stop is known (right after it is applied) and when the run ends;
a batch run writes it once. If there are several, the last one counts::

    format           "crane_brake_sim.run/1"
    stop_time_s      model time of the emergency stop (the applied instant), float repr;
                     "" if the run never stopped
    stop_source      "topic", "service", "batch", "limit_switch", ...
    sample_rate_hz   output sample rate of the run (float repr)
    start_time_s     model time of the run's first sample instant (float repr); samples are
                     at start_time_s + k / sample_rate_hz
    origin_ns        clock (log time) nanoseconds of model time 0: a sample of model time t
                     is stamped origin_ns + round(t * 1e9). A file without it (no run record:
                     made before the node wrote one at the start) leaves it to the reader of
                     the samples, which takes the first sample's stamp for start_time_s
                     (``RunMetadata.origin_known`` False)
    package_version  as above
    producer         as above
    (any further keys, e.g. stop_detail, duration_s: free-form strings)

:func:`read_run_metadata` reads them back (from a path or from records already read).
"""
from __future__ import annotations

import json
import math
import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

PARAMETERS_RECORD = "crane_brake_sim.parameters"
RUN_RECORD = "crane_brake_sim.run"
PARAMETERS_FORMAT = "crane_brake_sim.parameters/1"
RUN_FORMAT = "crane_brake_sim.run/1"

LIMIT_SWITCH_SOURCE = "limit_switch"

_RESERVED_RUN_KEYS = ("format", "stop_time_s", "stop_source", "sample_rate_hz", "start_time_s",
                      "origin_ns", "package_version", "producer")


class RunMetadataError(ValueError):
    """The file has no (or unusable) crane_brake_sim run metadata."""


# --------------------------------------------------------------------------- helpers

def package_version() -> str:
    """Version of crane_brake_sim: installed distribution, else package.xml of the checkout."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("crane_brake_sim")
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover
        pass
    xml = Path(__file__).resolve().parents[2] / "package.xml"
    try:
        m = re.search(r"<version>([^<]+)</version>", xml.read_text(encoding="utf-8"))
        if m:
            return m.group(1).strip()
    except OSError:
        pass
    return "unknown"


def _float_text(value: float | None) -> str:
    if value is None:
        return ""
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"not a finite number: {value!r}")
    return repr(value)


def _json_value(value: Any) -> Any:
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):  # numpy scalar
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"parameter value {value!r} is not finite")
    if not isinstance(value, (bool, int, float, str)):
        raise ValueError(f"parameter value {value!r} is not a number, boolean or string")
    return value


def parameters_json(values: Mapping[str, Any]) -> str:
    """The ``parameters`` text: a JSON object of the flat keys, sorted, exact floats."""
    return json.dumps({str(k): _json_value(v) for k, v in sorted(values.items())},
                      sort_keys=True, separators=(",", ":"), allow_nan=False)


# --------------------------------------------------------------------------- writing

def parameters_record(values: Mapping[str, Any], *, config_file: str | os.PathLike | Iterable = "",
                      producer: str = "", package_version_: str | None = None,
                      extra: Mapping[str, Any] | None = None) -> dict[str, str]:
    """The ``crane_brake_sim.parameters`` record's data (``values``: ``Config.values``)."""
    if not isinstance(config_file, (str, os.PathLike)):
        config_file = os.pathsep.join(str(f) for f in config_file)
    data = {
        "format": PARAMETERS_FORMAT,
        "parameters": parameters_json(values),
        "package_version": package_version_ or package_version(),
        "config_file": str(config_file or ""),
        "producer": producer,
    }
    for key, value in (extra or {}).items():
        if key in data:
            raise ValueError(f"extra key {key!r} is reserved")
        data[str(key)] = str(value)
    return data


def run_record(*, stop_time_s: float | None, stop_source: str, sample_rate_hz: float,
               start_time_s: float = 0.0, origin_ns: int = 0, producer: str = "",
               package_version_: str | None = None,
               extra: Mapping[str, Any] | None = None) -> dict[str, str]:
    """The ``crane_brake_sim.run`` record's data."""
    if not (sample_rate_hz and float(sample_rate_hz) > 0):
        raise ValueError(f"sample_rate_hz must be > 0, not {sample_rate_hz!r}")
    data = {
        "format": RUN_FORMAT,
        "stop_time_s": _float_text(stop_time_s),
        "stop_source": str(stop_source or ""),
        "sample_rate_hz": _float_text(sample_rate_hz),
        "start_time_s": _float_text(start_time_s),
        "origin_ns": str(int(origin_ns)),
        "package_version": package_version_ or package_version(),
        "producer": producer,
    }
    for key, value in (extra or {}).items():
        if key in _RESERVED_RUN_KEYS:
            raise ValueError(f"extra key {key!r} is reserved")
        data[str(key)] = value if isinstance(value, str) else (
            _float_text(value) if isinstance(value, float) else str(value))
    return data


def write_parameters(writer, values: Mapping[str, Any], **kwargs) -> None:
    """Add the parameters record to ``writer`` (anything with ``add_metadata(name, dict)``:
    :class:`~crane_brake_sim.recording.mcap_ros2.Ros2McapWriter`, the node's RunRecorder,
    ``mcap.writer.Writer``)."""
    writer.add_metadata(PARAMETERS_RECORD, parameters_record(values, **kwargs))


def write_run(writer, **kwargs) -> None:
    """Add a run record (stop instant, sample grid, clock origin) to ``writer``."""
    writer.add_metadata(RUN_RECORD, run_record(**kwargs))


def metadata_records(values: Mapping[str, Any], *, config_file="", producer: str = "",
                     **run_kwargs) -> dict[str, dict[str, str]]:
    """{record name: data} of both records (e.g. for ``RunRecorder.close(metadata=...)``)."""
    return {PARAMETERS_RECORD: parameters_record(values, config_file=config_file,
                                                 producer=producer),
            RUN_RECORD: run_record(producer=producer, **run_kwargs)}


# --------------------------------------------------------------------------- reading

@dataclass
class RunMetadata:
    """What a recording says about its run."""

    parameters: dict[str, Any]          # flat config keys -> typed values
    stop_time_s: float | None
    stop_source: str
    sample_rate_hz: float
    start_time_s: float
    origin_ns: int                      # 0 if not recorded (origin_known False)
    package_version: str = ""
    producer: str = ""
    config_file: str = ""
    layout: str = "crane_brake_sim/1"
    run_extra: dict[str, str] = field(default_factory=dict)
    records: dict[str, dict[str, str]] = field(default_factory=dict)  # last record of each name
    warnings: list[str] = field(default_factory=list)
    origin_known: bool = True           # origin_ns was recorded

    @property
    def stopped_by_limit_switch(self) -> bool:
        return self.stop_source == LIMIT_SWITCH_SOURCE

    def config(self):
        """The validated :class:`~crane_brake_sim.model.parameters.Config` of the run."""
        from crane_brake_sim.model.parameters import build_config

        return build_config(self.parameters)


def _records_of(source) -> list[tuple[str, dict[str, str]]]:
    """(name, data) of every Metadata record, in file order."""
    if isinstance(source, Mapping):
        return [(str(k), dict(v)) for k, v in source.items()]
    if isinstance(source, (str, os.PathLike)):
        return read_metadata_records(source)
    out = []
    for item in source:
        if isinstance(item, tuple):
            out.append((str(item[0]), dict(item[1])))
        else:  # mcap.records.Metadata
            out.append((item.name, dict(item.metadata)))
    return out


def read_metadata_records(path: str | os.PathLike) -> list[tuple[str, dict[str, str]]]:
    """All Metadata records of an MCAP file, in file order (works on an unfinished file:
    records after the point where a killed writer stopped are simply not there)."""
    from mcap.exceptions import EndOfFile, InvalidMagic, McapError
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    out: list[tuple[str, dict[str, str]]] = []
    try:
        with open(path, "rb") as f:
            started = False
            try:
                for record in StreamReader(f, emit_chunks=True).records:
                    started = True
                    if isinstance(record, Metadata):
                        out.append((record.name, dict(record.metadata)))
            except InvalidMagic:
                raise RunMetadataError(f"{path}: not an MCAP file (bad magic bytes)") from None
            except (EndOfFile, McapError, EOFError, ValueError, struct.error):
                if not started:
                    raise RunMetadataError(f"{path}: not an MCAP file (empty or truncated "
                                           "header)") from None
                # truncated after the header: keep what was read
    except OSError as exc:
        raise RunMetadataError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return out


def _parse_float(text: str, what: str) -> float | None:
    text = (text or "").strip()
    if not text or text.lower() in ("none", "null"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise RunMetadataError(f"{what} = {text!r}: not a number") from None
    if not math.isfinite(value):
        raise RunMetadataError(f"{what} = {text!r}: not finite")
    return value


def _typed_parameters(raw: Mapping[str, Any], what: str) -> dict[str, Any]:
    from crane_brake_sim.model.parameters import ConfigError, coerce_values

    try:
        return coerce_values(raw)
    except ConfigError as exc:
        raise RunMetadataError(f"{what}: {exc}") from None


def read_run_metadata(source) -> RunMetadata:
    """Read the run metadata of a recording.

    ``source``: a path to an MCAP file, an iterable of ``mcap.records.Metadata`` or of
    ``(name, data)`` pairs, or a ``{name: data}`` mapping. Raises :class:`RunMetadataError`
    if there is none or it is unusable.
    """
    records = _records_of(source)
    last: dict[str, dict[str, str]] = {}
    for name, data in records:
        last[name] = data
    if PARAMETERS_RECORD in last:
        return _read_current(last)
    names = ", ".join(sorted(last)) or "none"
    raise RunMetadataError(f"no crane_brake_sim run metadata (record {PARAMETERS_RECORD!r} "
                           f"missing; metadata records present: {names})")


def _read_current(last: Mapping[str, Mapping[str, str]]) -> RunMetadata:
    p = last[PARAMETERS_RECORD]
    fmt = p.get("format", "")
    if not fmt.startswith("crane_brake_sim.parameters/"):
        raise RunMetadataError(f"{PARAMETERS_RECORD}: unknown format {fmt!r}")
    try:
        raw = json.loads(p.get("parameters", ""))
    except ValueError as exc:
        raise RunMetadataError(f"{PARAMETERS_RECORD}.parameters: not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise RunMetadataError(f"{PARAMETERS_RECORD}.parameters: not a JSON object")
    params = _typed_parameters(raw, PARAMETERS_RECORD)
    warnings = []
    r = last.get(RUN_RECORD)
    if r is None:
        warnings.append(f"no {RUN_RECORD} record (the run ended before its stop instant was "
                        "written); assuming no stop, samples from t = 0 at publish_rate_hz, "
                        "clock origin unknown")
        r = {}
    rate = _parse_float(r.get("sample_rate_hz", ""), f"{RUN_RECORD}.sample_rate_hz")
    if rate is None:
        rate = float(params.get("publish_rate_hz") or params.get("simulation.sample_rate_hz") or 0)
    if not rate or rate <= 0:
        raise RunMetadataError(f"{RUN_RECORD}.sample_rate_hz: missing")
    start = _parse_float(r.get("start_time_s", ""), f"{RUN_RECORD}.start_time_s") or 0.0
    origin_text = (r.get("origin_ns") or "").strip()
    try:
        origin = int(origin_text or 0)
    except ValueError:
        raise RunMetadataError(f"{RUN_RECORD}.origin_ns = {r.get('origin_ns')!r}: not an "
                               "integer") from None
    return RunMetadata(
        parameters=params,
        stop_time_s=_parse_float(r.get("stop_time_s", ""), f"{RUN_RECORD}.stop_time_s"),
        stop_source=r.get("stop_source", ""), sample_rate_hz=rate, start_time_s=start,
        origin_ns=origin, package_version=r.get("package_version") or p.get("package_version", ""),
        producer=r.get("producer") or p.get("producer", ""), config_file=p.get("config_file", ""),
        layout="crane_brake_sim/1",
        run_extra={k: v for k, v in r.items() if k not in _RESERVED_RUN_KEYS},
        records={k: dict(v) for k, v in last.items()}, warnings=warnings,
        origin_known=bool(origin_text))

