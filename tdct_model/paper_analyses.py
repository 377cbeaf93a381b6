"""The paper's analyses (Sections 3-5, Figs 8-14, Table 3, Eq. 44) on top of the forward solver.

Every function returns plain dataclasses of numpy arrays in SI units (m, N, kg, rad, m/N).
Consecutive solves along a sweep are warm started from the previous converged solution
(``guess=``); a solve that did not converge is never used as a guess and is reported as such
(``converged`` arrays / fields), never silently dropped.

Tip masses hang at the tip: a mass ``m`` (kg) is the world-frame tip force
``(0, -m * 9.81, 0)`` N (the rig is horizontal, the weight pulls along -y; see
:func:`tip_weight`). The robot's own weight follows the ``gravity`` parameter.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .tip_compliance import compliance
from .forward_model import ForwardResult, TDCTModel
from .number_checks import finite_float

__all__ = [
    "FIG9_DEPTHS",
    "FIG9_TENSIONS",
    "STANDARD_GRAVITY",
    "TABLE3_DEPTHS",
    "TABLE3_TENSIONS",
    "TABLE3_TIP_LOADS",
    "TABLE3_TIP_MASSES",
    "ComplianceVsDepth",
    "DeltaYMax",
    "LoadCapacity",
    "OptimalDepth",
    "Sweep",
    "SweepRow",
    "TipPoseGrid",
    "Workspace",
    "compliance_vs_depth",
    "delta_y_max",
    "load_capacity",
    "optimal_depth",
    "table3",
    "tendon_tensions",
    "tip_pose_grid",
    "tip_weight",
    "workspace",
]

Array = NDArray[np.float64]

STANDARD_GRAVITY = 9.81
"""m/s^2: the weight of a tip mass is ``(0, -m * STANDARD_GRAVITY, 0)`` N."""

# Table 3 of the paper: 5 tensions x 4 depths x 3 tip loads = 60 cases, tendon 1.
TABLE3_TENSIONS: tuple[float, ...] = (0.0, 3.0, 6.0, 8.0, 10.0)  # N
TABLE3_DEPTHS: tuple[float, ...] = (0.0, 0.040, 0.080, 0.120)  # m
TABLE3_TIP_MASSES: tuple[float, ...] = (0.0, 0.020, 0.050)  # kg (0 g, 20 g, 50 g)
TABLE3_TIP_LOADS: tuple[float, ...] = (0.0, 0.20, 0.49)  # N, as printed in Table 3

# Fig 9: tension 0..10 N step 1 N, depth 0..150 mm step 10 mm = 176 cases, no tip load.
FIG9_TENSIONS: tuple[float, ...] = tuple(float(t) for t in range(11))
FIG9_DEPTHS: tuple[float, ...] = tuple(round(0.01 * k, 10) for k in range(16))


# --------------------------------------------------------------------------- small helpers
def tip_weight(mass: float) -> Array:
    """World-frame tip force of a mass (kg) hung at the tip: ``(0, -m g, 0)`` N."""
    m = float(mass)
    if not math.isfinite(m) or m < 0:
        msg = f"tip_mass must be a finite mass >= 0 kg, got {mass!r}"
        raise ValueError(msg)
    return np.array([0.0, -m * STANDARD_GRAVITY, 0.0])


def tendon_tensions(model: TDCTModel, tension: float | ArrayLike, tendon: int = 1) -> Array:
    """Tension vector (one entry per tendon, N).

    A scalar goes on tendon ``tendon`` (1-based), the others are slack; a sequence of
    ``n_tendons`` values is used as given (``tendon`` is then ignored).

    Raises:
        ValueError: bad tendon index, wrong count, NaN/inf or negative tension.
    """
    nt = model.n_tendons
    arr = np.asarray(tension, dtype=float)
    if arr.ndim == 0:
        if isinstance(tendon, bool) or not isinstance(tendon, (int, np.integer)) \
                or not 1 <= int(tendon) <= nt:
            msg = f"tendon must be an integer in 1..{nt}, got {tendon!r}"
            raise ValueError(msg)
        out = np.zeros(nt)
        out[int(tendon) - 1] = float(arr)
    else:
        out = arr.reshape(-1).astype(float)
    for i, t in enumerate(out.tolist()):
        if math.isfinite(t) and t < 0:
            msg = f"tensions[{i}] must be >= 0 N (tendons only pull), got {t!r}"
            raise ValueError(msg)
    # the solver's validation names the field and value (count, finite, >= 0)
    model.check_inputs(out, 0.0)
    return out


def _check_depths(model: TDCTModel, depths: Iterable[float]) -> Array:
    d = np.asarray(list(depths), dtype=float).reshape(-1)
    for x in d:
        model.check_inputs(np.zeros(model.n_tendons), x)
    return d


def _guess(prev: ForwardResult | None) -> ForwardResult | None:
    return prev if prev is not None and prev.converged else None


class _WarmSolver:
    """Solves at one (tensions, tip force) for varying depth or mass, warm starting each
    solve from the converged solution whose scalar parameter is nearest."""

    def __init__(self, model: TDCTModel) -> None:
        self.model = model
        self.cache: list[tuple[float, ForwardResult]] = []

    def solve(self, key: float, tensions: Array, depth: float, tip_force: Array) -> ForwardResult:
        guess = None
        if self.cache:
            guess = min(self.cache, key=lambda kv: abs(kv[0] - key))[1]
        res = self.model.solve(tensions, depth, tip_force=tip_force, guess=guess)
        if res.converged:
            self.cache.append((key, res))
        return res


class AnalysisError(RuntimeError):
    """An analysis could not be completed because a forward solve did not converge."""


def _require(res: ForwardResult, what: str) -> ForwardResult:
    if not res.converged:
        msg = (f"{what}: forward solve did not converge (tensions={res.tensions.tolist()}, "
               f"depth={res.depth!r}, tip_force={res.tip_force.tolist()}): {res.message}")
        raise AnalysisError(msg)
    return res


# --------------------------------------------------------------------------- sweep
@dataclass(frozen=True)
class SweepRow:
    """One solved case of a sweep. SI units; ``tip_angle`` is theta_tip (rad)."""

    index: int
    tensions: tuple[float, ...]
    depth: float
    tip_mass: float
    tip_x: float
    tip_y: float
    tip_z: float
    tip_angle: float
    converged: bool
    residual: float
    iterations: int
    message: str
    result: ForwardResult | None = field(default=None, repr=False, compare=False)

    @property
    def tip_position(self) -> Array:
        return np.array([self.tip_x, self.tip_y, self.tip_z])

    def as_dict(self) -> dict:
        out = asdict(self)
        out.pop("result")
        out["tensions"] = list(self.tensions)
        return out


class Sweep:
    """A grid of cases: every tension (vector) x tip mass x depth, solved with warm starts.

    Order: tip mass (outer), tension, depth (inner). Along the depths of one tension the
    previous converged solution is the guess; the first depth of a tension starts from the
    first depth of the previous tension.

    Args:
        tensions: scalars (put on ``tendon``) or full tension vectors.
        depths: insertion depths, m. tip_masses: kg hung at the tip.
        progress: show a tqdm bar on stderr. keep_results: keep each ForwardResult in its row.

    Raises:
        ValueError: at construction, for any bad input (nothing is solved yet).
    """

    def __init__(self, model: TDCTModel, tensions: Iterable[float | ArrayLike],
                 depths: Iterable[float], tip_masses: Iterable[float] = (0.0,), *,
                 tendon: int = 1, progress: bool = False, keep_results: bool = False) -> None:
        self.model = model
        self.tensions = [tendon_tensions(model, t, tendon) for t in tensions]
        self.depths = _check_depths(model, depths)
        self.tip_masses = np.asarray([float(m) for m in tip_masses], dtype=float)
        self.forces = [tip_weight(m) for m in self.tip_masses]
        self.progress = progress
        self.keep_results = keep_results

    def __len__(self) -> int:
        return len(self.tensions) * len(self.depths) * len(self.tip_masses)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(tip masses, tensions, depths): the order rows come in."""
        return len(self.tip_masses), len(self.tensions), len(self.depths)

    def __iter__(self) -> Iterator[SweepRow]:
        from tqdm import tqdm

        bar = tqdm(total=len(self), file=sys.stderr, disable=not self.progress,
                   unit="case", leave=False, dynamic_ncols=True)
        index = 0
        try:
            for mass, force in zip(self.tip_masses, self.forces, strict=True):
                first_prev: ForwardResult | None = None
                for tau in self.tensions:
                    prev = first_prev
                    for k, d in enumerate(self.depths):
                        res = self.model.solve(tau, d, tip_force=force, guess=_guess(prev))
                        if res.converged:
                            prev = res
                            if k == 0:
                                first_prev = res
                        p = res.tip_position
                        yield SweepRow(
                            index=index, tensions=tuple(float(t) for t in tau), depth=float(d),
                            tip_mass=float(mass), tip_x=float(p[0]), tip_y=float(p[1]),
                            tip_z=float(p[2]), tip_angle=float(res.tip_angle),
                            converged=res.converged, residual=float(res.residual),
                            iterations=res.iterations, message=res.message,
                            result=res if self.keep_results else None)
                        index += 1
                        bar.update(1)
        finally:
            bar.close()

    def rows(self) -> list[SweepRow]:
        return list(self)


