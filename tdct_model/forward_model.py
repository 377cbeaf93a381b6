"""Shooting solver of the two-segment TDCT model: inputs in, a checked shape out.

Unknowns are the base wrench ``n(0), m(0)``; residual is the tip balance (37)-(38) written
for the rod + tendon wrench (``N(L) = F_tip``, ``M(L) = M_tip``). Newton uses the exact
Jacobian of the discrete RK4 map (propagated tangents), an Armijo line search, an explicit
warm start, and continuation in load when a cold start fails. A result that did not converge
says so; it is never returned as if it had.

Every converged solve carries a stability verdict (``stable``: the conjugate-point test of
``stability.py``). A cold solve that lands on an unstable equilibrium is continued in load
from the unloaded robot; a warm start from a stable shape that lands on an unstable one (a
branch jump) is continued in the inputs from that shape; the message says which happened.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from .number_checks import finite_float
from .params import RobotParams
from .stability import conjugate_point

__all__ = ["ForwardResult", "TDCTModel"]

Array = NDArray[np.float64]
E3 = np.array([0.0, 0.0, 1.0])


def _cross(a: Array, b: Array) -> Array:
    """3-vector cross product (np.cross costs ~50 us of dispatch; this is a hot path)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True)
class ForwardResult:
    """A solved (or honestly failed) forward problem. SI units, frame ``tdct_base``.

    ``s`` (N,) arc length from the base; ``positions`` (N, 3); ``rotations`` (N, 3, 3) body
    frames; ``internal_force``/``internal_moment`` (N, 3) rod internal wrench (body +
    backbone, tendon excluded), world frame; ``strains`` (N, 6) body-frame v, u (these three
    computed on first use).
    ``residual`` is the tip-balance error in N (moments divided by L).
    """

    converged: bool
    message: str
    residual: float
    iterations: int
    s: Array
    positions: Array
    rotations: Array
    tensions: Array
    depth: float
    tip_force: Array
    tip_moment: Array
    base_wrench: Array
    solve_time: float
    # stability verdict (None: not checked, or not converged); s of the conjugate point, m
    stable: bool | None = None
    conjugate_point: float | None = None
    # the exact derivatives at the solution, computed on first use (a warm solve converges
    # on residual-only passes and never needs them unless asked), and what the next warm
    # solve reuses (its Jacobian estimate, the last full stability check)
    _derivs: _Derivatives = field(default=None, repr=False, compare=False)  # type: ignore[assignment]
    # the strains and the rod wrench at the nodes, from the solution's pass on first use (a
    # stream reads positions and rotations only: the nodes' local solves cost ~12 us a solve)
    _nodes: _NodeWrench = field(default=None, repr=False,  # type: ignore[assignment]
                                compare=False)

    @property
    def strains(self) -> Array:
        """(N, 6) body-frame strains v, u at the nodes."""
        return self._nodes.get()[0]

    @property
    def internal_force(self) -> Array:
        """(N, 3) rod internal force (body + backbone, tendons excluded), world frame, N."""
        return self._nodes.get()[1]

    @property
    def internal_moment(self) -> Array:
        """(N, 3) rod internal moment (body + backbone, tendons excluded), world frame, N m."""
        return self._nodes.get()[2]

    @property
    def jacobian(self) -> Array:
        """Exact d residual / d base wrench at the solution (scaled residual rows)."""
        return self._derivs.exact()[0]

    @property
    def tip_tangents(self) -> Array:
        """Exact d (tip p, tip R) / d base wrench at the solution (12 x 6)."""
        return self._derivs.exact()[1]

    @property
    def stability_margin(self) -> float | None:
        """min over s of det J(s) at the last full conjugate-point check this verdict rests
        on (1 for a straight, unloaded rod; 0 at a conjugate point); None if unchecked."""
        ref = self._derivs.verdict_ref if self._derivs is not None else None
        return None if ref is None else ref.margin

    @property
    def tip_position(self) -> Array:
        return self.positions[-1]

    @property
    def tip_rotation(self) -> Array:
        return self.rotations[-1]

    @property
    def tip_direction(self) -> Array:
        """Unit tangent of the backbone at the tip (R e3)."""
        t = self.rotations[-1][:, 2]
        n = float(np.linalg.norm(t))
        return t / n if n > 0.0 and math.isfinite(n) else np.full(3, math.nan)

    @property
    def tip_angle(self) -> float:
        """theta_tip of Fig. 8(a): tangent angle at the tip in the z-y plane (rad, +y positive)."""
        t = self.tip_direction
        return math.atan2(t[1], t[2])

    def to_dict(self, *, shape: bool = True) -> dict:
        """JSON-ready summary (lists, SI units). A result that did not converge has no pose:
        ``tip_position``, ``tip_rotation``, ``tip_angle`` and ``positions`` are None (its
        last iterate is no equilibrium and is not printed as if it were one)."""
        ok = self.converged
        out = {
            "converged": self.converged,
            "message": self.message,
            "residual": self.residual,
            "iterations": self.iterations,
            "solve_time": self.solve_time,
            "tensions": self.tensions.tolist(),
            "depth": self.depth,
            "tip_force": self.tip_force.tolist(),
            "tip_moment": self.tip_moment.tolist(),
            "tip_position": self.tip_position.tolist() if ok else None,
            "tip_rotation": self.tip_rotation.tolist() if ok else None,
            "tip_angle": self.tip_angle if ok else None,
            "stable": self.stable,
            "conjugate_point": self.conjugate_point,
        }
        if shape:
            out["s"] = self.s.tolist()
            out["positions"] = self.positions.tolist() if ok else None
        return out


