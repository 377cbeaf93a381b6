"""The sections of ``tdct-analyze BAG``, one module per experiment.

A bag's case windows (:func:`tdct_ros.analyze_cli.case_windows`) are grouped by the experiment
that announced them (``experiment/case`` ids are ``<experiment>/<case>``); each group goes to
the section module registered under that name in :data:`SECTIONS`, which provides:

* ``TOPICS``: extra topics it reads (their messages land in ``CaseWindow.messages``).
* ``section(windows, samples) -> dict``: its JSON section (SI units).
* ``print_text(section) -> None``: the human-readable table.
* optionally ``plot(section, path) -> None``: one PNG drawn like the paper's figure.

To add one: write ``tdct_ros/experiment_reports/<name>.py`` and add a line to ``SECTIONS``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["SECTIONS", "load", "topics"]

# experiment name -> section module
SECTIONS: dict[str, str] = {
    "table3": "tdct_ros.experiment_reports.table3",
    "pick_place": "tdct_ros.experiment_reports.pick_place",
    "payload": "tdct_ros.experiment_reports.payload",
    "orientation": "tdct_ros.experiment_reports.orientation",
}


def load(name: str) -> ModuleType | None:
    """The section module of experiment ``name`` (None: no section for it)."""
    mod = SECTIONS.get(name)
    return importlib.import_module(mod) if mod else None


def topics() -> list[str]:
    """Every extra topic some section reads."""
    out: list[str] = []
    for name in SECTIONS:
        for t in getattr(load(name), "TOPICS", ()):
            if t not in out:
                out.append(t)
    return out
