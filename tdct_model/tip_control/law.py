"""The tip controller's law: feed-forward from the inverse model, and one feedback
correction from a measured tip error.

Two feedback laws: ``jacobian`` (the error mapped through the model's exact tip Jacobian at
the commanded inputs, a damped least-norm step in the inverse's scaled unknowns) and
``resolve`` (the inverse re-solved at the target shifted by the accumulated error).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..forward_model import ForwardResult, TDCTModel
from ..inverse import InverseSolver, TendonMap
from .estimate import MeasuredTip, measure_tip
from .goal import ControlLimits, Inputs, TipGoal, Unreachable, angle_between, wrap
from .orientation import solve_orientation

__all__ = ["FEEDBACK_LAWS", "FeedbackLaw", "TipControlLaw"]

Array = NDArray[np.float64]
FeedbackLaw = Literal["jacobian", "resolve"]
FEEDBACK_LAWS = ("jacobian", "resolve")


class TipControlLaw:
    """Feed-forward and feedback of the tip controller for one robot model.

    Args:
        model: the controller's model (or what it was built from); in use it differs from
            the robot, which is why the feedback exists.
        limits: tension and depth bounds (rates are used by :func:`~.servo.slew`).
        feedback: ``jacobian`` or ``resolve`` (see the module docstring).
        gain: fraction of the measured error corrected per step (0, 1].
    """

    def __init__(self, model: TDCTModel, limits: ControlLimits, *,
                 feedback: FeedbackLaw = "jacobian", gain: float = 1.0) -> None:
        if feedback not in FEEDBACK_LAWS:
            msg = f"feedback must be one of {', '.join(FEEDBACK_LAWS)}, got {feedback!r}"
            raise ValueError(msg)
        if not (math.isfinite(gain) and 0 < gain <= 1):
            msg = f"gain must be in (0, 1], got {gain!r}"
            raise ValueError(msg)
        self.model = model
        self.L = model.length
        hi = min(limits.max_depth, model.max_depth)
        self.limits = replace(limits, max_depth=hi)
        if limits.min_depth > hi:
            msg = (f"min_depth {limits.min_depth!r} m is beyond the robot's insertion "
                   f"(max depth {model.max_depth!r} m)")
            raise ValueError(msg)
        self.feedback = feedback
        self.gain = float(gain)
        self.map = TendonMap(model.params, limits.max_tension)
        self.inverse = InverseSolver(model, max_tension=limits.max_tension,
                                     depth_range=(limits.min_depth, hi), tol=1e-6,
                                     angle_tol=1e-5)
        self._last: ForwardResult | None = None

    def warm_up(self, stop: Callable[[], bool] | None = None) -> None:
        """Run every path once (feed-forward, tip estimate, one correction) so that the
        first goal does not pay for compiling and caching (measured: 2 s on the first goal
        of a fresh node). ``stop``: asked before each path; True ends the warm-up there (a
        node shutting down does not wait for the rest)."""
        start = Inputs(np.zeros(self.map.n), self.limits.min_depth)
        d0 = self.limits.min_depth
        reach = self.predict(Inputs(self.map.tensions(np.array([0.0, 0.3]), 0.0), d0),
                             TipGoal(angle=0.0))
        for goal in (TipGoal(angle=0.2, mode="fixed", depth=d0),
                     TipGoal(direction=[0.1, 0.1, 1.0], mode="fixed", depth=d0),
                     TipGoal(position=reach.tip_position, mode="free")):
            if stop is not None and stop():
                break
            try:
                u = self.feed_forward(goal, start)
                fr = self.predict(u, goal)
                tip = measure_tip(fr.s, fr.positions, prior=fr)
                self.correct(goal, u, goal, tip)
            except Unreachable:  # limits too tight for this warm-up target: skip the path
                continue
        self._last = None
        self.inverse.reset()

    # ------------------------------------------------------------------ model
    def predict(self, u: Inputs, goal: TipGoal) -> ForwardResult:
        """The model's shape at ``u`` under the goal's known load (warm started).

        Raises:
            RuntimeError: the forward model did not converge.
        """
        fr = self.model.solve(u.tensions, u.depth, tip_force=goal.tip_force,
                              tip_moment=goal.tip_moment, guess=self._last)
        if not fr.converged:
            fr = self.model.solve(u.tensions, u.depth, tip_force=goal.tip_force,
                                  tip_moment=goal.tip_moment)
        if not fr.converged:
            msg = f"model did not converge at the command ({fr.message})"
            raise RuntimeError(msg)
        self._last = fr
        return fr

    def errors(self, goal: TipGoal, tip: MeasuredTip) -> tuple[float, float]:
        """(|position error| m, orientation error rad); 0 for a component not asked for.
        The orientation error is |angle - target| for an angle, the angle between the
        measured and the wanted tangent for a direction."""
        pe = 0.0 if goal.position is None else float(np.linalg.norm(tip.position - goal.position))
        if goal.angle is not None:
            ae = abs(wrap(tip.angle - goal.angle))
        elif goal.direction is not None:
            ae = angle_between(tip.direction, goal.direction)
        else:
            ae = 0.0
        return pe, ae

    def within(self, goal: TipGoal, tip: MeasuredTip) -> bool:
        pe, ae = self.errors(goal, tip)
        return pe <= goal.position_tolerance and ae <= goal.angle_tolerance

    # ------------------------------------------------------------------ feed-forward
    def feed_forward(self, goal: TipGoal, current: Inputs) -> Inputs:
        """Inputs that put the *model's* tip at the goal.

        Raises:
            Unreachable: no inputs within the limits reach it (the message says why).
        """
        return self._solve(goal, goal, current)

    def _solve(self, goal: TipGoal, aim: TipGoal, current: Inputs) -> Inputs:
        """Inputs that put the model's tip at ``aim`` (the goal, or a shifted target) in the
        goal's mode."""
        lo, hi = self.limits.min_depth, self.limits.max_depth
        depth = goal.depth if goal.mode == "fixed" else min(max(current.depth, lo), hi)
        if goal.mode == "fixed" and not lo <= depth <= hi:
            msg = f"depth {depth!r} m is outside the depth limits [{lo!r}, {hi!r}] m"
            raise Unreachable(msg)
        if aim.position is None:
            return solve_orientation(self, aim, depth)
        kw = {"tip_angle": aim.angle, "direction": aim.direction, "mode": goal.mode,
              "depth": depth, "tip_force": goal.tip_force, "tip_moment": goal.tip_moment}
        try:
            res = self.inverse.solve(aim.position, **kw)
            if not res.converged:  # a warm start can lead it astray: once more, cold
                res = self.inverse.solve(aim.position, warm=False, **kw)
        except ValueError as exc:
            raise Unreachable(str(exc)) from exc
        if not res.converged:
            msg = res.message  # the inverse's reason says where it is outside
            if not msg.startswith("target outside the workspace"):
                msg = f"target outside the workspace: {msg}"
            raise Unreachable(msg)
        return Inputs(res.tensions, res.depth)

    # ------------------------------------------------------------------ feedback
    def correct(self, goal: TipGoal, command: Inputs, aim: TipGoal, tip: MeasuredTip
                ) -> tuple[Inputs, TipGoal]:
        """One feedback step from the measured ``tip`` (taken at ``command``).

        ``aim`` is the target the last solve used (the goal itself, or for ``resolve`` the
        goal shifted by the errors so far). Returns the new command and the new aim.

        Raises:
            Unreachable: (resolve) the corrected target is outside the workspace.
            RuntimeError: the model did not converge at the command.
        """
        g = self.gain
        if self.feedback == "resolve":
            pos = ang = dirn = None
            if goal.position is not None:
                pos = aim.position + g * (goal.position - tip.position)
            if goal.angle is not None:
                ang = aim.angle + g * wrap(goal.angle - tip.angle)
            if goal.direction is not None:
                dirn = aim.direction + g * (goal.direction - tip.direction)
            new_aim = replace(aim, position=pos, angle=ang, direction=dirn)
            return self._solve(goal, new_aim, command), new_aim
        return self._jacobian_step(goal, command, tip), aim

    def _jacobian_step(self, goal: TipGoal, u: Inputs, tip: MeasuredTip) -> Inputs:
        fr = self.predict(u, goal)
        free_depth = goal.mode != "fixed"
        sens = self.model.tip_sensitivities(fr, depth=free_depth)
        beta, c = self.map.from_tensions(u.tensions)
        dtau = self.map.jacobian(beta, c)  # n x 3: d tau / d (beta_x, beta_y, c / tau_max)
        L = self.L
        rows, err = [], []
        if goal.position is not None:
            dp = sens["dp_dtau"] @ dtau
            if free_depth:
                dp = np.column_stack([dp, sens["dp_dd"] * L])
            rows.append(dp)
            err.append(goal.position - tip.position)
        if goal.oriented:
            t = fr.tip_direction
            raw = fr.rotations[-1][:, 2]
            nr = float(np.linalg.norm(raw))
            proj = (np.eye(3) - np.outer(t, t)) / nr
            dt = proj @ (sens["dt_dtau"] @ dtau)
            if free_depth:
                dt = np.column_stack([dt, proj @ sens["dt_dd"] * L])
            if goal.angle is not None:
                den = t[1] ** 2 + t[2] ** 2
                rows.append(L * ((t[2] * dt[1] - t[1] * dt[2]) / den)[None, :])
                err.append(np.array([L * wrap(goal.angle - tip.angle)]))
            else:
                assert goal.direction is not None
                rows.append(L * dt)
                err.append(L * (goal.direction - tip.direction))
        J = np.vstack(rows)
        e = np.concatenate(err)
        # unknowns: beta_x, beta_y, c/tau_max (only if the goal needs the preload: position
        # plus an orientation, or already in use), depth/L
        x = np.array([beta[0], beta[1], c / self.map.tau_max, u.depth / L])
        lo = np.array([-1.0, -1.0, 0.0, self.limits.min_depth / L])
        hi = np.array([1.0, 1.0, 0.999, self.limits.max_depth / L])
        cols = [0, 1]
        if (goal.position is not None and goal.oriented) or c > 0:
            cols.append(2)
        if free_depth:
            cols.append(3)
        jcols = [0, 1, 2, 3] if free_depth else [0, 1, 2]
        Jf = J[:, [jcols.index(k) for k in cols]]
        free = np.ones(len(cols), bool)
        dx = np.zeros(4)
        for _ in range(len(cols)):  # active set: drop unknowns pushed through their bounds
            A = Jf[:, free]
            lam = 1e-6 * float(np.trace(A @ A.T)) + 1e-18
            step = A.T @ np.linalg.solve(A @ A.T + lam * np.eye(A.shape[0]), self.gain * e)
            dx[:] = 0.0
            dx[np.asarray(cols)[free]] = step
            xn = x + dx
            out = [i for i, k in enumerate(cols) if free[i] and (xn[k] < lo[k] - 1e-12
                                                                  or xn[k] > hi[k] + 1e-12)]
            if not out:
                break
            for i in out:
                free[i] = False
            if not free.any():
                break
        xn = np.clip(x + dx, lo, hi)
        tau = self.map.tensions(xn[:2], xn[2] * self.map.tau_max)
        return Inputs(tau, float(xn[3] * L) if free_depth else u.depth)
