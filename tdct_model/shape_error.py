"""Shape error between a measured and a predicted backbone (Eq. 39 and the tip error).

Both shapes are sampled along arc length from the robot base; the prediction is linearly
interpolated to the measured arc lengths inside their common range, so the RMSE compares
points at the same s_k as Eq. (39) prescribes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ShapeErrorResult", "interpolate_shape", "shape_error"]


@dataclass(frozen=True)
class ShapeErrorResult:
    """RMSE (Eq. 39), tip error and largest point error in m, over ``point_count`` points."""

    rmse: float
    tip_error: float
    max_error: float
    point_count: int


def _shape(name: str, s: ArrayLike, p: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(s, dtype=float).reshape(-1)
    p = np.asarray(p, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != s.size:
        msg = f"{name}: need N arc lengths and N x 3 positions, got {s.shape} and {p.shape}"
        raise ValueError(msg)
    if s.size < 2:
        msg = f"{name}: need at least 2 points, got {s.size}"
        raise ValueError(msg)
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(p))):
        msg = f"{name}: arc lengths and positions must be finite"
        raise ValueError(msg)
    if np.any(np.diff(s) < 0):
        msg = f"{name}: arc lengths must be non-decreasing"
        raise ValueError(msg)
    return s, p


def interpolate_shape(s: ArrayLike, positions: ArrayLike, s_new: ArrayLike) -> np.ndarray:
    """Positions at ``s_new`` by linear interpolation along arc length."""
    s, p = _shape("shape", s, positions)
    s_new = np.asarray(s_new, dtype=float)
    return np.column_stack([np.interp(s_new, s, p[:, k]) for k in range(3)])


def shape_error(s_measured: ArrayLike, p_measured: ArrayLike, s_model: ArrayLike,
                p_model: ArrayLike) -> ShapeErrorResult:
    """Eq. (39) RMSE and the tip error of a measured shape against a model shape.

    The tip error compares the two shapes' last points (each its own tip).

    Raises:
        ValueError: malformed shapes, or no measured point inside the model's arc range.
    """
    sm, pm = _shape("measured shape", s_measured, p_measured)
    sp, pp = _shape("model shape", s_model, p_model)
    inside = (sm >= sp[0] - 1e-9) & (sm <= sp[-1] + 1e-9)
    if not inside.any():
        msg = "measured shape does not overlap the model's arc-length range"
        raise ValueError(msg)
    model_at = interpolate_shape(sp, pp, sm[inside])
    d = np.linalg.norm(pm[inside] - model_at, axis=1)
    return ShapeErrorResult(
        rmse=float(np.sqrt(np.mean(d**2))),
        tip_error=float(np.linalg.norm(pm[-1] - pp[-1])),
        max_error=float(d.max()),
        point_count=int(inside.sum()),
    )
