"""Inverse solves: which tensions and which insertion depth put the tip at a target pose.

Unknowns (scaled, box-bounded; see ``docs/inverse.md``)::

    x = (beta_x, beta_y, c / tau_max, d / L)

* ``b = (tau_max - c) * k(beta) * beta`` is the net pull vector ``sum_i tau_i u_i`` in the
  cross-section (``u_i = (cos a_i, sin a_i)``), i.e. the net bending direction and magnitude.
  It is realised by the two adjacent tendons whose sector contains it (least total tension;
  antagonistic tendons are never used for bending). For the 4-tendon layout ``k = 1`` and
  ``beta`` in [-1, 1]^2 is exactly the tension box: ``tau_4 - tau_2 = b_x``, ``tau_1 - tau_3
  = b_y``.
* ``c >= 0`` is a common preload added to every tendon. It leaves the net bending unchanged
  and only shortens the body (the model's silicone is extensible: 5 N on all four tendons
  shortens the robot by ~12 mm). It is the third tendon degree of freedom, needed to reach
  a 3-D point at a given depth; otherwise it is avoided (modes below).
* ``d`` the insertion depth, within ``[d_min, d_max]``.

Then every tension lies in [0, tau_max] by construction, for any x in the box.

Modes:

* ``fixed``: d given; unknowns (b, c). A position target is a square problem.
* ``free``: depth is a variable; the pair rule without preload (unknowns b, d; square for
  a position target). The preload is added only if the target cannot be reached without
  it (e.g. a position plus a tip angle, or a direction).
* ``least-tension`` / ``stiffest``: among all (b, c, d) that reach the target (a one-
  parameter family for a position target, parameterised by d), the one with the least
  ``sum tau^2`` / the smallest major compliance semi-axis: a coarse depth scan of fixed-mode
  solves, bisection of the feasibility boundaries and a bounded Brent refinement.

The solver is a bounded (projected, active-set) Levenberg-Marquardt on the scaled unknowns
with the exact tension Jacobians of the forward model (``tip_sensitivities``) and its depth
derivative. :class:`InverseSolver` keeps the last solution to warm start from;
:func:`solve_inverse` is the stateless call.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .compliance import ellipsoid
from .jsonout import dump_json
from .params import RobotParams
from .solver import ForwardResult, TDCTModel

__all__ = [
    "MODES",
    "InverseResult",
    "InverseSolver",
    "TendonMap",
    "add_inverse_parser",
    "run_inverse",
    "solve_inverse",
]

Array = NDArray[np.float64]
MODES = ("fixed", "free", "stiffest", "least-tension")
_TABLES: dict[tuple, tuple[Array, Array, Array]] = {}
_IBX, _IBY, _IC, _ID = range(4)


# =========================================================================== tendon map
class TendonMap:
    """Tensions from (bending 2-vector, preload) and back; the redundancy rule.

    ``tensions(beta, c)``: ``b = (tau_max - c) k(beta) beta`` realised by the adjacent tendon
    pair whose sector contains it, plus ``c`` on every tendon. Requires tendons that
    positively span the cross-section (every angular gap < 180 deg). The preload needs a
    balanced layout (``sum u_i = 0``); otherwise it is disabled.
    """

    def __init__(self, params: RobotParams, max_tension: float) -> None:
        a = np.mod(np.asarray(params.tendon_angles, dtype=float), 2 * math.pi)
        self.n = a.size
        if self.n < 3:
            msg = f"inverse needs at least 3 tendons to bend in every direction, got {self.n}"
            raise ValueError(msg)
        order = np.argsort(a)
        gaps = np.diff(np.concatenate([a[order], [a[order[0]] + 2 * math.pi]]))
        if gaps.max() >= math.pi - 1e-9:
            msg = ("inverse needs tendons that positively span the cross-section (every "
                   f"angular gap < 180 deg); largest gap {math.degrees(gaps.max()):.1f} deg")
            raise ValueError(msg)
        self.order = order
        self.sorted_angles = a[order]
        self.u = np.column_stack([np.cos(a), np.sin(a)])
        self.tau_max = float(max_tension)
        self.preload_ok = bool(np.linalg.norm(self.u.sum(axis=0)) < 1e-9)
        # per sector k (between sorted tendons k and k+1): 2x2 inverse
        self._sector_inv = []
        for k in range(self.n):
            i, j = order[k], order[(k + 1) % self.n]
            m = np.column_stack([self.u[i], self.u[j]])
            self._sector_inv.append((i, j, np.linalg.inv(m)))

    def sector(self, b: Array) -> Array:
        """Least-total-tension non-negative tensions with ``sum tau_i u_i = b``."""
        tau = np.zeros(self.n)
        if b[0] == 0.0 and b[1] == 0.0:
            return tau
        phi = math.atan2(b[1], b[0]) % (2 * math.pi)
        k = int(np.searchsorted(self.sorted_angles, phi, side="right")) - 1
        i, j, inv = self._sector_inv[k % self.n]
        t = inv @ b
        tau[i] = max(t[0], 0.0)
        tau[j] = max(t[1], 0.0)
        return tau

    def _k(self, beta: Array) -> float:
        inf = max(abs(beta[0]), abs(beta[1]))
        if inf == 0.0:
            return 1.0
        g = float(self.sector(beta).max())
        return inf / g

    def tensions(self, beta: Array, c: float) -> Array:
        s = self.tau_max - c
        b = s * self._k(beta) * np.asarray(beta, dtype=float)
        return self.sector(b) + c

    def bending(self, beta: Array, c: float) -> Array:
        return (self.tau_max - c) * self._k(beta) * np.asarray(beta, dtype=float)

    def jacobian(self, beta: Array, c: float, h: float = 1e-7) -> Array:
        """d tensions / d (beta_x, beta_y, c/tau_max), n x 3, by central differences.

        The map is piecewise linear, so this is exact inside a sector; on a sector edge
        (e.g. beta_x = 0) it is the mean of the two one-sided derivatives, which keeps the
        bending part and drops the (one-sided) change of total tension.
        """
        J = np.empty((self.n, 3))
        for k in range(2):
            e = np.zeros(2)
            e[k] = h
            J[:, k] = (self.tensions(beta + e, c) - self.tensions(beta - e, c)) / (2 * h)
        hc = h * self.tau_max
        J[:, 2] = (self.tensions(beta, c + hc) - self.tensions(beta, c - hc)) / (2 * h)
        return J

    def from_tensions(self, tau: ArrayLike) -> tuple[Array, float]:
        """(beta, c) reproducing ``tau`` under the rule (its rule-abiding part otherwise)."""
        tau = np.asarray(tau, dtype=float)
        b = self.u.T @ tau
        c = float(max(0.0, min(tau - self.sector(b)))) if self.preload_ok else 0.0
        c = min(c, self.tau_max)
        s = self.tau_max - c
        if s <= 0.0:
            return np.zeros(2), c
        beta = b / (s * self._k(b))
        return np.clip(beta, -1.0, 1.0), c


# =========================================================================== result
@dataclass(frozen=True)
class InverseResult:
    """An inverse solve: inputs found, tip pose achieved, errors. SI units.

    ``converged`` means the target is met within tolerance with every bound respected.
    Otherwise the inputs give the closest pose found and ``message`` says why (``needs
    tension 14.2 N on tendon 1 > tau_max 10 N``, ``target outside the workspace (closest
    3.1 mm away)``).
    """

    converged: bool
    message: str
    mode: str
    tensions: Array
    depth: float
    preload: float
    bending: Array
    tip_position: Array
    tip_direction: Array
    tip_angle: float
    target: Array
    position_error: float
    direction_error: float | None
    angle_error: float | None
    iterations: int
    forward_solves: int
    solve_time: float
    compliance_major: float | None = None
    forward: ForwardResult | None = field(default=None, repr=False)
    x: Array = field(default=None, repr=False)  # type: ignore[assignment]
    state: Any = field(default=None, repr=False, compare=False)  # last evaluation (warm start)

    def to_dict(self) -> dict[str, Any]:
        return {
            "converged": self.converged,
            "message": self.message,
            "mode": self.mode,
            "tensions": self.tensions.tolist(),
            "depth": self.depth,
            "preload": self.preload,
            "bending": self.bending.tolist(),
            "tip_position": self.tip_position.tolist(),
            "tip_direction": self.tip_direction.tolist(),
            "tip_angle": self.tip_angle,
            "target": self.target.tolist(),
            "position_error": self.position_error,
            "direction_error": self.direction_error,
            "angle_error": self.angle_error,
            "compliance_major": self.compliance_major,
            "iterations": self.iterations,
            "forward_solves": self.forward_solves,
            "solve_time": self.solve_time,
        }


@dataclass
class _Spec:
    target: Array
    direction: Array | None
    tip_angle: float | None
    tip_force: Array
    tip_moment: Array
    depth_lo: float
    depth_hi: float
    tol: float
    angle_tol: float

    @property
    def n_eq(self) -> int:
        return 3 + (2 if self.direction is not None else 0) + (1 if self.tip_angle is not None
                                                                 else 0)


@dataclass
class _Eval:
    x: Array
    fr: ForwardResult
    tau: Array
    r: Array
    cost: float
    pos_err: float
    dir_err: float
    ang_err: float
    # d(tip position)/dX and d(unit tip tangent)/dX, 3 x 4 each (depth column NaN if unknown)
    dp: Array | None = None
    dt: Array | None = None
    # derivatives of a nearby earlier iterate (a warm start's first step uses them)
    dp_old: Array | None = None
    dt_old: Array | None = None


class _Stats:
    def __init__(self) -> None:
        self.solves = 0
        self.iterations = 0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _vec3(name: str, value: ArrayLike | None, *, unit: bool = False) -> Array | None:
    if value is None:
        return None
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        msg = f"{name} must be 3 numbers, got {value!r}"
        raise ValueError(msg) from None
    if v.size != 3:
        msg = f"{name} must have 3 entries, got {v.size}"
        raise ValueError(msg)
    if not np.all(np.isfinite(v)):
        msg = f"{name} must be finite, got {v.tolist()!r}"
        raise ValueError(msg)
    if unit:
        n = float(np.linalg.norm(v))
        if n < 1e-12:
            msg = f"{name} must be a non-zero vector, got {v.tolist()!r}"
            raise ValueError(msg)
        v = v / n
    return v


# =========================================================================== solver
class InverseSolver:
    """Inverse kinematics of one robot with warm starts from the previous solution.

    >>> inv = InverseSolver(TDCTModel(load_params()))
    >>> res = inv.solve([0.0, 0.03, 0.15], mode="free")
    >>> res.converged, res.tensions, res.depth

    Args:
        model: the forward model (or its :class:`RobotParams`).
        max_tension: tau_max, N (default ``params.max_tension``).
        depth_range: (d_min, d_max), m, within [0, L] (default the whole robot).
        preload: allow the common preload c (the third tendon DoF); False = pure pair rule.
        tol: position tolerance, m (direction: ``tol / L`` rad unless ``angle_tol``).
        max_iter: Levenberg-Marquardt iterations per attempt.
    """

    def __init__(self, model: TDCTModel | RobotParams, *, max_tension: float | None = None,
                 depth_range: tuple[float, float] | None = None, preload: bool = True,
                 tol: float = 1e-9, angle_tol: float | None = None, max_iter: int = 60) -> None:
        self.model = model if isinstance(model, TDCTModel) else TDCTModel(model)
        p = self.model.params
        self.L = self.model.length
        tm = p.max_tension if max_tension is None else float(max_tension)
        if not (math.isfinite(tm) and tm > 0):
            msg = f"max_tension must be > 0 N, got {max_tension!r}"
            raise ValueError(msg)
        self.max_tension = tm
        self.map = TendonMap(p, tm)
        self.preload = bool(preload) and self.map.preload_ok
        lo, hi = (0.0, self.L) if depth_range is None else (float(depth_range[0]),
                                                            float(depth_range[1]))
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi <= self.L):
            msg = (f"depth_range must satisfy 0 <= d_min <= d_max <= L = {self.L!r} m, got "
                   f"{depth_range!r}")
            raise ValueError(msg)
        self.depth_range = (lo, hi)
        if not (math.isfinite(tol) and tol > 0):
            msg = f"tol must be > 0, got {tol!r}"
            raise ValueError(msg)
        self.tol = float(tol)
        self.angle_tol = float(angle_tol) if angle_tol is not None else self.tol / self.L
        self.max_iter = int(max_iter)
        self.max_step = 0.5
        self.last: InverseResult | None = None

    def reset(self) -> None:
        """Forget the previous solution (the next solve is cold)."""
        self.last = None

    # ------------------------------------------------------------------ public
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
        spec, mode, depth = self._check(target, direction, tip_angle, mode, depth, tip_force,
                                        tip_moment)
        st = _Stats()
        start = self.last if (warm and self.last is not None) else None
        if mode == "fixed":
            res = self._solve_fixed(spec, depth, start, st)
        elif mode == "free":
            res = self._solve_free(spec, depth, start, st)
        else:
            res = self._solve_family(spec, mode, depth, start, st)
        res = self._finish(res, spec, mode, st, t0)
        if res.converged or self.last is None:
            self.last = res
        return res

    # ------------------------------------------------------------------ validation
    def _check(self, target, direction, tip_angle, mode, depth, tip_force, tip_moment):
        if mode not in MODES:
            msg = f"mode must be one of {', '.join(MODES)}, got {mode!r}"
            raise ValueError(msg)
        tgt = _vec3("target", target)
        assert tgt is not None
        if tgt is None:  # pragma: no cover
            raise ValueError("target is required")
        dvec = _vec3("direction", direction, unit=True)
        ang = None
        if tip_angle is not None:
            if dvec is not None:
                msg = "give either a target direction or a tip angle, not both"
                raise ValueError(msg)
            try:
                ang = float(tip_angle)
            except (TypeError, ValueError):
                msg = f"tip_angle must be a number (rad), got {tip_angle!r}"
                raise ValueError(msg) from None
            if not math.isfinite(ang):
                msg = f"tip_angle must be finite, got {tip_angle!r}"
                raise ValueError(msg)
        lo, hi = self.depth_range
        if depth is not None:
            try:
                depth = float(depth)
            except (TypeError, ValueError):
                msg = f"depth must be a number (m), got {depth!r}"
                raise ValueError(msg) from None
            if not (math.isfinite(depth) and lo <= depth <= hi):
                msg = f"depth must be in [d_min, d_max] = [{lo!r}, {hi!r}] m, got {depth!r}"
                raise ValueError(msg)
        elif mode == "fixed":
            msg = "mode 'fixed' needs a depth"
            raise ValueError(msg)
        f = _vec3("tip_force", tip_force)
        mt = _vec3("tip_moment", tip_moment)
        spec = _Spec(tgt, dvec, ang, np.zeros(3) if f is None else f,
                     np.zeros(3) if mt is None else mt, lo, hi, self.tol, self.angle_tol)
        return spec, mode, depth

    # ------------------------------------------------------------------ evaluation
    def _full_x(self, x: Array, mask: Array, base: Array) -> Array:
        out = base.copy()
        out[mask] = x
        return out

    def _evaluate(self, X: Array, spec: _Spec, guess: ForwardResult | None, st: _Stats,
                  tau_max: float | None = None) -> _Eval | None:
        tmap = self.map if tau_max is None else TendonMap(self.model.params, tau_max)
        c = X[_IC] * tmap.tau_max
        tau = tmap.tensions(X[:2], c)
        d = min(max(X[_ID] * self.L, 0.0), self.L)
        st.solves += 1
        fr = self.model.solve(tau, d, tip_force=spec.tip_force, tip_moment=spec.tip_moment,
                              guess=guess)
        if not fr.converged and guess is not None:
            st.solves += 1
            fr = self.model.solve(tau, d, tip_force=spec.tip_force, tip_moment=spec.tip_moment)
        if not fr.converged:
            return None
        return self._residual(X, fr, tau, spec)

    def _residual(self, X: Array, fr: ForwardResult, tau: Array, spec: _Spec) -> _Eval:
        L = self.L
        parts = [fr.tip_position - spec.target]
        pos_err = float(np.linalg.norm(parts[0]))
        dir_err = ang_err = 0.0
        if spec.direction is not None:
            t = fr.tip_direction
            parts.append(L * (t - spec.direction))
            dir_err = 2.0 * math.asin(min(1.0, float(np.linalg.norm(t - spec.direction)) / 2))
        if spec.tip_angle is not None:
            da = _wrap(fr.tip_angle - spec.tip_angle)
            parts.append(np.array([L * da]))
            ang_err = abs(da)
        r = np.concatenate(parts)
        return _Eval(X, fr, tau, r, 0.5 * float(r @ r), pos_err, dir_err, ang_err)

    def _derivs(self, ev: _Eval, need_depth: bool, tau_max: float | None) -> None:
        """Fill ev.dp, ev.dt: exact in tensions, depth by the model's FD (when needed)."""
        if ev.dp is not None and (not need_depth or not np.isnan(ev.dp[0, _ID])):
            return
        tmap = self.map if tau_max is None else TendonMap(self.model.params, tau_max)
        X = ev.x
        sens = _sensitivities(self.model, ev.fr, need_depth)
        dtau = tmap.jacobian(X[:2], X[_IC] * tmap.tau_max)  # n x 3
        L = self.L
        nan = np.full(3, np.nan)
        dp = np.column_stack([sens["dp_dtau"] @ dtau, sens.get("dp_dd", nan / L) * L])
        draw = np.column_stack([sens["dt_dtau"] @ dtau, sens.get("dt_dd", nan / L) * L])
        raw = ev.fr.rotations[-1][:, 2]
        nr = float(np.linalg.norm(raw))
        t = raw / nr
        ev.dp = dp
        ev.dt = (np.eye(3) - np.outer(t, t)) @ draw / nr

    def _jacobian(self, ev: _Eval, mask: Array, spec: _Spec,
                  tau_max: float | None = None) -> Array:
        """d residual / d X[mask]."""
        self._derivs(ev, bool(mask[_ID]), tau_max)
        assert ev.dp is not None and ev.dt is not None
        L = self.L
        cols = [ev.dp]
        if spec.direction is not None:
            cols.append(L * ev.dt)
        if spec.tip_angle is not None:
            t = ev.fr.tip_direction
            den = t[1] ** 2 + t[2] ** 2
            cols.append(L * ((t[2] * ev.dt[1] - t[1] * ev.dt[2]) / den)[None, :])
        return np.vstack(cols)[:, mask]

    def _met(self, ev: _Eval, spec: _Spec) -> bool:
        return (ev.pos_err <= spec.tol and ev.dir_err <= spec.angle_tol
                and ev.ang_err <= spec.angle_tol)

    # ------------------------------------------------------------------ LM core
    def _lm(self, X0: Array, mask: Array, spec: _Spec, st: _Stats, guess: ForwardResult | None,
            lo: Array, hi: Array, tau_max: float | None = None,
            max_iter: int | None = None, reuse: _Eval | None = None) -> tuple[_Eval | None, str]:
        """Bounded Levenberg-Marquardt over X[mask] in the box [lo, hi] (full-size arrays)."""
        max_iter = self.max_iter if max_iter is None else max_iter
        X0 = np.clip(X0, lo, hi)
        ev = None
        if reuse is not None and tau_max is None and np.array_equal(reuse.x, X0) and \
                np.array_equal(reuse.fr.tip_force, spec.tip_force) and \
                np.array_equal(reuse.fr.tip_moment, spec.tip_moment):
            # warm start at the previous solution: its shape and derivatives still hold
            ev = self._residual(X0, reuse.fr, reuse.tau, spec)
            ev.dp, ev.dt = reuse.dp, reuse.dt
            ev.dp_old = reuse.dp if reuse.dp is not None else reuse.dp_old
            ev.dt_old = reuse.dt if reuse.dt is not None else reuse.dt_old
        if ev is None:
            ev = self._evaluate(X0, spec, guess, st, tau_max)
        if ev is None:
            # the forward model failed at the start: fall back to the straight robot
            X0 = X0.copy()
            X0[:3] = 0.0
            ev = self._evaluate(X0, spec, None, st, tau_max)
            if ev is None:
                return None, "forward solve failed at the initial guess"
        lo_m, hi_m = lo[mask], hi[mask]
        mu = 1e-4
        stall = 0
        first = True
        broyden: Array | None = None
        for _ in range(max_iter):
            if self._met(ev, spec):
                return ev, "converged"
            stale = (first and ev.dp is None and ev.dp_old is not None
                     and (not mask[_ID] or not np.isnan(ev.dp_old[0, _ID])))
            first = False
            try:
                if broyden is not None:
                    J = broyden
                elif stale:
                    ev.dp, ev.dt = ev.dp_old, ev.dt_old
                    J = self._jacobian(ev, mask, spec, tau_max)
                    ev.dp = ev.dt = None
                else:
                    J = self._jacobian(ev, mask, spec, tau_max)
            except (RuntimeError, ValueError, np.linalg.LinAlgError):
                return ev, "sensitivities failed"
            st.iterations += 1
            x = ev.x[mask]
            g = J.T @ ev.r
            at_lo = (x <= lo_m + 1e-12) & (g > 0)
            at_hi = (x >= hi_m - 1e-12) & (g < 0)
            free = ~(at_lo | at_hi)
            if not free.any():
                if broyden is not None or stale:
                    broyden = None
                    continue
                return ev, "stalled at bounds"
            Jf = J[:, free]
            A = Jf.T @ Jf
            dA = np.diag(A).copy()
            dA = np.maximum(dA, 1e-12 * max(1e-30, dA.max()))
            accepted = False
            for _ in range(10):
                try:
                    step_f = np.linalg.solve(A + mu * np.diag(dA), -g[free])
                except np.linalg.LinAlgError:
                    mu *= 10.0
                    continue
                big = float(np.max(np.abs(step_f)))
                if big > self.max_step:  # trust region in the scaled unknowns
                    step_f *= self.max_step / big
                step = np.zeros_like(x)
                step[free] = step_f
                x_new = np.clip(x + step, lo_m, hi_m)
                actual = x_new - x
                if float(np.max(np.abs(actual))) < 1e-14:
                    break
                Xn = ev.x.copy()
                Xn[mask] = x_new
                ev_new = self._evaluate(Xn, spec, ev.fr, st, tau_max)
                if ev_new is not None and ev_new.cost < ev.cost:
                    Ja = J @ actual
                    pred = -(g @ actual + 0.5 * Ja @ Ja)
                    rho = (ev.cost - ev_new.cost) / pred if pred > 0 else 0.0
                    mu = max(mu * (0.1 if rho > 0.75 else 0.5 if rho > 0.25 else 2.0), 1e-12)
                    rel = (ev.cost - ev_new.cost) / max(ev.cost, 1e-300)
                    far = ev_new.pos_err > 1e3 * spec.tol
                    stall = stall + 1 if rel < (1e-3 if far else 1e-6) else 0
                    ev_new.dp_old = ev.dp if ev.dp is not None else ev.dp_old
                    ev_new.dt_old = ev.dt if ev.dt is not None else ev.dt_old
                    # an inexact (stale / Broyden) Jacobian that gave a fast decrease is
                    # updated by Broyden's rank-1 rule instead of a new exact one
                    if mask[_ID] and (broyden is not None or stale) and ev_new.cost <= ev.cost / 400.0:
                        broyden = J + np.outer(ev_new.r - ev.r - Ja, actual) / float(
                            actual @ actual)
                    else:
                        broyden = None
                    ev = ev_new
                    accepted = True
                    break
                if broyden is not None or stale:
                    break
                mu = max(mu * 10.0, 1e-3)
            if not accepted and (broyden is not None or stale):
                broyden = None
                continue
            if not accepted:
                return ev, "no descent (local minimum of the error)"
            if stall >= 3:
                return ev, "stalled (error no longer decreasing)"
        if self._met(ev, spec):
            return ev, "converged"
        return ev, f"no convergence in {max_iter} iterations"

    def _box(self, mask_vars: tuple[int, ...], depth: float | None, spec: _Spec,
             preload: bool) -> tuple[Array, Array, Array]:
        lo = np.array([-1.0, -1.0, 0.0, spec.depth_lo / self.L])
        hi = np.array([1.0, 1.0, 0.95 if preload else 0.0, spec.depth_hi / self.L])
        if depth is not None and _ID not in mask_vars:
            lo[_ID] = hi[_ID] = depth / self.L
        mask = np.zeros(4, dtype=bool)
        mask[list(mask_vars)] = True
        return mask, lo, hi

    def _table(self) -> tuple[Array, Array, Array]:
        """Seed table for cold starts: (X rows, tip positions, tip directions) on a coarse
        grid of bending (9 x 9, no preload) and depth (5, over [0, L]), no tip wrench.
        Built once per robot and tau_max (~400 warm-started forward solves) and cached."""
        key = (self.model.params, self.max_tension)
        tab = _TABLES.get(key)
        if tab is not None:
            return tab
        bs = np.linspace(-1.0, 1.0, 9)
        xs, ps, ts = [], [], []
        for dd in np.linspace(0.0, 1.0, 5):
            prev = None
            for i, bx in enumerate(bs):
                for by in (bs if i % 2 == 0 else bs[::-1]):  # serpentine: warm starts
                    X = np.array([bx, by, 0.0, dd])
                    tau = self.map.tensions(X[:2], 0.0)
                    fr = self.model.solve(tau, dd * self.L, guess=prev)
                    if not fr.converged:
                        fr = self.model.solve(tau, dd * self.L)
                    if fr.converged:
                        prev = fr
                        xs.append(X)
                        ps.append(fr.tip_position)
                        ts.append(fr.tip_direction)
        tab = (np.array(xs), np.array(ps), np.array(ts))
        if len(_TABLES) > 16:
            _TABLES.clear()
        _TABLES[key] = tab
        return tab

    def _start(self, start: InverseResult | None, depth: float | None, spec: _Spec,
               preload: bool) -> list[Array]:
        """Starting points: the warm start first, then the nearest seed-table entries, then
        generic guesses."""
        L = self.L
        d0 = depth if depth is not None else 0.5 * (spec.depth_lo + spec.depth_hi)
        starts = []
        if start is not None and start.x is not None:
            X = start.x.copy()
            if depth is not None:
                X[_ID] = depth / L
            if not preload:
                X[_IC] = 0.0
            starts.append(X)
        xs, ps, ts = self._table()
        if len(xs):
            dist = np.sum((ps - spec.target) ** 2, axis=1)
            if spec.direction is not None:
                dist = dist + L**2 * np.sum((ts - spec.direction) ** 2, axis=1)
            if spec.tip_angle is not None:
                ang = np.arctan2(ts[:, 1], ts[:, 2])
                dist = dist + L**2 * (ang - spec.tip_angle) ** 2
            if depth is not None:
                # fixed depth: the table slice nearest to it, depth replaced by the given one
                dd = np.abs(xs[:, _ID] - depth / L)
                sel = np.flatnonzero(dd <= dd.min() + 1e-12)
            else:
                dl = xs[:, _ID] * L
                sel = np.flatnonzero((dl >= spec.depth_lo - 1e-12) & (dl <= spec.depth_hi + 1e-12))
                if not sel.size:
                    sel = np.arange(len(xs))
            # the nearest entry of each depth slice, nearest first (the same point is often
            # reached at several depths; one of them may sit in a bound-limited basin)
            picks = []
            for dd in np.unique(xs[sel, _ID]):
                ss = sel[xs[sel, _ID] == dd]
                k = ss[int(np.argmin(dist[ss]))]
                picks.append((float(dist[k]), k))
            for _, k in sorted(picks)[:4]:
                X = xs[k].copy()
                if depth is not None:
                    X[_ID] = depth / L
                starts.append(X)
        starts.append(np.array([0.0, 0.0, 0.0, d0 / L]))
        if depth is None:
            for dd in (spec.depth_lo, spec.depth_hi):
                starts.append(np.array([0.0, 0.0, 0.0, dd / L]))
        return starts

    def _multistart(self, starts: list[Array], mask: Array, lo: Array, hi: Array, spec: _Spec,
                    st: _Stats, guess: ForwardResult | None, max_starts: int = 5,
                    budget: float = 0.15, reuse: _Eval | None = None) -> tuple[_Eval | None, str]:
        best, best_msg = None, "forward solve failed"
        t0 = time.perf_counter()
        for k, X0 in enumerate(starts[:max_starts]):
            ev, msg = self._lm(X0, mask, spec, st, guess if k == 0 else None, lo, hi,
                               reuse=reuse if k == 0 else None)
            if ev is not None and (best is None or ev.cost < best.cost):
                best, best_msg = ev, msg
            if best is not None and self._met(best, spec):
                return best, "converged"
            if time.perf_counter() - t0 > budget:
                break
        return best, best_msg

    # ------------------------------------------------------------------ modes
    def _solve_fixed(self, spec: _Spec, depth: float, start: InverseResult | None,
                     st: _Stats, quick: bool = False) -> _Eval | None:
        vars_ = (_IBX, _IBY, _IC) if self.preload else (_IBX, _IBY)
        mask, lo, hi = self._box(vars_, depth, spec, self.preload)
        if quick and start is not None and start.x is not None:
            X = start.x.copy()
            X[_ID] = depth / self.L
            ev, _ = self._lm(X, mask, spec, st, start.forward, lo, hi, reuse=start.state)
            if ev is not None and self._met(ev, spec):
                return ev
            return ev
        starts = self._start(start, depth, spec, self.preload)
        guess = start.forward if start is not None else None
        reuse = start.state if start is not None else None
        ev, _ = self._multistart(starts, mask, lo, hi, spec, st, guess, reuse=reuse)
        return ev

    def _solve_free(self, spec: _Spec, depth: float | None, start: InverseResult | None,
                    st: _Stats) -> _Eval | None:
        guess = start.forward if start is not None else None
        mask, lo, hi = self._box((_IBX, _IBY, _ID), None, spec, False)
        starts = self._start(start, depth, spec, False)
        warm_preload = start is not None and start.x is not None and start.x[_IC] > 0
        best = None
        if not (warm_preload and self.preload):
            best, _ = self._multistart(starts, mask, lo, hi, spec, st, guess,
                                       reuse=start.state if start is not None else None)
            if best is not None and self._met(best, spec):
                return best
        if self.preload:
            mask, lo, hi = self._box((_IBX, _IBY, _IC, _ID), None, spec, True)
            starts = self._start(start, depth, spec, True)
            if best is not None:
                starts.insert(0, best.x.copy())
            ev, _ = self._multistart(starts, mask, lo, hi, spec, st, guess)
            if ev is not None and (best is None or ev.cost < best.cost):
                best = ev
        return best

    def _solve_family(self, spec: _Spec, mode: str, depth: float | None,
                      start: InverseResult | None, st: _Stats) -> _Eval | None:
        """least-tension / stiffest over the depth-parameterised family of solutions.

        Candidates: a coarse depth scan of fixed-mode solves, the feasibility boundaries
        (solved exactly with the active bound pinned: c = 0 or a tension at tau_max), the
        ends of the depth range, and a bounded Brent refinement around an interior best.
        """
        redundant = self.preload and spec.n_eq <= 3
        if not redundant:
            # no one-parameter family: the (isolated) free-mode solution
            return self._solve_free(spec, depth, start, st)

        def objective(ev: _Eval) -> float:
            if mode == "least-tension":
                return float(ev.tau @ ev.tau)
            return _major(self.model, ev.fr)

        lo_d, hi_d = spec.depth_lo, spec.depth_hi
        span = hi_d - lo_d
        n = 1 if span <= 0 else max(2, min(9, int(math.ceil(span / (0.125 * self.L))) + 1))
        grid = np.linspace(lo_d, hi_d, n)
        evs: list[_Eval | None] = []
        raw: list[_Eval | None] = []
        prev: InverseResult | None = start
        for d in grid:
            ev = self._solve_fixed(spec, float(d), prev, st, quick=prev is not None)
            if ev is None:
                # the forward model failed on the way from the neighbour: one cold attempt
                ev = self._solve_fixed(spec, float(d), None, st)
            raw.append(ev)
            ok = ev is not None and self._met(ev, spec)
            evs.append(ev if ok else None)
            if ok:
                prev = self._as_start(ev)
        cands: list[_Eval] = [e for e in evs if e is not None]
        if not cands:
            ev = self._solve_free(spec, depth, start, st)
            return ev
        for k in range(len(grid) - 1):
            a, b = evs[k], evs[k + 1]
            if (a is None) != (b is None):
                good = a if a is not None else b
                bad = raw[k] if a is None else raw[k + 1]
                assert good is not None
                e = self._edge(spec, good, bad, float(grid[k]), float(grid[k + 1]), st)
                if e is not None:
                    cands.append(e)
        vals = [objective(e) for e in cands]
        order = np.argsort([e.x[_ID] for e in cands], kind="stable")
        kb = int(np.argmin(vals))
        pos = int(np.flatnonzero(order == kb)[0])
        if 0 < pos < len(order) - 1:
            # interior best: refine between its feasible neighbours
            a_d = float(cands[order[pos - 1]].x[_ID] * self.L)
            b_d = float(cands[order[pos + 1]].x[_ID] * self.L)
            for e in self._brent(spec, cands[kb], a_d, b_d, objective, st):
                cands.append(e)
                vals.append(objective(e))
        return cands[int(np.argmin(vals))]

    def _as_start(self, ev: _Eval) -> InverseResult:
        return InverseResult(True, "", "", ev.tau, float(ev.x[_ID] * self.L), 0.0, np.zeros(2),
                             ev.fr.tip_position, ev.fr.tip_direction, 0.0, np.zeros(3), 0.0,
                             None, None, 0, 0, 0.0, forward=ev.fr, x=ev.x.copy(), state=ev)

    def _fixed_from(self, spec: _Spec, ev: _Eval, d: float, st: _Stats) -> _Eval | None:
        e = self._solve_fixed(spec, d, self._as_start(ev), st, quick=True)
        return e if e is not None and self._met(e, spec) else None

    def _edge(self, spec: _Spec, good: _Eval, bad: _Eval | None, d_a: float, d_b: float,
              st: _Stats) -> _Eval | None:
        """The feasibility boundary between depths d_a and d_b: the bound that stops the
        infeasible side (c = 0, or a tension at tau_max) pinned, depth free in [d_a, d_b]."""
        L = self.L
        pins: list[tuple[int, float]] = []
        ref = bad if bad is not None else good
        if ref.x[_IC] <= 1e-9:
            pins.append((_IC, 0.0))
        for i in (_IBX, _IBY):
            if abs(ref.x[i]) >= 1.0 - 1e-9:
                pins.append((i, float(np.sign(ref.x[i]))))
        for var, val in pins:
            mask = np.array([True, True, True, True])
            mask[var] = False
            lo = np.array([-1.0, -1.0, 0.0, d_a / L])
            hi = np.array([1.0, 1.0, 0.95, d_b / L])
            lo[var] = hi[var] = val
            X0 = good.x.copy()
            X0[var] = val
            e, _ = self._lm(X0, mask, spec, st, good.fr, lo, hi, max_iter=30)
            if e is not None and self._met(e, spec):
                return e
        return self._bisect_edge(spec, good, d_b if abs(good.x[_ID] * L - d_a) < 1e-12 else d_a,
                                 st)

    def _bisect_edge(self, spec: _Spec, good: _Eval, bad_d: float, st: _Stats,
                     tol: float = 1e-6) -> _Eval | None:
        g_d = float(good.x[_ID] * self.L)
        last = good
        while abs(bad_d - g_d) > tol:
            mid = 0.5 * (g_d + bad_d)
            e = self._fixed_from(spec, last, mid, st)
            if e is None:
                bad_d = mid
            else:
                g_d, last = mid, e
        return last

    def _brent(self, spec: _Spec, best: _Eval, a: float, b: float, objective, st: _Stats,
               xtol: float = 1e-6) -> list[_Eval]:
        from scipy.optimize import minimize_scalar

        if b - a <= xtol:
            return []
        found: list[_Eval] = []
        pool = [best]
        penalty = abs(objective(best)) * 10.0 + 1.0

        def f(d: float) -> float:
            near = min(pool, key=lambda e: abs(e.x[_ID] * self.L - d))
            e = self._fixed_from(spec, near, float(d), st)
            if e is None:
                return penalty
            pool.append(e)
            found.append(e)
            return objective(e)

        minimize_scalar(f, bounds=(a, b), method="bounded",
                        options={"xatol": xtol, "maxiter": 30})
        return found

    # ------------------------------------------------------------------ reasons
    def _reason(self, ev: _Eval, spec: _Spec, mode: str, st: _Stats) -> str:
        tau_hit = bool(np.any(ev.tau >= self.max_tension - 1e-6))
        depth_txt = f" at depth {ev.x[_ID] * self.L * 1e3:.1f} mm" if mode == "fixed" else ""
        if tau_hit:
            relaxed = 3.0 * self.max_tension
            mask = np.array([True, True, self.preload, mode != "fixed"])
            lo = np.array([-1.0, -1.0, 0.0, spec.depth_lo / self.L])
            hi = np.array([1.0, 1.0, 0.95 if self.preload else 0.0, spec.depth_hi / self.L])
            if mode == "fixed":
                lo[_ID] = hi[_ID] = ev.x[_ID]
            X0 = ev.x.copy()
            scale = self.max_tension / relaxed
            X0[_IC] *= scale
            X0[:2] *= (self.max_tension - ev.x[_IC] * self.max_tension) / (
                relaxed - X0[_IC] * relaxed)
            e2, _ = self._lm(X0, mask, spec, st, ev.fr, lo, hi, tau_max=relaxed, max_iter=30)
            if e2 is not None and self._met(e2, spec):
                i = int(np.argmax(e2.tau))
                return (f"needs tension {e2.tau[i]:.1f} N on tendon {i + 1} > tau_max "
                        f"{self.max_tension:g} N")
        parts = [f"{ev.pos_err * 1e3:.3g} mm"]
        if spec.direction is not None:
            parts.append(f"{math.degrees(ev.dir_err):.3g} deg")
        if spec.tip_angle is not None:
            parts.append(f"{math.degrees(ev.ang_err):.3g} deg")
        return f"target outside the workspace{depth_txt} (closest {', '.join(parts)} away)"

    def _finish(self, ev: _Eval | None, spec: _Spec, mode: str, st: _Stats,
                t0: float) -> InverseResult:
        if ev is None:
            nt = self.model.n_tendons
            return InverseResult(
                False, "forward model did not converge anywhere near the target", mode,
                np.zeros(nt), math.nan, 0.0, np.zeros(2), np.full(3, math.nan),
                np.full(3, math.nan), math.nan, spec.target, math.inf, None, None,
                st.iterations, st.solves, time.perf_counter() - t0)
        ok = self._met(ev, spec)
        msg = "converged" if ok else self._reason(ev, spec, mode, st)
        major = _major(self.model, ev.fr) if mode == "stiffest" else None
        X = ev.x
        c = float(X[_IC] * self.max_tension)
        fr = ev.fr
        return InverseResult(
            converged=ok, message=msg, mode=mode, tensions=ev.tau.copy(), depth=fr.depth,
            preload=c, bending=self.map.bending(X[:2], c), tip_position=fr.tip_position.copy(),
            tip_direction=fr.tip_direction.copy(), tip_angle=fr.tip_angle, target=spec.target,
            position_error=ev.pos_err,
            direction_error=ev.dir_err if spec.direction is not None else None,
            angle_error=ev.ang_err if spec.tip_angle is not None else None,
            iterations=st.iterations, forward_solves=st.solves,
            solve_time=time.perf_counter() - t0, compliance_major=major, forward=fr, x=X.copy(),
            state=ev)


