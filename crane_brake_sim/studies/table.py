"""The results table of a study: one row per run, resumable, CSV or Parquet (no ROS).

Columns: the point's columns (grid keys, or ``run`` and the drawn values), ``run_status``
(ok/error), the summary scalars, ``wall_time_s``, ``base_hash`` and ``error``. While a study
runs its rows are appended as CSV text to the partial file (``OUT.partial``, or
``OUT.partial.csv`` next to a Parquet table) and flushed one by one, so a killed study loses at
most the row being written. The finished table is written once, in point order, under a
temporary name and renamed: ``OUT`` only ever holds a finished study.

Cells are kept as the CSV text the CSV table always held (``repr`` of floats: exact), so the
two formats round-trip to the same rows. A Parquet table stores typed columns (float64, int64,
bool, string) and, in each field's metadata, its ``unit`` (from the name: ``_N``, ``_Nm``,
``_s``, ... as every key of this package says its unit); the schema metadata
``crane_brake_sim.table`` holds the column roles and the study's description.
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from crane_brake_sim.model.summary_rows import csv_value  # the one cell formatter of CSV outputs

from . import StudyError
from .grid import coerce

STATUS_COLUMN = "run_status"
TAIL_COLUMNS = ("wall_time_s", "base_hash", "error")
TEXT_COLUMNS = (STATUS_COLUMN, "error", "base_hash", "stop_source", "final_phase")
PARQUET_SUFFIXES = (".parquet", ".pq")
TABLE_METADATA_KEY = b"crane_brake_sim.table"

# unit of a column from its name's last suffix (the unit is part of every key's name)
_UNIT_SUFFIXES = (
    ("_Nm", "N m"), ("_N", "N"), ("_s", "s"), ("_m", "m"), ("_J", "J"), ("_W", "W"),
    ("_kg", "kg"), ("_rpm", "rpm"), ("_Hz", "Hz"), ("_Pa", "Pa"), ("_rad", "rad"),
    ("_m2", "m^2"), ("_m4", "m^4"), ("_kgm2", "kg m^2"), ("_Nm_per_rad", "N m/rad"),
    ("_N_per_m", "N/m"), ("_mps", "m/s"),
)


def unit_of(column: str) -> str:
    """The unit of a table column, "" if it has none (counts, flags, ratios, text).

    Parameters carry it at the end (``brakes.brake4.delay_s``), per-shaft and per-brake
    summary columns before the name (``peak_shaft_torque_Nm.ts3``)."""
    parts = column.split(".")
    for part in (parts[-1], parts[0]):
        for suffix, unit in sorted(_UNIT_SUFFIXES, key=lambda su: -len(su[0])):
            if part.endswith(suffix):
                return unit
    return ""


def is_parquet(path: str | os.PathLike) -> bool:
    return Path(path).suffix.lower() in PARQUET_SUFFIXES


def partial_path(out: Path) -> Path:
    """Where the rows of an unfinished study are appended (always CSV)."""
    return out.with_name(out.name + (".partial.csv" if is_parquet(out) else ".partial"))


# --------------------------------------------------------------------------- cells

def parse_cell(text: str) -> Any:
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        if text.lstrip("-").isdigit():
            return int(text)
        return float(text)
    except ValueError:
        return text


def typed_value(column: str, text: str, parameter_columns: Iterable[str]) -> Any:
    """A cell's value: parameters through their schema, text columns as text, else parsed."""
    if column in parameter_columns and text != "":
        try:
            return coerce(column, text)
        except StudyError:
            return parse_cell(text)
    if column in TEXT_COLUMNS:
        return text
    return parse_cell(text)


def point_columns(header: Sequence[str]) -> list[str]:
    """The columns before run_status: what identifies a run."""
    if STATUS_COLUMN not in header:
        raise StudyError(f"table has no {STATUS_COLUMN} column: not a crane-brake-sim study "
                         "table")
    return list(header[: list(header).index(STATUS_COLUMN)])


