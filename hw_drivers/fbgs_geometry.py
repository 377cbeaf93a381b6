"""FBGS fiber geometry: fiber frame -> ``tdct_base``, resampling, tangent frames (pure).

:class:`FiberMapping` holds the rigid transform from the fiber frame to ``tdct_base`` and the
arc-length offset of the robot base along the fiber; :func:`fiber_to_base` applies it,
converts cm -> m and resamples to an arc-length grid by linear interpolation.
:func:`uniform_grid` is that grid; :func:`tangent_frames` the twist-free frames along the
points that ``fbgs_node`` publishes as poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hw_drivers.errors import ConfigError

__all__ = [
    "POINT_SPACING",
    "FiberMapping",
    "check_grid",
    "fiber_to_base",
    "rotation_from_rpy",
    "tangent_frames",
    "uniform_grid",
]

POINT_SPACING = 0.001  # m between shape points along the fiber


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed-axis x-y-z, as ROS/URDF rpy)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class FiberMapping:
    """Fiber frame -> ``tdct_base``: ``p_base = R @ p_fiber + t``, base at ``arc_offset`` m
    of fiber arc length (the fiber's lead-in before the robot base is dropped)."""

    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    arc_offset: float = 0.0

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            msg = f"rotation must be a finite 3x3 matrix, got shape {r.shape}"
            raise ConfigError(msg)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            msg = "rotation must be orthonormal with det +1"
            raise ConfigError(msg)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            msg = f"translation must be 3 finite numbers (m), got {self.translation!r}"
            raise ConfigError(msg)
        if not (math.isfinite(self.arc_offset) and self.arc_offset >= 0):
            msg = f"arc_offset must be >= 0 m, got {self.arc_offset!r}"
            raise ConfigError(msg)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "arc_offset", float(self.arc_offset))

    def to_base(self, points: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def to_fiber(self, points: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=np.float64)
        return (p - self.translation) @ self.rotation


def check_grid(grid: ArrayLike | None) -> NDArray[np.float64] | None:
    if grid is None:
        return None
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    if g.size == 0 or not np.all(np.isfinite(g)) or g[0] < 0 or np.any(np.diff(g) < 0):
        msg = "grid must be a non-empty, finite, non-decreasing array of arc lengths >= 0 m"
        raise ConfigError(msg)
    return g


def fiber_to_base(
    points_cm: ArrayLike,
    mapping: FiberMapping,
    grid: ArrayLike | None = None,
    *,
    spacing: float = POINT_SPACING,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fiber points (cm, ``spacing`` m apart) -> (arc length from the base, base-frame points, m).

    Without ``grid`` the result starts at the base (s = 0, interpolated) followed by every
    fiber point beyond it; with ``grid`` it is interpolated linearly along arc length at the
    grid's arc lengths.

    Raises:
        ConfigError: the fiber does not reach the base or the end of the grid.
    """
    p = np.asarray(points_cm, dtype=np.float64) * 0.01
    s_f = np.arange(p.shape[0]) * spacing
    off = mapping.arc_offset
    length = s_f[-1] - off if p.shape[0] else -1.0
    g = check_grid(grid)
    if g is None:
        if length < 0:
            msg = (
                f"fiber of {s_f[-1] if p.shape[0] else 0:.4f} m does not reach the base at {off} m"
            )
            raise ConfigError(msg)
        beyond = s_f > off + 1e-12
        s = np.concatenate([[0.0], s_f[beyond] - off])
    else:
        if g[-1] > length + 0.5 * spacing:  # within half a point: clamp to the last point
            msg = (
                f"grid reaches {g[-1]:.4f} m but the fiber covers {max(length, 0):.4f} m "
                "past the base"
            )
            raise ConfigError(msg)
        s = g
    q = s + off
    pos = np.column_stack([np.interp(q, s_f, p[:, i]) for i in range(3)])
    return s, mapping.to_base(pos)


def uniform_grid(length: float, step: float) -> NDArray[np.float64]:
    """Arc lengths 0, step, 2 step, ... up to and including ``length`` (m)."""
    g = np.arange(0.0, length + 1e-12, step)
    if length - g[-1] > 1e-9:
        g = np.append(g, length)
    return g


def tangent_frames(positions: ArrayLike, half_window: int = 1) -> NDArray[np.float64]:
    """(N, 3) points -> (N, 3, 3) frames whose z is the unit tangent, without twist (the
    smallest rotation taking +z onto the tangent).

    The tangent at point i is the chord from point i - w to i + w (``w = half_window``,
    shortened at the ends): for a circular arc the symmetric chord is parallel to the tangent,
    and a wider chord averages the point noise.
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    i = np.arange(n)
    t = p[np.minimum(i + half_window, n - 1)] - p[np.maximum(i - half_window, 0)]
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    t = np.where(norm > 0, t / np.where(norm > 0, norm, 1.0), [0.0, 0.0, 1.0])
    # Rodrigues for e3 -> t: R = I + [v]x + [v]x^2 / (1 + c), v = e3 x t, c = t_z
    v = np.column_stack([-t[:, 1], t[:, 0], np.zeros(n)])
    c = t[:, 2]
    vx = np.zeros((n, 3, 3))
    vx[:, 0, 1], vx[:, 0, 2] = -v[:, 2], v[:, 1]
    vx[:, 1, 0], vx[:, 1, 2] = v[:, 2], -v[:, 0]
    vx[:, 2, 0], vx[:, 2, 1] = -v[:, 1], v[:, 0]
    back = c < -1 + 1e-9  # tangent along -z: half turn about x
    scale = np.where(back, 0.0, 1.0 / np.where(back, 1.0, 1.0 + c))
    rot = np.eye(3) + vx + (vx @ vx) * scale[:, None, None]
    rot[back] = np.diag([1.0, -1.0, -1.0])
    return rot
