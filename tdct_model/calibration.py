"""Calibration: fit robot parameters to measured shapes (the paper's Sec. 3.2, generalised).

A *case* is the inputs of one experiment (tensions, insertion depth, tip wrench) with the
measured backbone shape as arc lengths ``s_k`` and positions ``p_exp(s_k)`` (frame
``tdct_base``). The model shape is resampled *at the measured arc lengths* by cubic Hermite
interpolation between the solver's nodes (node positions and tangents ``p' = R v``; error
~1e-7 m at 50 steps, far below the FBG noise). The arc length is the model's material
(reference) coordinate.

The fit minimises the sum of squared point residuals ``p(s_k) - p_exp(s_k)`` over all cases
(each measured point counts once; Eq. (39) RMSE per case is reported), over a chosen subset
of ``RobotParams`` fields in log space (``value = value0 * exp(theta)``), with scipy's
``least_squares`` (trust-region reflective, bounded to value0 / 20 .. value0 * 20 and the
fields' own validity). The Jacobian is by central differences of warm-started forward
solves. Standard errors: ``sigma^2 (J^T J)^-1`` at the optimum with ``sigma^2 = SSR /
(m - n)``, mapped to the parameter's units (``se = value * se_theta``). They assume
independent point errors; correlated shape-sensor errors make them optimistic.

The cases and their files (CSV / JSON, ``docs/inverse.md``) are
:mod:`tdct_model.calibration_cases`; their names are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .calibration_cases import ShapeCase, check_cases, load_cases, save_cases
from .forward_model import ForwardResult, TDCTModel
from .params import RobotParams

__all__ = [
    "DEFAULT_FIT",
    "FITTABLE",
    "CalibrationResult",
    "ShapeCase",
    "calibrate",
    "case_errors",
    "check_cases",
    "check_fit",
    "load_cases",
    "model_shape_at",
    "save_cases",
    "synthetic_cases",
]

Array = NDArray[np.float64]
DEFAULT_FIT = ("body_youngs_modulus",)
FITTABLE = (
    "body_youngs_modulus",
    "tendon_offset",
    "body_linear_density",
    "backbone_youngs_modulus",
    "backbone_linear_density",
    "body_diameter",
    "length",
    "body_bending_stiffness",
    "body_torsional_stiffness",
    "body_axial_stiffness",
    "body_shear_stiffness",
)
# fields that shape the body's section only when it is derived from the diameters and moduli
_DERIVED_SECTION = ("body_youngs_modulus", "body_diameter")
_LOG_BOUND = math.log(20.0)


# =========================================================================== shapes
def model_shape_at(result: ForwardResult, s: ArrayLike) -> Array:
    """Model positions at arc lengths ``s`` (cubic Hermite on nodes with p' = R v)."""
    s = np.asarray(s, dtype=float)
    S = result.s
    P = result.positions
    dP = np.einsum("kij,kj->ki", result.rotations, result.strains[:, :3])
    j = np.clip(np.searchsorted(S, s, side="right") - 1, 0, len(S) - 2)
    h = S[j + 1] - S[j]
    t = np.clip((s - S[j]) / h, 0.0, 1.0)[:, None]
    t2, t3 = t * t, t * t * t
    h = h[:, None]
    return ((2 * t3 - 3 * t2 + 1) * P[j] + (t3 - 2 * t2 + t) * h * dP[j]
            + (-2 * t3 + 3 * t2) * P[j + 1] + (t3 - t2) * h * dP[j + 1])


def _tip_index(case: ShapeCase) -> int:
    return int(np.argmax(case.s))


def case_errors(model: TDCTModel, case: ShapeCase,
                guess: ForwardResult | None = None) -> tuple[float, float, ForwardResult]:
    """(RMSE Eq. 39, tip error, forward result) of one case, m. Tip error: at the measured
    point of largest arc length."""
    fr = model.solve(case.tensions, case.depth, tip_force=case.tip_force,
                     tip_moment=case.tip_moment, guess=guess)
    if not fr.converged:
        return math.inf, math.inf, fr
    e = model_shape_at(fr, case.s) - case.positions
    rmse = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    tip = float(np.linalg.norm(e[_tip_index(case)]))
    return rmse, tip, fr


def synthetic_cases(model: TDCTModel, inputs: Sequence[tuple[ArrayLike, float]]
                    | Sequence[tuple[ArrayLike, float, ArrayLike]], *, spacing: float = 0.004,
                    noise: float = 0.2e-3, seed: int | None = 0) -> list[ShapeCase]:
    """Cases made with the forward model: shapes every ``spacing`` m of arc length plus
    Gaussian noise of ``noise`` m per coordinate. ``inputs``: (tensions, depth[, tip_force])."""
    rng = np.random.default_rng(seed)
    L = model.length
    s = np.linspace(0.0, L, int(round(L / spacing)) + 1)
    out = []
    prev = None
    for k, item in enumerate(inputs):
        tau, d = item[0], item[1]
        f = item[2] if len(item) > 2 else None  # type: ignore[misc]
        fr = model.solve(tau, d, tip_force=f, guess=prev)
        if not fr.converged:
            msg = f"synthetic case {k}: forward solve failed ({fr.message})"
            raise RuntimeError(msg)
        prev = fr
        pos = model_shape_at(fr, s) + rng.normal(0.0, noise, (s.size, 3))
        out.append(ShapeCase(fr.tensions.copy(), fr.depth, s.copy(), pos, fr.tip_force.copy(),
                             fr.tip_moment.copy(), f"case{k + 1}"))
    return out


# =========================================================================== fit
@dataclass(frozen=True)
class CalibrationResult:
    """Fitted values and standard errors (parameter units), and errors before/after (m)."""

    converged: bool
    message: str
    fit: tuple[str, ...]
    initial: dict[str, float]
    fitted: dict[str, float]
    standard_errors: dict[str, float]
    correlation: Array
    params: RobotParams
    sigma: float
    rmse_before: float
    rmse_after: float
    cases: list[dict[str, Any]]
    nfev: int
    n_points: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "converged": self.converged,
            "message": self.message,
            "fit": list(self.fit),
            "initial": self.initial,
            "fitted": self.fitted,
            "standard_errors": self.standard_errors,
            "relative_standard_errors": {k: self.standard_errors[k] / self.fitted[k]
                                         for k in self.fit},
            "correlation": self.correlation.tolist(),
            "sigma": self.sigma,
            "rmse_before": self.rmse_before,
            "rmse_after": self.rmse_after,
            "mean_case_rmse_before": float(np.mean([c["rmse_before"] for c in self.cases])),
            "mean_case_rmse_after": float(np.mean([c["rmse_after"] for c in self.cases])),
            "mean_tip_error_before": float(np.mean([c["tip_error_before"] for c in self.cases])),
            "mean_tip_error_after": float(np.mean([c["tip_error_after"] for c in self.cases])),
            "cases": self.cases,
            "nfev": self.nfev,
            "n_points": self.n_points,
        }


