"""Rotation matrices to quaternions, compiled: the model's frames in the form ROS messages use.

Why here and compiled: a streamed shape has 51 frames per prediction at hundreds of Hz; the
vectorised numpy Shepperd took ~90 µs per shape (a sixth of the solve), this takes a few.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["quaternions_xyzw"]


@njit(cache=True)
def _shepperd(R: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    for k in range(R.shape[0]):
        r = R[k]
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr >= r[0, 0] and tr >= r[1, 1] and tr >= r[2, 2]:
            s = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
            x, y, z, w = (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, \
                (r[1, 0] - r[0, 1]) / s, s / 4.0
        elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
            s = 2.0 * math.sqrt(max(1.0 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
            x, y, z, w = s / 4.0, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, \
                (r[2, 1] - r[1, 2]) / s
        elif r[1, 1] >= r[2, 2]:
            s = 2.0 * math.sqrt(max(1.0 + r[1, 1] - r[0, 0] - r[2, 2], 0.0))
            x, y, z, w = (r[0, 1] + r[1, 0]) / s, s / 4.0, (r[1, 2] + r[2, 1]) / s, \
                (r[0, 2] - r[2, 0]) / s
        else:
            s = 2.0 * math.sqrt(max(1.0 + r[2, 2] - r[0, 0] - r[1, 1], 0.0))
            x, y, z, w = (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4.0, \
                (r[1, 0] - r[0, 1]) / s
        n = math.sqrt(x * x + y * y + z * z + w * w)
        if w < 0.0:
            n = -n
        out[k, 0] = x / n
        out[k, 1] = y / n
        out[k, 2] = z / n
        out[k, 3] = w / n


def quaternions_xyzw(rotations: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) unit quaternions x, y, z, w with w >= 0.

    Shepperd's method (largest of trace and diagonal as pivot: no cancellation near 180°).
    RK4 keeps the model's frames orthonormal to ~1e-9, so no re-orthonormalisation.
    """
    R = np.ascontiguousarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    out = np.empty((R.shape[0], 4))
    _shepperd(R, out)
    return out
