"""``<node> --help`` says how to run the node and exits 0 without starting it (before, every
node ignored the flag and came up: a driver on its default, real device port, until
stopped). Truth: the process's own exit and output; a node that started would log and never
exit by itself."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tdct_ros import installed

from .package_files import setup_module

NODES = setup_module().NODES


@pytest.mark.parametrize("name", NODES)
def test_help_prints_usage_and_starts_nothing(name, ros_env):
    exe = installed.executable(name)
    proc = subprocess.Popen([sys.executable, str(exe), "--help"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert out.startswith(f"usage: {name} [--ros-args"), out
    assert "ros2 param describe" in out
    assert "[INFO]" not in err and "[WARN]" not in err and "[ERROR]" not in err, err
