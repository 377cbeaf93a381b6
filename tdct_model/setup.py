"""ament_python packaging of tdct_model, for colcon on a rig only.

The dev venv installs tdct_model through the repository's pyproject.toml instead. This directory
is the Python package itself, so the package is mapped onto '.'; this file is kept out of
the installed package and does nothing when imported.
"""

from setuptools import find_packages, setup
from setuptools.command.build_py import build_py

PACKAGE = "tdct_model"


class BuildPy(build_py):
    """Do not install this setup.py as the module tdct_model.setup."""

    def find_package_modules(self, package, package_dir):
        modules = super().find_package_modules(package, package_dir)
        return [m for m in modules if not (m[0] == PACKAGE and m[1] == "setup")]


if __name__ == "__main__":
    subpackages = find_packages(".", exclude=["resource*", "test*"])
    setup(
        name=PACKAGE,
        version="0.1.0",
        description="Mechanics model of the TDCT soft robot (no ROS)",
        license="Apache-2.0",
        maintainer="tdct developers",
        maintainer_email="tdct-dev@example.org",
        packages=[PACKAGE] + [f"{PACKAGE}.{p}" for p in subpackages],
        package_dir={PACKAGE: "."},
        package_data={PACKAGE: ["py.typed", "data/*.yaml"]},
        data_files=[
            ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
            (f"share/{PACKAGE}", ["package.xml"]),
        ],
        install_requires=["setuptools"],
        zip_safe=True,
        cmdclass={"build_py": BuildPy},
        entry_points={"console_scripts": ["tdct-model=tdct_model.cli:main"]},
    )