@dataclass
class _VerdictRef:
    """A full conjugate-point check: its margin and the inputs it was made at."""

    stable: bool
    s: float | None
    margin: float
    tensions: Array
    depth: float
    tip_force: Array
    tip_moment: Array

    def covers(self, tau: Array, d: float, f: Array, mt: Array, length: float) -> bool:
        """Whether the verdict still holds at these inputs without a new check.

        ``det J(s)`` moves continuously with the inputs; over the paper's workspace its
        minimum falls by about 0.06 per N of tension (1 at rest, >= 0.4 at 10 N and 50 g).
        A stable verdict with a margin of at least ``VERDICT_MARGIN`` is carried within
        ``VERDICT_REACH`` of the inputs it was checked at (never chained: always measured
        from the full check itself); anything else is checked anew."""
        if not self.stable or self.margin < VERDICT_MARGIN or tau.shape != self.tensions.shape:
            return False
        reach = VERDICT_REACH
        if abs(d - self.depth) > reach["depth"] * length:
            return False
        for now, then, limit in ((tau, self.tensions, reach["tension"]),
                                 (f, self.tip_force, reach["force"]),
                                 (mt, self.tip_moment, reach["moment"] * length)):
            for x, y in zip(now.tolist(), then.tolist(), strict=True):  # (floats: tiny)
                if abs(x - y) > limit:
                    return False
        return True


# a stable verdict is carried (no new conjugate-point check) only from a check with this
# margin (min det J(s)), and only this close to the inputs of that check (see _VerdictRef)
VERDICT_MARGIN = 0.25
VERDICT_REACH = {"tension": 0.5, "depth": 0.03, "force": 0.05, "moment": 0.05}


class _Derivatives:
    """The derivative data of one result: the exact Jacobian and tip tangents (on demand),
    the Jacobian estimate a warm start reuses, and the full check its verdict rests on."""

    __slots__ = ("_compute", "chord", "depth_rate", "jac", "origin", "tip", "verdict_ref")

    def __init__(self, jac: Array | None, tip: Array | None, chord: Array,  # noqa: PLR0917
                 verdict_ref: _VerdictRef | None, compute,
                 origin: tuple[Array, Array] | None = None,
                 depth_rate: Array | None = None) -> None:
        self.jac = jac
        self.tip = tip
        self.chord = chord
        self.verdict_ref = verdict_ref
        self._compute = compute
        # (inputs, base wrench) of the converged result this one was warm started from:
        # the secant predictor's other point (values, not the result: no chain of results)
        self.origin = origin
        # d(residual)/d(depth) at the solution when its last pass carried the depth column
        # (a Newton solve's): the warm start after a depth change is first order in it
        self.depth_rate = depth_rate

    def exact(self) -> tuple[Array, Array]:
        if self.jac is None or self.tip is None:
            self.jac, self.tip = self._compute()
        return self.jac, self.tip


class _NodeWrench:
    """The strains and rod wrench at a result's nodes, computed from its pass on first use
    (:func:`kernels.node_strains` refines segment 1's strains at each node, then
    :func:`kernels.rod_wrench`). Read-only arrays; computed at most once per thread race
    (each computation writes fresh arrays, the last one kept)."""

    __slots__ = ("_args", "_out")

    def __init__(self, traj: Array, vus: Array, split: tuple[int, int], tau: Array,
                 r: Array, c: Array) -> None:
        n2, n1 = split
        self._args = (traj, vus, n2, n1, tau, r, c)
        self._out: tuple[Array, Array, Array] | None = None

    def get(self) -> tuple[Array, Array, Array]:
        out = self._out
        if out is None:
            traj, vus, n2, n1, tau, r, c = self._args
            vus = vus.copy()
            if n1 > 0:
                kernels.node_strains(traj, vus, n2, tau, r, c)
            nf = np.empty((traj.shape[0], 3))
            nm = np.empty((traj.shape[0], 3))
            # segment-1 nodes hold N, M: the rod wrench follows from the strains; the
            # transition node onward is in segment-1 form (d = L: none, the tip keeps n, m)
            kernels.rod_wrench(traj, vus, n2 if n1 > 0 else traj.shape[0], c, nf, nm)
            for a in (vus, nf, nm):
                a.flags.writeable = False
            out = self._out = (vus, nf, nm)
        return out


