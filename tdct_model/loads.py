"""A payload at the tip and its weight, along the robot's gravity vector (one home).

The rig is horizontal and the weight pulls along the robot's ``gravity`` (``params.gravity``,
m/s^2, default ``(0, -9.81, 0)``): the experiments command ``weight(m, g)``, and the mass of a
measured or estimated tip force is its component along gravity over ``|g|``
(:func:`mass_from_force`), as :class:`tdct_model.load_estimate.LoadEstimate` reports it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["mass_from_force", "weight"]


def _gravity(gravity: ArrayLike) -> NDArray[np.float64]:
    g = np.asarray(gravity, dtype=float).reshape(-1)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        msg = f"gravity must be 3 finite numbers (m/s^2), got {gravity!r}"
        raise ValueError(msg)
    return g


def weight(mass: float, gravity: ArrayLike) -> NDArray[np.float64]:
    """The force (N) of ``mass`` (kg) under ``gravity`` (m/s^2): ``m g``.

    Raises:
        ValueError: a mass that is not finite and >= 0, or a malformed gravity vector.
    """
    m = float(mass)
    if not (math.isfinite(m) and m >= 0):
        msg = f"mass must be a finite mass >= 0 kg, got {mass!r}"
        raise ValueError(msg)
    return m * _gravity(gravity)


def mass_from_force(force: ArrayLike, gravity: ArrayLike) -> float:
    """The mass (kg) whose weight the component of ``force`` (N) along gravity is:
    ``f . g / |g|^2`` (negative for a force against gravity; nan for zero gravity).

    Raises:
        ValueError: a malformed force or gravity vector.
    """
    g = _gravity(gravity)
    f = np.asarray(force, dtype=float).reshape(-1)
    if f.shape != (3,):
        msg = f"force must be 3 numbers (N), got {force!r}"
        raise ValueError(msg)
    gn2 = float(g @ g)
    return float(f @ g / gn2) if gn2 > 0 else math.nan