def _sensitivities(model: TDCTModel, fr: ForwardResult, need_depth: bool) -> dict[str, Array]:
    """Exact tip sensitivities (one shooting pass); the depth column only when needed."""
    return model.tip_sensitivities(fr, depth=need_depth)


def _major(model: TDCTModel, fr: ForwardResult) -> float:
    sv, _ = ellipsoid(model.compliance_matrix(fr))
    return float(sv[-1])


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


# =========================================================================== CLI
EXIT_OK, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT = 0, 1, 2


def _parse_vec(text: str | None, what: str, size: int) -> list[float] | None:
    if text is None:
        return None
    items = text.split(",")
    if len(items) != size or any(not t.strip() for t in items):
        msg = f"{what}: expected {size} comma-separated numbers, got {text!r}"
        raise ValueError(msg)
    out = []
    for t in items:
        try:
            v = float(t)
        except ValueError:
            msg = f"{what}: {t.strip()!r} is not a number"
            raise ValueError(msg) from None
        if not math.isfinite(v):
            msg = f"{what}: {t.strip()!r} is not a finite number"
            raise ValueError(msg)
        out.append(v)
    return out


def _parse_num(text: str | None, what: str) -> float | None:
    if text is None:
        return None
    v = _parse_vec(text, what, 1)
    assert v is not None
    return v[0]