_NO_COLUMNS = np.zeros((18, 0))  # a residual-only pass' tangents (empty: nothing to write)
_NO_COLUMNS.flags.writeable = False


def _inputs(tau: Array, d: float, f: Array, mt: Array) -> Array:
    """A solve's inputs as one vector (tensions, depth, tip force, tip moment)."""
    return np.concatenate((tau, (d,), f, mt))


def _vec(name: str, value: ArrayLike | None, size: int | None, default: float = 0.0) -> Array:
    if value is None:
        return np.zeros(size or 0) if default == 0.0 else np.full(size or 0, default)
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        msg = f"{name} must be a list of numbers, got {value!r}"
        raise ValueError(msg) from None
    if size is not None and arr.size != size:
        msg = f"{name} must have {size} entries, got {arr.size} ({np.asarray(value).tolist()!r})"
        raise ValueError(msg)
    if not math.isfinite(sum(arr.tolist())):  # (one pass; the slow check only when it fails)
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.argmax(bad))
            msg = f"{name}[{i}] must be finite, got {float(arr[i])!r}"
            raise ValueError(msg)
    return arr


@dataclass
class _Eval:
    ok: bool
    res: Array
    jac: Array  # (6, 0) for a residual-only pass (``full`` False)
    y_tip: Array
    Y_tip: Array
    traj: Array
    vus: Array
    jw: Array | None
    full: bool = True
    # d(residual)/d(depth) at fixed base wrench (a full pass with the depth column), or None
    res_d: Array | None = None


