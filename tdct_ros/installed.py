"""Where the installed files of tdct_ros are, as ``ros2 run`` / ``ros2 launch`` find them.

Run-time code never looks into the source tree: the ament index (AMENT_PREFIX_PATH, set by
sourcing a colcon install, or by the venv's .pth) gives the prefix of tdct_ros, and under it
``share/tdct_ros/config/*.yaml`` and ``lib/tdct_ros/<executable>``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["config_file", "executable", "prefix"]

PACKAGE = "tdct_ros"


def prefix() -> Path:
    """The install prefix of tdct_ros.

    Raises:
        FileNotFoundError: tdct_ros is in no prefix of the ament index (not sourced).
    """
    from ament_index_python.packages import (  # noqa: PLC0415 - only when asked
        PackageNotFoundError,
        get_package_prefix,
    )

    try:
        return Path(get_package_prefix(PACKAGE))
    except PackageNotFoundError:
        msg = (f"package {PACKAGE} not found in the ament index (AMENT_PREFIX_PATH); source "
               "the install's setup.bash or run scripts/bootstrap")
        raise FileNotFoundError(msg) from None


def config_file(name: str) -> Path:
    """``share/tdct_ros/config/<name>`` of the install (e.g. sim.yaml, rig.yaml)."""
    return prefix() / "share" / PACKAGE / "config" / name


def executable(name: str) -> Path:
    """``lib/tdct_ros/<name>``: where ``ros2 run tdct_ros <name>`` finds it."""
    return prefix() / "lib" / PACKAGE / name
