"""The test harness's own diagnostics: a node process that does not end when signalled
leaves its threads' stacks in its log before it is killed."""
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from crane_brake_sim.testing.harness import NodeProcess

HUNG = """import signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
print("ready", flush=True)
def hung_here():
    time.sleep(600)
hung_here()
"""


def test_a_process_that_does_not_end_leaves_its_stacks_in_its_log(tmp_path):
    if not Path(sys.executable).with_name("py-spy").exists():
        pytest.skip("py-spy is not installed (tools/install.sh installs it)")
    proc = NodeProcess.__new__(NodeProcess)  # (a stand-in that ignores SIGINT, not a node)
    proc.log_path = tmp_path / "node.log"
    proc._log = open(proc.log_path, "w")
    proc.proc = subprocess.Popen([sys.executable, "-c", HUNG], stdout=proc._log,
                                 stderr=subprocess.STDOUT)
    try:
        while "ready" not in proc.log_path.read_text():  # (its SIGINT handler in place)
            assert proc.proc.poll() is None, proc.log_path.read_text()
            time.sleep(0.05)
        rc = proc.stop(signal.SIGINT, timeout=1.0)
    finally:
        if proc.proc.poll() is None:
            proc.proc.kill()
    assert rc == -signal.SIGKILL
    log = proc.log_path.read_text()
    assert "the node did not end: py-spy dump" in log
    assert "hung_here" in log, log
