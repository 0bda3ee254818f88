import os
import sys
from glob import glob

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

package_name = "crane_brake_sim"
# where `ros2 run crane_brake_sim EXECUTABLE` looks (ament_index: lib/<package>/)
ROS_SCRIPT_DIR = "$base/lib/" + package_name


def built_by_colcon() -> bool:
    """True when colcon runs this setup.py (colcon build, with or without --symlink-install).

    colcon-core puts its own ``colcon_distutils_commands`` folder on PYTHONPATH for every
    setup.py it runs (colcon_core/task/python/build.py), and nothing else does; pip never
    does, whatever path it takes (wheel, PEP 660 editable, legacy ``setup.py develop`` or
    ``setup.py install``).
    """
    return any(os.path.basename(os.path.normpath(p)) == "colcon_distutils_commands"
               for p in sys.path if p)


class ColconAwareDevelop(develop):
    """``setup.py develop``: scripts to lib/<package> under colcon --symlink-install, else the
    default (bin/ of the environment, on PATH)."""

    def finalize_options(self):
        if self.script_dir is None and built_by_colcon():
            self.script_dir = ROS_SCRIPT_DIR
        super().finalize_options()


class ColconAwareInstall(install):
    """``setup.py install``: scripts to lib/<package> under colcon, else the default bin/."""

    def finalize_options(self):
        if self.install_scripts is None and built_by_colcon():
            self.install_scripts = ROS_SCRIPT_DIR
        super().finalize_options()


setup(
    name=package_name,
    version="0.3.0",
    packages=find_packages(exclude=["test", "test.*"]),
    # the Fast DDS profile of the test bench (short heartbeats: fast acknowledged commands)
    package_data={"crane_brake_sim.ros": ["*.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
        ("share/" + package_name + "/config", glob("config/*.yaml") + glob("config/*.json")),
        ("share/" + package_name + "/config/scenarios", glob("config/scenarios/*.yaml")),
        ("share/" + package_name + "/config/studies", glob("config/studies/*.yaml")),
    ],
    cmdclass={"develop": ColconAwareDevelop, "install": ColconAwareInstall},
    # rclpy and the message packages come from ROS 2 (a workspace or the PyPI wheels);
    # numba: the model's compiled kernels (numerics/kernels/), required; rosdep has no key
    # for it on Ubuntu 24.04, so in a colcon workspace it is installed with pip
    # (docs/installation.md)
    install_requires=["setuptools", "numpy", "scipy", "pyyaml", "mcap", "mcap-ros2-support",
                      "matplotlib", "numba"],
    extras_require={
        # Parquet tables and Dask clusters for sweep / montecarlo / worstcase; optional
        # because rosdep has no keys for them (docs/installation.md, "Dependencies")
        "studies": ["pyarrow", "dask[distributed]"],
        # the node's Foxglove WebSocket server (foxglove.enabled); no rosdep key
        # (docs/foxglove.md); 0.30.x: the loss reports per connection read its log lines
        "foxglove": ["foxglove-sdk==0.30.*"],
        "test": ["pytest", "websockets"],
    },
    zip_safe=True,
    maintainer="crane_brake_sim developers",
    maintainer_email="dev@crane-brake-sim.invalid",
    description="Real-time emergency-braking simulation of an overhead crane hoist with MCAP recording",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "brake_sim_node = crane_brake_sim.ros.node:main",
            "crane-brake-sim = crane_brake_sim.cli.main:main",
        ],
        # the crane_sim fixtures for controller tests in any package (crane_brake_sim.testing)
        "pytest11": ["crane_brake_sim = crane_brake_sim.testing.plugin"],
    },
)
