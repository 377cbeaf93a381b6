"""A guard on an experiment's per-case errors: a case far outside its neighbours' budget.

Why: a case whose data were unsound (a measured frame compared with a prediction from
other inputs, a robot still moving) shows up as an RMSE many times that of cases with
similar inputs, while the model's and the sensor's own error changes smoothly over the
inputs (0.4-0.9 mm over the Table 3 grid on the simulated rig). The guard compares each
case with the median of its neighbours (same depth and tip load, any tension) and flags it
``suspect`` beyond ``factor`` times that plus ``margin``. It is a backstop behind the
runner's own checks (stamps, settling, frame rate), not a substitute for them.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence

__all__ = ["FACTOR", "MARGIN", "suspect_cases"]

FACTOR = 3.0  # times the neighbours' median RMSE ...
MARGIN = 1e-3  # ... plus this (m): the sensor noise and the model's error stay far below


def suspect_cases(rmse: Sequence[float], groups: Sequence[Hashable], *,
                  factor: float = FACTOR, margin: float = MARGIN, label: str = "RMSE",
                  unit: str = "mm", scale: float = 1e3) -> list[str]:
    """For each case, '' or why it is suspect. ``groups[i]``: the neighbourhood of case i
    (e.g. its depth and tip load); NaN RMSEs (failed cases) neither judge nor are judged.
    A case with no finite neighbour is judged against every other finished case.

    Any per-case error works (a tip error in m, an angle error in deg, a mass error in kg):
    ``margin`` is in its unit; the reason names it as ``label``, shown times ``scale`` in
    ``unit``."""
    finite = [i for i, r in enumerate(rmse) if math.isfinite(r)]
    out = []
    for i, r in enumerate(rmse):
        if not math.isfinite(r):
            out.append("")
            continue
        near = [rmse[j] for j in finite if j != i and groups[j] == groups[i]]
        if not near:
            near = [rmse[j] for j in finite if j != i]
        if not near:
            out.append("")
            continue
        ref = _median(near)
        limit = factor * ref + margin
        out.append(f"suspect: {label} {r * scale:.2f} {unit}, above {factor:g} x its "
                   f"neighbours' median {ref * scale:.2f} {unit} + {margin * scale:g} {unit}"
                   if r > limit else "")
    return out


def _median(values: list[float]) -> float:
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])
