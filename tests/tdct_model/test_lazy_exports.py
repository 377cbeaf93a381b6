"""``tdct_model``'s names load on first use (PEP 562), and stay what they are whatever was
imported before: a submodule named like one of them (``tdct_model.compliance`` once held
``compliance()``) is bound on the package by its import, so ``from tdct_model import
compliance`` gave the module after any other module had imported it (the model-node test
failed after the scheduler's tests had imported ``tdct_model.stiffness``). Run in a fresh
interpreter: this process has imported everything in some order already."""

from __future__ import annotations

import subprocess
import sys

import tdct_model

CHECK = """
import importlib, pkgutil, sys, types
import tdct_model
for info in pkgutil.walk_packages(tdct_model.__path__, "tdct_model."):
    if ".cli" in info.name or info.name.endswith("__main__"):
        continue
    importlib.import_module(info.name)  # every submodule first: the worst order
bad = [n for n in tdct_model.__all__ if isinstance(getattr(tdct_model, n), types.ModuleType)]
print(bad)
sys.exit(1 if bad else 0)
"""


def test_no_exported_name_is_shadowed_by_a_submodule():
    clash = [n for n in tdct_model.__all__ if n in {m.rsplit(".", 1)[-1] for m in
                                                      _submodules()}]
    assert not clash, f"a submodule carries an exported name: {clash}"
    proc = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _submodules() -> list[str]:
    import pkgutil  # noqa: PLC0415

    return [info.name for info in pkgutil.iter_modules(tdct_model.__path__)]
