"""The compiled kernels (numerics/kernels/), the model's one implementation of its
numerics: no compilation during a run, the same results however a run is cut or repeated,
a missing numba said at import, a kernel's arguments in their structures' order."""
import os
import subprocess
import sys

import numpy as np
import pytest

from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.model.summary import summarize
from crane_brake_sim.model.telemetry import Telemetry
from crane_brake_sim.numerics import kernels
from crane_brake_sim.numerics.batch import simulate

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


def _run(path, overrides):
    cfg = load_config(path, overrides=overrides)
    result = simulate(cfg, until_held=True)
    return result, summarize(result.telemetry, result.events, cfg)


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


@pytest.mark.parametrize("name,path,overrides", [CASES[0]] + CASES[-4:],
                         ids=[c[0] for c in [CASES[0]] + CASES[-4:]])
def test_a_repeated_run_gives_the_same_numbers_to_the_last_bit(name, path, overrides):
    """The second run of a configuration takes its modes from the process's cache
    (modes.cached_mode) and its kernels warm: the same events, telemetry, summary and
    exact extrema, bit for bit (nothing a run leaves behind changes the next one)."""
    first, first_summary = _run(path, overrides)
    again, again_summary = _run(path, overrides)
    assert [(e.kind, e.subject, e.time_s) for e in first.events] == \
        [(e.kind, e.subject, e.time_s) for e in again.events]
    a, b = first.telemetry, again.telemetry
    assert len(a) == len(b) and len(a) > 1000
    for field in Telemetry.array_fields():
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for field in ("sample", "column", "value", "time_s"):
        np.testing.assert_array_equal(getattr(a.extrema, field), getattr(b.extrema, field))
    assert _numbers(first_summary) == _numbers(again_summary)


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
    _run(path, overrides)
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


def test_without_numba_the_kernels_say_what_to_install():
    """numba is required to compile the kernels: without it (and without a module compiled
    ahead of time to load) the first use fails at once, with one message naming numba and how
    to install it (not a NameError in the middle of a run). (A module compiled ahead of time
    loads without importing numba, but its key names numba's version: test_kernel_build.)"""
    script = ("import sys; sys.modules['numba'] = None\n"
              "from crane_brake_sim.model.parameters import config_dir, load_config\n"
              "from crane_brake_sim.numerics.batch import simulate\n"
              "cfg = load_config(config_dir() / 'scenarios' / 'scenario_a.yaml')\n"
              "try:\n"
              "    simulate(cfg, duration_s=0.05)\n"
              "except ImportError as exc:\n"
              "    print(exc)\n"
              "else:\n"
              "    print('ran')\n")

    def run(kernels_choice: str) -> str:
        env = dict(os.environ, CRANE_BRAKE_SIM_KERNELS=kernels_choice)
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                             check=True, env=env)
        return out.stdout.strip()

    message = run("jit")
    assert "needs numba" in message and "pip install numba" in message, message


def test_a_sample_does_not_depend_on_where_the_run_is_cut():
    """The sample at t has the same value, to the last bit, whether the model was advanced
    to t or past it (a chunk that ends at a sample or runs on; BLAS must not treat the
    product's last column differently): what lets `simulate --from` reproduce a recording
    exactly."""
    from crane_brake_sim.numerics.simulator import BrakingSimulator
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


def test_kernels_that_do_not_compile_fail_the_warm_up(monkeypatch):
    """A numba that cannot compile the kernels (another version, a broken cache) fails the
    warm-up with its error (there is no other implementation to fall back on), and a
    later warm-up tries again."""
    def broken():
        raise TypeError("no such signature")

    monkeypatch.setattr(kernels, "_compile_all", broken)
    monkeypatch.setattr(kernels, "_warm", False)
    with pytest.raises(TypeError, match="no such signature"):
        kernels.warm_up()
    assert kernels._warm is False


def _stepped(steps: int, actions, overrides):
    """A run to 2.5 s in ``steps`` advance_to calls (50: as the node advances) with brake
    actions and speed commands."""
    from crane_brake_sim.numerics.simulator import BrakingSimulator
    cfg = load_config(SCENARIOS / "scenario_b.yaml", overrides=overrides)
    sim = BrakingSimulator(cfg, 1000.0)
    for t, action in actions:
        sim.apply(action, t)
    sim.trigger_emergency_stop(1.5, "test")
    tel = Telemetry.concatenate([sim.advance_to(2.5 * (i + 1) / steps) for i in range(steps)])
    return sim.events, tel


@pytest.mark.parametrize("name", ["brake_actions", "speed_commands"])
def test_actions_and_commands_stepped_as_the_node_gives_the_run_in_one_advance(name):
    """Brake drops, lifts and faults, and speed commands with the torque limit: advanced
    in 50 ms steps (the node's look-ahead) the run has the events and samples of one
    advance_to to the end, to round-off (each step's end starts a new segment)."""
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
    fast_events, fast = _stepped(50, actions, overrides)
    slow_events, slow = _stepped(1, actions, overrides)
    assert [(e.kind, e.subject) for e in fast_events] == [(e.kind, e.subject) for e in slow_events]
    np.testing.assert_allclose([e.time_s for e in fast_events], [e.time_s for e in slow_events],
                               rtol=0, atol=1e-10)
    assert len(fast) == len(slow) == 2501  # (0 to 2.5 s at 1 kHz)
    for field in Telemetry.array_fields():
        x, y = getattr(fast, field), getattr(slow, field)
        scale = np.maximum(np.abs(y).max(axis=0), 1e-6) if y.dtype.kind == "f" else 0
        assert np.all(np.abs(x - y) <= 1e-9 * scale), field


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
