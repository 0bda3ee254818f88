"""Test bench for crane safety controllers: brake_sim_node in lockstep under pytest.

* :mod:`.plugin` -- the pytest plugin (entry point ``pytest11``): fixtures ``crane_sim`` and
  ``crane_sim_factory`` and the marker ``crane_sim(params=..., scenario=..., step_s=...,
  timeout_scale=...)``;
* :mod:`.sim` -- :class:`CraneSim`: the node in a subprocess (own ROS domain, lockstep, a
  temporary ``record_dir``) and a client that steps it, reads the telemetry and the status,
  sends commands and sensor faults, attaches your own nodes, resets, and gives the
  :class:`Outcome` of the run (final or provisional);
* :mod:`.attach` -- what :meth:`CraneSim.attach` keeps of your node;
* :mod:`.timeouts` -- every wait's limit from one setting (``timeout_scale``);
* :mod:`.harness` -- the lower-level parts (:class:`NodeProcess`, :class:`Peer`, ``wait_for``).

The API reference is ``docs/testing.md``. Importing this package (as the pytest plugin does in
every pytest run of the environment) imports no ROS: :class:`CraneSim`, :class:`Outcome` and
:class:`SimState` load their modules when first used.
"""
__all__ = ["CraneSim", "Outcome", "SimState"]
_MODULES = {"CraneSim": "sim", "Outcome": "outcome", "SimState": "outcome"}


def __getattr__(name):
    if name in _MODULES:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_MODULES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
