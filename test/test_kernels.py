"""The compiled kernels (numerics/kernels/) against the numpy code they replace: the same
runs to round-off, no compilation during a run, and the switch that turns them off."""
import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.model.summary import summarize
from crane_brake_sim.model.telemetry import Telemetry
from crane_brake_sim.numerics import kernels
from crane_brake_sim.numerics.simulator import simulate

needs_numba = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

SCENARIOS = config_dir() / "scenarios"
SLACK = {"rope_length_m": 2, "motor_speed_rpm": 712, "payload_mass_kg": 500,
         "brakes.brake4.capacity_Nm": 7000, "brakes.brake6.capacity_Nm": 7000,
         "brakes.brake4.ramp_s": 0.01, "brakes.brake6.ramp_s": 0.01}
CASES = [(p.stem, p, {}) for p in sorted(SCENARIOS.glob("*.yaml"))] + [
    ("scenario_a_category_1", SCENARIOS / "scenario_a.yaml", {"stop_category": 1}),
    ("scenario_b_category_2", SCENARIOS / "scenario_b.yaml", {"stop_category": 2}),
    ("slack_rope", SCENARIOS / "scenario_a.yaml", SLACK),
    ("brake4_failed_lowering", SCENARIOS / "scenario_b.yaml", {"brakes.brake4.failed": True}),
]


def _run(path, overrides, compiled: bool):
    previous = kernels.set_enabled(compiled)
    try:
        cfg = load_config(path, overrides=overrides)
        result = simulate(cfg, until_held=True)
        return result, summarize(result.telemetry, result.events, cfg)
    finally:
        kernels.set_enabled(previous)


