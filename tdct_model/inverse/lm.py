"""Bounded least squares on the scaled unknowns: the hand-written bounded (projected,
active-set) Levenberg-Marquardt, and ``scipy.optimize.least_squares`` (trf) with the same
exact Jacobian for comparison (``bench/bench_inverse.py`` measures both)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..forward_model import ForwardResult

if TYPE_CHECKING:
    from .base import Eval, InverseBase, Spec, Stats

__all__ = ["bounded_lm", "trf"]

Array = NDArray[np.float64]
ID = 3  # index of d / L in the scaled unknowns (as base.ID)


def _start(solver: InverseBase, X0: Array, spec: Spec, st: Stats, guess: ForwardResult | None,
           lo: Array, hi: Array, tau_max: float | None,
           reuse: Eval | None) -> tuple[Eval | None, Array]:
    """The first evaluation: the previous solution itself when it is the start (its shape
    and derivatives still hold), else a forward solve, else the straight robot."""
    X0 = np.clip(X0, lo, hi)
    ev = None
    if reuse is not None and tau_max is None and np.array_equal(reuse.x, X0) and \
            np.array_equal(reuse.fr.tip_force, spec.tip_force) and \
            np.array_equal(reuse.fr.tip_moment, spec.tip_moment):
        # warm start at the previous solution: its shape and derivatives still hold
        ev = solver.residual(X0, reuse.fr, reuse.tau, spec)
        ev.dp, ev.dt = reuse.dp, reuse.dt
        ev.dp_old = reuse.dp if reuse.dp is not None else reuse.dp_old
        ev.dt_old = reuse.dt if reuse.dt is not None else reuse.dt_old
    if ev is None:
        ev = solver.evaluate(X0, spec, guess, st, tau_max)
    if ev is None:
        # the forward model failed at the start: fall back to the straight robot
        X0 = X0.copy()
        X0[:3] = 0.0
        ev = solver.evaluate(X0, spec, None, st, tau_max)
    return ev, X0


def bounded_lm(solver: InverseBase, X0: Array, mask: Array, spec: Spec, st: Stats,
               guess: ForwardResult | None, lo: Array, hi: Array, tau_max: float | None = None,
               max_iter: int | None = None, reuse: Eval | None = None) -> tuple[Eval | None, str]:
    """Bounded Levenberg-Marquardt over X[mask] in the box [lo, hi] (full-size arrays)."""
    max_iter = solver.max_iter if max_iter is None else max_iter
    ev, X0 = _start(solver, X0, spec, st, guess, lo, hi, tau_max, reuse)
    if ev is None:
        return None, "forward solve failed at the initial guess"
    lo_m, hi_m = lo[mask], hi[mask]
    mu = 1e-4
    stall = 0
    first = True
    broyden: Array | None = None
    for _ in range(max_iter):
        if solver.met(ev, spec):
            return ev, "converged"
        stale = (first and ev.dp is None and ev.dp_old is not None
                 and (not mask[ID] or not np.isnan(ev.dp_old[0, ID])))
        first = False
        try:
            if broyden is not None:
                J = broyden
            elif stale:
                ev.dp, ev.dt = ev.dp_old, ev.dt_old
                J = solver.jacobian(ev, mask, spec, tau_max)
                ev.dp = ev.dt = None
            else:
                J = solver.jacobian(ev, mask, spec, tau_max)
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
            if big > solver.max_step:  # trust region in the scaled unknowns
                step_f *= solver.max_step / big
            step = np.zeros_like(x)
            step[free] = step_f
            x_new = np.clip(x + step, lo_m, hi_m)
            actual = x_new - x
            if float(np.max(np.abs(actual))) < 1e-14:
                break
            Xn = ev.x.copy()
            Xn[mask] = x_new
            ev_new = solver.evaluate(Xn, spec, ev.fr, st, tau_max)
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
                if mask[ID] and (broyden is not None or stale) and ev_new.cost <= ev.cost / 400.0:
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
    if solver.met(ev, spec):
        return ev, "converged"
    return ev, f"no convergence in {max_iter} iterations"


def trf(solver: InverseBase, X0: Array, mask: Array, spec: Spec, st: Stats,
        guess: ForwardResult | None, lo: Array, hi: Array, tau_max: float | None = None,
        max_iter: int | None = None, reuse: Eval | None = None) -> tuple[Eval | None, str]:
    """``scipy.optimize.least_squares(method="trf")`` over X[mask] in [lo, hi], exact Jacobian.

    Stops as soon as the target is met (a callback), like :func:`bounded_lm`. A failed
    forward solve inside a step is a large residual, which trf rejects as a bad step.
    """
    from scipy.optimize import least_squares  # noqa: PLC0415 - only this backend needs it

    max_iter = solver.max_iter if max_iter is None else max_iter
    ev0, X0 = _start(solver, X0, spec, st, guess, lo, hi, tau_max, reuse)
    if ev0 is None:
        return None, "forward solve failed at the initial guess"
    if solver.met(ev0, spec):
        return ev0, "converged"
    m = mask & (hi > lo)
    if not m.any():
        return ev0, "stalled at bounds"
    best = [ev0]
    cache: dict[bytes, Eval | None] = {X0[m].tobytes(): ev0}
    big = np.full(ev0.r.size, 1e3)

    def at(x: Array) -> Eval | None:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            X = best[0].x.copy()
            X[m] = x
            e = solver.evaluate(X, spec, best[0].fr, st, tau_max)
            cache.clear()
            cache[key] = e
            if e is not None and e.cost < best[0].cost:
                best[0] = e
        return cache[key]

    def fun(x: Array) -> Array:
        e = at(x)
        return big if e is None else e.r

    def jac(x: Array) -> Array:
        e = at(x)
        st.iterations += 1
        if e is None:
            return np.zeros((big.size, int(m.sum())))
        return solver.jacobian(e, m, spec, tau_max)

    def stop(intermediate_result: object) -> None:
        if solver.met(best[0], spec):
            raise StopIteration

    try:
        res = least_squares(fun, X0[m], jac=jac, bounds=(lo[m], hi[m]), method="trf",
                            x_scale="jac", ftol=1e-15, xtol=1e-15, gtol=1e-15,
                            max_nfev=max_iter, callback=stop)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        return best[0], f"least_squares failed: {exc}"
    if solver.met(best[0], spec):
        return best[0], "converged"
    return best[0], f"not converged: {res.message}"
