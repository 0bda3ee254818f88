"""Build the ahead-of-time kernel module: ``python -m crane_brake_sim.numerics.kernels.build``.

Every kernel recorded by jit.compiled (the public ones: no leading underscore) is exported
from one extension module, compiled by numba.pycc from the same source as the JIT kernels,
for the signatures warmup.compile_all gives them (where a kernel is warmed up with several
array layouts, its export takes layout 'A', any strides). The exported wrapper checks an
array argument's item size only, not its layout, dtype or dimensions, so the warm-up must
call each kernel with the types the model passes (test/test_kernel_build.py checks that
the shipped scenarios compile no JIT signature the module does not export). Each export is a thin generated wrapper calling
the njit'ed kernel, so the kernel's body is compiled with its own flags (jit.FLAGS:
error_model="numpy", nogil): pycc compiles an exported function with numba's default flags
(error_model="python", the GIL held in its CPython wrapper), so the build also gives the
wrappers release_gil and error_model="numpy".

The module goes to the cache directory of its key (cache.py), built under a file lock into a
temporary directory and renamed into place, so that processes starting at once (Monte
Carlo workers, pytest, the node's look-ahead child) wait for one build and never load half
a module. kernels/__init__.py runs this command at first use when the module is missing;
tools/install.sh and .ci/run run it ahead of time.
"""
from __future__ import annotations

import argparse
import inspect
import json
import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from . import cache


def exported_signatures() -> dict:
    """Each public kernel's argument types (layout 'A' arrays) from its warm-up signatures."""
    from . import warmup
    from .jit import KERNELS
    warmup.compile_all()
    exports = {}
    for name, kernel in KERNELS.items():
        if name.startswith("_"):
            continue
        found = {tuple(map(_unliteral, sig.args)) for sig in kernel.nopython_signatures}
        if not found:
            continue  # (not exercised by the warm-up: not called by the model directly)
        if len(found) > 1:  # (one export per kernel: arrays of any layout where they differ)
            found = {tuple(map(_any_layout, args)) for args in found}
        if len(found) > 1:
            raise TypeError(f"kernel {name} is warmed up with {len(found)} signatures that "
                            f"differ in more than array layouts: {sorted(map(str, found))}; "
                            "the compiled module exports one per kernel")
        exports[name] = (kernel, found.pop())
    return exports


def _unliteral(ty):
    from numba.core import types
    return types.unliteral(ty)


def _any_layout(ty):
    """``ty`` with every array in it (also in tuples) of layout 'A' and no literal values."""
    from numba.core import types
    ty = types.unliteral(ty)
    if isinstance(ty, types.Array):
        return ty.copy(layout="A")
    if isinstance(ty, types.UniTuple):
        return types.UniTuple(_any_layout(ty.dtype), ty.count)
    if isinstance(ty, types.NamedTuple):
        return type(ty)([_any_layout(t) for t in ty.types], ty.instance_class)
    if isinstance(ty, types.BaseTuple):
        return types.Tuple([_any_layout(t) for t in ty.types])
    return ty


def _wrapper(name: str, kernel):
    """A function of the kernel's parameters that calls it (compiled by pycc with the
    exports' flags; the kernel's own body keeps its flags)."""
    params = ", ".join(inspect.signature(kernel.py_func).parameters)
    namespace = {"_kernel": kernel}
    exec(f"def {name}({params}):\n    return _kernel({params})\n", namespace)  # noqa: S102
    return namespace[name]


@contextmanager
def _export_flags():
    """pycc's exports compiled with release_gil and error_model='numpy' (it builds its
    Flags() with numba's defaults, which hold the GIL; numba.pycc.compiler._cull_exports)."""
    from numba.core.compiler import Flags
    from numba.pycc import compiler

    def flags():
        made = Flags()
        made.release_gil = True
        made.error_model = "numpy"
        return made

    compiler.Flags = flags
    try:
        yield
    finally:
        compiler.Flags = Flags


