"""Feed-forward of a goal without a position: point the tip (a tip angle or a direction).

The robot bends in the plane of its net tendon pull ``b = beta * e`` (``e`` a unit vector
in the cross-section, see :mod:`tdct_model.inverse`): along that plane the tip's in-plane
angle ``atan2(t . e, t_z)`` is monotonic in ``beta`` and falls with insertion (the backbone
straightens the robot, Fig. 9c), so the wanted angle is a scalar root in ``beta`` at a
depth, and the depths that reach it are an interval ``[min_depth, d*]``. A tip angle
(theta_tip, Fig. 8a) is the plane ``e = +y``. A direction picks its own plane; gravity and a
known tip load bend the robot out of it, so the pull is then polished in both components
(bounded least squares on the exact tip Jacobian) until the tangent is the direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq, least_squares, minimize_scalar

from ..tip_compliance import compliance
from .goal import Inputs, TipGoal, Unreachable, angle_between

if TYPE_CHECKING:
    from .law import TipControlLaw

__all__ = ["BendingPlane", "plane_of", "solve_orientation"]

Array = NDArray[np.float64]
POLISH_TOL = 1e-5  # rad: a direction polished to this is reached
DEPTH_XTOL = 1e-4  # m: the stiffest / least-tension depth to this


@dataclass(frozen=True)
class BendingPlane:
    """The plane of the pull ``beta * e`` and the in-plane angle wanted in it; ``span`` is
    the largest ``|beta|`` along ``e`` inside the tension box ``[-1, 1]^2``."""

    e: Array
    target: float

    @property
    def span(self) -> float:
        return 1.0 / float(np.max(np.abs(self.e)))

    def angle(self, t: Array) -> float:
        """In-plane angle of a tip tangent ``t``."""
        return math.atan2(float(t[0] * self.e[0] + t[1] * self.e[1]), float(t[2]))


def plane_of(goal: TipGoal) -> BendingPlane:
    """The bending plane of a goal's orientation (angle: z-y; direction: its own)."""
    if goal.direction is None:
        assert goal.angle is not None
        return BendingPlane(np.array([0.0, 1.0]), float(goal.angle))
    d = goal.direction
    n = float(np.hypot(d[0], d[1]))
    if n < 1e-9:  # straight ahead (or straight back): any plane, the tilt is all there is
        return BendingPlane(np.array([0.0, 1.0]), 0.0 if d[2] > 0 else math.pi)
    return BendingPlane(np.array([d[0] / n, d[1] / n]), math.atan2(n, float(d[2])))


def _tensions(law: TipControlLaw, beta: Array) -> Array:
    return law.map.tensions(np.asarray(beta, dtype=float), 0.0)


def _angle_at(law: TipControlLaw, goal: TipGoal, plane: BendingPlane, beta: float,
              d: float) -> float:
    return plane.angle(law.predict(Inputs(_tensions(law, beta * plane.e), d), goal)
                       .tip_direction)


def _beta_for(law: TipControlLaw, goal: TipGoal, plane: BendingPlane, d: float
              ) -> float | None:
    """The pull along the plane that gives its angle at depth ``d`` (None: beyond reach)."""
    s = plane.span
    f_lo = _angle_at(law, goal, plane, -s, d) - plane.target
    f_hi = _angle_at(law, goal, plane, s, d) - plane.target
    if f_lo > 0 or f_hi < 0:
        return None
    if f_lo == 0:
        return -s
    if f_hi == 0:
        return s
    return float(brentq(lambda b: _angle_at(law, goal, plane, b, d) - plane.target, -s, s,
                        xtol=1e-9, rtol=1e-9))


def _refuse(law: TipControlLaw, goal: TipGoal, plane: BendingPlane, where: str) -> Unreachable:
    what = (f"tip angle {math.degrees(plane.target):.2f} deg" if goal.direction is None else
            f"a tip direction {math.degrees(plane.target):.2f} deg off the axis")
    return Unreachable(f"target outside the workspace: {what} needs more than tau_max "
                       f"{law.limits.max_tension:g} N {where}")


class _Reach:
    """The pull that points the model's tip as the goal asks at a depth, or None; for a
    direction, polished out of the plane (gravity), so a depth counts as reaching only if
    the polish succeeds there. Memoised per depth (the depth search asks again)."""

    def __init__(self, law: TipControlLaw, goal: TipGoal, plane: BendingPlane) -> None:
        self.law, self.goal, self.plane = law, goal, plane
        self._memo: dict[float, tuple[Array | None, float]] = {}

    def pull(self, d: float) -> Array | None:
        return self._solve(d)[0]

    def miss(self, d: float) -> float:
        """The polish's closest angle (rad) at ``d``; inf if the in-plane root failed."""
        return self._solve(d)[1]

    def _solve(self, d: float) -> tuple[Array | None, float]:
        d = float(d)
        if d not in self._memo:
            beta = _beta_for(self.law, self.goal, self.plane, d)
            if beta is None:
                self._memo[d] = (None, math.inf)
            elif self.goal.direction is None:
                self._memo[d] = (beta * self.plane.e, 0.0)
            else:
                pull, err = _polish(self.law, self.goal, beta * self.plane.e, d)
                self._memo[d] = (pull if err <= POLISH_TOL else None, err)
        return self._memo[d]


