"""Shared machinery of the inverse methods: validation, evaluation of the forward model,
residuals and their exact Jacobians, the seed table, starting points, multi-start, reasons.

A method (``fixed.py``, ``free.py``, ``stiffest.py``, ``least_tension.py``) is a function
``solve(solver, spec, depth, start, stats)`` that returns the best evaluation it found; the
solver turns it into an :class:`InverseResult` with :meth:`InverseBase.finish`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..tip_compliance import ellipsoid
from ..forward_model import ForwardResult, TDCTModel
from ..number_checks import finite_float
from ..params import RobotParams
from . import lm
from .result import FORWARD_FAILED, OUTSIDE_WORKSPACE, SUCCESS, TENSION_LIMIT, InverseResult
from .tendon_map import TendonMap

Array = NDArray[np.float64]
MODES = ("fixed", "free", "stiffest", "least-tension")
LM_BACKENDS = ("bounded_lm", "trf")
_TABLES: dict[tuple, tuple[Array, Array, Array]] = {}
IBX, IBY, IC, ID = range(4)  # the scaled unknowns: beta_x, beta_y, c / tau_max, d / L


@dataclass
class Spec:
    """One target, checked: what the residual measures and within which depths."""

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
class Eval:
    """One forward evaluation at scaled unknowns ``x``: shape, residual, its derivatives."""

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


class Stats:
    """Work counters of one inverse solve."""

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


class InverseBase:
    """Inverse kinematics of one robot: the state and machinery every method shares.

    Args:
        model: the forward model (or its :class:`RobotParams`).
        max_tension: tau_max, N (default ``params.max_tension``).
        depth_range: (d_min, d_max), m, within [0, L] (default the whole robot).
        preload: allow the common preload c (the third tendon DoF); False = pure pair rule.
        tol: position tolerance, m (direction: ``tol / L`` rad unless ``angle_tol``).
        max_iter: Levenberg-Marquardt iterations per attempt.
        least_squares: ``bounded_lm`` (the hand-written bounded Levenberg-Marquardt, default)
            or ``trf`` (``scipy.optimize.least_squares``, same exact Jacobian); see
            ``bench/bench_inverse.py`` for the comparison.
    """

    def __init__(self, model: TDCTModel | RobotParams, *, max_tension: float | None = None,
                 depth_range: tuple[float, float] | None = None, preload: bool = True,
                 tol: float = 1e-9, angle_tol: float | None = None, max_iter: int = 60,
                 least_squares: Literal["bounded_lm", "trf"] = "bounded_lm") -> None:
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
        dmax = self.model.max_depth
        lo, hi = (0.0, dmax) if depth_range is None else (float(depth_range[0]),
                                                          float(depth_range[1]))
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi <= dmax):
            msg = (f"depth_range must satisfy 0 <= d_min <= d_max <= max depth = {dmax!r} m, got "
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
        if least_squares not in LM_BACKENDS:
            msg = f"least_squares must be one of {', '.join(LM_BACKENDS)}, got {least_squares!r}"
            raise ValueError(msg)
        self.least_squares = least_squares
        self.last: InverseResult | None = None

    def reset(self) -> None:
        """Forget the previous solution (the next solve is cold)."""
        self.last = None

    # ------------------------------------------------------------------ validation
    def check(self, target, direction, tip_angle, mode, depth, tip_force, tip_moment):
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
            ang = finite_float(tip_angle, "tip_angle (rad)")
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
        spec = Spec(tgt, dvec, ang, np.zeros(3) if f is None else f,
                     np.zeros(3) if mt is None else mt, lo, hi, self.tol, self.angle_tol)
        return spec, mode, depth

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, X: Array, spec: Spec, guess: ForwardResult | None, st: Stats,
                  tau_max: float | None = None) -> Eval | None:
        tmap = self.map if tau_max is None else TendonMap(self.model.params, tau_max)
        c = X[IC] * tmap.tau_max
        tau = tmap.tensions(X[:2], c)
        d = min(max(X[ID] * self.L, 0.0), self.L)
        st.solves += 1
        fr = self.model.solve(tau, d, tip_force=spec.tip_force, tip_moment=spec.tip_moment,
                              guess=guess)
        if not fr.converged and guess is not None:
            st.solves += 1
            fr = self.model.solve(tau, d, tip_force=spec.tip_force, tip_moment=spec.tip_moment)
        if not fr.converged:
            return None
        return self.residual(X, fr, tau, spec)

    def residual(self, X: Array, fr: ForwardResult, tau: Array, spec: Spec) -> Eval:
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
        return Eval(X, fr, tau, r, 0.5 * float(r @ r), pos_err, dir_err, ang_err)

    def _derivs(self, ev: Eval, need_depth: bool, tau_max: float | None) -> None:
        """Fill ev.dp, ev.dt: exact in tensions, depth by the model's FD (when needed)."""
        if ev.dp is not None and (not need_depth or not np.isnan(ev.dp[0, ID])):
            return
        tmap = self.map if tau_max is None else TendonMap(self.model.params, tau_max)
        X = ev.x
        sens = _sensitivities(self.model, ev.fr, need_depth)
        dtau = tmap.jacobian(X[:2], X[IC] * tmap.tau_max)  # n x 3
        L = self.L
        nan = np.full(3, np.nan)
        dp = np.column_stack([sens["dp_dtau"] @ dtau, sens.get("dp_dd", nan / L) * L])
        draw = np.column_stack([sens["dt_dtau"] @ dtau, sens.get("dt_dd", nan / L) * L])
        raw = ev.fr.rotations[-1][:, 2]
        nr = float(np.linalg.norm(raw))
        t = raw / nr
        ev.dp = dp
        ev.dt = (np.eye(3) - np.outer(t, t)) @ draw / nr

    def jacobian(self, ev: Eval, mask: Array, spec: Spec,
                  tau_max: float | None = None) -> Array:
        """d residual / d X[mask]."""
        self._derivs(ev, bool(mask[ID]), tau_max)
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

    def met(self, ev: Eval, spec: Spec) -> bool:
        return (ev.pos_err <= spec.tol and ev.dir_err <= spec.angle_tol
                and ev.ang_err <= spec.angle_tol)

    # ------------------------------------------------------------------ least squares
    def fit(self, X0: Array, mask: Array, spec: Spec, st: Stats, guess: ForwardResult | None,
            lo: Array, hi: Array, tau_max: float | None = None,
            max_iter: int | None = None, reuse: Eval | None = None) -> tuple[Eval | None, str]:
        """Bounded least squares over X[mask] in the box [lo, hi] (full-size arrays)."""
        fn = lm.bounded_lm if self.least_squares == "bounded_lm" else lm.trf
        return fn(self, X0, mask, spec, st, guess, lo, hi, tau_max=tau_max, max_iter=max_iter,
                  reuse=reuse)

    def box(self, mask_vars: tuple[int, ...], depth: float | None, spec: Spec,
             preload: bool) -> tuple[Array, Array, Array]:
        lo = np.array([-1.0, -1.0, 0.0, spec.depth_lo / self.L])
        hi = np.array([1.0, 1.0, 0.95 if preload else 0.0, spec.depth_hi / self.L])
        if depth is not None and ID not in mask_vars:
            lo[ID] = hi[ID] = depth / self.L
        mask = np.zeros(4, dtype=bool)
        mask[list(mask_vars)] = True
        return mask, lo, hi

    def seed_table(self) -> tuple[Array, Array, Array]:
        """Seed table for cold starts: (X rows, tip positions, tip directions) on a coarse
        grid of bending (9 x 9, no preload) and depth (5, over [0, max depth]), no tip wrench.
        Built once per robot and tau_max (~400 warm-started forward solves) and cached."""
        key = (self.model.params, self.max_tension)
        tab = _TABLES.get(key)
        if tab is not None:
            return tab
        bs = np.linspace(-1.0, 1.0, 9)
        xs, ps, ts = [], [], []
        # depth fractions of L over the robot's insertion (a single 0 without a backbone)
        for dd in np.unique(np.linspace(0.0, self.model.max_depth / self.L, 5)):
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

    def starts(self, start: InverseResult | None, depth: float | None, spec: Spec,
               preload: bool) -> list[Array]:
        """Starting points: the warm start first, then the nearest seed-table entries, then
        generic guesses."""
        L = self.L
        d0 = depth if depth is not None else 0.5 * (spec.depth_lo + spec.depth_hi)
        starts = []
        if start is not None and start.x is not None:
            X = start.x.copy()
            if depth is not None:
                X[ID] = depth / L
            if not preload:
                X[IC] = 0.0
            starts.append(X)
        xs, ps, ts = self.seed_table()
        if len(xs):
            dist = np.sum((ps - spec.target) ** 2, axis=1)
            if spec.direction is not None:
                dist = dist + L**2 * np.sum((ts - spec.direction) ** 2, axis=1)
            if spec.tip_angle is not None:
                ang = np.arctan2(ts[:, 1], ts[:, 2])
                dist = dist + L**2 * (ang - spec.tip_angle) ** 2
            if depth is not None:
                # fixed depth: the table slice nearest to it, depth replaced by the given one
                dd = np.abs(xs[:, ID] - depth / L)
                sel = np.flatnonzero(dd <= dd.min() + 1e-12)
            else:
                dl = xs[:, ID] * L
                sel = np.flatnonzero((dl >= spec.depth_lo - 1e-12) & (dl <= spec.depth_hi + 1e-12))
                if not sel.size:
                    sel = np.arange(len(xs))
            # the nearest entry of each depth slice, nearest first (the same point is often
            # reached at several depths; one of them may sit in a bound-limited basin)
            picks = []
            for dd in np.unique(xs[sel, ID]):
                ss = sel[xs[sel, ID] == dd]
                k = ss[int(np.argmin(dist[ss]))]
                picks.append((float(dist[k]), k))
            for _, k in sorted(picks)[:4]:
                X = xs[k].copy()
                if depth is not None:
                    X[ID] = depth / L
                starts.append(X)
        starts.append(np.array([0.0, 0.0, 0.0, d0 / L]))
        if depth is None:
            for dd in (spec.depth_lo, spec.depth_hi):
                starts.append(np.array([0.0, 0.0, 0.0, dd / L]))
        return starts

    def multistart(self, starts: list[Array], mask: Array, lo: Array, hi: Array, spec: Spec,
                    st: Stats, guess: ForwardResult | None, max_starts: int = 5,
                    budget: int = 150, reuse: Eval | None = None) -> tuple[Eval | None, str]:
        """The best of LM runs from ``starts`` (at most ``max_starts``), stopping at the first
        that meets the target or once ``budget`` forward solves are spent. The budget counts
        solves, not seconds, so a loaded machine gets the same answer, only later."""
        best, best_msg = None, "forward solve failed"
        solves0 = st.solves
        for k, X0 in enumerate(starts[:max_starts]):
            ev, msg = self.fit(X0, mask, spec, st, guess if k == 0 else None, lo, hi,
                               reuse=reuse if k == 0 else None)
            if ev is not None and (best is None or ev.cost < best.cost):
                best, best_msg = ev, msg
            if best is not None and self.met(best, spec):
                return best, "converged"
            if st.solves - solves0 > budget:
                break
        return best, best_msg

    def as_start(self, ev: Eval) -> InverseResult:
        return InverseResult(True, SUCCESS, "", "", ev.tau, float(ev.x[ID] * self.L), 0.0, np.zeros(2),
                             ev.fr.tip_position, ev.fr.tip_direction, 0.0, np.zeros(3), 0.0,
                             None, None, 0, 0, 0.0, forward=ev.fr, x=ev.x.copy(), state=ev)

    # ------------------------------------------------------------------ reasons
    def _reason(self, ev: Eval, spec: Spec, mode: str, st: Stats) -> tuple[int, str]:
        """Why ``ev`` misses the target: (status, message naming the limit)."""
        tau_hit = bool(np.any(ev.tau >= self.max_tension - 1e-6))
        depth_txt = f" at depth {ev.x[ID] * self.L * 1e3:.1f} mm" if mode == "fixed" else ""
        if tau_hit:
            relaxed = 3.0 * self.max_tension
            mask = np.array([True, True, self.preload, mode != "fixed"])
            lo = np.array([-1.0, -1.0, 0.0, spec.depth_lo / self.L])
            hi = np.array([1.0, 1.0, 0.95 if self.preload else 0.0, spec.depth_hi / self.L])
            if mode == "fixed":
                lo[ID] = hi[ID] = ev.x[ID]
            X0 = ev.x.copy()
            scale = self.max_tension / relaxed
            X0[IC] *= scale
            X0[:2] *= (self.max_tension - ev.x[IC] * self.max_tension) / (
                relaxed - X0[IC] * relaxed)
            e2, _ = self.fit(X0, mask, spec, st, ev.fr, lo, hi, tau_max=relaxed, max_iter=30)
            if e2 is not None and self.met(e2, spec):
                i = int(np.argmax(e2.tau))
                return TENSION_LIMIT, (f"needs tension {e2.tau[i]:.1f} N on tendon {i + 1} "
                                       f"> tau_max {self.max_tension:g} N")
        parts = [f"{ev.pos_err * 1e3:.3g} mm"]
        if spec.direction is not None:
            parts.append(f"{math.degrees(ev.dir_err):.3g} deg")
        if spec.tip_angle is not None:
            parts.append(f"{math.degrees(ev.ang_err):.3g} deg")
        return OUTSIDE_WORKSPACE, (f"target outside the workspace{depth_txt} (closest "
                                   f"{', '.join(parts)} away)")

    def finish(self, ev: Eval | None, spec: Spec, mode: str, st: Stats,
               t0: float) -> InverseResult:
        """The :class:`InverseResult` of a method's best evaluation (None: nothing solved)."""
        if ev is None:
            nt = self.model.n_tendons
            return InverseResult(
                False, FORWARD_FAILED, "forward model did not converge anywhere near the target",
                mode,
                np.zeros(nt), math.nan, 0.0, np.zeros(2), np.full(3, math.nan),
                np.full(3, math.nan), math.nan, spec.target, math.inf, None, None,
                st.iterations, st.solves, time.perf_counter() - t0)
        ok = self.met(ev, spec)
        status, msg = (SUCCESS, "converged") if ok else self._reason(ev, spec, mode, st)
        major = major_axis(self.model, ev.fr) if mode == "stiffest" else None
        X = ev.x
        c = float(X[IC] * self.max_tension)
        fr = ev.fr
        return InverseResult(
            converged=ok, status=status, message=msg, mode=mode, tensions=ev.tau.copy(), depth=fr.depth,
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


def major_axis(model: TDCTModel, fr: ForwardResult) -> float:
    """The largest compliance-ellipsoid semi-axis at a solution, m/N."""
    sv, _ = ellipsoid(model.compliance_matrix(fr))
    return float(sv[-1])
