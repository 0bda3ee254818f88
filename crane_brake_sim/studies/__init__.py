"""Studies over many runs of the braking model (no ROS): the engine behind ``sweep``,
``montecarlo`` and ``worstcase``.

grid.py      grid axes (``key=v1,v2``, ``start:stop:count``, linked keys), grid files, expansion
sampling.py  Monte Carlo study files: uncertain parameters, seeded draws, limits
points.py    run_point: one model run -> one flat summary row (picklable, for any backend)
runner.py    one ``map`` protocol over backends: SerialRunner, ProcessPoolRunner, DaskRunner
table.py     the resumable results table: CSV while running, CSV or Parquet when finished
engine.py    run_study: the points not yet in the table, through a runner, into the table
statistics.py  percentiles, exceedance probabilities with confidence intervals
worstcase.py   differential evolution over an operating envelope, grid confirmation

Errors are :class:`StudyError` (a ``ValueError``): one line naming the key, value and what
is allowed; the CLI prints them as such.
"""


class StudyError(ValueError):
    """Bad study input (grid, study file, table) or a study that cannot continue."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.code = code  # exit status the CLI should use (None: bad input)


MAX_STUDY_FILE_BYTES = 1_000_000


def read_study_yaml(path, label: str = ""):
    """The YAML tree of a study or grid file, read as strictly as a configuration (duplicate
    keys and binary files refused); StudyError naming ``label`` and the file."""
    from pathlib import Path

    from crane_brake_sim.model.parameters import ConfigError, load_yaml_text, read_text_file

    path = Path(path)
    try:
        size = path.stat().st_size
    except OSError:
        size = 0  # read_text_file names the error
    if size > MAX_STUDY_FILE_BYTES:  # a 50 MB file of 1.5 M keys ran past 900 s at 2.4 GB
        raise StudyError(f"{label}{' ' if label else ''}{path}: {size / 1e6:.3g} MB, more than "
                         f"the {MAX_STUDY_FILE_BYTES / 1e6:g} MB a study or grid file may have "
                         "(it names parameters and ranges, not runs)")
    try:
        return load_yaml_text(read_text_file(path), path)
    except ConfigError as exc:
        raise StudyError(f"{label}{' ' if label else ''}{' '.join(str(exc).split())}") from None
