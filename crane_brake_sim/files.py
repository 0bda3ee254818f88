"""Writing files so that a reader never sees half of one (no ROS, no CLI)."""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path


def is_special_file(path: Path) -> bool:
    """A FIFO, a device (/dev/stdout): written to in place, since a rename would replace it."""
    try:
        return path.exists() and not path.is_file() and not path.is_dir()
    except OSError:
        return False


@contextmanager
def atomic_write(path: str | os.PathLike, *, binary: bool = False, newline: str | None = None,
                 fsync: bool = False):
    """Open ``path`` for writing (UTF-8 text, or bytes if ``binary``) under a temporary name
    next to it; the file takes its name only when the block ends without an exception (after
    an ``os.fsync`` if asked), else the temporary file is removed. For files rewritten in
    place (the sweep's table, CSV or Parquet)."""
    path = Path(path)
    mode = "wb" if binary else "w"
    kwargs = {} if binary else {"encoding": "utf-8", "newline": newline}
    if is_special_file(path):
        with open(path, mode, **kwargs) as f:
            yield f
        return
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        if isinstance(exc, OSError) and exc.errno is not None:
            # name the user's file, not the temporary one (or none: ENOSPC from a write)
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
