"""ament_python packaging of tdct_ros (for colcon on a rig and for the dev venv).

Layout: this directory is both the ROS package (package.xml, resource/, launch/, rviz/) and the
Python package ``tdct_ros`` itself (node modules live next to this file), so the Python
package is mapped onto '.'. This file is kept out of the installed package; imported, it
only defines the lists below (scripts/bootstrap and the tests read them).
"""

import os
from glob import glob as _glob

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

PACKAGE = "tdct_ros"
_HERE = os.path.dirname(os.path.abspath(__file__))


def glob(pattern: str) -> list[str]:
    """Paths relative to this directory, wherever the caller runs from."""
    return _glob(pattern, root_dir=_HERE)

# Every node executable, named after the module whose main() it runs (tdct_ros/<name>.py;
# stop_signals.py relies on that). The one list: the console scripts below, colcon's
# lib/tdct_ros/ on a rig, scripts/bootstrap's lib/tdct_ros/ in the venv and the tests derive
# from it. A new node: add it here (and to launch/tdct.launch.py's NODES to launch it).
NODES = [
    "model_node",
    "tendon_driver_node",
    "insertion_driver_node",
    "force_sensor_node",
    "fbgs_node",
    "stiffness_scheduler_node",
    "recorder_node",
    "experiment_runner",
    "sim_rig_node",
    "tip_controller_node",
]
TOOLS = {"tdct-bringup": "bringup", "tdct-analyze": "analyze_cli", "tdct-bag": "bag_cli",
         "tdct-halt": "halt_cli", "tdct-rig": "rig_cli"}
# tools under a ros2-run name too (`ros2 run tdct_ros rig_check` = `tdct-rig check`)
ALIASES = {"rig_check": "rig_cli:check_main"}

CONSOLE_SCRIPTS = [f"{n}={PACKAGE}.{n}:main" for n in NODES] + [
    f"{tool}={PACKAGE}.{module}:main" for tool, module in TOOLS.items()] + [
    f"{name}={PACKAGE}.{target}" for name, target in ALIASES.items()]

# What colcon installs besides the Python package, relative to this directory (setuptools
# wants relative paths): the ament index marker, package.xml, the launch files, the node
# parameter files the launch file uses, the RViz config. scripts/bootstrap lays the same
# files out in the venv as file links.
DATA_FILES = [
    ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
    (f"share/{PACKAGE}", ["package.xml"]),
    (f"share/{PACKAGE}/launch",
     sorted(glob("launch/*.py") + glob("launch/*.xml") + glob("launch/*.yaml"))),
    (f"share/{PACKAGE}/config", sorted(glob("../config/*.yaml") + glob("../config/*.xml"))),
    (f"share/{PACKAGE}/rviz", sorted(glob("rviz/*.rviz"))),
]


class BuildPy(build_py):
    """Do not install this setup.py as the module tdct_ros.setup."""

    def find_package_modules(self, package, package_dir):
        modules = super().find_package_modules(package, package_dir)
        return [m for m in modules if not (m[0] == PACKAGE and m[1] == "setup")]


if __name__ == "__main__":
    subpackages = find_packages(".", exclude=["launch*", "resource*", "rviz*", "test*"])
    setup(
        name=PACKAGE,
        version="0.1.0",
        description="ROS 2 adapters of the tdct suite (nodes, bringup, launch files)",
        license="Apache-2.0",
        maintainer="tdct developers",
        maintainer_email="tdct-dev@example.org",
        packages=[PACKAGE] + [f"{PACKAGE}.{p}" for p in subpackages],
        package_dir={PACKAGE: "."},
        data_files=DATA_FILES,
        install_requires=["setuptools"],
        zip_safe=True,
        cmdclass={"build_py": BuildPy},
        entry_points={"console_scripts": CONSOLE_SCRIPTS},
    )