def check_fit(fit: Sequence[str] | str) -> tuple[str, ...]:
    if isinstance(fit, str):
        fit = [f.strip() for f in fit.split(",") if f.strip()]
    fit = tuple(fit)
    if not fit:
        raise ValueError("--fit: name at least one parameter")
    for name in fit:
        if name not in FITTABLE:
            msg = f"cannot fit {name!r}; fittable: {', '.join(FITTABLE)}"
            raise ValueError(msg)
    if len(set(fit)) != len(fit):
        msg = f"fit lists a parameter twice: {', '.join(fit)}"
        raise ValueError(msg)
    return fit


def _upper(name: str, params: RobotParams) -> float:
    """Largest valid value of a field (validity of RobotParams), or inf."""
    if name == "tendon_offset" and not params.section_given:
        return 0.999 * params.body_diameter / 2
    return math.inf


def _check_fit_applies(params: RobotParams, fit: tuple[str, ...]) -> None:
    """Refuse a field that cannot move the model (a fit along it would be singular)."""
    for name in fit:
        if params.section_given and name in _DERIVED_SECTION:
            msg = (f"cannot fit {name}: this robot's section is given by its stiffnesses "
                   f"(fit body_bending_stiffness etc. instead)")
            raise ValueError(msg)
        if getattr(params, name) is None:
            msg = (f"cannot fit {name}: the robot does not give it (its section comes from "
                   f"the diameters and moduli)")
            raise ValueError(msg)
        if name == "tendon_offset" and params.tendon_offsets is not None:
            msg = "cannot fit tendon_offset: the robot gives one offset per tendon (tendon_offsets)"
            raise ValueError(msg)


class _Problem:
    def __init__(self, params: RobotParams, cases: Sequence[ShapeCase], fit: tuple[str, ...]):
        self.base = params
        self.cases = list(cases)
        self.fit = fit
        self.v0 = np.array([float(getattr(params, n)) for n in fit])
        if np.any(self.v0 <= 0):
            bad = fit[int(np.argmax(self.v0 <= 0))]
            msg = f"cannot fit {bad}: its starting value must be > 0 (log-space fit)"
            raise ValueError(msg)
        self.guesses: list[ForwardResult | None] = [None] * len(self.cases)
        self.m = 3 * sum(c.s.size for c in self.cases)
        self.nfev = 0

    def params_at(self, theta: Array) -> RobotParams:
        vals = self.v0 * np.exp(theta)
        return self.base.replace(**{n: float(v) for n, v in zip(self.fit, vals, strict=True)})

    def residual(self, theta: Array, *, keep: bool = True) -> Array:
        self.nfev += 1
        try:
            model = TDCTModel(self.params_at(theta))
        except ValueError:
            return np.full(self.m, 1.0)
        parts = []
        for k, c in enumerate(self.cases):
            fr = model.solve(c.tensions, c.depth, tip_force=c.tip_force,
                             tip_moment=c.tip_moment, guess=self.guesses[k])
            if not fr.converged:
                parts.append(np.full(3 * c.s.size, 1.0))  # 1 m: pushes the fit away
                continue
            if keep:
                self.guesses[k] = fr
            parts.append((model_shape_at(fr, c.s) - c.positions).ravel())
        return np.concatenate(parts)

    def jacobian(self, theta: Array, h: float = 1e-4) -> Array:
        J = np.empty((self.m, theta.size))
        for j in range(theta.size):
            e = np.zeros_like(theta)
            e[j] = h
            J[:, j] = (self.residual(theta + e, keep=False)
                       - self.residual(theta - e, keep=False)) / (2 * h)
        return J