def table3(model: TDCTModel, *, tendon: int = 1, progress: bool = False) -> list[SweepRow]:
    """The paper's 60 Table 3 input cases (tendon 1, tensions x depths x tip masses)."""
    return Sweep(model, TABLE3_TENSIONS, TABLE3_DEPTHS, TABLE3_TIP_MASSES, tendon=tendon,
                 progress=progress).rows()


# --------------------------------------------------------------------------- Fig 9
@dataclass(frozen=True)
class TipPoseGrid:
    """Tip pose over tension x depth (Fig 9). Arrays are (tip mass, tension, depth), m and
    rad; NaN where the solve did not converge (``converged`` says where)."""

    tensions: Array
    depths: Array
    tip_masses: Array
    z_tip: Array
    y_tip: Array
    x_tip: Array
    theta_tip: Array
    converged: NDArray[np.bool_]
    residual: Array


def tip_pose_grid(model: TDCTModel, tensions: Sequence[float], depths: Sequence[float],
                  tendon: int = 1, tip_masses: Sequence[float] = (0.0,), *,
                  progress: bool = False) -> TipPoseGrid:
    """z_tip, y_tip, theta_tip for every tension (on ``tendon``) x depth (x tip mass)."""
    sweep = Sweep(model, tensions, depths, tip_masses, tendon=tendon, progress=progress)
    rows = sweep.rows()
    shape = sweep.shape

    conv = np.array([r.converged for r in rows], dtype=bool).reshape(shape)

    def grid(attr: str) -> NDArray:
        vals = np.array([getattr(r, attr) for r in rows], dtype=float).reshape(shape)
        return np.where(conv, vals, np.nan)

    return TipPoseGrid(
        tensions=np.asarray(tensions, dtype=float), depths=sweep.depths,
        tip_masses=sweep.tip_masses, z_tip=grid("tip_z"), y_tip=grid("tip_y"),
        x_tip=grid("tip_x"), theta_tip=grid("tip_angle"), converged=conv,
        residual=np.array([r.residual for r in rows], dtype=float).reshape(shape))


