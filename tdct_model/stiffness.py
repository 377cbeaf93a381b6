"""Stiffness scheduling: which insertion depth gives a wanted tip stiffness, and depth profiles.

The paper's point (Sec. 4.2, Fig. 11) is that the Nitinol depth sets the tip compliance; this
module turns that into answers a scheduler can act on. Pure functions, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .tip_compliance import compliance
from .forward_model import TDCTModel

__all__ = ["DepthForCompliance", "DepthProfile", "depth_for_compliance"]


@dataclass(frozen=True)
class DepthForCompliance:
    """Shallowest depth whose major CE semi-axis is <= the target (m, m/N)."""

    depth: float
    major: float
    reachable: bool
    message: str


def depth_for_compliance(model: TDCTModel, tensions: ArrayLike, target_major: float, *,
                         tip_force: ArrayLike | None = None, d_min: float = 0.0,
                         d_max: float | None = None, grid: int = 17,
                         xtol: float = 1e-5) -> DepthForCompliance:
    """Shallowest depth in [d_min, d_max] with major compliance <= ``target_major``.

    A grid finds the first depth that is stiff enough, then Brent's method refines the
    crossing. If no depth is stiff enough, the stiffest grid depth is returned with
    ``reachable=False`` and the reason.

    Raises:
        ValueError: bad target or bounds (and bad forward inputs).
    """
    L = model.max_depth
    d_max = L if d_max is None else float(d_max)
    if not np.isfinite(target_major) or target_major <= 0:
        msg = f"target_major must be a positive compliance in m/N, got {target_major!r}"
        raise ValueError(msg)
    if not 0.0 <= d_min <= d_max <= L:
        msg = f"need 0 <= d_min <= d_max <= L = {L}, got d_min={d_min!r}, d_max={d_max!r}"
        raise ValueError(msg)
    guess = None

    def major(d: float) -> float:
        nonlocal guess
        c = compliance(model, tensions, d, tip_force=tip_force,
                       result=model.solve(tensions, d, tip_force=tip_force, guess=guess))
        guess = c.result
        return c.major

    depths = np.linspace(d_min, d_max, grid)
    values = []
    for i, d in enumerate(depths):
        values.append(major(float(d)))
        if values[-1] <= target_major:
            if i == 0:
                return DepthForCompliance(float(d), values[-1], True, "ok")
            from scipy.optimize import brentq  # noqa: PLC0415 - scipy's import: 0.14 s of a
            # node's start-up that only a compliance goal needs
            root = brentq(lambda x: major(x) - target_major, depths[i - 1], d, xtol=xtol)
            return DepthForCompliance(float(root), float(major(root)), True, "ok")
    best = int(np.argmin(values))
    msg = (f"no depth in [{d_min:.4f}, {d_max:.4f}] m reaches {target_major * 1e3:.1f} mm/N; "
           f"stiffest is {values[best] * 1e3:.1f} mm/N at {depths[best]:.4f} m")
    return DepthForCompliance(float(depths[best]), float(values[best]), False, msg)


@dataclass(frozen=True)
class DepthProfile:
    """Piecewise-linear depth over time (s -> m), optionally looping."""

    times: tuple[float, ...]
    depths: tuple[float, ...]
    loop: bool = False

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        d = np.asarray(self.depths, dtype=float)
        if t.size == 0 or t.size != d.size:
            msg = (f"profile needs as many times as depths (>= 1), got {t.size} times and "
                   f"{d.size} depths")
            raise ValueError(msg)
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(d))):
            msg = "profile times and depths must be finite"
            raise ValueError(msg)
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            msg = f"profile times must start at 0 and increase, got {t.tolist()}"
            raise ValueError(msg)

    def depth_at(self, t: float) -> float:
        times = np.asarray(self.times)
        if self.loop and times[-1] > 0:
            t = t % times[-1]
        return float(np.interp(t, times, self.depths))
