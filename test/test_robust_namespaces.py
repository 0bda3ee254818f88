"""Issue 25, item 5: a malformed --namespace is one line and exit status 2, not an rclpy
traceback (15 of 18 probed forms ended in InvalidTopicNameException, exit 1)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

from crane_brake_sim.cli.main import main  # noqa: E402
from crane_brake_sim.cli.node_tools import namespace_problem  # noqa: E402

BAD = ["/a//b", "/a b", "/1abc", "~/x", "/a-b", "/a/", "//", "/a.b", "/crane/", "/ä",
       "/a/1b", "", " ", "/a\tb", "~", "/a//", "crane-1", "/a:b"]
GOOD = ["/", "/crane", "/plant/crane_1", "/_x", "crane", "/A9/b_c"]


@pytest.mark.parametrize("command", ["watch", "stop", "reset"])
@pytest.mark.parametrize("namespace", BAD)
def test_a_malformed_namespace_is_one_line_and_exit_2(capsys, command, namespace):
    rc = main([command, "--namespace", namespace, "--timeout", "1"])
    _, err = capsys.readouterr()
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("crane-brake-sim: error: --namespace")
    assert "valid ROS namespace" in lines[0] and "Traceback" not in err


@pytest.mark.parametrize("namespace", BAD + GOOD)
def test_the_rule_is_rclpys(namespace):
    """Absolute forms are judged as rclpy judges them (its validator is the reference)."""
    rclpy_ns = pytest.importorskip("rclpy.validate_namespace")
    from rclpy.exceptions import InvalidNamespaceException

    absolute = namespace if namespace.startswith(("/", "~")) or not namespace else "/" + namespace
    try:
        rclpy_ns.validate_namespace(absolute)
        rclpy_ok = True
    except InvalidNamespaceException:
        rclpy_ok = False
    assert (namespace_problem(namespace) == "") == rclpy_ok, namespace
