"""No module at a package's top shadows the standard library.

colcon (``ament_python``) runs each package's ``setup.py`` with the package directory as the
working directory, so a top-level ``tdct_model/numbers.py`` was imported by setuptools as the
standard ``numbers`` and the build failed (``module 'numbers' has no attribute 'Number'``).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tdct_model", "hw_drivers", "tdct_ros", "msg_defs")


def test_no_top_level_module_is_named_like_a_standard_library_module():
    shadowing = [
        str(path.relative_to(ROOT))
        for package in PACKAGES
        for path in (ROOT / package).iterdir()
        if (path.suffix == ".py" or (path / "__init__.py").is_file())
        and path.stem in sys.stdlib_module_names
    ]
    assert not shadowing, f"rename these (colcon builds from the package directory): {shadowing}"