def _unidentifiable(J: Array, fit: tuple[str, ...]) -> list[str]:
    """Fields the data cannot determine: the residual's sensitivity to them vanishes (all of
    them at once when J is rank-deficient: a combination is not determined)."""
    col = np.linalg.norm(J, axis=0)
    scale = float(col.max()) if col.size else 0.0
    if not np.all(np.isfinite(col)) or scale <= 1e-12:
        return list(fit)
    blind = [n for n, c in zip(fit, col, strict=True) if c <= 1e-9 * scale]
    if blind:
        return blind
    sv = np.linalg.svd(J / col, compute_uv=False)
    return list(fit) if sv[-1] <= 1e-9 * sv[0] else []


def calibrate(params: RobotParams, cases: Sequence[ShapeCase],
              fit: Sequence[str] | str = DEFAULT_FIT) -> CalibrationResult:
    """Fit ``fit`` (RobotParams field names) to measured shapes by least squares.

    Raises:
        ValueError: unknown/unfittable field names or bad cases.
    """
    from scipy.optimize import least_squares

    fit = check_fit(fit)
    _check_fit_applies(params, fit)
    check_cases(cases, params)
    prob = _Problem(params, cases, fit)
    ub = np.array([min(_LOG_BOUND, math.log(_upper(n, params) / v) if math.isfinite(
        _upper(n, params)) else _LOG_BOUND) for n, v in zip(fit, prob.v0, strict=True)])
    lb = np.full(len(fit), -_LOG_BOUND)
    theta0 = np.zeros(len(fit))
    r0 = prob.residual(theta0)
    sol = least_squares(prob.residual, theta0, jac=lambda th: prob.jacobian(th),
                        bounds=(lb, np.maximum(ub, 1e-12)), method="trf", x_scale=1.0,
                        xtol=1e-10, ftol=1e-12, gtol=1e-12, max_nfev=100)
    theta = sol.x
    r1 = prob.residual(theta)
    J = prob.jacobian(theta)
    n = len(fit)
    dof = max(prob.m - n, 1)
    ssr = float(r1 @ r1)
    sigma2 = ssr / dof
    try:
        cov = sigma2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((n, n), math.inf)
    se_theta = np.sqrt(np.abs(np.diag(cov)))
    vals = prob.v0 * np.exp(theta)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_theta, se_theta)
    fitted_params = prob.params_at(theta)
    # per-case errors before / after
    m0, m1 = TDCTModel(params), TDCTModel(fitted_params)
    rows = []
    for c in cases:
        rb, tb, _ = case_errors(m0, c)
        ra, ta, _ = case_errors(m1, c)
        rows.append({"name": c.name, "n_points": int(c.s.size), "rmse_before": rb,
                     "rmse_after": ra, "tip_error_before": tb, "tip_error_after": ta})
    npts = prob.m // 3
    at_bound = np.any(np.isclose(theta, lb, atol=1e-9) | np.isclose(theta, ub, atol=1e-9))
    blind = _unidentifiable(J, fit)
    ok = (bool(sol.success) and bool(np.all(np.isfinite(r1))) and not at_bound and not blind
          and bool(np.all(np.isfinite(se_theta))))
    msg = sol.message if not at_bound else (
        f"{sol.message}; a parameter ended on its bound (value0/20 .. value0*20)")
    if blind:
        msg = (f"not identifiable from these points: the measured positions do not depend on "
               f"{', '.join(blind)} (e.g. only points at s = 0, the clamped base); give "
               "points along the robot")
    elif not np.all(np.isfinite(se_theta)):
        msg = f"{msg}; standard errors are infinite (the fit is not determined by the data)"
    return CalibrationResult(
        converged=ok, message=str(msg), fit=fit,
        initial={k: float(v) for k, v in zip(fit, prob.v0, strict=True)},
        fitted={k: float(v) for k, v in zip(fit, vals, strict=True)},
        standard_errors={k: float(v * s) for k, v, s in zip(fit, vals, se_theta, strict=True)},
        correlation=corr, params=fitted_params, sigma=math.sqrt(sigma2),
        rmse_before=float(np.sqrt(r0 @ r0 / npts)), rmse_after=float(np.sqrt(r1 @ r1 / npts)),
        cases=rows, nfev=prob.nfev, n_points=npts)