# --------------------------------------------------------------------------- Fig 8b
@dataclass(frozen=True)
class Workspace:
    """Tip points over tension x depth (Fig 8b). ``points`` is (tension, depth, 3), m; NaN
    where the solve did not converge."""

    tensions: Array
    depths: Array
    points: Array
    converged: NDArray[np.bool_]

    def boundary(self) -> Array:
        """Closed outline of the reached region in the z-y plane, (K, 2) as (z, y).

        Edges of the (tension, depth) grid mapped to the tip: d = first depth over
        increasing tension, tension = last over increasing depth, then back. With one depth
        (or one tension) the outline degenerates to a curve traced forth and back.
        """
        zy = self.points[:, :, [2, 1]]
        edge = [zy[:, 0], zy[-1, 1:], zy[::-1, -1][1:], zy[0, ::-1][1:]]
        return np.concatenate(edge, axis=0)

    def area(self, resolution: float | None = None) -> float:
        """Area (m^2) of the z-y region the tip reaches: the union of the grid cells mapped
        to the tip (the map folds over itself for small tensions, so no shoelace formula),
        rasterised at ``resolution`` m (default 1/1000 of the larger extent). 0 for a curve
        (one depth or one tension); cells with an unconverged corner are left out.
        """
        from matplotlib.path import Path as _Path

        zy = self.points[..., [2, 1]]
        if zy.shape[0] < 2 or zy.shape[1] < 2:
            return 0.0
        flat = zy.reshape(-1, 2)
        ok = np.isfinite(flat).all(axis=1)
        if not ok.any():
            return 0.0
        lo, hi = flat[ok].min(axis=0), flat[ok].max(axis=0)
        h = float(resolution) if resolution else float(max(hi - lo)) / 1000
        if not h > 0:
            return 0.0
        n = np.ceil((hi - lo) / h).astype(int) + 1
        mask = np.zeros((int(n[0]), int(n[1])), dtype=bool)
        for i in range(zy.shape[0] - 1):
            for j in range(zy.shape[1] - 1):
                quad = np.array([zy[i, j], zy[i + 1, j], zy[i + 1, j + 1], zy[i, j + 1]])
                if not np.isfinite(quad).all():
                    continue
                k0 = np.maximum(np.floor((quad.min(axis=0) - lo) / h).astype(int), 0)
                k1 = np.minimum(np.ceil((quad.max(axis=0) - lo) / h).astype(int) + 1, n)
                if (k1 <= k0).any():
                    continue
                cz = lo[0] + (np.arange(k0[0], k1[0]) + 0.5) * h
                cy = lo[1] + (np.arange(k0[1], k1[1]) + 0.5) * h
                gz, gy = np.meshgrid(cz, cy, indexing="ij")
                inside = _Path(quad, closed=False).contains_points(
                    np.column_stack([gz.ravel(), gy.ravel()])).reshape(gz.shape)
                mask[k0[0]:k1[0], k0[1]:k1[1]] |= inside
        return float(mask.sum()) * h * h

    def curve_deviation(self) -> float:
        """Largest distance (m) of a tip point from the d = first-depth curve, in z-y.

        0 when all points lie on that curve (only one depth): a tendon-only robot's tip moves
        along a curve, the insertion DoF spreads it into an area.
        """
        curve = self.points[:, 0][:, [2, 1]]
        curve = curve[np.isfinite(curve).all(axis=1)]
        pts = self.points[:, :, [2, 1]].reshape(-1, 2)
        pts = pts[np.isfinite(pts).all(axis=1)]
        if len(curve) < 2:
            return float(np.max(np.linalg.norm(pts - curve[0], axis=1)))
        a, b = curve[:-1], curve[1:]
        ab = b - a
        t = np.clip(np.einsum("pkj,kj->pk", pts[:, None] - a, ab)
                    / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-300), 0, 1)
        proj = a + t[..., None] * ab
        return float(np.max(np.min(np.linalg.norm(pts[:, None] - proj, axis=2), axis=1)))


