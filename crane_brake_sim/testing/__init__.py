"""Test bench for crane safety controllers: brake_sim_node in lockstep under pytest.

* :mod:`.plugin` -- the pytest plugin (entry point ``pytest11``): fixtures ``crane_sim`` and
  ``crane_sim_factory`` and the marker ``crane_sim(params=..., scenario=...)``;
* :mod:`.sim` -- :class:`CraneSim`: the node in a subprocess (own ROS domain, lockstep, a
  temporary ``record_dir``) and a client that steps it, reads the telemetry and the status,
  sends the stop, resets, and gives the :class:`Outcome` of the run;
* :mod:`.harness` -- the lower-level parts (:class:`NodeProcess`, :class:`Peer`, ``wait_for``).

Importing this package (as the pytest plugin does in every pytest run of the environment)
imports no ROS: :class:`CraneSim` and :class:`Outcome` load :mod:`.sim` when first used.
"""
__all__ = ["CraneSim", "Outcome"]


def __getattr__(name):
    if name in __all__:
        from crane_brake_sim.testing import sim

        return getattr(sim, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
