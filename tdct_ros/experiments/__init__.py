"""The experiments ``tdct-bringup --experiment NAME`` can run, one module per experiment.

An experiment module is looked up by name in :data:`EXPERIMENTS` and provides:

* ``run(runner) -> list[result]``: drive the rig through its cases with the runner's shared
  machinery (:class:`tdct_ros.experiment_runner.ExperimentRunner`: ``announce``,
  ``move_insertion``, ``settle``, ``tell_model_load``, ``set_payload``, ``wait_errors``,
  ``wait_shapes``, ``wait_estimates``, ``set_remote_parameter``, ``with_retries``,
  ``close_window``, ...).
  Each result is a dataclass with at least ``case_id``, ``ok`` and ``message``; the runner
  writes them as CSV. ``run`` returns early (fewer results) when ``runner.stopping``.
* ``planned(runner) -> int``: how many results a complete run gives.
* ``format_table(results) -> str``: the table printed at the end of ``tdct-bringup``.
* optionally ``declare(runner)``: declare the experiment's own parameters.

To add one: write ``tdct_ros/experiments/<name>.py`` and add a line to ``EXPERIMENTS`` (and,
for ``tdct-analyze``, a section in :mod:`tdct_ros.experiment_reports`). ``all`` runs every experiment
in registry order.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Hashable
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["ALL", "EXPERIMENTS", "expand", "flag_suspects", "load", "names", "output_path"]

# name -> module; the order is the order ``all`` runs them in.
EXPERIMENTS: dict[str, str] = {
    "table3": "tdct_ros.experiments.table3",
    "pick_place": "tdct_ros.experiments.pick_place",
    "payload": "tdct_ros.experiments.payload",
    "orientation": "tdct_ros.experiments.orientation",
}
ALL = "all"


def names() -> list[str]:
    """Registered experiment names, in ``all`` order."""
    return list(EXPERIMENTS)


def expand(spec: str) -> list[str]:
    """``"all"`` -> every experiment; ``"a,b"`` -> [a, b]; raise ValueError naming an unknown one."""
    if spec.strip() == ALL:
        return names()
    out = [s.strip() for s in spec.split(",") if s.strip()]
    if not out:
        msg = f"experiment: empty; choose from {', '.join([*names(), ALL])}"
        raise ValueError(msg)
    for name in out:
        if name not in EXPERIMENTS:
            msg = f"experiment: unknown {name!r}; choose from {', '.join([*names(), ALL])}"
            raise ValueError(msg)
    return out


def load(name: str) -> ModuleType:
    """The module of experiment ``name``."""
    if name not in EXPERIMENTS:
        msg = f"experiment: unknown {name!r}; choose from {', '.join(names())}"
        raise ValueError(msg)
    return importlib.import_module(EXPERIMENTS[name])


def output_path(output: str | Path, name: str) -> Path:
    """Where experiment ``name``'s CSV goes: ``output`` itself for table3 (the historical
    summary.csv), ``<stem>_<name><suffix>`` beside it for the others."""
    path = Path(output)
    if name == "table3":
        return path
    return path.with_name(f"{path.stem}_{name}{path.suffix or '.csv'}")


def flag_suspects(results: list, error: Callable[[Any], float],
                  group: Callable[[Any], Hashable] = lambda _r: 0, **guard: Any) -> list:
    """The guard on the results themselves (:func:`tdct_model.case_guard.suspect_cases`): an
    ok case whose ``error`` is far above its neighbours' (same ``group``) is not ok, with the
    reason; ``guard``: the guard's margin, label, unit and scale."""
    from tdct_model.case_guard import suspect_cases  # noqa: PLC0415

    why = suspect_cases([error(r) if r.ok else math.nan for r in results],
                        [group(r) for r in results], **guard)
    for r, w in zip(results, why, strict=True):
        if w:
            r.ok, r.message = False, w
    return results