def typed_rows(header: Sequence[str], rows: Sequence[Mapping[str, str]],
               parameter_columns: Iterable[str] | None = None) -> tuple[list[str], list[dict]]:
    """Point columns and rows with typed values (parameters: all point columns by default)."""
    keys = point_columns(header)
    params = set(keys if parameter_columns is None else parameter_columns)
    return keys, [{c: typed_value(c, t, params) for c, t in r.items()} for r in rows]


def row_cells(header: Sequence[str], columns: Mapping[str, Any], summary: Mapping[str, Any],
              wall: float, err: str, bhash: str) -> list[str]:
    values = dict(summary)
    values.update(columns)
    values[STATUS_COLUMN] = "error" if err else "ok"
    values["wall_time_s"] = wall
    values["base_hash"] = bhash
    values["error"] = err
    return [csv_value(values.get(col)) for col in header]


def csv_line(cells: Sequence[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


# --------------------------------------------------------------------------- CSV

def read_csv_table(path: Path) -> tuple[list[str], list[dict[str, str]], int]:
    """(header, complete rows as text dicts, number of incomplete lines dropped)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise StudyError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        data = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise StudyError(f"{path}: not a readable study table (byte 0x{raw[exc.start]:02x} at "
                         f"offset {exc.start} is not UTF-8: the file is damaged); move it away "
                         "to keep it, or run again with --fresh to start over") from None
    if "\0" in data:
        raise StudyError(f"{path}: not a readable study table (it holds NUL bytes: the file is "
                         "damaged); move it away to keep it, or run again with --fresh to "
                         "start over")
    if not data.strip():
        return [], [], 0
    lines = data.splitlines(keepends=True)
    dropped = 0
    if not lines[-1].endswith("\n"):  # a row cut by a kill
        lines = lines[:-1]
        dropped += 1
    reader = csv.reader(io.StringIO("".join(lines)))
    try:
        header = next(reader)
    except StopIteration:
        return [], [], dropped
    rows = []
    for cells in reader:
        if len(cells) != len(header):
            dropped += 1
            continue
        rows.append(dict(zip(header, cells)))
    return header, rows, dropped


# --------------------------------------------------------------------------- the partial table
#
# A row of the partial table ends with a CRC-32 of its cells: a row damaged after it was written
# (a cut cell, a byte flipped, a line pasted twice) is found on resuming and run again instead
# of being copied into the finished table. The finished table has no such column.

CHECK_COLUMN = "row_crc32"


def row_check(cells: Sequence[str]) -> str:
    import zlib

    return f"{zlib.crc32(csv_line(cells).encode('utf-8')):08x}"


def partial_header(header: Sequence[str]) -> list[str]:
    return [*header, CHECK_COLUMN]


def partial_cells(cells: Sequence[str]) -> list[str]:
    return [*cells, row_check(cells)]


def _cells_as_written(header: Sequence[str], row: Mapping[str, str],
                      parameter_columns: Iterable[str]) -> bool:
    """Each cell re-reads to its type and back to the very text the study writes (``972.``
    is not how 972.795403181716 or 972.0 are written: a cut cell)."""
    params = set(parameter_columns)
    if row.get(STATUS_COLUMN) not in ("ok", "error"):
        return False
    bhash = row.get("base_hash", "")
    if len(bhash) != 12 or any(c not in "0123456789abcdef" for c in bhash):
        return False
    for col in header:
        text = row.get(col, "")
        if col in TEXT_COLUMNS or text == "":
            continue
        value = typed_value(col, text, params)
        if isinstance(value, str) and col in params:
            return False                        # a parameter its schema does not take
        if csv_value(value) != text:
            return False
    return True


def validate_resumed_rows(header: Sequence[str], rows: Sequence[Mapping[str, str]],
                          keys: Sequence[str], parameter_columns: Iterable[str]
                          ) -> tuple[list[str], list[dict[str, str]], int, int]:
    """Rows of an earlier run of a study that may be kept: (header without the check column,
    rows, damaged rows dropped, repeated rows dropped). A row is kept if its check matches
    (partial tables that have one), every cell reads back exactly as written, and no earlier
    row is for the same point."""
    params = set(parameter_columns)
    checked = bool(header) and header[-1] == CHECK_COLUMN
    header = list(header[:-1]) if checked else list(header)
    kept: list[dict[str, str]] = []
    seen: set[tuple] = set()
    damaged = repeated = 0
    for r in rows:
        cells = [r.get(c, "") for c in header]
        if checked and r.get(CHECK_COLUMN) != row_check(cells):
            damaged += 1
            continue
        row = dict(zip(header, cells))
        if not _cells_as_written(header, row, params):
            damaged += 1
            continue
        if row[STATUS_COLUMN] == "ok":          # (failed rows are run again anyway)
            pid = tuple(repr(typed_value(k, row.get(k, ""), params)) for k in keys)
            if pid in seen:
                repeated += 1
                continue
            seen.add(pid)
        kept.append(row)
    return header, kept, damaged, repeated


def write_csv_table(path: Path, header: Sequence[str], rows: Iterable[Sequence[str]]) -> None:
    from crane_brake_sim.files import atomic_write

    with atomic_write(path, newline="", fsync=True) as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow(r)


# --------------------------------------------------------------------------- Parquet

def _pyarrow():
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:
        raise StudyError(f"Parquet tables need pyarrow: pip install pyarrow ({exc})") from None
    return pyarrow


def _arrow_type(pa, values: Sequence[Any], text: bool):
    present = [v for v in values if v is not None]
    if text or not present:
        return pa.string()
    if all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def write_parquet_table(path: Path, header: Sequence[str], rows: Sequence[Mapping[str, str]],
                        parameter_columns: Iterable[str], description: Mapping[str, Any]) -> None:
    """The finished table as Parquet (typed columns, units in the field metadata)."""
    pa = _pyarrow()
    params = set(parameter_columns)
    keys = point_columns(header)
    fields, arrays = [], []
    for col in header:
        values = [typed_value(col, r.get(col, ""), params) for r in rows]
        kind = _arrow_type(pa, values, col in TEXT_COLUMNS)
        if kind == pa.string():
            values = [None if v is None else (v if isinstance(v, str) else csv_value(v))
                      for v in values]
        elif kind == pa.float64():
            values = [None if v is None else float(v) for v in values]
        meta = {b"unit": unit_of(col).encode()}
        meta[b"role"] = (b"point" if col in keys else b"status" if col in (STATUS_COLUMN,)
                         else b"bookkeeping" if col in TAIL_COLUMNS else b"result")
        fields.append(pa.field(col, kind, metadata=meta))
        arrays.append(pa.array(values, type=kind))
    info = {"point_columns": keys, "parameter_columns": sorted(params & set(keys)),
            **dict(description)}
    schema = pa.schema(fields, metadata={TABLE_METADATA_KEY: json.dumps(info, default=str)})
    table = pa.Table.from_arrays(arrays, schema=schema)
    from crane_brake_sim.files import atomic_write

    with atomic_write(path, binary=True) as f:
        pa.parquet.write_table(table, f)


def read_parquet_table(path: Path) -> tuple[list[str], list[dict[str, str]], int]:
    """A Parquet study table as (header, rows as CSV text cells, 0)."""
    pa = _pyarrow()
    try:
        table = pa.parquet.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise StudyError(f"{path}: not a readable Parquet file ({' '.join(str(exc).split())})") \
            from None
    header = list(table.column_names)
    rows = [{c: csv_value(v) for c, v in r.items()} for r in table.to_pylist()]
    return header, rows, 0


def read_table(path: Path) -> tuple[list[str], list[dict[str, str]], int]:
    """Any study table (CSV, Parquet) as (header, text rows, incomplete rows dropped)."""
    if is_parquet(path):
        return read_parquet_table(path)
    return read_csv_table(path)


def write_table(path: Path, header: Sequence[str], rows: Sequence[Mapping[str, str]],
                parameter_columns: Iterable[str], description: Mapping[str, Any]) -> None:
    """The finished table, in the format its name asks for."""
    if is_parquet(path):
        write_parquet_table(path, header, rows, parameter_columns, description)
    else:
        write_csv_table(path, header, ([r.get(c, "") for c in header] for r in rows))
