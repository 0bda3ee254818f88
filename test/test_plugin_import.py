"""Installing the package leaves other projects' pytest runs alone (issue 22, item 9).

The ``pytest11`` entry point loads ``crane_brake_sim.testing.plugin`` in every pytest run of
the environment; until a test uses a ``crane_sim`` fixture it must import nothing heavy (no
rclpy, no numpy) and change nothing (no BLAS thread variables, no allocator settings).
"""
import json
import os
import subprocess
import sys
import textwrap

from crane_brake_sim.process import BLAS_THREAD_VARIABLES

HEAVY_PARTS = ("model", "numerics", "sensors", "recording", "runtime", "studies", "ros", "cli",
               "process", "heap")
TRIVIAL_TEST = textwrap.dedent("""
    import json, os, sys

    def test_unrelated():
        report = {
            "environment": {k: os.environ.get(k) for k in %r},
            "modules": sorted(m for m in sys.modules
                              if m.split(".")[0] in ("crane_brake_sim", "rclpy", "numpy",
                                                     "scipy", "numba", "yaml")),
        }
        with open(os.environ["PLUGIN_REPORT"], "w") as fh:
            json.dump(report, fh)
""" % (BLAS_THREAD_VARIABLES,))


def test_an_unrelated_pytest_run_is_unchanged(tmp_path):
    (tmp_path / "test_unrelated.py").write_text(TRIVIAL_TEST)
    report_file = tmp_path / "report.json"
    env = {k: v for k, v in os.environ.items()
           if k not in BLAS_THREAD_VARIABLES and not k.startswith("PYTEST_")}
    env["PLUGIN_REPORT"] = str(report_file)
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          "test_unrelated.py"], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads(report_file.read_text())
    # the plugin was loaded (else this test would prove nothing) ...
    assert "crane_brake_sim.testing.plugin" in report["modules"], report
    # ... and it changed no environment variable and imported nothing heavy
    assert report["environment"] == {k: None for k in BLAS_THREAD_VARIABLES}
    heavy = [m for m in report["modules"] if not m.startswith("crane_brake_sim")]
    assert heavy == [], heavy
    # of the package: the plugin's own light modules only, not the node's client, the model,
    # the ROS bridge or the process settings
    loaded = [m for m in report["modules"] if m.count(".") and (
        m.split(".")[1] in HEAVY_PARTS or m.startswith(("crane_brake_sim.testing.sim",
                                                        "crane_brake_sim.testing.harness")))]
    assert loaded == [], loaded
