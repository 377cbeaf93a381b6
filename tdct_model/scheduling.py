"""Stiffness scheduling policy for an estimated payload: which depth, when to re-plan, how fast.

Pure functions and small state holders (no ROS) for the stiffness scheduler node:

* :func:`payload_depth`: for the measured tensions and an (estimated) tip mass, the depth
  that lifts it highest (Eq. 44, Fig. 13) or, with a target compliance, the shallowest depth
  whose major tip compliance under that load meets it (Fig. 11); clamped to [d_min, d_max].
* :class:`Hysteresis`: re-plan only when the inputs moved by more than their bands, and
  take a new goal only when it differs from the current one by more than ``depth_band``, so
  estimate noise does not make the axis chatter.
* :func:`slew`: move a setpoint towards its goal at a bounded speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .forward_model import TDCTModel
from .paper_analyses import AnalysisError, optimal_depth, tip_weight
from .stiffness import depth_for_compliance

__all__ = ["DepthPlan", "Hysteresis", "payload_depth", "slew"]


@dataclass(frozen=True)
class DepthPlan:
    """A planned depth (m) and why; ``ok`` false: keep the previous goal (``reason`` says)."""

    depth: float
    ok: bool
    reason: str
    tip_mass: float
    y_tip: float = math.nan  # m, model's tip height at ``depth`` (lift mode)
    major_compliance: float = math.nan  # m/N (compliance mode)


def payload_depth(model: TDCTModel, tensions: ArrayLike, tip_mass: float, *,
                  d_min: float = 0.0, d_max: float | None = None,
                  target_compliance: float | None = None) -> DepthPlan:
    """The depth for ``tip_mass`` at ``tensions`` (never raises for bad input: ``ok`` false)."""
    L = model.max_depth
    d_max = L if d_max is None else float(d_max)
    if not (0.0 <= d_min <= d_max <= L):
        return DepthPlan(math.nan, False, f"need 0 <= d_min <= d_max <= L, got {d_min}, "
                         f"{d_max}", tip_mass)
    try:
        force = tip_weight(tip_mass)
        tau = np.asarray(tensions, dtype=float)
        model.check_inputs(tau, 0.0)
        if target_compliance is not None:
            out = depth_for_compliance(model, tau, float(target_compliance), tip_force=force,
                                       d_min=d_min, d_max=d_max)
            return DepthPlan(out.depth, True, out.message if not out.reachable else
                             f"shallowest depth with compliance <= {target_compliance:g} m/N",
                             float(tip_mass), major_compliance=out.major)
        opt = optimal_depth(model, tau, float(tip_mass))
    except (ValueError, AnalysisError, RuntimeError) as exc:
        return DepthPlan(math.nan, False, f"plan failed: {' '.join(str(exc).split())}",
                         float(tip_mass) if math.isfinite(tip_mass) else math.nan)
    depth = float(np.clip(opt.depth, d_min, d_max))
    why = "depth lifting the payload highest (Eq. 44)"
    y = opt.y_tip
    if depth != opt.depth:
        res = model.solve(tau, depth, tip_force=force)
        y = float(res.tip_position[1]) if res.converged else math.nan
        why += f", clamped from {opt.depth:.4f} m to [{d_min:g}, {d_max:g}]"
    return DepthPlan(depth, True, why, float(tip_mass), y_tip=y)


@dataclass
class Hysteresis:
    """Bands below which a change of input or goal is treated as noise."""

    mass_band: float = 0.002  # kg
    tension_band: float = 0.2  # N
    depth_band: float = 0.001  # m
    _mass: float = math.nan
    _tensions: np.ndarray | None = None

    def needs_plan(self, tensions: ArrayLike, tip_mass: float) -> bool:
        """True when the inputs moved out of their bands since the last :meth:`planned`."""
        tau = np.asarray(tensions, dtype=float)
        if self._tensions is None or not math.isfinite(self._mass):
            return True
        if tau.shape != self._tensions.shape:
            return True
        return (abs(tip_mass - self._mass) > self.mass_band
                or float(np.max(np.abs(tau - self._tensions))) > self.tension_band)

    def planned(self, tensions: ArrayLike, tip_mass: float) -> None:
        self._tensions = np.asarray(tensions, dtype=float).copy()
        self._mass = float(tip_mass)

    def accept(self, goal: float | None, new: float) -> bool:
        """Take ``new`` as the goal? (yes when there is none or it moved beyond the band)"""
        return goal is None or abs(new - goal) > self.depth_band

    def reset(self) -> None:
        self._mass = math.nan
        self._tensions = None


def slew(setpoint: float, goal: float, max_speed: float, dt: float) -> float:
    """``setpoint`` moved towards ``goal`` by at most ``max_speed * dt``."""
    step = max(0.0, float(max_speed) * max(0.0, float(dt)))
    return float(setpoint + np.clip(goal - setpoint, -step, step))