def workspace(model: TDCTModel, tensions: Sequence[float], depths: Sequence[float],
              tendon: int = 1, tip_mass: float = 0.0, *, progress: bool = False) -> Workspace:
    """Tip points reached over tension (on ``tendon``) x depth. With d = 0 only: a curve."""
    grid = tip_pose_grid(model, tensions, depths, tendon, (tip_mass,), progress=progress)
    pts = np.stack([grid.x_tip[0], grid.y_tip[0], grid.z_tip[0]], axis=-1)
    return Workspace(grid.tensions, grid.depths, pts, grid.converged[0])


# --------------------------------------------------------------------------- Figs 10-11
@dataclass(frozen=True)
class ComplianceVsDepth:
    """CE semi-axes per (tension, depth): ``semi_axes`` (T, D, 3) ascending (m/N),
    ``axes`` (T, D, 3, 3) unit vectors (rows, same order), ``matrices`` (T, D, 3, 3)."""

    tensions: Array
    depths: Array
    semi_axes: Array
    axes: Array
    matrices: Array
    tip_positions: Array
    converged: NDArray[np.bool_]

    @property
    def major(self) -> Array:
        """Largest semi-axis per case (T, D), m/N (the paper's lambda_2 of Fig 11)."""
        return self.semi_axes[..., -1]


