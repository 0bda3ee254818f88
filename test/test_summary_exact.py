"""The summary's extrema are located exactly between samples (issue 11, items 2 and 3):
independent of the sample rate, never below any sample, and including the stop instant."""
from functools import lru_cache

import numpy as np
import pytest

from crane_brake_sim.model.crane import CraneModel
from crane_brake_sim.model.parameters import config_dir, load_config
from crane_brake_sim.model.summary import SummaryAccumulator
from crane_brake_sim.model.telemetry import Telemetry
from crane_brake_sim.numerics.batch import simulate
from crane_brake_sim.numerics.simulator import BrakingSimulator

SCEN = config_dir() / "scenarios"
PEAKS = ("peak_rope_force_N", "min_rope_force_N", "peak_girder_moment_Nm", "min_girder_moment_Nm")
TABLES = ("peak_shaft_torque_Nm", "min_shaft_torque_Nm", "peak_brake_torque_Nm",
          "peak_friction_power_W")


@lru_cache(maxsize=None)
def run(name, rate, duration=1.2):
    return simulate(load_config(SCEN / f"{name}.yaml"), duration_s=duration, sample_rate_hz=rate)


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b", "one_brake_failed_hoisting"])
def test_extrema_do_not_depend_on_the_sample_rate(name):
    node, batch = run(name, 1000.0).summary, run(name, 5000.0).summary
    for key in PEAKS:
        assert node[key] == pytest.approx(batch[key], rel=1e-9), key
    for key in TABLES:
        for sub, v in batch[key].items():
            assert node[key][sub] == pytest.approx(v, rel=1e-9, abs=1e-9), (key, sub)
    for key in ("peak_shaft_torque_time_s", "min_shaft_torque_time_s"):
        for sub, v in batch[key].items():
            assert node[key][sub] == pytest.approx(v, abs=1e-7), (key, sub)
    assert node["peak_rope_force_time_s"] == pytest.approx(batch["peak_rope_force_time_s"], abs=1e-7)


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b"])
def test_extrema_bound_a_dense_sampling_and_are_attained(name):
    """Against 200 kHz samples (5 us apart: a smooth peak is then within f'' h^2 / 8,
    ~1e-4 N m, of its best sample): the exact extremum is never below a sample, and the
    sample next to the reported instant is within that of it."""
    exact = run(name, 1000.0).summary
    dense = simulate(load_config(SCEN / f"{name}.yaml"), duration_s=0.8, sample_rate_hz=200000.0)
    tel = dense.telemetry
    after = tel.time_s >= 0.0
    ts = tel.shaft_torque_Nm[after]
    t = tel.time_s[after]
    for j, shaft in enumerate(tel.shaft_names):
        hi, lo = exact["peak_shaft_torque_Nm"][shaft], exact["min_shaft_torque_Nm"][shaft]
        tol = 2e-3 + 1e-9 * abs(hi)
        assert hi >= ts[:, j].max() - 1e-9 and hi - ts[:, j].max() < tol, shaft
        assert lo <= ts[:, j].min() + 1e-9 and ts[:, j].min() - lo < tol, shaft
        k = int(np.argmin(np.abs(t - exact["peak_shaft_torque_time_s"][shaft])))
        assert abs(ts[k, j] - hi) < 0.05 + 1e-4 * abs(hi), shaft  # the peak is there
    F = tel.rope_force_N[after]
    assert exact["peak_rope_force_N"] >= F.max() - 1e-6
    assert exact["peak_rope_force_N"] - F.max() < 1.0


def test_the_stop_instant_counts():
    """Lowering (scenario B), T_s2 is largest at the stop itself: the steady motor torque
    eta r m_Q g on the high-speed shaft, whatever the sample rate."""
    cfg = load_config(SCEN / "scenario_b.yaml")
    m = CraneModel(cfg)
    steady = m.eta * m.r * m.m_Q * m.g / m.i_g
    for rate in (1000.0, 5000.0):
        s = run("scenario_b", rate).summary
        assert s["peak_shaft_torque_Nm"]["ts2"] == pytest.approx(steady, rel=1e-9)
        assert s["peak_shaft_torque_time_s"]["ts2"] == pytest.approx(0.0, abs=1e-12)


def test_tick_by_tick_feeding_gives_the_batch_summary():
    """The node feeds the summary 1 ms at a time (blocks cut into ticks): same extrema."""
    cfg = load_config(SCEN / "scenario_a.yaml")
    sim = BrakingSimulator(cfg, sample_rate_hz=1000.0)
    sim.trigger_emergency_stop(0.0, "test")
    acc = SummaryAccumulator(cfg)
    for k in range(0, 1201):
        block = sim.advance_to(k * 1e-3)
        for i in range(len(block)):  # publish sample by sample
            acc.update(block.take(slice(i, i + 1)), sim.pop_events() if i == 0 else ())
    s, ref = acc.as_dict(), run("scenario_a", 5000.0).summary
    for key in PEAKS:
        assert s[key] == pytest.approx(ref[key], rel=1e-9), key
    for key in ("peak_shaft_torque_Nm", "min_shaft_torque_Nm"):
        for sub, v in ref[key].items():
            assert s[key][sub] == pytest.approx(v, rel=1e-9, abs=1e-9), (key, sub)