def _add_model_options(p: argparse.ArgumentParser) -> None:
    # SUPPRESS: do not clobber --params/--set given to a parent parser
    if "--params" not in p._option_string_actions:
        p.add_argument("--params", metavar="FILE", default=argparse.SUPPRESS,
                       help="robot parameter YAML (default: config/tdct_paper.yaml)")
    if "--set" not in p._option_string_actions:
        p.add_argument("--set", metavar="KEY=VALUE", action="append", default=argparse.SUPPRESS,
                       help="override a parameter (YAML key names); repeatable")


def add_inverse_parser(subparsers: Any, parents: tuple = ()) -> argparse.ArgumentParser:
    """Register ``tdct-model inverse`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "inverse", parents=list(parents), help="tensions and depth for a target tip pose",
        description="Inverse solve: tendon tensions and insertion depth that put the tip at "
                    "--target (m, frame tdct_base). Exit 0 converged, 1 not (closest pose "
                    "and reason printed), 2 bad input.")
    p.add_argument("--target", metavar="X,Y,Z", default=None, help="target tip position, m")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--direction", metavar="DX,DY,DZ", default=None,
                   help="target tip tangent (normalised)")
    g.add_argument("--tip-angle", metavar="THETA", default=None,
                   help="target theta_tip in the z-y plane, rad (Fig. 8a)")
    p.add_argument("--mode", default="free", metavar="|".join(MODES),
                   help="insertion mode (default free)")
    p.add_argument("--depth", metavar="D", default=None,
                   help="insertion depth, m (required for --mode fixed; else a start guess)")
    p.add_argument("--depth-range", metavar="DMIN,DMAX", default=None,
                   help="allowed insertion depths, m (default 0,L)")
    p.add_argument("--max-tension", metavar="T", default=None,
                   help="tau_max, N (default: the parameter file's max_tension)")
    p.add_argument("--no-preload", action="store_true",
                   help="never pull antagonistic tendons together (pure pair rule)")
    p.add_argument("--tip-force", metavar="FX,FY,FZ", default=None, help="tip force, N")
    p.add_argument("--tip-moment", metavar="MX,MY,MZ", default=None, help="tip moment, N m")
    p.add_argument("--tol", metavar="M", default=None, help="position tolerance, m (1e-9)")
    _add_model_options(p)
    if "--json" not in p._option_string_actions:
        p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_inverse)
    return p


def _load_model_args(args: argparse.Namespace) -> RobotParams:
    from .params import load_params

    sets = getattr(args, "set", None) or None
    return load_params(getattr(args, "params", None), sets)


def _cli_error(prog: str, exc: Exception) -> int:
    sys.stderr.write(f"{prog}: error: {' '.join(str(exc).split())}\n")
    return EXIT_BAD_INPUT


def run_inverse(args: argparse.Namespace, out: Any = None) -> int:
    """``tdct-model inverse``: JSON (``--json``) or a short table on ``out`` (stdout)."""
    out = sys.stdout if out is None else out
    prog = "tdct-model inverse"
    try:
        if args.target is None:
            raise ValueError("--target X,Y,Z is required")
        target = _parse_vec(args.target, "--target", 3)
        direction = _parse_vec(args.direction, "--direction", 3)
        if direction is not None and np.linalg.norm(direction) < 1e-12:
            raise ValueError(f"--direction must be a non-zero vector, got {args.direction!r}")
        angle = _parse_num(args.tip_angle, "--tip-angle")
        if args.mode not in MODES:
            raise ValueError(f"--mode must be one of {', '.join(MODES)}, got {args.mode!r}")
        depth = _parse_num(args.depth, "--depth")
        if args.mode == "fixed" and depth is None:
            raise ValueError("--mode fixed needs --depth D")
        drange = _parse_vec(args.depth_range, "--depth-range", 2)
        tmax = _parse_num(args.max_tension, "--max-tension")
        if tmax is not None and tmax <= 0:
            raise ValueError(f"--max-tension must be > 0 N, got {args.max_tension!r}")
        f = _parse_vec(args.tip_force, "--tip-force", 3)
        mt = _parse_vec(args.tip_moment, "--tip-moment", 3)
        tol = _parse_num(args.tol, "--tol")
        params = _load_model_args(args)
        if depth is not None and not 0.0 <= depth <= params.length:
            raise ValueError(f"--depth must be in [0, L] = [0, {params.length!r}] m, got {depth!r}")
        inv = InverseSolver(params, max_tension=tmax,
                            depth_range=tuple(drange) if drange else None,  # type: ignore[arg-type]
                            preload=not args.no_preload, tol=tol if tol is not None else 1e-9)
        res = inv.solve(target, direction=direction, tip_angle=angle, mode=args.mode,
                        depth=depth, tip_force=f, tip_moment=mt, warm=False)
    except ValueError as exc:
        return _cli_error(prog, exc)
    if getattr(args, "json", False):
        dump_json(res.to_dict(), out)
    else:
        p = res.tip_position
        out.write(f"converged       {res.converged}  ({res.message})\n"
                  f"mode            {res.mode}\n"
                  f"tensions        {', '.join(f'{t:.6g}' for t in res.tensions)} N\n"
                  f"depth           {res.depth * 1e3:.6g} mm\n"
                  f"tip             x {p[0] * 1e3:.4f}  y {p[1] * 1e3:.4f}  "
                  f"z {p[2] * 1e3:.4f} mm\n"
                  f"position error  {res.position_error:.3e} m\n")
        if res.direction_error is not None:
            out.write(f"direction error {res.direction_error:.3e} rad\n")
        if res.angle_error is not None:
            out.write(f"angle error     {res.angle_error:.3e} rad\n")
        if res.compliance_major is not None:
            out.write(f"major compliance {res.compliance_major * 1e3:.4g} mm/N\n")
    return EXIT_OK if res.converged else EXIT_NOT_CONVERGED
