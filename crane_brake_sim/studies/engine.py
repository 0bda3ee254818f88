"""run_study: every point not yet in the table, through a runner, into the table (no ROS).

A study is a base configuration and a list of :class:`StudyPoint` (the columns that identify
the run in the table, and the parameter overrides it runs with). ``run_study`` keeps the rows
already in the partial or finished table (same columns, same ``base_hash``), runs the others
on the runner (:mod:`.runner`: serial, local processes or Dask, so all three resume alike),
appends each row as it arrives, and writes the finished table in point order. Failed runs are
rows with ``run_status = error`` and are retried by the next run of the same study.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from crane_brake_sim.model.parameters import ConfigError

from . import StudyError
from . import points as P
from . import table as T
from .runner import make_runner

EXIT_MODEL = 3
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class StudyPoint:
    columns: dict[str, Any]     # what identifies the run in the table (in column order)
    overrides: dict[str, Any]   # parameters the run uses on top of the base


@dataclass
class StudyResult:
    out: Path
    header: list[str]
    rows: list[dict[str, str]]      # the finished table's rows (CSV text), point order
    keys: list[str]                 # point columns
    ran: int
    skipped: int
    failed: int
    first_error: str
    wall_s: float
    workers: int
    runner: str


def study_hash(base_values: Mapping[str, Any], skip: Sequence[str] = (),
               extra: Mapping[str, Any] | None = None) -> str:
    """Digest of the fixed settings of a study: a table only resumes under the same one.

    ``skip``: keys the points set themselves; ``extra``: what else defines the study (a Monte
    Carlo study's distributions and seed)."""
    skipped = set(skip)
    data = {k: v for k, v in sorted(base_values.items()) if k not in skipped}
    if extra:
        data = {"base": data, "study": dict(extra)}
    text = json.dumps(data, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def validate_points(base, points: Sequence[StudyPoint]) -> None:
    """A point the configuration rejects is an input error, found before any run."""
    for p in points:
        try:
            base.with_overrides(p.overrides)
        except ConfigError as exc:
            desc = ", ".join(f"{k}={v!r}" for k, v in p.columns.items())
            raise StudyError(f"point {desc}: {exc}") from None


def _prepare_table(out: Path, partial: Path, keys: Sequence[str], bhash: str, fresh: bool,
                   info: Callable[[str], None], label: str, params: Sequence[str] = (),
                   warn: Callable[[str], None] | None = None
                   ) -> tuple[list[str], list[dict[str, str]]]:
    """Header and kept rows of an earlier run of this study; the partial file holds them."""
    if not out.parent.is_dir():
        raise StudyError(f"--out {out}: directory {out.parent} does not exist")
    if out.is_dir():
        raise StudyError(f"--out {out}: is a directory")
    if fresh:
        for p in (partial, out):
            if p.exists():
                p.unlink()
    source = partial if partial.exists() else (out if out.exists() else None)
    if source is None:
        return [], []
    header, rows, dropped = T.read_table(source)
    if not header:
        if source == partial:
            partial.unlink()
        return [], []
    if T.STATUS_COLUMN not in header:
        raise StudyError(f"{source}: not a crane-brake-sim study table (no {T.STATUS_COLUMN} "
                         "column); use another --out or --fresh")
    file_keys = header[: header.index(T.STATUS_COLUMN)]
    if sorted(file_keys) != sorted(keys):
        raise StudyError(f"{source}: holds a {label} over {', '.join(file_keys)}, not over "
                         f"{', '.join(keys)}; use another --out or --fresh")
    header, rows, damaged, repeated = T.validate_resumed_rows(header, rows, keys, params)
    hashes = {r.get("base_hash") for r in rows if r.get(T.STATUS_COLUMN) == "ok"}
    if hashes - {bhash}:
        raise StudyError(f"{source}: was computed with other fixed settings (scenario, --set, "
                         "--duration, study file); use another --out or --fresh")
    kept = [r for r in rows if r.get(T.STATUS_COLUMN) == "ok"]
    retried = len(rows) - len(kept)
    if dropped or retried or damaged or repeated:
        # rows lost to damage are said even with --quiet (the progress bar is what it hides)
        ((warn or info) if damaged or repeated else info)(f"{source}: dropped {dropped} incomplete and {retried} failed row(s)"
             + (f", {damaged} damaged row(s) (a cell that does not read back as written, or a "
                "row check that does not match)" if damaged else "")
             + (f", {repeated} repeated row(s) of a point already in the table (the first "
                "kept)" if repeated else "")
             + "; they are run again")
    # the table continues under the partial name until the study is complete
    T.write_csv_table(partial, T.partial_header(header),
                      (T.partial_cells([r.get(c, "") for c in header]) for r in kept))
    if source == out:
        out.unlink()
    return header, kept


def run_study(base, points: Sequence[StudyPoint], out: str | Path, *, bhash: str,
              parameter_columns: Sequence[str], description: Mapping[str, Any] | None = None,
              scheduler: str | None = None, jobs: int | None = None, fresh: bool = False,
              validate: bool = True, log: Callable[[str], None] | None = None,
              progress: Callable[[int], Callable[[int], None]] | None = None,
              warn: Callable[[str], None] | None = None,
              label: str = "study", points_label: str | None = None,
              runner=None) -> StudyResult:
    """Run the points not yet in ``out``; returns the finished table.

    ``log(message)`` receives the study's messages (what it keeps, reruns and runs where);
    ``progress(total)``, called once before the runs, returns the function that is called with
    the number of finished runs after each; ``warn(message)`` receives what must be said even
    when ``log`` is quiet (resumed rows dropped as damaged; default: ``log``). All default to
    silence (the CLI passes its stderr messages and progress bar).
    """
    info = log or (lambda message: None)

    out = Path(out)
    partial = T.partial_path(out)
    keys = list(points[0].columns) if points else []
    params = set(parameter_columns)
    if validate:
        validate_points(base, points)
    header, kept = _prepare_table(out, partial, keys, bhash, fresh, info, label, params,
                                  warn)

    def row_id(r: Mapping[str, str]) -> tuple:
        try:
            return tuple(repr(T.typed_value(k, r[k], params)) for k in keys)
        except KeyError:
            return ("?",)

    ids = [tuple(repr(p.columns[k]) for k in keys) for p in points]
    done = {row_id(r) for r in kept}
    todo = [i for i, pid in enumerate(ids) if pid not in done]
    skipped = len(points) - len(todo)
    runner = runner or make_runner(scheduler, jobs, len(todo))

    failed = 0
    first_error = ""
    new_rows: list[dict[str, str]] = []
    waiting: list[tuple] = []      # failures that came before the first success (no header)
    fh = None

    def open_table() -> None:
        nonlocal fh
        if not partial.exists():
            T.write_csv_table(partial, T.partial_header(header), [])
        try:
            fh = open(partial, "a", encoding="utf-8", newline="")
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(partial)) from None

    def write_row(index: int, result) -> None:
        cells = T.row_cells(header, points[index].columns, result.row, result.wall_time_s,
                            result.error, bhash)
        try:
            fh.write(T.csv_line(T.partial_cells(cells)))
            fh.flush()
        except OSError as exc:  # e.g. disk full: name the table, not no file at all
            raise OSError(exc.errno, exc.strerror, str(partial)) from None
        new_rows.append(dict(zip(header, cells)))

    def record(index: int, result) -> None:
        nonlocal header, failed, first_error
        if result.error:
            failed += 1
            first_error = first_error or result.error
        if not header:
            if not result.row:
                waiting.append((index, result))
                return
            header = [*keys, T.STATUS_COLUMN, *[c for c in result.row if c not in keys],
                      *T.TAIL_COLUMNS]
        if fh is None:
            open_table()
            for item in waiting:
                write_row(*item)
            waiting.clear()
        write_row(index, result)

    t0 = time.perf_counter()
    try:
        with runner:
            info(f"{label}: {len(points)} runs over {points_label or ', '.join(keys)}; "
                 f"{skipped} already in the table, {len(todo)} to run on {runner.description}")
            advanced = progress(len(todo)) if progress else (lambda done: None)
            items = ((i, points[i].overrides) for i in todo)
            for n, (index, result) in enumerate(runner.map(P.base_values_of(base), items), 1):
                record(index, result)
                advanced(n)
        if waiting:  # every run failed: a table of failures
            header = header or [*keys, T.STATUS_COLUMN, *T.TAIL_COLUMNS]
            open_table()
            for item in waiting:
                write_row(*item)
        if not header:
            header = [*keys, T.STATUS_COLUMN, *T.TAIL_COLUMNS]
    except KeyboardInterrupt:
        n_done = len(kept) + len(new_rows)
        raise StudyError(f"interrupted: {n_done}/{len(points)} rows saved in {partial}; run the "
                         "same command again to resume", code=EXIT_INTERRUPTED) from None
    finally:
        if fh is not None and not fh.closed:
            fh.close()
    wall = time.perf_counter() - t0

    # the finished table, in point order (rows of points no longer in the study at the end)
    all_rows = kept + new_rows
    order = {pid: i for i, pid in enumerate(ids)}
    all_rows.sort(key=lambda r: order.get(row_id(r), len(order)))
    T.write_table(out, header, all_rows, params, {"base_hash": bhash, **(description or {})})
    try:
        partial.unlink()
    except FileNotFoundError:
        pass
    return StudyResult(out=out, header=header, rows=all_rows, keys=keys, ran=len(todo),
                       skipped=skipped, failed=failed, first_error=first_error, wall_s=wall,
                       workers=runner.workers, runner=runner.description)