def compliance_vs_depth(model: TDCTModel, tensions: Sequence[float], depths: Sequence[float],
                        tendon: int = 1, tip_mass: float = 0.0, *,
                        progress: bool = False) -> ComplianceVsDepth:
    """Exact compliance ellipsoid semi-axes for every tension x depth (NaN where unsolved)."""
    sweep = Sweep(model, tensions, depths, (tip_mass,), tendon=tendon, progress=progress,
                  keep_results=True)
    nt, nd = len(sweep.tensions), len(sweep.depths)
    semi = np.full((nt, nd, 3), np.nan)
    axes = np.full((nt, nd, 3, 3), np.nan)
    mats = np.full((nt, nd, 3, 3), np.nan)
    tips = np.full((nt, nd, 3), np.nan)
    conv = np.zeros((nt, nd), dtype=bool)
    for row in sweep:
        i, j = divmod(row.index, nd)
        res = row.result
        assert res is not None
        tips[i, j] = res.tip_position
        if res.converged:
            c = compliance(model, result=res)
            semi[i, j], axes[i, j], mats[i, j] = c.eigenvalues, c.axes, c.matrix
            conv[i, j] = True
    return ComplianceVsDepth(np.asarray(tensions, dtype=float), sweep.depths, semi, axes, mats,
                             tips, conv)


# --------------------------------------------------------------------------- Eq. 44, Fig 13
@dataclass(frozen=True)
class DeltaYMax:
    """y_tip(d) at one tension and tip mass (Fig 13) and Eq. 44 over the given depths."""

    tension: Array
    tip_mass: float
    depths: Array
    y_tip: Array
    y_tip0: float  # y_tip at d = 0 (no backbone)
    converged: NDArray[np.bool_]

    @property
    def y_tip_max(self) -> float:
        return float(np.nanmax(self.y_tip))

    @property
    def depth_at_max(self) -> float:
        return float(self.depths[int(np.nanargmax(self.y_tip))])

    @property
    def delta_y_max(self) -> float:
        """Eq. 44: max_d y_tip(d) - y_tip(0), m."""
        return self.y_tip_max - self.y_tip0


def _y_at_zero(ws: _WarmSolver, tau: Array, force: Array, what: str) -> float:
    return float(_require(ws.solve(0.0, tau, 0.0, force), what).tip_position[1])


def delta_y_max(model: TDCTModel, tension: float | ArrayLike, tip_mass: float,
                depths: Sequence[float], tendon: int = 1) -> DeltaYMax:
    """y_tip over ``depths`` with a tip mass, and Δy_max = max y_tip - y_tip(d=0) (Eq. 44).

    y_tip(0) is solved even when 0 is not among ``depths``.
    """
    tau = tendon_tensions(model, tension, tendon)
    return _delta_y_max(model, tau, tip_mass, depths, _WarmSolver(model))


