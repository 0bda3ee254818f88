"""Where the ahead-of-time kernel module lives, and whether a cached one may be loaded.

One directory per key under the user's cache (``$CRANE_BRAKE_SIM_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/crane_brake_sim/kernels``, else ``~/.cache/crane_brake_sim/kernels``): the
install tree may be read-only (a colcon or system install). The key is a hash of the
kernels' sources (every module of this folder and the package modules they import, found
by their relative imports), of the numba, numpy and Python versions and of the CPU (the
module is compiled for the host's instruction set). Each directory holds the extension
module and ``manifest.json`` (the key, the module's size and sha256): a module whose
manifest does not match, or which is missing or truncated, is rebuilt, never loaded.

Nothing here imports numba (the point of the compiled module is not to pay its 0.3 s).
"""
from __future__ import annotations

import fcntl
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import platform
import re
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

MODULE_NAME = "_crane_brake_sim_kernels"  # (the extension's PyInit_ name: fixed)
MANIFEST = "manifest.json"
_PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # .../crane_brake_sim
_RELATIVE_IMPORT = re.compile(r"^\s*from\s+(\.+)([\w.]*)\s+import\s+(\([^)]*\)|[^\n]*)",
                              re.MULTILINE)


def cache_root() -> Path:
    """The directory of the compiled kernel modules (one subdirectory per key)."""
    explicit = os.environ.get("CRANE_BRAKE_SIM_KERNEL_CACHE")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "crane_brake_sim" / "kernels"


def kernel_sources() -> list[Path]:
    """The kernels' source files: this folder's modules and, transitively, the package
    modules they import relatively (their constants are frozen into the compiled code)."""
    here = Path(__file__).resolve().parent
    todo = sorted(here.glob("*.py"))
    seen: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in seen or not path.is_file():
            continue
        seen.add(path)
        for dots, name, names in _RELATIVE_IMPORT.findall(path.read_text(encoding="utf-8")):
            base = path.parent
            for _ in range(len(dots) - 1):
                base = base.parent
            target = base.joinpath(*name.split(".")) if name else base
            candidates = [target.with_suffix(".py"), target / "__init__.py"]
            for imported in re.findall(r"\w+", names.split("#")[0]):  # (submodules too)
                candidates.append(target / f"{imported}.py")
            todo.extend(p for p in candidates if p.is_file())
    return sorted(seen)


def _numba_version() -> str:
    """numba's version without importing it (0.3 s): the name of its dist-info folder
    (importlib.metadata costs tens of milliseconds), else its version file's content."""
    spec = importlib.util.find_spec("numba")
    if spec is None or not spec.origin:
        return "none"
    package = Path(spec.origin).parent
    infos = sorted(p.name for p in package.parent.glob("numba-*.dist-info"))
    if infos:
        return ",".join(infos)
    version_file = package / "_version.py"
    return hashlib.sha256(version_file.read_bytes()).hexdigest() if version_file.is_file() else str(package)


def _cpu() -> str:
    """The CPU the module is compiled for: model and feature flags where Linux tells them."""
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    wanted = [line for line in text.splitlines()[:40]
              if line.split(":")[0].strip() in ("model name", "flags", "Features", "CPU part")]
    return platform.machine() + "|" + "|".join(wanted or [platform.processor()])


def key_inputs() -> dict:
    """What the compiled module depends on (its key hashes them)."""
    digest = hashlib.sha256()
    for path in kernel_sources():
        digest.update(path.relative_to(_PACKAGE_ROOT).as_posix().encode())
        digest.update(path.read_bytes())
    return {"sources": digest.hexdigest(), "numba": _numba_version(), "numpy": np.__version__,
            "python": sys.version, "cpu": hashlib.sha256(_cpu().encode()).hexdigest()}


def cache_key(inputs: dict | None = None) -> str:
    inputs = key_inputs() if inputs is None else inputs
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:24]


def module_file(directory: Path) -> Path:
    return directory / (MODULE_NAME + importlib.machinery.EXTENSION_SUFFIXES[0])


def file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def problem(directory: Path, key: str) -> str | None:
    """Why the module in ``directory`` must not be loaded for ``key`` (None: it may)."""
    try:
        manifest = json.loads((directory / MANIFEST).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return "not built"
    except (OSError, ValueError) as exc:
        return f"unreadable manifest ({exc})"
    if manifest.get("key") != key:
        return f"built for key {manifest.get('key')!r}, not {key!r}"
    path = module_file(directory)
    try:
        size = path.stat().st_size
    except OSError:
        return f"no module file {path.name}"
    if size != manifest.get("size") or file_digest(path) != manifest.get("sha256"):
        return f"module file {path.name} differs from its manifest (truncated or replaced)"
    return None


def load(directory: Path):
    """Import the compiled module in ``directory`` (numba is not imported)."""
    path = module_file(directory)
    spec = importlib.util.spec_from_file_location(MODULE_NAME, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@contextmanager
def locked(root: Path, key: str):
    """An exclusive lock of ``key``'s build among processes (released when they end)."""
    root.mkdir(parents=True, exist_ok=True)
    with open(root / f"{key}.lock", "a+b") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
