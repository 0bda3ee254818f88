"""pytest plugin (entry point ``pytest11``): a lockstep brake_sim_node for controller tests.

Installed with the package, so a test in any package only needs::

    def test_stop_holds_the_load(crane_sim):
        crane_sim.run_for(0.5)
        crane_sim.stop()
        out = crane_sim.wait_final(max_s=5.0)      # not the first "held": it may not last
        assert out.final and out.braking_distance_m < 0.05

Parameters, a scenario, the step and the scale of every wait go on the marker::

    @pytest.mark.crane_sim(params={"motor_speed_rpm": -712.0}, scenario="my_crane.yaml",
                           step_s=0.01, timeout_scale=2.0)

or, for several nodes or a node per parameter set, through ``crane_sim_factory(params=...,
scenario=...)``. Each node runs in its own ROS domain with ``record_dir`` in the test's
temporary directory; the fixture stops it after the test (its MCAP files stay there).
The API reference is ``docs/testing.md``.
"""
from __future__ import annotations

import pytest


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers", "crane_sim(params=None, scenario=None, step_s=None, timeout_scale=None, "
                   "namespace='/crane'): settings of the crane_sim fixture's brake_sim_node "
                   "(lockstep); timeout_scale multiplies every wait of the fixture (default: "
                   "$CRANE_SIM_TIMEOUT_SCALE, else 1)")


@pytest.fixture
def crane_sim_factory(tmp_path):
    """``make(params=None, scenario=None, step_s=None, timeout_scale=None, namespace="/crane")
    -> CraneSim``: started now, stopped after the test."""
    from crane_brake_sim.testing.sim import CraneSim

    sims = []

    def make(params=None, scenario=None, step_s=None, **kwargs):
        sim = CraneSim(tmp_path / f"crane_sim_{len(sims)}", params, scenario=scenario,
                       step_s=step_s, **kwargs)
        sims.append(sim)
        return sim

    yield make
    for sim in sims:
        sim.close()


@pytest.fixture
def crane_sim(request, crane_sim_factory):
    """A lockstep brake_sim_node and its client (:class:`~crane_brake_sim.testing.CraneSim`),
    with the settings of the test's ``crane_sim`` marker."""
    marker = request.node.get_closest_marker("crane_sim")
    kwargs = dict(marker.kwargs) if marker is not None else {}
    return crane_sim_factory(**kwargs)
