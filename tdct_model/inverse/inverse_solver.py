"""The inverse solver: validation, one method per mode (``METHODS``), warm starts."""

from __future__ import annotations

import time

from numpy.typing import ArrayLike

from ..forward_model import TDCTModel
from ..params import RobotParams
from . import fixed, free, least_tension, stiffest
from .base import InverseBase, Stats
from .result import InverseResult

__all__ = ["METHODS", "InverseSolver", "solve_inverse"]

# mode -> solve(solver, spec, depth, start, stats) -> best evaluation or None
METHODS = {
    "fixed": fixed.solve,
    "free": free.solve,
    "stiffest": stiffest.solve,
    "least-tension": least_tension.solve,
}


class InverseSolver(InverseBase):
    """Inverse kinematics of one robot with warm starts from the previous solution.

    >>> inv = InverseSolver(TDCTModel(load_params()))
    >>> res = inv.solve([0.0, 0.03, 0.15], mode="free")
    >>> res.converged, res.tensions, res.depth

    Constructor arguments: see :class:`InverseBase`.
    """

    def solve(self, target: ArrayLike, *, direction: ArrayLike | None = None,
              tip_angle: float | None = None, mode: str = "free", depth: float | None = None,
              tip_force: ArrayLike | None = None, tip_moment: ArrayLike | None = None,
              warm: bool = True) -> InverseResult:
        """Tensions and depth that put the tip at ``target`` (m, frame ``tdct_base``).

        Args:
            direction: optional target unit tangent at the tip.
            tip_angle: optional target theta_tip (rad, Fig. 8a: tangent angle in the z-y
                plane, +y positive). Not together with ``direction``.
            mode: ``fixed`` (``depth`` required), ``free``, ``stiffest``, ``least-tension``.
                For the other modes ``depth`` is only the starting guess.
            tip_force / tip_moment: wrench on the tip, world frame.
            warm: start from the previous solution of this solver, if any.

        Raises:
            ValueError: bad input (names the field and value).
        """
        t0 = time.perf_counter()
        spec, mode, depth = self.check(target, direction, tip_angle, mode, depth, tip_force,
                                       tip_moment)
        st = Stats()
        start = self.last if (warm and self.last is not None) else None
        ev = METHODS[mode](self, spec, depth, start, st)
        res = self.finish(ev, spec, mode, st, t0)
        if res.converged or self.last is None:
            self.last = res
        return res


def solve_inverse(model: TDCTModel | RobotParams, target: ArrayLike, *,
                  direction: ArrayLike | None = None, tip_angle: float | None = None,
                  mode: str = "free", depth: float | None = None,
                  tip_force: ArrayLike | None = None, tip_moment: ArrayLike | None = None,
                  max_tension: float | None = None,
                  depth_range: tuple[float, float] | None = None, preload: bool = True,
                  tol: float = 1e-9) -> InverseResult:
    """Stateless inverse solve (cold start); see :meth:`InverseSolver.solve`."""
    inv = InverseSolver(model, max_tension=max_tension, depth_range=depth_range,
                        preload=preload, tol=tol)
    return inv.solve(target, direction=direction, tip_angle=tip_angle, mode=mode, depth=depth,
                     tip_force=tip_force, tip_moment=tip_moment, warm=False)
