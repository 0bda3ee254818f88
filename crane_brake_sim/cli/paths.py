"""Outputs that would destroy an input or another output, refused before anything runs.

``report X.mcap --json X.mcap`` used to replace the recording with JSON; ``simulate --json F
--out F`` wrote one output over the other. Every command lists its inputs and outputs here
before it starts; two names are the same file when their resolved paths are equal or, for
existing files, their device and inode are (so symlinks and hard links count). Special files
(``/dev/null``, ``/dev/stdout``, a FIFO) are written in place, not replaced, and are left out.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

from crane_brake_sim.files import is_special_file

from .common import CliError

Named = tuple[str, "str | os.PathLike | None"]   # (what the user gave, e.g. "--json", path)


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    real = os.path.realpath(path)
    try:
        st = os.stat(path)
        inode = (st.st_dev, st.st_ino)
    except OSError:
        inode = None
    return real, inode


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True if ``a`` and ``b`` name one file (resolved path, or device and inode)."""
    ra, ia = _identity(Path(a))
    rb, ib = _identity(Path(b))
    return ra == rb or (ia is not None and ia == ib)


def _present(items: Iterable[Named]) -> list[tuple[str, Path]]:
    return [(what, Path(p)) for what, p in items
            if p not in (None, "") and not is_special_file(Path(p))]


def check_distinct(inputs: Sequence[Named], outputs: Sequence[Named]) -> None:
    """CliError (exit 2) naming both if an output is the same file as an input or as another
    output; nothing has been written when it is raised."""
    ins, outs = _present(inputs), _present(outputs)
    for i, (what, path) in enumerate(outs):
        for in_what, in_path in ins:
            if same_file(path, in_path):
                raise CliError(f"{what} {path} is the same file as the input {in_what} "
                               f"{in_path}: writing it would destroy the input; nothing was "
                               "written (choose another output name)")
        for other_what, other in outs[:i]:
            if same_file(path, other):
                raise CliError(f"{what} {path} and {other_what} {other} are the same file: "
                               "one output would overwrite the other; nothing was written "
                               "(give each output its own name)")


def in_directory(what: str, directory: str | os.PathLike | None,
                 names: Iterable[str]) -> list[Named]:
    """The files an output directory option writes (``--csv DIR``: telemetry.csv, ...)."""
    if directory in (None, ""):
        return []
    return [(what, Path(directory) / name) for name in names]