def _delta_y_max(model: TDCTModel, tau: Array, tip_mass: float, depths: Sequence[float],
                 ws: _WarmSolver) -> DeltaYMax:
    d = _check_depths(model, depths)
    force = tip_weight(tip_mass)
    y0 = _y_at_zero(ws, tau, force, "delta_y_max at d=0")
    ys = np.full(len(d), np.nan)
    conv = np.zeros(len(d), dtype=bool)
    for k, dk in enumerate(d):
        res = ws.solve(float(dk), tau, float(dk), force)
        conv[k] = res.converged
        if res.converged:
            ys[k] = res.tip_position[1]
    if not conv.any():
        msg = f"delta_y_max: no depth converged for tensions={tau.tolist()}, mass={tip_mass}"
        raise AnalysisError(msg)
    return DeltaYMax(tau, float(tip_mass), d, ys, y0, conv)


@dataclass(frozen=True)
class OptimalDepth:
    """The insertion depth that lifts a tip mass highest (Eq. 44, Fig 13)."""

    tension: Array
    tip_mass: float
    depth: float  # m
    y_tip: float  # m, y_tip at the optimal depth
    y_tip0: float  # m, y_tip at d = 0
    grid: DeltaYMax  # the coarse grid the refinement started from
    evaluations: int

    @property
    def delta_y_max(self) -> float:
        """Eq. 44 with the refined maximum, m."""
        return self.y_tip - self.y_tip0

    def to_dict(self) -> dict:
        return {"tension": self.tension.tolist(), "tip_mass": self.tip_mass,
                "depth": self.depth, "delta_y_max": self.delta_y_max, "y_tip": self.y_tip,
                "y_tip0": self.y_tip0, "evaluations": self.evaluations}


def optimal_depth(model: TDCTModel, tension: float | ArrayLike, tip_mass: float,
                  tendon: int = 1, *, grid_step: float = 0.010,
                  xatol: float = 1e-6) -> OptimalDepth:
    """Depth in [0, max depth] (L unless the robot says less) maximising y_tip with a tip
    mass hung at the tip.

    A coarse grid (``grid_step``, plus d = L) brackets the best grid point; a bounded
    ``minimize_scalar`` refines inside its neighbouring grid cells. The answer is never worse
    than the best grid point (end points included, where the optimum may sit).

    Raises:
        ValueError: bad inputs. AnalysisError: a needed solve did not converge.
    """
    if not (math.isfinite(grid_step) and grid_step > 0):
        msg = f"grid_step must be > 0, got {grid_step!r}"
        raise ValueError(msg)
    L = model.max_depth
    n = max(2, math.ceil(L / grid_step - 1e-9) + 1) if L > 0 else 1
    depths = np.minimum(np.arange(n) * grid_step, L)
    depths[-1] = L
    tau = tendon_tensions(model, tension, tendon)
    force = tip_weight(tip_mass)
    ws = _WarmSolver(model)
    grid = _delta_y_max(model, tau, tip_mass, depths, ws)
    if not grid.converged.all():
        bad = depths[~grid.converged].tolist()
        msg = (f"optimal_depth: forward solve did not converge at depths {bad} "
               f"(tensions={tau.tolist()}, tip_mass={tip_mass})")
        raise AnalysisError(msg)

    def neg_y(dd: float) -> float:
        res = ws.solve(dd, tau, dd, force)
        return -float(_require(res, f"optimal_depth at d={dd!r}").tip_position[1])

    k = int(np.argmax(grid.y_tip))
    best_d, best_y = float(depths[k]), float(grid.y_tip[k])
    if n == 1:  # no sliding backbone (max_depth 0): d = 0 is the only depth
        return OptimalDepth(tau, float(tip_mass), best_d, best_y, grid.y_tip0, grid, n)
    lo, hi = float(depths[max(k - 1, 0)]), float(depths[min(k + 1, n - 1)])
    from scipy.optimize import minimize_scalar  # noqa: PLC0415 - (start-up: stiffness.py)

    opt = minimize_scalar(neg_y, bounds=(lo, hi), method="bounded",
                          options={"xatol": xatol})
    evals = len(depths) + int(opt.nfev)
    if -opt.fun > best_y:
        best_d, best_y = float(opt.x), float(-opt.fun)
    return OptimalDepth(tau, float(tip_mass), best_d, best_y, grid.y_tip0, grid, evals)


