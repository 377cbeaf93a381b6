"""Tip-load estimation from a measured backbone shape (deflection-based force sensing).

The idea of Rucker & Webster (IROS 2011, "Deflection-based force sensing for continuum
robots: a probabilistic approach"): the model predicts the shape for a tip load; the load
that best explains the measured shape, each weighted by how far it is trusted (the sensor's
noise for the measurement, an a-priori covariance for the load and for the model's own
error), is the estimate, and the model's sensitivity of the shape to the load gives its
covariance. Here it is a Levenberg-Marquardt fit (a trust region: the robot sags far from
linear) of the tip load to the measured positions, with

* the model's exact sensitivities: the position tangents of the discrete shooting map at every
  node (``kernels.shoot(..., ptan=...)``) times ``dw/dF = J^-1 [I; 0]`` from the tip balance,
  the same exact derivatives as the compliance matrix (Eq. 41);
* ``load="force"`` (3 components) or ``load="mass"`` (a payload: F = m g; the shape barely
  sees the force along a sagging backbone, so a payload is better told as one number);
* optionally a tip-moment nuisance along the tendons' moment, whose prior std grows with the
  tension (``offset_std`` per N): a tendon offset or a bending stiffness that is a little off
  bends the model like a tip moment, and without it that error would be read as load;
* covariance ``s^2 (A^T A + prior)^-1`` with ``s`` the larger of the sensor noise and the fit
  residual (the residual carries the model's own error, which no noise figure knows);
* ``converged`` false, with a reason, for too few points, non-finite data, bad actuation, a
  failed solve, no convergence, or a load the shape cannot identify (its posterior std not
  well below the prior's).

What it cannot remove is a model error that looks exactly like load: with the body 2 % stiffer
than the model, a 60 g payload at d = 0 reads ~1.7 g light (the sag of load and self-weight
both scale with 1/EI); calibrate the model (``tdct-analyze --calibrate``) to remove it.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .forward_model import ForwardResult, TDCTModel
from .loads import mass_from_force

__all__ = ["LoadEstimate", "estimate_tip_load", "shape_sensitivity"]

Array = NDArray[np.float64]

MIN_POINTS = 3


@dataclass(frozen=True)
class LoadEstimate:
    """An estimated tip load (world frame ``tdct_base``, SI units).

    ``tip_force`` (3,) N; ``tip_moment`` (3,) N m (zero unless estimated); ``covariance``
    (3 x 3, N^2) of the force (``covariance_full`` over every estimated component);
    ``rmse`` (m) the RMS distance of the measured points to the fitted shape (Eq. 39);
    ``tip_mass`` (kg) = force along gravity / |g|. ``converged`` false means do not use it:
    ``message`` says why.
    """

    converged: bool
    message: str
    tip_force: Array
    tip_moment: Array
    covariance: Array
    covariance_full: Array
    rmse: float
    tip_mass: float
    iterations: int
    points: int
    solve_time: float
    result: ForwardResult | None = field(default=None, repr=False)
    # the model linearised at this estimate, for the next frame's estimate (see _Linear)
    _linear: _Linear | None = field(default=None, repr=False, compare=False)
    reused: bool = False  # True: from the previous estimate's linearisation, no new solve
    tip_mass_std: float = math.nan  # kg, the std of tip_mass (noise and model error)
    model_error: str = ""  # non-empty: the fit residual shows model error (what it means)

    @property
    def force_std(self) -> Array:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def to_dict(self) -> dict:
        return {
            "converged": self.converged,
            "message": self.message,
            "tip_force": self.tip_force.tolist(),
            "tip_moment": self.tip_moment.tolist(),
            "tip_mass": self.tip_mass,
            "tip_mass_std": self.tip_mass_std,
            "model_error": self.model_error,
            "covariance": self.covariance.tolist(),
            "force_std": self.force_std.tolist(),
            "rmse": self.rmse,
            "iterations": self.iterations,
            "points": self.points,
            "solve_time": self.solve_time,
        }


def _failed(why: str, n_points: int, t0: float, p: int = 1) -> LoadEstimate:
    nan3 = np.full(3, math.nan)
    return LoadEstimate(False, why, nan3, nan3.copy(), np.full((3, 3), math.nan),
                        np.full((p, p), math.nan), math.nan, math.nan, 0, n_points,
                        time.perf_counter() - t0)


def _interp_index(s_nodes: Array, s: Array) -> tuple[Array, Array]:
    """Left node index and weight of each query arc length (linear interpolation, as the
    FBGS resampling does)."""
    i = np.clip(np.searchsorted(s_nodes, s, side="right") - 1, 0, len(s_nodes) - 2)
    h = s_nodes[i + 1] - s_nodes[i]
    w = np.where(h > 0, (s - s_nodes[i]) / np.where(h > 0, h, 1.0), 0.0)
    return i, np.clip(w, 0.0, 1.0)


def shape_sensitivity(model: TDCTModel, result: ForwardResult, *,
                      moment: bool = False) -> tuple[Array, Array]:
    """Exact d positions / d (tip force[, tip moment]) at every node of ``result``.

    Returns ``(positions (N, 3), S (N, 3, p))`` with p = 3 (force) or 6 (force, moment): the
    shape only depends on the base wrench w, and the tip balance r(w, F, M) = 0 gives
    ``dw/dF = J^-1 [I; 0]`` and ``dw/dM = J^-1 [0; I/L]``.
    """
    if not result.converged:
        msg = f"sensitivity needs a converged solution ({result.message})"
        raise ValueError(msg)
    split = model.split(result.depth)
    nodes = split[0] + split[1] + 1
    ptan = np.zeros((nodes, 3, 6))
    ev = model._evaluate(result.base_wrench, result.tensions, result.depth, result.tip_force,
                         result.tip_moment, model._g, split, ptan=ptan)
    if not ev.ok:
        msg = "re-integration for the shape sensitivity failed"
        raise ValueError(msg)
    p = 6 if moment else 3
    rhs = np.zeros((6, p))
    rhs[:3, :3] = np.eye(3)
    if moment:
        rhs[3:, 3:] = np.eye(3) / model.length
    dw = np.linalg.solve(ev.jac, rhs)
    return ev.traj[:, 0:3].copy(), ptan @ dw


@dataclass
class _Fit:
    """The model linearised at one load: its solution, residual and sensitivity (d shape /
    d theta, 3N x q)."""

    result: ForwardResult
    A: Array
    resid: Array

    def cost(self, x: Array, prior: Array) -> float:
        return float(self.resid @ self.resid + x @ prior @ x)


class _Load:
    """The estimated parameters theta -> tip force and moment: ``force`` theta = (F[, M]),
    ``mass`` theta = (m[, M]) with F = m g (a payload: the force is along gravity)."""

    def __init__(self, kind: str, moment: bool, gravity: Array, length: float,
                 moment_axes: Array | None = None) -> None:
        if kind == "force":
            self.B = np.eye(3)
        elif kind == "mass":
            if not np.linalg.norm(gravity) > 0:
                msg = "load 'mass' needs a gravity vector (params.gravity is zero)"
                raise ValueError(msg)
            self.B = np.asarray(gravity, dtype=float).reshape(3, 1)
        else:
            msg = f"load must be 'force' or 'mass', got {kind!r}"
            raise ValueError(msg)
        self.kind = kind
        self.Bm = (np.eye(3) if moment_axes is None else moment_axes) if moment else np.zeros((3, 0))
        self.moment = self.Bm.shape[1] > 0
        self.q = self.B.shape[1]
        self.k = self.Bm.shape[1]
        self.p = self.q + self.k
        # each parameter's size as an equivalent tip force (N): kg -> N, N m -> N (/ L)
        self.scale = np.concatenate([np.linalg.norm(self.B, axis=0),
                                     np.full(self.k, 1.0 / length)])
        self.names = (["F_x", "F_y", "F_z"] if kind == "force" else ["m"]) + [
            f"M_{i}" for i in range(self.k)]

    def wrench(self, x: Array) -> tuple[Array, Array]:
        return self.B @ x[:self.q], self.Bm @ x[self.q:]

    def columns(self, S: Array) -> Array:
        """d shape / d theta (N, 3, p) from d shape / d (F, M) (N, 3, 6)."""
        return np.concatenate([S[:, :, :3] @ self.B, S[:, :, 3:] @ self.Bm], axis=2)


def _linearise(model: TDCTModel, tau: Array, d: float, x: Array, load: _Load, s: Array,
               pos: Array, guess: ForwardResult | None) -> _Fit | str:
    """Solve at load ``x`` and linearise the shape there (a str says why not)."""
    n = s.size
    f, mt = load.wrench(x)
    res = model.solve(tau, d, tip_force=f, tip_moment=mt, guess=guess)
    if not res.converged:
        return f"forward solve failed at load {np.round(x, 4).tolist()}: {res.message}"
    try:
        nodes, S = shape_sensitivity(model, res, moment=True)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return f"sensitivity failed: {exc}"
    S = load.columns(S)
    i, w = _interp_index(res.s, s)
    pred = nodes[i] * (1 - w)[:, None] + nodes[i + 1] * w[:, None]
    A = (S[i] * (1 - w)[:, None, None] + S[i + 1] * w[:, None, None]).reshape(3 * n, load.p)
    return _Fit(res, A, (pos - pred).reshape(-1))


# the previous estimate's linearisation is reused while the tensions stay this close (N; the
# depth must be the same) and the load moves less than this (equivalent N): there the
# shape is linear in both to far below the sensor noise (tests/tdct_model/test_load_estimate)
REUSE_TENSION = 0.1
# N m: below this net tendon moment (~15 mN of pull at the paper's 7 mm offset) there is no
# tendon-moment nuisance
MOMENT_AXIS_MIN = 1e-4
REUSE_DEPTH = 1e-9
REUSE_STEP = 0.02


@dataclass(frozen=True)
class _Linear:
    """The measured points' model positions at one estimate (load ``x0``, tensions
    ``tau0``, depth ``d0``) and their exact derivatives with respect to the load parameters
    (``A``, 3N x p) and the tensions (``Bt``, 3N x nt): a stream of frames at unchanged
    actuation is estimated by one linear least-squares step each, no solve."""

    key: tuple
    s: Array
    x0: Array
    tau0: Array
    d0: float
    pred0: Array
    A: Array
    Bt: Array
    load: _Load
    prior: Array
    result: ForwardResult
    stiffness: Array | None = None  # d pred / d ln(E_body) (see _stiffness_column)
    # d pred / d (tip moment along the tendons' moment) and that moment's prior std (N m):
    # the tendon-moment error a fit without the nuisance cannot absorb, marginalised instead
    moment_col: Array | None = None
    moment_std: float = 0.0

    def usable(self, key: tuple, s: Array, tau: Array, d: float, load: _Load) -> bool:
        """Same settings, points, depth and parameterisation (the tendon-moment nuisance
        along the same axis, or absent in both), tensions within ``REUSE_TENSION``."""
        if not (key == self.key and s.shape == self.s.shape and bool(np.all(s == self.s))
                and abs(d - self.d0) <= REUSE_DEPTH and tau.shape == self.tau0.shape
                and float(np.max(np.abs(tau - self.tau0), initial=0.0)) <= REUSE_TENSION
                and load.Bm.shape == self.load.Bm.shape):
            return False
        return load.k == 0 or float(abs(np.sum(load.Bm * self.load.Bm))) >= 0.9999


def _linearise_full(model: TDCTModel, result: ForwardResult, x: Array, load: _Load,
                    s: Array, key: tuple, prior: Array, axis: Array | None = None,
                    axis_std: float = 0.0) -> _Linear | None:
    """The :class:`_Linear` model at a converged fit (one pass with the tension columns)."""
    tau, d = result.tensions, result.depth
    nt = model.n_tendons
    split = model.split(d)
    nodes = split[0] + split[1] + 1
    ptan = np.zeros((nodes, 3, 6 + nt))
    with np.errstate(all="ignore"):
        ev = model._evaluate(result.base_wrench, tau, d, result.tip_force, result.tip_moment,
                             model._g, split, seed_tau=np.eye(nt), ptan=ptan)
    if not ev.ok:
        return None
    J = ev.jac  # rows: residual; columns: base wrench (6), tensions (nt)
    rhs = np.zeros((6, 6))
    rhs[:3, :3] = np.eye(3)
    rhs[3:, 3:] = np.eye(3) / model.length
    try:
        dw_load = np.linalg.solve(J[:, :6], rhs)
        dw_tau = -np.linalg.solve(J[:, :6], J[:, 6:])
    except np.linalg.LinAlgError:
        return None
    S_wrench = ptan[:, :, :6] @ dw_load
    S_load = load.columns(S_wrench)
    S_tau = ptan[:, :, :6] @ dw_tau + ptan[:, :, 6:]
    i, w = _interp_index(result.s, s)
    n = s.size
    pos = ev.traj[:, 0:3]
    pred = pos[i] * (1 - w)[:, None] + pos[i + 1] * w[:, None]
    A = (S_load[i] * (1 - w)[:, None, None] + S_load[i + 1] * w[:, None, None]).reshape(3 * n, -1)
    Bt = (S_tau[i] * (1 - w)[:, None, None] + S_tau[i + 1] * w[:, None, None]).reshape(3 * n, nt)
    moment_col = None
    if not load.moment and axis is not None and axis_std > 0:
        Sm = S_wrench[:, :, 3:] @ axis  # (nodes, 3)
        moment_col = (Sm[i] * (1 - w)[:, None] + Sm[i + 1] * w[:, None]).reshape(-1)
    return _Linear(key, s.copy(), x.copy(), tau.copy(), float(d), pred.reshape(-1), A, Bt,
                   load, prior, result, _stiffness_column(model, result, s), moment_col,
                   axis_std)


STIFFNESS_STEP = 1e-3  # relative step of the body modulus for its shape column
_stiffer_models: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _stiffness_column(model: TDCTModel, result: ForwardResult, s: Array) -> Array | None:
    """d (model positions at ``s``) / d ln(E_body) at ``result`` (3N,), by a forward
    difference against a copy of the model whose body is ``STIFFNESS_STEP`` stiffer: the
    shape's sensitivity to the model error no load fit can remove (the sag of load and
    self-weight both scale with 1/EI)."""
    stiffer = _stiffer_models.get(model)
    if stiffer is None:
        stiffer = TDCTModel(model.params.body_stiffer(1 + STIFFNESS_STEP))
        _stiffer_models[model] = stiffer
    with np.errstate(all="ignore"):
        other = stiffer.solve(result.tensions, result.depth, tip_force=result.tip_force,
                              tip_moment=result.tip_moment, guess=result, stability=False)
    if not other.converged:
        return None
    i, w = _interp_index(result.s, s)

    def at(pos: Array) -> Array:
        return (pos[i] * (1 - w)[:, None] + pos[i + 1] * w[:, None]).reshape(-1)
    return (at(other.positions) - at(result.positions)) / STIFFNESS_STEP


def _check_shape(s: ArrayLike, positions: ArrayLike, length: float) -> tuple[Array, Array, str]:
    try:
        s = np.asarray(s, dtype=float).reshape(-1)
        pos = np.asarray(positions, dtype=float)
    except (TypeError, ValueError) as exc:
        return np.zeros(0), np.zeros((0, 3)), f"shape is not numeric: {exc}"
    if pos.ndim != 2 or pos.shape[1] != 3:
        return s, pos, f"positions must be N x 3, got shape {pos.shape}"
    if s.size != pos.shape[0]:
        return s, pos, f"{s.size} arc lengths for {pos.shape[0]} positions"
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(pos))):
        bad = int(np.sum(~np.isfinite(s)) + np.sum(~np.all(np.isfinite(pos), axis=1)))
        return s, pos, f"shape has non-finite values ({bad} NaN/inf entries)"
    if s.size < MIN_POINTS:
        return s, pos, f"too few points: {s.size} (need >= {MIN_POINTS})"
    tol = 1e-6
    if np.any(s < -tol) or np.any(s > length + tol):
        return s, pos, (f"arc lengths outside [0, L = {length}]: "
                        f"{float(s.min()):.4g}..{float(s.max()):.4g} m")
    return np.clip(s, 0.0, length), pos, ""


def estimate_tip_load(model: TDCTModel, s: ArrayLike, positions: ArrayLike,
                      tensions: ArrayLike, depth: float, *, noise: float = 2e-4,
                      load: str = "force", moment: bool = False,
                      guess: LoadEstimate | ArrayLike | None = None, prior_std: float = 5.0,
                      moment_std: float = 2e-4, offset_std: float = 5e-5,
                      max_iter: int = 30, max_step: float = 0.5, min_information: float = 4.0,
                      chi2_tol: float = 1e-3, stiffness_std: float = 0.03) -> LoadEstimate:
    """Estimate the tip load from a measured shape (positions at arc lengths ``s``).

    Args:
        s, positions: the measured backbone, (N,) m and (N, 3) m in ``tdct_base``.
        tensions, depth: the actuation measured with the shape (N, m).
        noise: sensor noise per coordinate, m (> 0).
        load: ``force`` (the 3 force components) or ``mass`` (a payload: a force along
            gravity, one parameter; the shape then need not resolve the force along the
            backbone, which it barely sees).
        moment: also estimate a tip moment, as a nuisance that absorbs a moment-like model
            error (a wrong tendon offset r makes the tendons' moment wrong by tau dr);
            otherwise the load is a point force.
        moment_std, offset_std: the moment's prior std is ``moment_std + offset_std *
            sum(tensions)`` (N m): how wrong the model's moment can be (Rucker & Webster weigh
            the model's error the same way), so at zero tension it is held near zero.
        guess: a previous estimate (or a force) to start from; the stream's warm start.
        prior_std: std of the zero-mean prior on each load component as an equivalent tip
            force (N; moments / L), Rucker & Webster's a-priori covariance; large = weak.
        max_step: largest load change per iteration (equivalent N): a trust region, since
            the shape is far from linear in the load when the robot sags.
        min_information: a component is identifiable when the prior's std is at least this
            many times the estimate's (the measurement, not the prior, determines it).
        chi2_tol: stop when an iteration improves the fit by less than this (chi-square:
            squared residual / noise^2), far below what the noise can tell apart.
        stiffness_std: how well the body's stiffness is known (relative, 1 sigma; 3 %
            uncalibrated silicone): marginalised into the covariance, so ``tip_mass_std``
            covers the error a stiffer or softer robot makes (0: noise and residual only).

    Never raises for bad data: ``converged`` false and ``message`` say what is wrong.
    """
    t0 = time.perf_counter()
    L = model.length
    s, pos, why = _check_shape(s, positions, L)
    n = int(s.size)
    if why:
        return _failed(why, n, t0)
    if not (math.isfinite(stiffness_std) and stiffness_std >= 0):
        return _failed(f"stiffness_std must be a number >= 0, got {stiffness_std!r}", n, t0)
    if not (math.isfinite(noise) and noise > 0):
        return _failed(f"noise must be a positive number of metres, got {noise!r}", n, t0)
    try:
        tau, d, _, _ = model.check_inputs(tensions, depth)
    except ValueError as exc:
        return _failed(f"bad actuation: {exc}", n, t0)
    # the tendons' moment on the body, sum tau_i r_i x e3 (base frame): the direction a wrong
    # tendon offset or bending stiffness errs in; a moment nuisance only along it
    tm = np.cross(tau @ np.asarray(model.params.tendon_positions, dtype=float), [0.0, 0.0, 1.0])
    tmn = float(np.linalg.norm(tm))
    # (a net pull of a few mN, the force sensors' noise around slack tendons, has no
    # direction: no nuisance then, rather than one along the noise)
    axes = (tm / tmn).reshape(3, 1) if tmn > MOMENT_AXIS_MIN else np.zeros((3, 0))
    try:
        par = _Load(load, moment, np.asarray(model.params.gravity, dtype=float), model.length,
                    axes)
    except ValueError as exc:
        return _failed(str(exc), n, t0)
    p = par.p
    g = np.asarray(model.params.gravity, dtype=float)
    gn2 = float(g @ g)
    x = np.zeros(p)
    f0 = None
    if isinstance(guess, LoadEstimate):
        if guess.converged:
            f0 = guess.tip_force
            if par.moment and np.all(np.isfinite(guess.tip_moment)):
                x[par.q:] = par.Bm.T @ guess.tip_moment
    elif guess is not None:
        g0 = np.asarray(guess, dtype=float).reshape(-1)
        if g0.size >= 3 and np.all(np.isfinite(g0[:3])):
            f0 = g0[:3]
    if f0 is not None:
        x[:par.q] = f0 if load == "force" else float(f0 @ g) / gn2
    stds = np.full(p, float(prior_std))  # per parameter, equivalent N
    if par.moment:
        stds[par.q:] = (moment_std + offset_std * float(np.sum(tau))) / L
    prior = np.diag((noise * par.scale / stds) ** 2)  # noise-normalised units
    key = (id(model), load, bool(moment), float(noise), float(prior_std), float(moment_std),
           float(offset_std), float(stiffness_std))
    lin = guess._linear if isinstance(guess, LoadEstimate) else None
    if lin is not None and lin.usable(key, s, tau, d, par):
        # the stream's case: the actuation as at the last estimate, a new frame: one linear
        # least-squares step in the previous linearisation, if the load moved little
        r0 = pos.reshape(-1) - (lin.pred0 + lin.Bt @ (tau - lin.tau0))
        H = lin.A.T @ lin.A + lin.prior
        try:
            dx = np.linalg.solve(H, lin.A.T @ r0 - lin.prior @ lin.x0)
        except np.linalg.LinAlgError:
            dx = None
        if dx is not None and float(np.linalg.norm(dx * lin.load.scale)) <= REUSE_STEP:
            return _assemble(lin.A, r0 - lin.A @ dx, lin.result, lin.x0 + dx, lin.load,
                             lin.prior, noise, n, True, "converged (linearised at the last "
                             "estimate)", 0, t0, min_information, prior_std, g, lin,
                             reused=True, stiffness_std=stiffness_std)
        if dx is not None and np.all(np.isfinite(dx)) and lin.load.p == p:
            x = lin.x0 + dx  # a better start for the full fit
    state = _linearise(model, tau, d, x, par, s, pos, guess.result
                       if isinstance(guess, LoadEstimate) and guess.result is not None
                       and guess.result.converged else None)
    if isinstance(state, str):
        return _failed(state, n, t0, p)
    mu = 1e-3
    it = 0
    converged = False
    why = f"no convergence in {max_iter} iterations"
    while it < max_iter:
        it += 1
        A, resid = state.A, state.resid
        H = A.T @ A + prior
        rhs = A.T @ resid - prior @ x
        cost = state.cost(x, prior)
        accepted = False
        for _try in range(8):  # Levenberg-Marquardt: damp the step until the fit improves
            try:
                dx = np.linalg.solve(H + mu * np.diag(np.diag(H)), rhs)
            except np.linalg.LinAlgError:
                return _failed("singular normal equations: the shape does not identify the "
                               "load", n, t0, p)
            size = float(np.linalg.norm(dx * par.scale))
            if size > max_step:  # trust region: the shape is far from linear in large loads
                dx *= max_step / size
            # the decrease the linear model promises; below chi2_tol nothing is left to gain
            predicted = float(2 * dx @ rhs - dx @ H @ dx) / noise**2
            if predicted < chi2_tol:
                converged = True
                break
            trial = _linearise(model, tau, d, x + dx, par, s, pos, state.result)
            if not isinstance(trial, str) and trial.cost(x + dx, prior) < cost:
                accepted = True
                break
            mu *= 4.0
        if converged:
            break
        if not accepted:
            why = "stalled: no step improves the fit (load outside what the model can solve?)"
            break
        x = x + dx
        state = trial
        mu = max(mu / 4.0, 1e-7)
    A, r_fit, result = state.A, state.resid, state.result
    message = "converged" if converged else why
    linear = (_linearise_full(model, result, x, par, s, key, prior,
                              axes[:, 0] if axes.shape[1] else None,
                              moment_std + offset_std * float(np.sum(tau)))
              if converged else None)
    return _assemble(A, r_fit, result, x, par, prior, noise, n, converged, message, it, t0,
                     min_information, prior_std, g, linear, stiffness_std=stiffness_std)


def _assemble(A: Array, r_fit: Array, result: ForwardResult, x: Array, par: _Load,
              prior: Array, noise: float, n: int, converged: bool, message: str, it: int,
              t0: float, min_information: float, prior_std: float, g: Array,
              linear: _Linear | None, *, reused: bool = False,
              stiffness_std: float = 0.0) -> LoadEstimate:
    """The estimate at ``x`` from the fit's sensitivity ``A`` and residual ``r_fit``:
    covariance, mass, identifiability.

    The covariance covers the model's error as well as the noise: (1) a residual above the
    sensor noise is model error, smooth along the backbone, so its excess variance counts
    ``(1 + rho) / (1 - rho)`` times (rho: the residual's correlation between neighbouring
    points; a white residual adds nothing); (2) the body's stiffness, known to
    ``stiffness_std`` (relative, 1 sigma), is marginalised: the load shifts by
    ``H^-1 A^T c`` per unit of its log (``c``: the shape's sensitivity to it), an error no
    load fit can remove; (3) without the tendon-moment nuisance, that moment error (a tendon
    offset or a stiffness a little off, with the nuisance's own prior std) is marginalised
    the same way instead of fitted."""
    p = par.p
    gn2 = float(g @ g)
    rms_point = float(np.sqrt(np.sum(r_fit**2) / n))
    dof = max(3 * n - p, 1)
    s2 = float(np.sum(r_fit**2) / dof)
    R = r_fit.reshape(n, 3)
    den = float(np.sum(R * R))
    rho = min(max(float(np.sum(R[1:] * R[:-1])) / den, 0.0), 0.99) if den > 0 else 0.0
    sigma2 = noise**2 + max(0.0, s2 - noise**2) * (1 + rho) / (1 - rho)
    H = A.T @ A + prior * (sigma2 / noise**2)
    try:
        cov = sigma2 * np.linalg.inv(H)
        stiff = None
        col = linear.stiffness if linear is not None else None
        if col is not None and stiffness_std > 0:
            stiff = np.linalg.solve(A.T @ A + prior, A.T @ col)
            cov = cov + stiffness_std**2 * np.outer(stiff, stiff)
        mcol = linear.moment_col if linear is not None else None
        if mcol is not None:  # (3) the tendon-moment error, when it is not fitted
            gm = np.linalg.solve(A.T @ A + prior, A.T @ mcol)
            cov = cov + linear.moment_std**2 * np.outer(gm, gm)
    except np.linalg.LinAlgError:
        return _failed("singular normal equations: the shape does not identify the load", n,
                       t0, p)
    f, mt = par.wrench(x)
    cov_f = par.B @ cov[:par.q, :par.q] @ par.B.T
    mass = mass_from_force(f, g)
    mass_std = (float(np.sqrt(max(float(g @ cov_f @ g), 0.0))) / gn2 if gn2 > 0 else math.nan)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * par.scale
    weak = [k for k in range(par.q) if std[k] * min_information > prior_std]
    if converged and weak:
        converged = False
        message = ("unidentifiable: the shape does not determine "
                   + ", ".join(par.names[k] for k in weak)
                   + " (std " + ", ".join(f"{std[k]:.3g}" for k in weak)
                   + f" N-equivalent vs prior {prior_std:g})")
    notes = []
    if s2 > noise**2 * (1 + 3 * math.sqrt(2 / dof)):  # chi-square well above its spread
        notes.append(f"the fit residual ({math.sqrt(s2) * 1e3:.3f} mm) is above the sensor "
                     f"noise ({noise * 1e3:.3f} mm): the model differs from the robot, and "
                     "the std includes that error")
    if stiff is not None and gn2 > 0:
        stiff_f = par.B @ stiff[:par.q]
        stiff_mass = stiffness_std * abs(float(g @ stiff_f)) / gn2
        if stiff_mass > 0.5 * mass_std:
            notes.append(f"the shape cannot tell this load from a {stiffness_std:.0%} error "
                         f"of the body's stiffness ({stiff_mass * 1e3:.2f} g of the "
                         f"{mass_std * 1e3:.2f} g std): calibrate the model "
                         "(tdct-analyze --calibrate) to narrow it")
    return LoadEstimate(converged, message, f, mt, cov_f, cov, rms_point, mass, it, n,
                        time.perf_counter() - t0, result,
                        _linear=linear if converged else None, reused=reused,
                        tip_mass_std=mass_std, model_error="; ".join(notes))
