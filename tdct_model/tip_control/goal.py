"""What a tip goal asks for and what the controller may command: the data of the tip
controller, validated at construction so that a bad goal never reaches a solve."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..inverse import MODES

__all__ = ["POSE_ORIENTATIONS", "ControlLimits", "Inputs", "TipGoal", "Unreachable",
           "angle_between", "pose_goal", "wrap"]

Array = NDArray[np.float64]


class Unreachable(ValueError):
    """The target is outside the workspace within the limits; the message says why."""


def wrap(a: float) -> float:
    """``a`` wrapped into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def angle_between(a: Array, b: Array) -> float:
    """Angle between two unit vectors (rad), accurate near 0 (unlike acos of the dot)."""
    return 2.0 * math.asin(min(1.0, float(np.linalg.norm(a - b)) / 2.0))


@dataclass(frozen=True)
class Inputs:
    """Actuation: tendon tensions (N, index i = tendon i+1) and insertion depth (m)."""

    tensions: Array
    depth: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "tensions", np.asarray(self.tensions, dtype=float).copy())
        object.__setattr__(self, "depth", float(self.depth))


@dataclass(frozen=True, kw_only=True)
class ControlLimits:
    """What the controller may command: tensions in [0, max_tension] N, depth in
    [min_depth, max_depth] m, changing at most ``tension_rate`` N/s and ``depth_rate`` m/s.

    Raises:
        ValueError: a limit that is not finite or out of order (named).
    """

    max_tension: float = 9.5
    min_depth: float = 0.0
    max_depth: float = 0.16
    tension_rate: float = 20.0
    depth_rate: float = 0.005

    def __post_init__(self) -> None:
        for name in ("max_tension", "tension_rate", "depth_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                msg = f"{name} must be finite and > 0, got {v!r}"
                raise ValueError(msg)
        lo, hi = self.min_depth, self.max_depth
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
            msg = f"min_depth/max_depth must satisfy 0 <= min <= max, got {lo!r}, {hi!r}"
            raise ValueError(msg)


def _vector(name: str, value: object) -> Array:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.size != 3 or not np.all(np.isfinite(v)):
        msg = f"{name} must be 3 finite numbers, got {value!r}"
        raise ValueError(msg)
    return v


@dataclass(frozen=True, kw_only=True)
class TipGoal:
    """A target tip pose: ``position`` (m, 3) and/or an orientation, given either as
    ``angle`` (theta_tip, rad: the tangent's angle in the z-y plane, Fig. 8a) or as
    ``direction`` (the unit tip tangent in ``tdct_base``, any bending plane; normalised here).

    ``mode`` resolves the insertion redundancy as the inverse does (``fixed`` uses
    ``depth``); ``tip_force``/``tip_moment`` is the load the model is told about.
    ``angle_tolerance`` bounds the angle error, or for a direction the angle between the
    measured and the wanted tangent.

    Raises:
        ValueError: no target, angle and direction together, NaN, a zero direction, a bad
            mode or depth (named).
    """

    position: Array | None = None
    angle: float | None = None
    direction: Array | None = None
    mode: str = "free"
    depth: float | None = None
    position_tolerance: float = 5e-4
    angle_tolerance: float = math.radians(0.2)
    tip_force: Array = field(default_factory=lambda: np.zeros(3))
    tip_moment: Array = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if self.position is None and self.angle is None and self.direction is None:
            msg = ("a goal needs a target position, a target orientation (angle or "
                   "direction) or both")
            raise ValueError(msg)
        self._check_targets()
        if self.mode not in MODES:
            msg = f"mode must be one of {', '.join(MODES)}, got {self.mode!r}"
            raise ValueError(msg)
        if self.mode == "fixed":
            if self.depth is None or not math.isfinite(float(self.depth)):
                msg = f"mode 'fixed' needs a finite depth (m), got {self.depth!r}"
                raise ValueError(msg)
            object.__setattr__(self, "depth", float(self.depth))
        for name in ("position_tolerance", "angle_tolerance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                msg = f"{name} must be finite and > 0, got {v!r}"
                raise ValueError(msg)
        for name in ("tip_force", "tip_moment"):
            object.__setattr__(self, name, _vector(name, getattr(self, name)))

    def _check_targets(self) -> None:
        """Validate and normalise the position, angle and direction."""
        if self.angle is not None and self.direction is not None:
            msg = "give a target tip angle or a target direction, not both"
            raise ValueError(msg)
        if self.position is not None:
            object.__setattr__(self, "position", _vector("position (m)", self.position))
        if self.angle is not None:
            a = float(self.angle)
            if not (math.isfinite(a) and abs(a) < math.pi):
                msg = f"angle must be finite, |angle| < pi rad, got {self.angle!r}"
                raise ValueError(msg)
            object.__setattr__(self, "angle", a)
        if self.direction is not None:
            d = _vector("direction", self.direction)
            big = float(np.max(np.abs(d)))
            if not big > 0.0:
                msg = f"direction must be a nonzero vector, got {self.direction!r}"
                raise ValueError(msg)
            d = d / big  # first: the norm of a huge vector overflows
            object.__setattr__(self, "direction", d / float(np.linalg.norm(d)))

    @property
    def oriented(self) -> bool:
        """True if the goal asks for an orientation (angle or direction)."""
        return self.angle is not None or self.direction is not None


POSE_ORIENTATIONS = ("angle", "direction")


def pose_goal(position: Array, quaternion: Array, mode: str, depth: float,
              tolerances: dict[str, float], *, orientation: str = "angle") -> TipGoal:
    """A target pose (position m, quaternion x, y, z, w in ``tdct_base``) -> TipGoal.

    The tip tangent is R e3 of the quaternion (scipy's Rotation). ``orientation`` "angle":
    the position and the tangent as theta_tip; "direction": the tangent as the target
    direction and no position (pointing: a position and a direction are 5 constraints on 4
    inputs). An all-zero quaternion asks for the position only. ``tolerances`` gives
    ``position_tolerance`` and ``angle_tolerance``.

    Raises:
        ValueError: a NaN quaternion, an unknown orientation, a goal TipGoal refuses.
    """
    from scipy.spatial.transform import Rotation  # noqa: PLC0415 - only streamed targets

    if orientation not in POSE_ORIENTATIONS:
        msg = f"orientation must be one of {', '.join(POSE_ORIENTATIONS)}, got {orientation!r}"
        raise ValueError(msg)
    quat = np.asarray(quaternion, dtype=float).reshape(-1)
    if quat.size != 4 or not np.all(np.isfinite(quat)):
        msg = f"tip/target orientation must be finite, got {quat.tolist()}"
        raise ValueError(msg)
    angle = direction = None
    if np.any(quat != 0.0):
        t = Rotation.from_quat(quat).apply([0.0, 0.0, 1.0])
        if orientation == "direction":
            direction = t
        else:
            angle = math.atan2(t[1], t[2])
    target = None if direction is not None else np.asarray(position, dtype=float)
    return TipGoal(position=target, angle=angle, direction=direction, mode=mode,
                   depth=depth if mode == "fixed" else None,
                   position_tolerance=tolerances["position_tolerance"],
                   angle_tolerance=tolerances["angle_tolerance"])