def _box_array_from_environment(typ, val, c):
    """numba's array boxer (numba.core.boxing.box_array) with the array's Python type read
    from the function's environment, as its dtype already is. numba's own unpickles that
    type at every boxing; in a pycc module that is a pickle.loads per returned array (the
    JIT caches it, numba._helperlib's numba_unpickle), about 0.45 us each, which made
    run_segment's 19-value return 5 us slower than the JIT's. The environment's constants
    are unpickled once, when the module loads (numba/pycc/modulemixin.c)."""
    from llvmlite import ir
    from numba.core import boxing, cgutils, types
    from numba.np import numpy_support
    if not c.context.enable_nrt:  # (no runtime: numba's boxer returns the parent array)
        return boxing.box_array(typ, val, c)
    env = c.env_manager
    dtype = env.read_const(env.add_const(numpy_support.as_dtype(typ.dtype)))
    pytype = env.read_const(env.add_const(typ.box_type))
    pyapi = c.pyapi
    fnty = ir.FunctionType(pyapi.pyobj, [pyapi.voidptr, pyapi.pyobj, ir.IntType(32),
                                         ir.IntType(32), pyapi.pyobj])
    fn = pyapi._get_function(fnty, name="NRT_adapt_ndarray_to_python_acqref")
    fn.args[0].add_attribute("captures(none)")
    ndim = c.context.get_constant(types.int32, typ.ndim)
    writable = c.context.get_constant(types.int32, int(typ.mutable))
    aryptr = cgutils.alloca_once_value(c.builder, val)
    boxed = c.builder.call(fn, [c.builder.bitcast(aryptr, pyapi.voidptr), pytype, ndim,
                                writable, dtype])
    c.context.nrt.decref(c.builder, typ, val)  # (a boxer steals the NRT reference)
    return boxed


@contextmanager
def _arrays_boxed_from_environment():
    """The exports' returned arrays boxed by _box_array_from_environment."""
    from numba.core import boxing, pythonapi, types  # (boxing registers numba's boxers)
    assert pythonapi._boxers.lookup(types.Array) is boxing.box_array
    boxers = pythonapi._boxers.functions
    original = boxers[types.Array]
    boxers[types.Array] = _box_array_from_environment
    try:
        yield
    finally:
        boxers[types.Array] = original


def compile_module(directory: Path, target_cpu: str = "host") -> list[str]:
    """Compile every exported kernel into ``directory``/cache.module_file; returns the
    exported names."""
    from numba.pycc import CC
    exports = exported_signatures()
    cc = CC(cache.MODULE_NAME)
    cc.output_dir = str(directory)
    cc.target_cpu = target_cpu
    for name, (kernel, args) in exports.items():
        cc.export(name, args)(_wrapper(name, kernel))
    with _export_flags(), _arrays_boxed_from_environment():
        cc.compile()
    return list(exports)


def ensure_built(root: Path | None = None, force: bool = False) -> Path:
    """The directory of the current key's compiled module, built if missing or stale."""
    root = cache.cache_root() if root is None else root
    inputs = cache.key_inputs()
    key = cache.cache_key(inputs)
    target = root / key
    if not force and cache.problem(target, key) is None:
        return target
    with cache.locked(root, key):
        if not force and cache.problem(target, key) is None:
            return target  # (another process built it while this one waited)
        scratch = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=root))
        try:
            started = time.perf_counter()
            names = compile_module(scratch)
            path = cache.module_file(scratch)
            manifest = {"key": key, "inputs": inputs, "size": path.stat().st_size,
                        "sha256": cache.file_digest(path), "kernels": names,
                        "build_s": round(time.perf_counter() - started, 1)}
            (scratch / cache.MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n",
                                                  encoding="utf-8")
            if target.exists():  # (stale: out of the way first, rename needs no target)
                stale = Path(tempfile.mkdtemp(prefix=f".stale-{key}-", dir=root))
                os.replace(target, stale / "old")
                shutil.rmtree(stale, ignore_errors=True)
            os.replace(scratch, target)
            (root / f"{key}.failed").unlink(missing_ok=True)  # (kernels/__init__.py's mark)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m crane_brake_sim.numerics.kernels.build",
        description="Compile the model's kernels ahead of time into the user's cache "
                    "(CRANE_BRAKE_SIM_KERNEL_CACHE overrides where), unless already built.")
    parser.add_argument("--cache", type=Path, default=None,
                        help="the cache directory (default: %(default)s, see above)")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    directory = ensure_built(args.cache, force=args.force)
    print(f"{cache.module_file(directory)} ({time.perf_counter() - started:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