def _numbers(summary, prefix=""):
    """The summary's numbers by key (the instants of peaks left out: where a quantity
    stays at its peak, a brake's torque at its capacity, which instant is first is
    decided by round-off)."""
    out = {}
    for key, value in summary.items():
        if isinstance(value, dict):
            out.update(_numbers(value, f"{prefix}{key}."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool) \
                and "time_s" not in prefix + key:
            out[prefix + key] = float(value)
    return out


@needs_numba
@pytest.mark.parametrize("name,path,overrides", CASES, ids=[c[0] for c in CASES])
def test_the_kernels_give_the_numpy_run_to_round_off(name, path, overrides):
    fast, fast_summary = _run(path, overrides, True)
    slow, slow_summary = _run(path, overrides, False)
    assert [(e.kind, e.subject) for e in fast.events] == [(e.kind, e.subject) for e in slow.events]
    np.testing.assert_allclose([e.time_s for e in fast.events], [e.time_s for e in slow.events],
                               rtol=0, atol=1e-10)
    a, b = fast.telemetry, slow.telemetry
    assert len(a) == len(b) and len(a) > 1000
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if not isinstance(x, np.ndarray):
            continue
        if x.dtype.kind != "f":
            np.testing.assert_array_equal(x, y, err_msg=field.name)
            continue
        # within 1e-9 of each column's largest value (round-off, and event instants that
        # differ by ~1e-13 s)
        scale = np.maximum(np.abs(y).max(axis=0), 1e-6)
        assert np.all(np.abs(x - y) <= 1e-9 * scale), field.name
    for key, value in _numbers(slow_summary).items():
        assert _numbers(fast_summary)[key] == pytest.approx(value, rel=1e-9, abs=1e-6), key
    # each quantity's exact largest and smallest value
    for col in np.unique(b.extrema.column):
        for pick in (np.max, np.min):
            ref = pick(b.extrema.value[b.extrema.column == col])
            got = pick(a.extrema.value[a.extrema.column == col])
            assert got == pytest.approx(ref, rel=1e-9, abs=1e-6), (col, pick.__name__)


@needs_numba
@pytest.mark.parametrize("name", ["scenario_a", "one_brake_failed_hoisting", "slow_brake_ramp"])
def test_the_compiled_refinement_settles_the_candidates_as_the_numpy_code(name, monkeypatch):
    """kernels.refine_candidates (hopeful candidates, their refinement, settling) gives
    what the numpy code's refine_candidates (extrema.py) gives from the same candidates and values
    known before them, in every advance_to of a run until held."""
    from crane_brake_sim.numerics.extrema import ExtremaTracker
    compared = []
    original = ExtremaTracker.refine_compiled

    def both(self, cand):
        hi, lo = self.hi.copy(), self.lo.copy()
        fast = original(self, cand)
        fast_hi, fast_lo = self.hi.copy(), self.lo.copy()
        self.hi[:], self.lo[:] = hi, lo
        kept, self.found = self.found, []
        previous = kernels.set_enabled(False)
        try:
            self.candidates = cand
            self.refine_candidates()  # (the numpy code)
        finally:
            kernels.set_enabled(previous)
        slow = self.found[0]
        self.found = kept
        np.testing.assert_array_equal(fast[1], slow[1])  # the same columns, in order
        np.testing.assert_allclose(fast[2], slow[2], rtol=1e-12, atol=1e-9)
        # the same instants, but where a quantity stays at its extremum (a brake's torque
        # at its capacity): round-off may then pick another point of that plateau
        other = np.abs(fast[0] - slow[0]) > 1e-12
        assert other.sum() <= max(1, other.size // 10)
        np.testing.assert_allclose(fast_hi, self.hi, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(fast_lo, self.lo, rtol=1e-12, atol=1e-9)
        self.hi[:], self.lo[:] = fast_hi, fast_lo
        compared.append(fast[1].size)
        return fast

    monkeypatch.setattr(ExtremaTracker, "refine_compiled", both)
    simulate(load_config(SCENARIOS / f"{name}.yaml"), until_held=True)
    assert compared and sum(compared) >= 10


@needs_numba
def test_a_run_compiles_nothing_after_the_warm_up():
    """The warm-up compiles every kernel for the types the model passes (layouts, read-only
    flags): a run after it compiles no new specialisation (which would stall the node's
    first braking segment). In a process of its own: one where other tests have run
    would have compiled what the warm-up misses already."""
    script = """
import json, sys
sys.path[:0] = [%r]
from test_kernels import CASES, _run
from crane_brake_sim.numerics import kernels
kernels.warm_up()
dispatchers = {name: getattr(kernels, name) for name in dir(kernels)
               if hasattr(getattr(kernels, name), "signatures") and not name.startswith("_")}
before = {name: list(d.signatures) for name, d in dispatchers.items()}
assert all(before.values()), before
for _, path, overrides in CASES:
    _run(path, overrides, True)
# times given as ints (a stop at 0, advancing to whole seconds) are the model's floats too
from crane_brake_sim.model.parameters import load_config
from crane_brake_sim.numerics.simulator import BrakingSimulator
sim = BrakingSimulator(load_config(CASES[0][1]))
sim.trigger_emergency_stop(0, "test")
sim.advance_to(1)
print(json.dumps({name: [str(sig) for sig in d.signatures if sig not in before[name]]
                  for name, d in dispatchers.items() if len(d.signatures) > len(before[name])}))
""" % os.path.dirname(os.path.abspath(__file__))
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "{}"


def test_the_environment_selects_the_numpy_code():
    env = dict(os.environ, CRANE_BRAKE_SIM_KERNELS="numpy")
    out = subprocess.run([sys.executable, "-c", "from crane_brake_sim.numerics import kernels; "
                          "print(kernels.AVAILABLE, kernels.ENABLED)"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("compiled", [True, False], ids=["kernels", "numpy"])
def test_a_sample_does_not_depend_on_where_the_run_is_cut(compiled):
    """The sample at t has the same value, to the last bit, whether the model was advanced
    to t or past it (a chunk that ends at a sample or runs on; BLAS must not treat the
    product's last column differently): what lets `simulate --from` reproduce a recording
    exactly."""
    if compiled and not kernels.AVAILABLE:
        pytest.skip("numba is not installed")
    from crane_brake_sim.numerics.simulator import BrakingSimulator
    previous = kernels.set_enabled(compiled)
    try:
        cfg = load_config(SCENARIOS / "scenario_b.yaml",
                          overrides={"simulation.sample_rate_hz": 1000.0, "rope_length_m": 20.0})
        for t_cut in (0.4, 0.7, 1.1, 1.2, 1.3):
            values = []
            for beyond in (0.0, 0.25e-3, 0.6e-3):
                sim = BrakingSimulator(cfg, sample_rate_hz=1000.0, start_time_s=-0.05)
                sim.trigger_emergency_stop(0.0, "test")
                tel = sim.advance_to(t_cut + beyond)
                k = int(np.argmin(np.abs(tel.time_s - t_cut)))
                values.append((tel.shaft_torque_Nm[k].copy(), tel.rope_force_N[k]))
            for shaft, rope in values[1:]:
                np.testing.assert_array_equal(shaft, values[0][0])
                assert rope == values[0][1]
    finally:
        kernels.set_enabled(previous)


@needs_numba
def test_kernels_that_do_not_compile_leave_the_numpy_code(monkeypatch):
    """A numba that cannot compile the kernels (another version, a broken cache) must not
    stop the model: the warm-up warns and the numpy code runs."""
    def broken():
        raise TypeError("no such signature")

    monkeypatch.setattr(kernels, "_compile_all", broken)
    monkeypatch.setattr(kernels, "_warm", False)
    previous = kernels.ENABLED
    try:
        with pytest.warns(RuntimeWarning, match="numpy code"):
            kernels.warm_up()
        assert not kernels.ENABLED
        result = simulate(load_config(SCENARIOS / "scenario_b.yaml"), duration_s=0.5)
        assert len(result.telemetry) > 1000
    finally:
        kernels.set_enabled(previous)


def _stepped(compiled: bool, actions, overrides):
    """A node-like run (advanced in 50 ms steps) with brake actions and speed commands."""
    from crane_brake_sim.numerics.simulator import BrakingSimulator
    previous = kernels.set_enabled(compiled)
    try:
        cfg = load_config(SCENARIOS / "scenario_b.yaml", overrides=overrides)
        sim = BrakingSimulator(cfg, 1000.0)
        for t, action in actions:
            sim.apply(action, t)
        sim.trigger_emergency_stop(1.5, "test")
        tel = Telemetry.concatenate([sim.advance_to(0.05 * (i + 1)) for i in range(50)])
        return sim.events, tel
    finally:
        kernels.set_enabled(previous)


@needs_numba
@pytest.mark.parametrize("name", ["brake_actions", "speed_commands"])
def test_actions_and_commands_give_the_numpy_run_to_round_off(name):
    """In one process (the numpy code is what a ROS workspace without numba runs; the
    model's own tests cover it through bench/parity.py with CRANE_BRAKE_SIM_KERNELS=numpy):
    brake drops, lifts and faults, and speed commands with the torque limit."""
    from crane_brake_sim.model.actions import BrakeFault, BrakeRelease, SpeedCommand
    actions, overrides = {
        "brake_actions": ([(0.5, BrakeRelease("brake4", released=False)),
                           (1.6, BrakeFault("brake6", capacity_factor=0.6)),
                           (1.9, BrakeRelease("brake4", released=True)),
                           (2.1, BrakeRelease("brake4", released=False))],
                          {"rope_length_m": 20.0}),
        "speed_commands": ([(0.3, SpeedCommand(-300.0)), (0.9, SpeedCommand(-650.0))],
                           {"rope_length_m": 20.0, "stop_category": 1,
                            "drive.torque_limit_Nm": 700.0}),
    }[name]
    fast_events, fast = _stepped(True, actions, overrides)
    slow_events, slow = _stepped(False, actions, overrides)
    assert [(e.kind, e.subject) for e in fast_events] == [(e.kind, e.subject) for e in slow_events]
    np.testing.assert_allclose([e.time_s for e in fast_events], [e.time_s for e in slow_events],
                               rtol=0, atol=1e-10)
    assert len(fast) == len(slow) == 2501  # (0 to 2.5 s at 1 kHz)
    for field in Telemetry.array_fields():
        x, y = getattr(fast, field), getattr(slow, field)
        scale = np.maximum(np.abs(y).max(axis=0), 1e-6) if y.dtype.kind == "f" else 0
        assert np.all(np.abs(x - y) <= 1e-9 * scale), field


@needs_numba
def test_a_chunk_of_any_length_gives_the_exponentials_at_its_own_points():
    """kernels.scan_chunk at every chunk from a few points to two blocks, ending on the
    grid and off it (a segment's planned end between two grid points, which blocked
    exponentials must not treat as one more grid step), against e^{lam tau} evaluated
    directly at each point's tau."""
    lam = np.array([-1000.0 + 0.0j, -50.0 + 300.0j])  # one real mode, one complex pair
    coeff = np.array([1.5 + 0.0j, 0.8 - 0.6j])
    nr, m, block, h = 1, 2, 64, 1e-3
    S = np.zeros((5 + m + (m - nr), 1))
    S[5, 0], S[6, 0], S[7, 0] = coeff[0].real, coeff[1].real, -coeff[1].imag
    offsets = np.exp(lam[:, None] * (h * np.arange(block)))
    rates_r, rates_c = np.array([1000.0]), np.array([50.0])
    shared = np.zeros((2, 0), dtype=np.int64)
    checked = 0
    for t_from in (0.0, 0.25e-3, 1.05e-3):
        for points in range(1, 2 * block + 3):
            for past in (0.0, 0.5e-3, 0.9e-3):  # on the grid, between grid points
                t_to = h * (np.floor(t_from / h + 1e-9) + points) + past
                grid, tau, out, first, cols, j0 = kernels.scan_chunk(
                    S, lam, nr, rates_r, rates_c, offsets, block, 0.0, h, 0, 0.0, t_from,
                    t_to, 0, 0, np.zeros(0), shared)
                assert grid[-1] == t_to and np.all(np.diff(grid) > 0)
                exact = (coeff[None, :] * np.exp(np.outer(grid, lam))).real.sum(axis=1)
                np.testing.assert_allclose(out[0], exact, rtol=1e-12, atol=1e-14,
                                           err_msg=f"chunk ({t_from}, {t_to}]")
                checked += 1
    assert checked == 3 * (2 * block + 2) * 3


def test_the_fused_kernel_reads_the_boundary_structures_in_their_fields_order():
    """kernels.run_segment takes boundary.py's structures as plain tuples (numba types a
    NamedTuple's fields slower at every call) and unpacks them by position: the unpacking
    must name the fields in the NamedTuples' order, and telemetry_into's arrays must be
    Telemetry's fields in their order (a field out of place would not fail otherwise)."""
    import ast
    import inspect

    from crane_brake_sim.numerics import boundary
    from crane_brake_sim.numerics.kernels import segment as kernel_segment
    tree = ast.parse(inspect.getsource(kernel_segment))
    fused = next(n for n in tree.body if isinstance(n, ast.FunctionDef)
                 and n.name == "run_segment")
    unpacked = {stmt.value.id: [e.id for e in stmt.targets[0].elts] for stmt in fused.body
                if isinstance(stmt, ast.Assign) and isinstance(stmt.value, ast.Name)}
    assert unpacked["mode"] == list(boundary.ModeArrays._fields)
    assert unpacked["crane"] == list(boundary.RunConstants._fields)
    assert unpacked["seg"] == list(boundary.SegmentInputs._fields)
    assert unpacked["tel"] == list(boundary.TelemetryArrays._fields) == Telemetry.array_fields()
    into = next(n for n in tree.body if isinstance(n, ast.FunctionDef)
                and n.name == "telemetry_into")
    names = [a.arg for a in into.args.args]
    assert names[-len(Telemetry.array_fields()):] == Telemetry.array_fields()
