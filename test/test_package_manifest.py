"""package.xml: the dependency keys are the ones docs/installation.md lists as resolving with
rosdep on Ubuntu 24.04 / Jazzy, and no invented pip keys creep back in (issue 12: python3-mcap-pip and
python3-mcap-ros2-support-pip do not exist); setup.py installs the example study."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

ROS_PACKAGES = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs",
                "std_srvs", "builtin_interfaces", "rosgraph_msgs", "rcl_interfaces",
                "ament_index_python",
                "launch", "launch_ros", "ros2launch"}
SYSTEM_KEYS = {"python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
               "python3-pytest"}
PIP_KEYS = {"mcap-ros2-support"}


def test_dependency_keys_are_the_documented_resolvable_ones():
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3"
    keys = {e.text.strip() for e in root if e.tag.endswith("depend")}
    assert keys == ROS_PACKAGES | SYSTEM_KEYS | PIP_KEYS
    assert not [k for k in keys if k.endswith("-pip")]
    page = (REPO / "docs" / "installation.md").read_text()
    section = page[page.index("## A ROS 2 Jazzy workspace"):]
    for key in keys:
        assert f"`{key}`" in section, key
    assert root.find("export/build_type").text == "ament_python"


def test_setup_installs_the_studies_and_has_no_script_dirs_in_setup_cfg():
    setup_py = (REPO / "setup.py").read_text()
    assert 'glob("config/studies/*.yaml")' in setup_py
    assert list((REPO / "config" / "studies").glob("*.yaml"))
    cfg = (REPO / "setup.cfg").read_text()
    assert not re.search(r"^\s*(script_dir|install_scripts)\s*=", cfg, re.M)
