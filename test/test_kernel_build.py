"""The kernels compiled ahead of time (numerics/kernels/build.py, cache.py) against the same
kernels compiled by numba's JIT: the same runs to round-off, every signature the model
passes exported, the compiled module loaded without numba, a stale or truncated module
rebuilt rather than loaded, processes building at once, and the JIT fallback."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from crane_brake_sim.model.parameters import config_dir
from crane_brake_sim.numerics import kernels
from crane_brake_sim.numerics.kernels import cache


SCENARIOS = config_dir() / "scenarios"
RUN_SCENARIO_A = f"""
import sys
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics import kernels
from crane_brake_sim.numerics.batch import simulate
result = simulate(load_config({str(SCENARIOS / 'scenario_a.yaml')!r}), until_held=True)
print(kernels.kind(), "numba" in sys.modules, len(result.telemetry))
"""


def _parity():
    """bench/parity.py: every shipped scenario, stop categories 1 and 2, the slack rope,
    faults, brake actions, node-sized steps, speed commands, the far clock, the sensors."""
    bench = str(Path(__file__).resolve().parents[1] / "bench")
    if bench not in sys.path:
        sys.path.insert(0, bench)
    import parity
    return parity


def test_the_compiled_module_gives_the_jit_kernels_results(tmp_path, capsys):
    """Both ways of compiling the one source, in this process, on bench/parity.py's cases:
    summaries within 1e-12 relative, telemetry within 1e-12 of each field's range."""
    parity = _parity()
    previous = kernels.use("jit")
    try:
        assert kernels.kind() == "jit"
        parity.save(tmp_path / "jit.npz")
        kernels.use("aot")
        assert kernels.kind() == "aot"
        assert parity.compare(tmp_path / "jit.npz", 1e-12) == 0, capsys.readouterr().out
    finally:
        kernels.use(previous or "aot")


def test_every_signature_the_model_passes_is_exported():
    """The exported wrapper checks an array's item size only: a layout, dtype or dimension
    the warm-up does not give would be read wrong. After bench/parity.py's cases on the JIT
    kernels, no kernel has a signature its export does not take."""
    from crane_brake_sim.numerics.kernels import build, jit
    exports = build.exported_signatures()
    previous = kernels.use("jit")
    try:
        _parity().collect()
    finally:
        kernels.use(previous or "aot")
    for name, (kernel, exported) in exports.items():
        for sig in kernel.nopython_signatures:
            args = tuple(build._unliteral(t) for t in sig.args)
            assert exported in (args, tuple(build._any_layout(t) for t in args)), (
                f"{name} called with {args}, exported as {exported}: add the call to warmup.py")
    assert set(exports) == {n for n, k in jit.KERNELS.items()
                            if not n.startswith("_") and k.nopython_signatures}


