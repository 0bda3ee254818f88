"""The kernels compiled ahead of time (numerics/kernels/build.py, cache.py) against the same
kernels compiled by numba's JIT: the same runs to round-off, every signature the model
passes exported, the compiled module loaded without numba, a stale or truncated module
rebuilt rather than loaded, processes building at once, and the JIT fallback."""
import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.numerics import kernels
from crane_brake_sim.numerics.kernels import cache
from crane_brake_sim.numerics.simulator import simulate

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="the kernels are turned off")

SCENARIOS = config_dir() / "scenarios"
SLACK = {"rope_length_m": 2, "motor_speed_rpm": 712, "payload_mass_kg": 500,
         "brakes.brake4.capacity_Nm": 7000, "brakes.brake6.capacity_Nm": 7000,
         "brakes.brake4.ramp_s": 0.01, "brakes.brake6.ramp_s": 0.01}
CASES = [(p, {}) for p in sorted(SCENARIOS.glob("*.yaml"))] + [
    (SCENARIOS / "scenario_a.yaml", {"stop_category": 1}),
    (SCENARIOS / "scenario_b.yaml", {"stop_category": 2}),
    (SCENARIOS / "scenario_a.yaml", SLACK),
    (SCENARIOS / "scenario_b.yaml", {"brakes.brake4.failed": True}),
]
RUN_SCENARIO_A = f"""
import sys
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics import kernels
from crane_brake_sim.numerics.simulator import simulate
result = simulate(load_config({str(SCENARIOS / 'scenario_a.yaml')!r}), until_held=True)
print(kernels.kind(), "numba" in sys.modules, len(result.telemetry))
"""


def _runs(how):
    previous = kernels.use(how)
    try:
        assert kernels.kind() == how
        out = []
        for path, overrides in CASES:
            cfg = load_config(path, overrides=overrides)
            if cfg.values.get("stop_category") == 2:
                out.append(simulate(cfg, until_held=True, sample_rate_hz=200.0))
            else:
                out.append(simulate(cfg, until_held=True))
        return out
    finally:
        kernels.use(previous or "aot")


def test_the_compiled_module_gives_the_jit_kernels_results():
    """Both ways of compiling the one source, in this process: each telemetry field within
    1e-12 of its range, the summaries' numbers within 1e-12 relative, the same events."""
    for aot, jit in zip(_runs("aot"), _runs("jit")):
        assert [(e.kind, e.subject) for e in aot.events] == [(e.kind, e.subject)
                                                              for e in jit.events]
        for field in dataclasses.fields(aot.telemetry):
            a, j = getattr(aot.telemetry, field.name), getattr(jit.telemetry, field.name)
            if not isinstance(a, np.ndarray):
                continue
            assert a.shape == j.shape, field.name
            span = float(np.ptp(j)) if j.size else 0.0
            assert np.allclose(a, j, rtol=0.0, atol=1e-12 * max(span, 1e-300)), field.name
        for key, value in aot.summary.items():
            if isinstance(value, float):
                assert value == pytest.approx(jit.summary[key], rel=1e-12, abs=1e-300), key


def test_every_signature_the_model_passes_is_exported():
    """The exported wrapper checks an array's item size only: a layout, dtype or dimension
    the warm-up does not give would be read wrong. After the cases above (JIT), no kernel
    has a signature its export does not take."""
    from crane_brake_sim.numerics.kernels import build, jit
    exports = build.exported_signatures()
    _runs("jit")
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
    """No C compiler (CC names none): one warning, then numba's JIT kernels."""
    out, err = _fresh(RUN_SCENARIO_A, tmp_path / "cache",
                      CC=str(tmp_path / "no-such-compiler")).communicate()
    assert out.split()[:2] == ["jit", "True"], err
    assert err.count("the ahead-of-time kernels are not available (its build failed") == 1, err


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