# --------------------------------------------------------------------------- Fig 14
@dataclass(frozen=True)
class LoadCapacity:
    """Largest tip mass (kg) the tension lifts to y_tip = target_y at a depth (Fig 14).

    ``reached`` is False when even the unloaded tip stays below the target (mass = 0).
    """

    tension: Array
    depth: float
    target_y: float
    mass: float
    y_tip: float  # y_tip at ``mass`` (== target_y when reached)
    y_tip_unloaded: float
    reached: bool
    message: str
    evaluations: int

    def to_dict(self) -> dict:
        return {"tension": self.tension.tolist(), "depth": self.depth, "mass": self.mass,
                "target_y": self.target_y, "reached": self.reached, "y_tip": self.y_tip,
                "y_tip_unloaded": self.y_tip_unloaded, "message": self.message}


def load_capacity(model: TDCTModel, tension: float | ArrayLike, depth: float, tendon: int = 1,
                  target_y: float = 0.0, *, mass_start: float = 0.01, mass_limit: float = 100.0,
                  xtol: float = 1e-12) -> LoadCapacity:
    """Root in mass of ``y_tip(mass) - target_y`` (brentq after a doubling bracket search).

    Raises:
        ValueError: bad inputs. AnalysisError: a needed solve did not converge, or no mass
            up to ``mass_limit`` kg pulls the tip below the target.
    """
    tau = tendon_tensions(model, tension, tendon)
    model.check_inputs(tau, depth)
    t = finite_float(target_y, "target_y")
    d = float(depth)
    ws = _WarmSolver(model)
    evals = 0

    def f(mass: float) -> float:
        nonlocal evals
        evals += 1
        res = ws.solve(mass, tau, d, tip_weight(mass))
        what = f"load_capacity at tip mass {mass!r} kg"
        return float(_require(res, what).tip_position[1]) - t

    f0 = f(0.0)
    y_unloaded = f0 + t
    if f0 < 0.0:
        msg = (f"tension {tau.tolist()} N at depth {d} m lifts the unloaded tip only to "
               f"y = {y_unloaded:.6g} m < target {t:.6g} m")
        return LoadCapacity(tau, d, t, 0.0, y_unloaded, y_unloaded, False, msg, evals)
    if f0 == 0.0:
        return LoadCapacity(tau, d, t, 0.0, y_unloaded, y_unloaded, True,
                            "the unloaded tip is exactly at the target", evals)
    lo, hi = 0.0, float(mass_start)
    fhi = f(hi)
    while fhi > 0.0:
        lo = hi
        hi *= 2.0
        if hi > mass_limit:
            msg = (f"load_capacity: no tip mass up to {mass_limit} kg pulls the tip below "
                   f"y = {t} m (tensions={tau.tolist()}, depth={d})")
            raise AnalysisError(msg)
        fhi = f(hi)
    from scipy.optimize import brentq  # noqa: PLC0415 - (start-up: stiffness.py)

    mass = float(brentq(f, lo, hi, xtol=xtol, rtol=4 * np.finfo(float).eps, maxiter=200))
    y = f(mass) + t
    return LoadCapacity(tau, d, t, mass, y, y_unloaded, True, "converged", evals)