# ------------------------------------------------------------------ motion definitions

def test_backward_motion_is_reported_separately_from_the_paper_reversal():
    """Scenario A: the brake drums' stick-slip lets the drum turn back before the final
    stop (not a reversal before the brakes act); 0.25 n_e at full load: the paper's
    reversal. Lowering: never backwards."""
    def s(name, **ov):
        return simulate(load_config(SCEN / f"{name}.yaml", overrides=ov), until_held=True).summary
    a = s("scenario_a")
    assert a["drum_reversed_before_brakes_act"] is False
    assert a["backward_motion_before_held"] is True
    assert a["largest_backward_drum_speed_rad_s"] > 1e-3
    assert a["largest_backward_payload_speed_m_s"] > 1e-3
    low = s("low_speed_hoisting_025")
    assert low["drum_reversed_before_brakes_act"] is True and low["backward_motion_before_held"] is True
    b = s("scenario_b")
    assert b["drum_reversed_before_brakes_act"] is False and b["backward_motion_before_held"] is False
    # the old field stays for the node's status
    assert "reversed_before_stop" in a


def test_largest_backward_speed_against_dense_samples():
    r = simulate(load_config(SCEN / "low_speed_hoisting_025.yaml"), duration_s=0.6,
                 sample_rate_hz=100000.0)
    s, tel = r.summary, r.telemetry
    held = s["braking_time_s"]
    m = (tel.time_s >= 0) & (tel.time_s <= held)
    drum = tel.body_speed_rad_s[m, tel.body_names.index("J5")]
    assert s["largest_backward_drum_speed_rad_s"] == pytest.approx(-drum.min(), rel=1e-4)
    assert s["largest_backward_payload_speed_m_s"] == pytest.approx(-tel.hook_velocity_m_s[m].min(),
                                                                    rel=1e-3)


@pytest.mark.parametrize("name", ["scenario_a", "scenario_b", "one_brake_failed_lowering"])
def test_braking_distance_on_the_drum_and_of_the_payload(name):
    """Rope paid out on the drum = r x drum rotation from the stop to held; payload
    displacement = the hook's travel over the same time (the rope's stretch and the girder
    deflection change it); both from dense samples around the two instants."""
    r = simulate(load_config(SCEN / f"{name}.yaml"), until_held=True, sample_rate_hz=100000.0)
    s, tel = r.summary, r.telemetry
    t_held = s["stop_time_s"] + s["braking_time_s"]
    k0 = int(np.searchsorted(tel.time_s, s["stop_time_s"]))
    k1 = int(np.searchsorted(tel.time_s, t_held))
    rope = abs(tel.rope_length_m[k1] - tel.rope_length_m[k0])
    payload = abs(tel.hook_position_m[k1] - tel.hook_position_m[k0])
    assert s["braking_distance_rope_m"] == pytest.approx(rope, rel=1e-3)
    assert s["braking_distance_payload_m"] == pytest.approx(payload, rel=1e-3)
    assert s["braking_distance_m"] == s["braking_distance_rope_m"]


def test_candidates_of_all_segments_refined_at_once_as_one_by_one():
    """The extrema's candidates of all segments of an advance_to are refined in one
    compiled call (ExtremaTracker.refine_compiled, kernels.refine_candidates): the same
    instants and values as refining the segments one by one, each against the largest /
    smallest values as the segments before it raised them, whatever their modes
    (eigenvalue counts) and columns."""
    from crane_brake_sim.numerics.extrema import Candidates, ExtremaTracker

    captured = []
    original = ExtremaTracker.refine_compiled

    def capture(self, cand):
        captured.append((cand, self.hi.copy(), self.lo.copy(), self.n_brakes))
        return original(self, cand)

    ExtremaTracker.refine_compiled = capture
    try:
        simulate(load_config(SCEN / "one_brake_failed_hoisting.yaml"), duration_s=1.0)
    finally:
        ExtremaTracker.refine_compiled = original
    assert captured
    several = 0
    for cand, hi, lo, n_brakes in captured:
        groups = np.unique(cand.group).tolist()
        several = max(several, len(groups))
        whole = ExtremaTracker(hi.size, n_brakes)
        whole.hi[:], whole.lo[:] = hi, lo
        t_all, c_all, v_all = whole.refine_compiled(cand)
        one = ExtremaTracker(hi.size, n_brakes)
        one.hi[:], one.lo[:] = hi, lo
        pieces = []
        for g in groups:
            m = cand.group == g
            sub = Candidates(cand.segments, *(getattr(cand, f)[m] for f in Candidates.__slots__[1:]))
            pieces.append(one.refine_compiled(sub))
        t_one, c_one, v_one = (np.concatenate([p[i] for p in pieces]) for i in range(3))
        order_all, order_one = np.lexsort((c_all, t_all)), np.lexsort((c_one, t_one))
        np.testing.assert_array_equal(c_all[order_all], c_one[order_one])
        np.testing.assert_allclose(t_all[order_all], t_one[order_one], rtol=0, atol=1e-12)
        np.testing.assert_allclose(v_all[order_all], v_one[order_one], rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(whole.hi, one.hi)
        np.testing.assert_array_equal(whole.lo, one.lo)
    assert several >= 3  # several segments, different modes