def _depth(law: TipControlLaw, goal: TipGoal, reach: _Reach, depth: float) -> float:
    """The depth of the goal's mode (fixed, free: kept if it reaches, stiffest, least-tension)."""
    lo, hi = law.limits.min_depth, law.limits.max_depth
    plane = reach.plane
    reaches = reach.pull(depth) is not None
    if goal.mode == "fixed" or (goal.mode == "free" and reaches):
        if not reaches:
            miss = reach.miss(depth)
            if math.isinf(miss):
                raise _refuse(law, goal, plane, f"at depth {depth * 1e3:.1f} mm")
            msg = (f"target outside the workspace: the closest tip direction at depth "
                   f"{depth * 1e3:.1f} mm is {math.degrees(miss):.2f} deg away (tau_max "
                   f"{law.limits.max_tension:g} N)")
            raise Unreachable(msg)
        return depth
    # the depths that reach it: insertion straightens the robot, so [lo, d*]
    if reach.pull(lo) is None:
        raise _refuse(law, goal, plane, "at every depth")
    if reach.pull(hi) is not None:
        d_star = hi
    else:
        a, b = lo, hi
        while b - a > 1e-4:
            mid = 0.5 * (a + b)
            a, b = (mid, b) if reach.pull(mid) is not None else (a, mid)
        d_star = a
    if goal.mode == "free":
        return min(depth, d_star)

    def score(d: float) -> float:
        """sum tau^2 or the major compliance eigenvalue at depth d (inf: not reached)."""
        pull = reach.pull(d)
        if pull is None:
            return math.inf
        tau = _tensions(law, pull)
        if goal.mode == "least-tension":
            return float(tau @ tau)
        fr = law.predict(Inputs(tau, d), goal)
        return float(compliance(law.model, result=fr).eigenvalues[-1])

    # a coarse scan, then a bounded Brent refinement between the best point's neighbours
    grid = np.linspace(lo, d_star, 7)
    scores = [score(float(d)) for d in grid]
    i = int(np.argmin(scores))
    a, b = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, len(grid) - 1)])
    if b - a <= DEPTH_XTOL:
        return float(grid[i])
    res = minimize_scalar(score, bounds=(a, b), method="bounded",
                          options={"xatol": DEPTH_XTOL})
    return float(res.x) if res.fun <= scores[i] else float(grid[i])


def _polish(law: TipControlLaw, goal: TipGoal, beta: Array, d: float) -> tuple[Array, float]:
    """Both pull components at depth ``d`` that bring the model's tip tangent closest to
    the goal's direction (bounded least squares from ``beta``), and that closest angle."""
    assert goal.direction is not None
    want = goal.direction

    def tangent(b: Array):
        return law.predict(Inputs(_tensions(law, b), d), goal)

    def fun(b: Array) -> Array:
        return tangent(b).tip_direction - want

    def jac(b: Array) -> Array:
        fr = tangent(b)
        sens = law.model.tip_sensitivities(fr, depth=False)
        dtau = law.map.jacobian(b, 0.0)[:, :2]
        raw = fr.rotations[-1][:, 2]
        nr = float(np.linalg.norm(raw))
        t = raw / nr
        return (np.eye(3) - np.outer(t, t)) @ (sens["dt_dtau"] @ dtau) / nr

    sol = least_squares(fun, np.clip(beta, -1.0, 1.0), jac=jac, bounds=([-1.0, -1.0],
                        [1.0, 1.0]), method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return np.asarray(sol.x, dtype=float), angle_between(tangent(sol.x).tip_direction, want)


def solve_orientation(law: TipControlLaw, goal: TipGoal, depth: float) -> Inputs:
    """Inputs that point the *model's* tip as ``goal`` asks (no position), starting the
    insertion search from ``depth`` (the depth of ``fixed``).

    Raises:
        Unreachable: no pull within tau_max reaches it at the depths allowed (why).
    """
    reach = _Reach(law, goal, plane_of(goal))
    d = _depth(law, goal, reach, depth)
    pull = reach.pull(d)
    assert pull is not None
    return Inputs(_tensions(law, pull), d)