class TDCTModel:
    """Forward mechanics of one robot (parameters fixed at construction).

    >>> model = TDCTModel(load_params())
    >>> res = model.solve([5, 0, 0, 0], depth=0.08)
    >>> res.converged, res.tip_position
    """

    def __init__(self, params: RobotParams) -> None:
        self.params = params
        p = params
        self._c = np.array([
            p.bending_stiffness + p.backbone_bending_stiffness,
            p.torsional_stiffness,
            p.axial_stiffness,
            p.body_linear_density + p.backbone_linear_density,
            p.shear_stiffness,
            p.bending_stiffness,
            p.body_linear_density,
        ])
        self._g = np.asarray(p.gravity, dtype=float)
        self._r = np.ascontiguousarray(p.tendon_positions)
        self._r_list = self._r.tolist()  # (initial_guess' scalar sums)
        self._kink = 1 if p.transition_model == "tendon_kink" else 0
        self.n_tendons = p.n_tendons
        self.length = p.length
        self.max_depth = p.depth_limit
        self._seed_w = np.eye(6)
        self._seed_t = np.zeros((p.n_tendons, 6))
        self._seed_w0 = np.zeros((6, 0))  # a residual-only pass: no tangent columns
        self._seed_wd = np.eye(6, 7)  # a full pass with the depth column (Newton's last)
        self._seed_td = np.zeros((p.n_tendons, 7))
        self._seed_t0 = np.zeros((p.n_tendons, 0))
        self._s_nodes: dict[tuple[float, int, int], Array] = {}
        self._scale = self._input_scale(p.n_tendons)  # (the secant's weights: _predict)

    # ------------------------------------------------------------------ validation
    def check_inputs(self, tensions: ArrayLike, depth: float, tip_force: ArrayLike | None = None,
                     tip_moment: ArrayLike | None = None) -> tuple[Array, float, Array, Array]:
        """Validate and normalise the inputs.

        Raises:
            ValueError: naming the field and the bad value (NaN/inf, negative tension, wrong
                tendon count, depth outside [0, L], malformed vectors).
        """
        tau = _vec("tensions", tensions, self.n_tendons)
        if tau.size and min(tau.tolist()) < 0.0:  # (scalar: numpy's dispatch costs more)
            i = int(np.argmax(tau < 0))
            msg = f"tensions[{i}] must be >= 0 N (tendons only pull), got {float(tau[i])!r}"
            raise ValueError(msg)
        d = finite_float(depth, "depth")
        if not 0.0 <= d <= self.max_depth:
            where = "L" if self.max_depth == self.length else "max_depth"
            msg = f"depth must be in [0, {where}] = [0, {self.max_depth!r}] m, got {d!r}"
            raise ValueError(msg)
        f = _vec("tip_force", tip_force, 3)
        mt = _vec("tip_moment", tip_moment, 3)
        return tau, d, f, mt

    # ------------------------------------------------------------------ internals
    def split(self, depth: float) -> tuple[int, int]:
        """RK4 steps in segment 2 (0..d) and segment 1 (d..L), proportional to length."""
        steps = self.params.steps
        L = self.length
        if depth <= 0.0:
            return 0, steps
        if depth >= L:
            return steps, 0
        n2 = min(max(round(steps * depth / L), 1), steps - 1)
        return n2, steps - n2

    def s_nodes(self, d: float, split: tuple[int, int]) -> Array:
        """Arc length of every node for depth ``d`` (cached: a hot path; read-only)."""
        key = (d, *split)
        s = self._s_nodes.get(key)
        if s is None:
            n2, n1 = split
            s = np.concatenate([np.linspace(0.0, d, n2 + 1),
                                np.linspace(d, self.length, n1 + 1)[1:]])
            s.flags.writeable = False
            if len(self._s_nodes) > 512:
                self._s_nodes.clear()
            self._s_nodes[key] = s
        return s

    def _evaluate(self, w: Array, tau: Array, d: float, f: Array, mt: Array, g: Array,
                  split: tuple[int, int], seed_tau: Array | None = None,
                  depth_column: bool = False, ptan: Array | None = None,
                  tangents: bool = True, depth_rate: bool = False) -> _Eval:
        """One shooting pass at base wrench ``w``: the residual, and unless ``tangents`` is
        False its Jacobian in ``w`` and the tip tangents (columns: base wrench, then
        ``seed_tau``'s, then depth with ``depth_column``). ``depth_rate``: the depth column
        as well (~10 us more at 115 us), kept apart in ``res_d`` with ``jac`` the 6 x 6
        in ``w``: the warm start after a depth change predicts from it."""
        n2, n1 = split
        nodes = n2 + n1 + 1
        traj = np.zeros((nodes, 18))
        vus = np.zeros((nodes, 6))
        nt = self.n_tendons
        if not tangents:  # the residual and the shape only (about 60 % of a full pass)
            ok, yL, YL = kernels.shoot(w, self._seed_w0, self._seed_t0, tau, self._r, self._c,
                                       g, d, self.length, n2, n1, traj, vus, -1, None,
                                       self._kink, None)
            res = np.empty(6)
            res[:3] = yL[12:15] - f
            res[3:] = (yL[15:18] - mt) / self.length
            ok = bool(ok) and bool(np.all(np.isfinite(res)))
            return _Eval(ok, res, YL[12:18], yL, YL, traj, vus, None, full=False)
        if depth_rate:
            seed_w = self._seed_wd
            seed_t = self._seed_td
            depth_column = True
        elif seed_tau is None and not depth_column:
            seed_w = self._seed_w
            seed_t = self._seed_t
        else:
            ntau = 0 if seed_tau is None else seed_tau.shape[1]
            nc = 6 + ntau + int(depth_column)
            seed_w = np.zeros((6, nc))
            seed_w[:, :6] = np.eye(6)
            seed_t = np.zeros((nt, nc))
            if ntau:
                seed_t[:, 6:6 + ntau] = seed_tau
        jw = np.empty((nodes + 1, 6, 6))
        ok, yL, YL = kernels.shoot(w, seed_w, seed_t, tau, self._r, self._c, g, d, self.length,
                                   n2, n1, traj, vus, seed_w.shape[1] - 1 if depth_column else -1,
                                   jw, self._kink, ptan)
        L = self.length
        res = np.empty(6)
        res[:3] = yL[12:15] - f
        res[3:] = (yL[15:18] - mt) / L
        jac = YL[12:18].copy()
        jac[3:] /= L
        ok = bool(ok) and bool(np.all(np.isfinite(res))) and bool(np.all(np.isfinite(jac)))
        if depth_rate:
            return _Eval(ok, res, jac[:, :6].copy(), yL, YL[:, :6], traj, vus, jw,
                         res_d=jac[:, 6].copy())
        return _Eval(ok, res, jac, yL, YL, traj, vus, jw)

    def initial_guess(self, tau: Array, d: float, f: Array, mt: Array, g: Array) -> Array:
        """Base wrench from the equilibrium of the straight robot.

        n(0) = tip force + weight - tendon pull; m(0) = tip moment + moment of tip force and
        weight about the base - tendon moments (``sum tau_i r_i x e3``). (Scalar arithmetic:
        on 3-vectors numpy's dispatch costs more than the sums; this runs twice per warm
        solve.)
        """
        p = self.params
        L = self.length
        rho1 = p.body_linear_density
        rho2 = p.backbone_linear_density
        fx, fy, fz = f.tolist()
        gx, gy, gz = g.tolist()
        mx, my, mz = mt.tolist()
        a = rho1 * L + rho2 * d  # weight / g
        b = rho1 * L * L / 2 + rho2 * d * d / 2  # its moment arm integral
        vx, vy = fx * L + gx * b, fy * L + gy * b  # (E3 x v = (-v_y, v_x, 0))
        ts = rx = ry = 0.0  # (r x E3 = (r_y, -r_x, 0))
        for t, (px, py, _) in zip(tau.tolist(), self._r_list, strict=True):
            ts += t
            rx += t * px
            ry += t * py
        return np.array([fx + gx * a, fy + gy * a, fz + gz * a - ts,
                         mx - vy - ry, my + vx + rx, mz])

    def _newton(self, w: Array, tau: Array, d: float, f: Array, mt: Array, g: Array,
                split: tuple[int, int], tol: float, max_iter: int) -> tuple[bool, _Eval, Array, int, str]:
        ev = self._evaluate(w, tau, d, f, mt, g, split)
        if not ev.ok:
            return False, ev, w, 0, "integration failed at the initial guess"
        rn = float(np.linalg.norm(ev.res))
        rate = 1.0  # Newton's quadratic rate, |r_k+1| / |r_k|^2 (1/N), from the last step
        for it in range(1, max_iter + 1):
            if rn <= tol:
                return True, ev, w, it - 1, "converged"
            try:
                step = np.linalg.solve(ev.jac, -ev.res)
            except np.linalg.LinAlgError:
                return False, ev, w, it, "singular shooting Jacobian"
            # the pass expected to be the last carries the depth column (the next warm start
            # after a depth change predicts from it: one pass fewer, 10 us more here)
            last = rate * rn * rn <= tol
            alpha = 1.0
            while alpha >= 1.0 / 1024:
                w_try = w + alpha * step
                ev_try = self._evaluate(w_try, tau, d, f, mt, g, split, depth_rate=last)
                if ev_try.ok:
                    rn_try = float(np.linalg.norm(ev_try.res))
                    if rn_try <= (1.0 - 1e-4 * alpha) * rn or rn_try <= tol:
                        break
                alpha *= 0.5
            else:
                return False, ev, w, it, f"line search stalled at residual {rn:.3e}"
            if alpha == 1.0 and rn_try > 0.0:
                rate = max(rn_try / (rn * rn), 1e-3)
            w, ev, rn = w_try, ev_try, rn_try
        if rn <= tol:
            return True, ev, w, max_iter, "converged"
        return False, ev, w, max_iter, f"no convergence in {max_iter} iterations (residual {rn:.3e})"

    # ------------------------------------------------------------------ public API
    def solve(self, tensions: ArrayLike, depth: float, *, tip_force: ArrayLike | None = None,
              tip_moment: ArrayLike | None = None, guess: ForwardResult | ArrayLike | None = None,
              tol: float = 1e-10, max_iter: int = 30, stability: bool = True,
              continuation: bool = True) -> ForwardResult:
        """Solve the forward problem.

        Args:
            tensions: one tension per tendon, N, >= 0.
            depth: Nitinol insertion depth d in [0, L], m.
            tip_force / tip_moment: wrench applied to the tip, world frame (N, N m).
            guess: a previous result (or base wrench, 6 values) to warm start from; ``None``
                is a deterministic cold start from the straight-robot equilibrium.
            tol: residual tolerance (N; moments divided by L).
            stability: give the verdict (``stable``) and stay on the stable branch; False
                leaves ``stable`` None and returns the first equilibrium found.
            continuation: allow continuation in load (a failed or unstable cold start) and in
                the inputs (a branch jump of a warm start); False: Newton only.

        Raises:
            ValueError: bad input (see :meth:`check_inputs`).
        """
        t0 = time.perf_counter()
        tau, d, f, mt = self.check_inputs(tensions, depth, tip_force, tip_moment)
        # huge loads overflow inside a failing Newton step: that is reported as a failed
        # solve (converged False, a message), not as numpy warnings leaking to the caller
        with np.errstate(all="ignore"):
            return self._solve(tau, d, f, mt, guess, tol, max_iter, stability, continuation, t0)

    def _solve(self, tau: Array, d: float, f: Array, mt: Array,
               guess: ForwardResult | ArrayLike | None, tol: float, max_iter: int,
               stability: bool, continuation: bool, t0: float) -> ForwardResult:
        split = self.split(d)
        g = self._g
        prev = guess if isinstance(guess, ForwardResult) else None
        if guess is None:
            w0 = self.initial_guess(tau, d, f, mt, g)
            warm = False
        elif prev is not None:
            x_prev = _inputs(prev.tensions, prev.depth, prev.tip_force, prev.tip_moment)
            w0 = self._predict(prev, x_prev, tau, d, f, mt, g)
            warm = True
        else:
            w0 = _vec("guess", guess, 6)
            warm = True
        ok = False
        iters = 0
        chord = None
        ev = None
        if (prev is not None and prev.converged and prev._derivs is not None
                and prev.tensions.shape == tau.shape):
            # warm: Broyden steps from the previous solution's Jacobian on residual-only
            # passes; anything but a fast contraction falls back to Newton
            ok, ev, w, iters, chord = self._broyden(w0, prev._derivs.chord, tau, d, f, mt, g,
                                                    split, tol)
            if not ok:
                w0 = w  # (the best iterate: Newton starts there)
        if not ok:
            ok, ev, w, more, msg = self._newton(w0, tau, d, f, mt, g, split, tol, max_iter)
            iters += more
            chord = None
        else:
            msg = "converged"
        if not ok and warm:
            w0 = self.initial_guess(tau, d, f, mt, g)
            ok, ev, w, more, msg = self._newton(w0, tau, d, f, mt, g, split, tol, max_iter)
            iters += more
        if not ok and continuation:
            ok, ev, w, more, msg = self._continuation(tau, d, f, mt, split, tol, max_iter)
            iters += more
        verdict = None
        ref = None
        if ok and stability:
            carried = prev._derivs.verdict_ref if chord is not None else None
            if carried is not None and carried.covers(tau, d, f, mt, self.length):
                verdict, ref = carried, carried  # the last full check still holds here
            else:
                if not ev.full:  # the full pass at the solution: its J and the check
                    ev = self._evaluate(w, tau, d, f, mt, g, split)
                    chord = None
                verdict = self._verdict(ev, d, split)
        if verdict is not None and not verdict.stable and continuation:
            tries = []
            if prev is not None and prev.stable:
                tries.append(("the warm start jumped to an unstable branch: continued in the "
                              "inputs from the previous (stable) shape", prev))
            tries.append(("the direct solve found an unstable equilibrium: continued in load "
                          "from the unloaded robot through stable shapes", None))
            for why, start in tries:
                ok2, ev2, w2, more, _ = self._continuation(tau, d, f, mt, split, tol, max_iter,
                                                           start=start, stable_steps=True)
                iters += more
                v2 = self._verdict(ev2, d, split) if ok2 else None
                if v2 is not None and v2.stable:
                    ev, w, verdict, msg = ev2, w2, v2, f"converged ({why})"
                    chord = None
                    break
        if verdict is not None and not verdict.stable:
            where = (f" (conjugate point near s = {verdict.s * 1e3:.1f} mm)"
                     if verdict.s is not None else "")
            msg = f"{msg}; UNSTABLE equilibrium{where}"
        if verdict is not None and ref is None:
            ref = _VerdictRef(bool(verdict.stable), verdict.s, verdict.margin, tau, d, f, mt)
        origin = None
        if prev is not None and prev.converged and prev.tensions.shape == tau.shape:
            origin = (x_prev, prev.base_wrench)
        return self._result(ok, msg, ev, w, iters, tau, d, f, mt, time.perf_counter() - t0,
                            verdict, chord, ref, origin)

    def _predict(self, prev: ForwardResult, x1: Array, tau: Array, d: float, f: Array,
                 mt: Array, g: Array) -> Array:
        """The warm start's base wrench from the previous result ``prev`` (inputs ``x1``,
        :func:`_inputs`).

        Along the line of the last change (``prev`` and the result it was itself warm
        started from): the secant between their base wrenches, taken as far as the new
        inputs project onto that line (a ramp, or any smooth stream of inputs: 10x closer
        than the shift alone on a 0.4 N ramp, one Broyden step fewer). What lies off that
        line, and everything when there is no line: the previous base wrench shifted by
        the change of the straight-robot equilibrium, the direct effect of changed
        tensions, tip wrench and depth; after a Newton solve (its last pass carried the depth
        column), the depth's effect to first order instead."""
        x = _inputs(tau, d, f, mt)
        origin = prev._derivs.origin if prev._derivs is not None else None
        if prev.converged and origin is not None and origin[0].shape == x1.shape:
            x0, w_before = origin
            scale = self._scale
            line = (x1 - x0) * scale
            nn = float(line @ line)
            if nn > 0.0:
                # how far along the line (-1: back to its start; at most twice its length)
                ratio = min(2.0, max(-1.0, float(((x - x1) * scale) @ line) / nn))
                on = x1 + ratio * (x1 - x0)
                nt = tau.shape[0]
                return (prev.base_wrench + ratio * (prev.base_wrench - w_before)
                        + self.initial_guess(tau, d, f, mt, g)
                        - self.initial_guess(on[:nt], float(on[nt]), on[nt + 1:nt + 4],
                                             on[nt + 4:], g))
        rate = prev._derivs.depth_rate if prev._derivs is not None else None
        if prev.converged and rate is not None and d != prev.depth:
            # the depth's effect to first order from the exact d(residual)/d(depth) of the
            # previous solution's last pass; the other inputs' by the shift at the new depth
            # (one Broyden step fewer after a 1 mm change: 34 vs 40 steps over the bench's 15)
            dw = np.linalg.solve(prev._derivs.chord, rate)
            return (prev.base_wrench - (d - prev.depth) * dw
                    + self.initial_guess(tau, d, f, mt, g)
                    - self.initial_guess(prev.tensions, d, prev.tip_force, prev.tip_moment, g))
        return (prev.base_wrench + self.initial_guess(tau, d, f, mt, g)
                - self.initial_guess(prev.tensions, prev.depth, prev.tip_force,
                                     prev.tip_moment, g))

    def _input_scale(self, nt: int) -> Array:
        """Weights that make the inputs' changes comparable for the secant's projection:
        each by the span of the paper's workspace (10 N of tension, the body's length of
        depth, 1 N of tip force, 1 N times the length of tip moment)."""
        L = self.length
        return np.concatenate((np.full(nt, 0.1), (1.0 / L,), np.ones(3), np.full(3, 1.0 / L)))

    def _broyden(self, w: Array, J: Array, tau: Array, d: float, f: Array, mt: Array,
                 g: Array, split: tuple[int, int], tol: float,
                 max_steps: int = 6) -> tuple[bool, _Eval | None, Array, int, Array]:
        """Quasi-Newton from ``w`` with the Jacobian estimate ``J`` (the last solve's),
        updated by Broyden's (good) rank-one formula on residual-only passes
        (:func:`kernels.broyden`: the whole loop compiled).

        Returns (converged, evaluation at the solution or None, best iterate, steps,
        Jacobian estimate). Gives up (converged False) on a failed pass, a step that does not
        halve the residual, or ``max_steps`` steps: near the last solution one step gains
        3-4 digits."""
        n2, n1 = split
        nodes = n2 + n1 + 1
        traj = np.zeros((nodes, 18))
        vus = np.zeros((nodes, 6))
        w = np.array(w, dtype=float)
        J = np.array(J, dtype=float)
        res = np.empty(6)
        status, steps, _ = kernels.broyden(w, J, tau, self._r, self._c, g, d, self.length,
                                           n2, n1, traj, vus, f, mt, tol, max_steps,
                                           self._kink, res)
        if status != 1:
            return False, None, w, steps, J
        ev = _Eval(True, res, _NO_COLUMNS[:6], traj[-1], _NO_COLUMNS, traj, vus, None,
                   full=False)
        return True, ev, w, steps, J

    def _verdict(self, ev: _Eval, d: float, split: tuple[int, int]):
        """The conjugate-point test on the shooting pass of a converged solution."""
        return conjugate_point(ev.jw, self.s_nodes(d, split), split[0])

    def _continuation(self, tau: Array, d: float, f: Array, mt: Array, split: tuple[int, int],
                      tol: float, max_iter: int, start: ForwardResult | None = None,
                      stable_steps: bool = False) -> tuple[bool, _Eval, Array, int, str]:
        """Ramp the inputs from a known equilibrium to the requested ones, warm starting each
        step: from the unloaded straight robot (tensions, tip wrench and gravity from 0 to 1;
        ``start=None``), or from a previous solution ``start`` (its tensions, depth and tip
        wrench moved linearly to the new ones). ``stable_steps``: a step that lands on an
        unstable equilibrium is refused like a failed one (shorter steps follow the stable
        branch instead of jumping across to another)."""
        g = self._g
        if start is None:
            src = (tau * 0, d, f * 0, mt * 0, g * 0)
            w = self.initial_guess(*src)
        else:
            src = (start.tensions, start.depth, start.tip_force, start.tip_moment, g)
            w = start.base_wrench.copy()
        dst = (tau, d, f, mt, g)

        def at(lam: float):
            if lam >= 1.0:
                return dst
            return tuple(a + lam * (b - a) for a, b in zip(src, dst, strict=True))

        lam = 0.0
        dlam = 0.25
        total = 0
        ev = None
        msg = ""
        while lam < 1.0:
            nxt = min(1.0, lam + dlam)
            tau_l, d_l, f_l, mt_l, g_l = at(nxt)
            d_l = float(d_l)
            ok, ev_n, w_n, it, msg = self._newton(w, tau_l, d_l, f_l, mt_l, g_l,
                                                  split if nxt >= 1.0 else self.split(d_l),
                                                  tol, max_iter)
            total += it
            if ok and stable_steps:
                d_split = split if nxt >= 1.0 else self.split(d_l)
                ok = self._verdict(ev_n, d_l, d_split).stable
                msg = msg if ok else "the next step is unstable"
            if ok:
                lam, w, ev = nxt, w_n, ev_n
                dlam = min(0.5, dlam * 1.5)
            else:
                dlam *= 0.5
                if dlam < 1e-3:
                    # report the full-load residual of the last iterate, not the partial load's
                    if start is not None and d != start.depth:
                        w = self.initial_guess(tau, d, f, mt, g)
                    ev = self._evaluate(w, tau, d, f, mt, g, split)
                    return False, ev, w, total, (f"continuation failed: equilibrium found up "
                                                 f"to load fraction {lam:.3f} only ({msg})")
        return True, ev, w, total, "converged (after load continuation)"

    def _result(self, ok: bool, msg: str, ev: _Eval, w: Array, iters: int, tau: Array, d: float,
                f: Array, mt: Array, elapsed: float, verdict=None, chord: Array | None = None,
                ref: _VerdictRef | None = None,
                origin: tuple[Array, Array] | None = None) -> ForwardResult:
        split = self.split(d)
        s = self.s_nodes(d, split)
        traj = ev.traj
        pos = traj[:, 0:3].copy()
        rot = traj[:, 3:12].reshape(-1, 3, 3).copy()
        nodes = _NodeWrench(traj, ev.vus, split, tau, self._r, self._c)
        residual = math.sqrt(float(ev.res @ ev.res)) if ev.ok else math.inf
        if not ok and ev.ok is False:
            msg = msg or "integration failed"
        w = np.asarray(w, dtype=float).copy()
        if ev.full:
            jac, tip = ev.jac, ev.Y_tip[0:12].copy()
            chord = jac
        else:
            jac = tip = None
        derivs = _Derivatives(jac, tip, chord if chord is not None else np.eye(6), ref,
                              lambda: self._exact_derivatives(w, tau, d, f, mt, split), origin,
                              ev.res_d if ev.full else None)
        return ForwardResult(
            converged=bool(ok), message=msg, residual=residual, iterations=int(iters), s=s,
            positions=pos, rotations=rot, tensions=tau, depth=d, tip_force=f, tip_moment=mt,
            base_wrench=w, solve_time=elapsed,
            stable=None if verdict is None else bool(verdict.stable),
            conjugate_point=None if verdict is None else verdict.s,
            _derivs=derivs, _nodes=nodes,
        )

    def _exact_derivatives(self, w: Array, tau: Array, d: float, f: Array, mt: Array,
                           split: tuple[int, int]) -> tuple[Array, Array]:
        """The exact Jacobian and tip tangents at ``w`` (one full pass), on first use."""
        with np.errstate(all="ignore"):
            ev = self._evaluate(w, tau, d, f, mt, self._g, split)
        return ev.jac, ev.Y_tip[0:12].copy()

    # ------------------------------------------------------------------ stability
    def check_stability(self, result: ForwardResult) -> tuple[bool, float | None]:
        """(stable, s of the first conjugate point or None) of a converged solution, whether
        or not it was solved with ``stability=True`` (see ``stability.py``)."""
        if not result.converged:
            msg = f"stability needs a converged solution ({result.message})"
            raise ValueError(msg)
        split = self.split(result.depth)
        ev = self._evaluate(result.base_wrench, result.tensions, result.depth, result.tip_force,
                            result.tip_moment, self._g, split)
        v = self._verdict(ev, result.depth, split)
        return bool(v.stable), v.s

    # ------------------------------------------------------------------ derivatives
    def compliance_matrix(self, result: ForwardResult) -> Array:
        """Exact CM = d p(L) / d f_tip (Eq. 41) at a converged solution, m/N.

        From the tip balance r(w, F) = 0: dw/dF = J^-1 [I; 0], and CM = (dp(L)/dw) dw/dF,
        all from the propagated tangents of the discrete model.
        """
        if not result.converged:
            msg = f"compliance needs a converged solution ({result.message})"
            raise ValueError(msg)
        rhs = np.zeros((6, 3))
        rhs[:3, :3] = np.eye(3)
        dw_df = np.linalg.solve(result.jacobian, rhs)
        return result.tip_tangents[0:3] @ dw_df

    def tip_sensitivities(self, result: ForwardResult, *, depth: bool = True) -> dict[str, Array]:
        """Exact d(tip position, tip direction)/d(tensions, depth) from propagated tangents.

        Returns ``dp_dtau`` (3 x nt), ``dt_dtau`` (3 x nt) and, unless ``depth=False``,
        ``dp_dd`` (3,), ``dt_dd`` (3,). ``t`` is the raw R e3 (unit up to RK4 drift). At d = 0
        and d = L the depth derivative is the one-sided one from inside [0, L].
        """
        if not result.converged:
            msg = f"sensitivities need a converged solution ({result.message})"
            raise ValueError(msg)
        tau, d, f, mt = result.tensions, result.depth, result.tip_force, result.tip_moment
        nt = self.n_tendons
        ev = self._evaluate(result.base_wrench, tau, d, f, mt, self._g, self.split(d),
                            np.eye(nt), depth_column=depth)
        J = ev.jac
        # columns: 0..5 base wrench, 6..6+nt tensions, last: depth
        dw = -np.linalg.solve(J[:, :6], J[:, 6:])
        Yp = ev.Y_tip[0:3]
        Yt = ev.Y_tip[[5, 8, 11]]  # column 2 of R
        dp = Yp[:, :6] @ dw + Yp[:, 6:]
        dt = Yt[:, :6] @ dw + Yt[:, 6:]
        out = {"dp_dtau": dp[:, :nt], "dt_dtau": dt[:, :nt]}
        if depth:
            out["dp_dd"] = dp[:, nt]
            out["dt_dd"] = dt[:, nt]
        return out
