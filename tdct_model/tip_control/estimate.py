"""The tip pose of a measured backbone shape (FBGS: noisy points only).

:func:`measure_tip` fits a quadratic to the *residual* between the measured points and the
model's shape at the commanded inputs over the last ``window`` m of the robot (not across
the Nitinol transition, where the curvature jumps): the residual is small and smooth, so a
quadratic is nearly unbiased where a fit of the raw points is not (measured on the perturbed
model with 0.2 mm noise: bias < 0.15 deg, 0.2-0.3 deg sd per frame; a quadratic of the raw
points, the fallback without a prior, needs a short window to stay unbiased on a bent robot
and has 1.2 deg sd over 30 mm).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..forward_model import ForwardResult

__all__ = ["MeasuredTip", "average", "measure_tip", "standard_errors"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MeasuredTip:
    """Tip position (m), unit tangent and theta_tip (rad) estimated from a measured shape."""

    position: Array
    direction: Array
    angle: float


def average(tips: Sequence[MeasuredTip]) -> MeasuredTip:
    """The mean of several estimates (the tangent renormalised, the angle of the mean)."""
    pos = np.mean([t.position for t in tips], axis=0)
    t = np.mean([t.direction for t in tips], axis=0)
    t = t / float(np.linalg.norm(t))
    return MeasuredTip(pos, t, float(np.mean([x.angle for x in tips])))


def standard_errors(tips: Sequence[MeasuredTip]) -> tuple[float, float, float]:
    """Standard errors of :func:`average`'s position (m), tangent (rad: the spread of the
    unit tangents, both axes) and angle (rad); zeros for fewer than two estimates."""
    n = len(tips)
    if n < 2:
        return 0.0, 0.0, 0.0
    pos = np.array([t.position for t in tips])
    dirs = np.array([t.direction for t in tips])
    ang = np.array([t.angle for t in tips])

    def se(x: Array) -> float:
        dev = x - x.mean(axis=0)
        return math.sqrt(float(np.sum(dev * dev)) / (n - 1) / n)

    return se(pos), se(dirs), se(ang)


def measure_tip(s: ArrayLike, positions: ArrayLike, *, window: float | None = None,
                min_window: float = 0.03, prior: ForwardResult | None = None) -> MeasuredTip:
    """Tip pose of a measured backbone (``s`` (N,) from the base, ``positions`` (N, 3)).

    A quadratic in arc length is fitted over the last ``window`` m (shortened to start past
    the Nitinol transition of ``prior``, but never below ``min_window``); with a ``prior``
    (the model's solution at the commanded inputs) the fit is of the residual
    measured - prior, whose slope corrects the prior's tangent. ``window`` defaults to 0.10 m
    with a prior and 0.04 m without (a quadratic through a circular arc of curvature 9 1/m
    over 40 mm: 0.1 deg off at the tip; over 100 mm: 1.4 deg).

    Raises:
        ValueError: shapes of the wrong size, NaN, or fewer than 4 points in the window.
    """
    s = np.asarray(s, dtype=float).reshape(-1)
    p = np.asarray(positions, dtype=float)
    if p.shape != (s.size, 3) or s.size < 4:
        msg = f"measured shape must be s (N,) and positions (N, 3), N >= 4: {s.shape}, {p.shape}"
        raise ValueError(msg)
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(p))):
        msg = "measured shape contains NaN or inf"
        raise ValueError(msg)
    end = s[-1]
    if window is None:
        window = 0.10 if prior is not None else 0.04
    lo = end - window
    if prior is not None:
        lo = max(lo, min(prior.depth + 0.002, end - min_window))
    k = s >= lo - 1e-12
    if int(k.sum()) < 4:
        msg = f"only {int(k.sum())} measured points in the last {end - lo:.3g} m (need 4)"
        raise ValueError(msg)
    x = s[k] - end
    if prior is not None:
        ref = np.column_stack([np.interp(s[k], prior.s, prior.positions[:, i]) for i in range(3)])
        c = np.polynomial.polynomial.polyfit(x, p[k] - ref, 2)
        pos = np.array([np.interp(end, prior.s, prior.positions[:, i]) for i in range(3)]) + c[0]
        t = prior.tip_direction + c[1]
    else:
        c = np.polynomial.polynomial.polyfit(x, p[k], 2)
        pos, t = c[0], c[1]
    n = float(np.linalg.norm(t))
    if not n > 0:
        msg = "measured tip tangent is zero"
        raise ValueError(msg)
    t = t / n
    return MeasuredTip(np.asarray(pos, dtype=float), t, math.atan2(t[1], t[2]))