def _fresh(code, cache_dir, **env):
    environ = dict(os.environ, CRANE_BRAKE_SIM_KERNEL_CACHE=str(cache_dir), **env)
    environ.pop("CRANE_BRAKE_SIM_KERNELS", None)
    environ.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.Popen([sys.executable, "-c", code], env=environ, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _built_directory():
    """The current key's module in the user's cache (built here where missing)."""
    from crane_brake_sim.numerics.kernels import build
    return build.ensure_built()


def test_a_fresh_process_runs_on_the_compiled_module_without_importing_numba():
    directory = _built_directory()
    out, err = _fresh(RUN_SCENARIO_A, directory.parent).communicate()
    kind, numba_loaded, samples = out.split()
    assert (kind, numba_loaded) == ("aot", "False"), err
    assert int(samples) > 1000


def test_a_stale_or_truncated_module_is_not_loaded(tmp_path):
    source = _built_directory()
    key = source.name
    target = tmp_path / key
    shutil.copytree(source, target)
    assert cache.problem(target, key) is None
    manifest = json.loads((target / cache.MANIFEST).read_text())
    (target / cache.MANIFEST).write_text(json.dumps(dict(manifest, key="0" * 24)))
    assert "built for key" in cache.problem(target, key)
    shutil.copy(source / cache.MANIFEST, target / cache.MANIFEST)
    so = cache.module_file(target)
    so.write_bytes(so.read_bytes()[: so.stat().st_size // 2])
    assert "truncated" in cache.problem(target, key)
    (target / cache.MANIFEST).write_text("{")
    assert "unreadable" in cache.problem(target, key)
    assert cache.problem(tmp_path / "elsewhere", key) == "not built"


def test_processes_starting_at_once_on_a_truncated_module_both_run_on_the_rebuilt_module(tmp_path):
    """Two processes find the module truncated: one rebuilds it under the lock, the other
    waits for it; both then run on the compiled module."""
    source = _built_directory()
    target = tmp_path / source.name
    shutil.copytree(source, target)
    so = cache.module_file(target)
    so.write_bytes(so.read_bytes()[:4096])
    procs = [_fresh(RUN_SCENARIO_A, tmp_path) for _ in range(2)]
    for proc in procs:
        out, err = proc.communicate()
        assert proc.returncode == 0, err
        assert out.split()[:2] == ["aot", "False"], err
    assert cache.problem(target, source.name) is None
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_where_the_build_fails_a_warning_names_why_and_the_jit_kernels_run(tmp_path):
    """No C compiler (CC names none): one warning, then numba's JIT kernels; later processes
    do not retry the build, the build command does."""
    no_compiler = {"CC": str(tmp_path / "no-such-compiler")}
    out, err = _fresh(RUN_SCENARIO_A, tmp_path / "cache", **no_compiler).communicate()
    assert out.split()[:2] == ["jit", "True"], err
    assert err.count("the ahead-of-time kernels are not available (its build failed") == 1, err
    # the next process does not try again (a Monte Carlo's workers would each pay for it)
    out, err = _fresh(RUN_SCENARIO_A, tmp_path / "cache", **no_compiler).communicate()
    assert out.split()[:2] == ["jit", "True"], err
    assert err.count("not available (its build failed before") == 1, err
    # the build command does, and clears the mark where it succeeds
    done = subprocess.run([sys.executable, "-m", "crane_brake_sim.numerics.kernels.build",
                           "--cache", str(tmp_path / "cache")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not list((tmp_path / "cache").glob("*.failed"))
    out, err = _fresh(RUN_SCENARIO_A, tmp_path / "cache").communicate()
    assert out.split()[:2] == ["aot", "False"], err


def test_the_exports_keep_the_kernels_error_model_and_release_the_gil(tmp_path):
    """pycc compiles an export with numba's default flags (error_model="python": 1/0 raises;
    the GIL held): build.py's wrappers call the kernel, whose body keeps its own flags, and
    are compiled with release_gil. A module of one such export, built here, divides by zero
    as numpy does and calls PyEval_SaveThread (the GIL released), as the kernels' module does."""
    import importlib.util

    import numba
    from numba.pycc import CC

    from crane_brake_sim.numerics.kernels import build, jit

    @numba.njit(**jit.FLAGS)
    def divide(a, b):
        return a / b

    cc = CC("_flags_probe")
    cc.output_dir = str(tmp_path)
    cc.export("divide", "f8(f8, f8)")(build._wrapper("divide", divide))
    with build._export_flags():
        cc.compile()
    path = next(tmp_path.glob("_flags_probe*"))
    spec = importlib.util.spec_from_file_location("_flags_probe", path)
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    assert probe.divide(1.0, 0.0) == np.inf
    assert b"PyEval_SaveThread" in path.read_bytes()
    assert b"PyEval_SaveThread" in cache.module_file(_built_directory()).read_bytes()


COUNT_UNPICKLING = """
import pickle
calls = [0]
loads = pickle.loads
def counting(*args, **kwargs):
    calls[0] += 1
    return loads(*args, **kwargs)
pickle.loads = counting  # (before the module loads: its numba_unpickle keeps this function)
"""


def _probe_returning_arrays(directory: Path, boxed_from_environment: bool):
    """A module of one export returning two arrays, built with or without build.py's boxer,
    loaded after pickle.loads is counted; (the export, the unpickling count)."""
    import importlib.util
    import pickle

    import numba
    from numba.pycc import CC

    from crane_brake_sim.numerics.kernels import build, jit

    @numba.njit(**jit.FLAGS)
    def halves(a):
        return a / 2.0, np.arange(a.size)

    name = "_boxing_probe_" + ("environment" if boxed_from_environment else "numba")
    cc = CC(name)
    cc.output_dir = str(directory)
    cc.export("halves", "Tuple((f8[:], i8[:]))(f8[:])")(build._wrapper("halves", halves))
    if boxed_from_environment:
        with build._export_flags(), build._arrays_boxed_from_environment():
            cc.compile()
    else:
        with build._export_flags():
            cc.compile()
    namespace: dict = {}
    original = pickle.loads
    exec(COUNT_UNPICKLING, namespace)  # noqa: S102
    try:
        path = next(directory.glob(name + "*"))
        spec = importlib.util.spec_from_file_location(name, path)
        probe = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(probe)
    finally:
        pickle.loads = original
    return probe.halves, namespace["calls"]


def test_the_exports_box_returned_arrays_without_unpickling_their_type(tmp_path):
    """numba boxes a returned array with its Python type unpickled at each call, which in a
    pycc module is a pickle.loads per array (0.45 us: 5 us on run_segment's return); build.py's
    boxer reads it from the environment, unpickled once when the module loads."""
    halves, calls = _probe_returning_arrays(tmp_path, boxed_from_environment=True)
    loaded = calls[0]
    for _ in range(10):
        a, idx = halves(np.array([1.0, 3.0, 5.0]))
    assert calls[0] == loaded
    np.testing.assert_array_equal(a, [0.5, 1.5, 2.5])
    np.testing.assert_array_equal(idx, [0, 1, 2])
    assert (type(a), a.dtype, idx.dtype, a.flags.writeable) == (np.ndarray, np.float64,
                                                                np.int64, True)
    a[0] = 7.0  # (owned by the array: writable, and freed with it)
    # numba's own boxer, for comparison: one unpickling per returned array and call
    numba_halves, numba_calls = _probe_returning_arrays(tmp_path, boxed_from_environment=False)
    loaded = numba_calls[0]
    for _ in range(10):
        numba_halves(np.array([1.0, 3.0, 5.0]))
    assert numba_calls[0] - loaded == 20


def test_the_model_boxes_no_array_by_unpickling(tmp_path):
    """The kernels' module built by build.py: a run unpickles nothing after the module loads."""
    directory = _built_directory()
    code = COUNT_UNPICKLING + RUN_SCENARIO_A.replace(
        "result = simulate", "kernels.warm_up()\n"
        "loaded = calls[0]\nresult = simulate") + "print(calls[0] - loaded)\n"
    out, err = _fresh(code, directory.parent).communicate()
    kind, _numba, samples, unpickled = out.split()
    assert (kind, int(unpickled)) == ("aot", 0), err
    assert int(samples) > 1000
