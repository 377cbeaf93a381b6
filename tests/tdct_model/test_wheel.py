"""The wheel of the root pyproject carries the robot parameters as package data (the same
bytes as config/tdct_paper.yaml), so a wheel install finds them without the source tree."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(300)
def test_wheel_ships_the_robot_parameters(tmp_path):
    src = tmp_path / "src"  # a copy: the build writes build/ and *.egg-info next to its input
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for pkg in ("tdct_model", "hw_drivers"):
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         str(src), "-w", str(tmp_path / "dist")],
        capture_output=True, text=True, timeout=280, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (wheel,) = (tmp_path / "dist").glob("tdct-*.whl")
    with zipfile.ZipFile(wheel) as z:
        data = z.read("tdct_model/data/tdct_paper.yaml")
    assert data == (ROOT / "config" / "tdct_paper.yaml").read_bytes()
