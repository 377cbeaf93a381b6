"""The paper's analyses (tdct_model.paper_analyses), each checked against independent truth:
re-solving at the answer, brute-force grids, cold solves, and the trends the paper states."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tdct_model import TDCTModel, compliance, load_params
from tdct_model.paper_analyses import (
    FIG9_DEPTHS,
    FIG9_TENSIONS,
    STANDARD_GRAVITY,
    TABLE3_DEPTHS,
    TABLE3_TENSIONS,
    TABLE3_TIP_LOADS,
    TABLE3_TIP_MASSES,
    Sweep,
    compliance_vs_depth,
    delta_y_max,
    load_capacity,
    optimal_depth,
    table3,
    tendon_tensions,
    tip_pose_grid,
    tip_weight,
    workspace,
)


@pytest.fixture(scope="module")
def robot() -> TDCTModel:
    return TDCTModel(load_params())


def _y(model: TDCTModel, tension: float, depth: float, mass: float) -> float:
    """y_tip from a cold solve, outside the analysis code."""
    res = model.solve(tendon_tensions(model, tension, 1), depth,
                      tip_force=[0.0, -mass * 9.81, 0.0])
    assert res.converged, res.message
    return float(res.tip_position[1])


# --------------------------------------------------------------------------- helpers
def test_tip_weight_is_minus_y_mg():
    np.testing.assert_allclose(tip_weight(0.05), [0.0, -0.4905, 0.0])
    assert STANDARD_GRAVITY == 9.81
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="tip_mass"):
            tip_weight(bad)


def test_tendon_tensions(robot):
    np.testing.assert_array_equal(tendon_tensions(robot, 3.0, 1), [3, 0, 0, 0])
    np.testing.assert_array_equal(tendon_tensions(robot, 3.0, 4), [0, 0, 0, 3])
    np.testing.assert_array_equal(tendon_tensions(robot, [1, 2, 3, 4]), [1, 2, 3, 4])
    for tendon in (0, 5, True, 1.5):
        with pytest.raises(ValueError, match="tendon"):
            tendon_tensions(robot, 1.0, tendon)
    with pytest.raises(ValueError, match="tensions"):
        tendon_tensions(robot, [1, 2, 3])
    with pytest.raises(ValueError, match=r"tensions\[0\].*-1"):
        tendon_tensions(robot, -1.0)
    with pytest.raises(ValueError, match="tensions"):
        tendon_tensions(robot, float("nan"))


def test_table3_grid_constants():
    assert TABLE3_TENSIONS == (0.0, 3.0, 6.0, 8.0, 10.0)
    assert TABLE3_DEPTHS == (0.0, 0.04, 0.08, 0.12)
    assert TABLE3_TIP_MASSES == (0.0, 0.02, 0.05)
    # the loads printed in Table 3 are these masses' weights
    np.testing.assert_allclose([m * 9.81 for m in TABLE3_TIP_MASSES], TABLE3_TIP_LOADS,
                               atol=0.005)
    assert len(FIG9_TENSIONS) * len(FIG9_DEPTHS) == 176
    assert FIG9_DEPTHS[-1] == 0.15


# --------------------------------------------------------------------------- sweep
def test_table3_runs_all_60_cases_and_matches_cold_solves(robot):
    rows = table3(robot)
    assert len(rows) == 60
    assert all(r.converged and r.residual < 1e-8 for r in rows)
    seen = {(r.tensions[0], r.depth, r.tip_mass) for r in rows}
    assert seen == {(t, d, m) for t in TABLE3_TENSIONS for d in TABLE3_DEPTHS
                    for m in TABLE3_TIP_MASSES}
    for r in rows[::7]:  # warm starting must not change the answer
        cold = robot.solve(list(r.tensions), r.depth, tip_force=tip_weight(r.tip_mass))
        np.testing.assert_allclose(r.tip_position, cold.tip_position, atol=1e-9)
        assert r.tip_angle == pytest.approx(cold.tip_angle, abs=1e-8)


def test_sweep_order_and_rows(robot):
    sw = Sweep(robot, [0.0, 5.0], [0.0, 0.1], [0.0, 0.02], tendon=2)
    assert len(sw) == 8 and sw.shape == (2, 2, 2)
    rows = list(sw)
    assert [r.index for r in rows] == list(range(8))
    assert [(r.tip_mass, r.tensions[1], r.depth) for r in rows] == [
        (m, t, d) for m in (0.0, 0.02) for t in (0.0, 5.0) for d in (0.0, 0.1)]
    assert all(r.tensions[0] == r.tensions[2] == r.tensions[3] == 0 for r in rows)
    d = rows[3].as_dict()
    for key in ("tensions", "depth", "tip_mass", "tip_x", "tip_y", "tip_z", "tip_angle",
                "converged", "residual", "iterations"):
        assert key in d
    assert "result" not in d


def test_sweep_rejects_bad_input_before_solving(robot):
    with pytest.raises(ValueError, match="depth"):
        Sweep(robot, [1.0], [0.0, 0.2])
    with pytest.raises(ValueError, match="tip_mass"):
        Sweep(robot, [1.0], [0.0], [-0.01])
    with pytest.raises(ValueError, match="tendon"):
        Sweep(robot, [1.0], [0.0], tendon=7)


class _FlakyModel(TDCTModel):
    """Reports the solve at one depth as not converged; records the guesses it is given."""

    bad_depth = 0.08

    def __init__(self, params):
        super().__init__(params)
        self.guesses: list = []

    def solve(self, tensions, depth, **kw):
        self.guesses.append((depth, kw.get("guess")))
        res = super().solve(tensions, depth, **kw)
        if depth == self.bad_depth:
            return dataclasses.replace(res, converged=False, message="forced failure")
        return res


def test_sweep_reports_and_never_warm_starts_from_a_failed_solve():
    model = _FlakyModel(load_params())
    rows = Sweep(model, [4.0], [0.04, 0.08, 0.12]).rows()
    assert [r.converged for r in rows] == [True, False, True]
    assert rows[1].message == "forced failure"
    depth, guess = model.guesses[2]
    assert depth == 0.12
    assert guess is not None and guess.depth == 0.04  # the last converged one


# --------------------------------------------------------------------------- Fig 9, Fig 8b
def test_tip_pose_grid_matches_cold_solves_and_fig9_trends(robot):
    g = tip_pose_grid(robot, FIG9_TENSIONS, FIG9_DEPTHS)
    assert g.y_tip.shape == (1, 11, 16)
    assert g.converged.all() and (g.residual < 1e-8).all()
    for i, j in ((0, 0), (10, 0), (10, 15), (5, 7)):
        cold = robot.solve(tendon_tensions(robot, FIG9_TENSIONS[i]), FIG9_DEPTHS[j])
        assert g.z_tip[0, i, j] == pytest.approx(cold.tip_position[2], abs=1e-9)
        assert g.y_tip[0, i, j] == pytest.approx(cold.tip_position[1], abs=1e-9)
        assert g.theta_tip[0, i, j] == pytest.approx(cold.tip_angle, abs=1e-8)
    # Sec 4.1: the backbone straightens the robot, theta_tip falls with depth (large tensions)
    for i in (8, 9, 10):
        assert np.all(np.diff(g.theta_tip[0, i]) < 0)
    # ... and the gradient of y_tip, z_tip in depth shrinks towards full insertion
    for i in (8, 9, 10):
        for arr in (g.y_tip, g.z_tip):
            slope = np.abs(np.diff(arr[0, i]))
            assert slope[-3:].max() < slope[:3].min()


def test_workspace_is_a_curve_without_insertion_and_an_area_with_it(robot):
    curve = workspace(robot, FIG9_TENSIONS, [0.0])
    assert curve.points.shape == (11, 1, 3)
    assert curve.area() == 0.0
    assert curve.curve_deviation() == pytest.approx(0.0, abs=1e-12)
    area = workspace(robot, FIG9_TENSIONS, FIG9_DEPTHS)
    assert area.converged.all()
    # > 1 cm^2 reached, and points well off the d = 0 curve
    assert area.area() > 1e-4
    assert area.curve_deviation() > 1e-3
    # planar: tendon 1 bends in the y-z plane only
    assert np.abs(area.points[..., 0]).max() < 1e-12
    # a fold-free part of the grid (6-10 N, 0-80 mm; the full map folds over itself): its
    # union area equals the sum of the mapped cells' areas, computed here by triangles
    part = workspace(robot, FIG9_TENSIONS[6:], FIG9_DEPTHS[:9])
    zy = part.points[..., [2, 1]]
    a, b, c, d = zy[:-1, :-1], zy[1:, :-1], zy[1:, 1:], zy[:-1, 1:]

    def tri(p, q, r):
        return 0.5 * ((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                      - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    signed = np.concatenate([tri(a, b, c).ravel(), tri(a, c, d).ravel()])
    assert np.all(signed > 0) or np.all(signed < 0)  # no fold in this part
    assert part.area() == pytest.approx(float(np.abs(signed).sum()), rel=0.01)
    assert area.area() > part.area()


def test_tendon_three_mirrors_tendon_one_without_gravity():
    model = TDCTModel(load_params(overrides=["gravity=0,0,0"]))
    g1 = tip_pose_grid(model, [0, 4, 8], [0.0, 0.05, 0.16], tendon=1)
    g3 = tip_pose_grid(model, [0, 4, 8], [0.0, 0.05, 0.16], tendon=3)
    np.testing.assert_allclose(g3.y_tip, -g1.y_tip, atol=1e-10)
    np.testing.assert_allclose(g3.z_tip, g1.z_tip, atol=1e-10)
    np.testing.assert_allclose(g3.theta_tip, -g1.theta_tip, atol=1e-9)


# --------------------------------------------------------------------------- Figs 10-11
def test_compliance_major_axis_falls_with_depth(robot):
    c = compliance_vs_depth(robot, [0, 2, 4, 6, 8], FIG9_DEPTHS)
    assert c.converged.all()
    assert c.semi_axes.shape == (5, 16, 3)
    assert np.all(np.diff(c.semi_axes, axis=-1) >= 0)  # ascending
    for i in range(5):
        assert np.all(np.diff(c.major[i]) < 0), c.major[i]
        # Sec 4.2: a large reduction from d = 0 to 150 mm (paper: -57.7 %)
        assert 0.35 < 1 - c.major[i, -1] / c.major[i, 0] < 0.75
    # Fig 11: lambda_2, lambda_3 are about two orders of magnitude above lambda_1
    assert np.all(c.semi_axes[..., 1] > 50 * c.semi_axes[..., 0])
    # same numbers as a cold solve + exact compliance
    for i, j in ((0, 0), (4, 15), (2, 6)):
        ref = compliance(robot, tendon_tensions(robot, [0, 2, 4, 6, 8][i]), FIG9_DEPTHS[j])
        np.testing.assert_allclose(c.semi_axes[i, j], ref.eigenvalues, rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(c.matrices[i, j], ref.matrix, rtol=1e-7, atol=1e-10)


# --------------------------------------------------------------------------- Eq. 44, Fig 13
def test_delta_y_max_definition(robot):
    depths = [0.02, 0.05, 0.09, 0.13]  # 0 deliberately absent: y_tip(0) is still the base
    r = delta_y_max(robot, 10.0, 0.05, depths)
    ys = np.array([_y(robot, 10.0, d, 0.05) for d in depths])
    y0 = _y(robot, 10.0, 0.0, 0.05)
    np.testing.assert_allclose(r.y_tip, ys, atol=1e-9)
    assert r.y_tip0 == pytest.approx(y0, abs=1e-9)
    assert r.delta_y_max == pytest.approx(ys.max() - y0, abs=1e-9)
    assert r.depth_at_max == depths[int(np.argmax(ys))]


@pytest.mark.parametrize(("tension", "mass"), [(10.0, 0.05), (10.0, 0.1), (5.0, 0.02),
                                               (5.0, 0.1), (10.0, 0.0)])
def test_optimal_depth_beats_a_1mm_brute_force_grid(robot, tension, mass):
    opt = optimal_depth(robot, tension, mass)
    assert 0.0 <= opt.depth <= robot.length
    y_opt = _y(robot, tension, opt.depth, mass)
    assert opt.y_tip == pytest.approx(y_opt, abs=1e-9)
    grid = np.linspace(0.0, robot.length, 161)  # 1 mm
    brute = np.array([_y(robot, tension, d, mass) for d in grid])
    assert y_opt >= brute.max() - 1e-9
    # the optimum is within 1 mm of the brute-force argmax's neighbourhood
    assert abs(opt.depth - grid[int(np.argmax(brute))]) <= 1.5e-3
    y0 = _y(robot, tension, 0.0, mass)
    assert opt.delta_y_max == pytest.approx(y_opt - y0, abs=1e-9)
    assert opt.delta_y_max >= -1e-12


def test_optimal_depth_is_interior_for_the_paper_50g_case(robot):
    # Sec 5.1: with 10 N and 50 g the best depth is shorter than L, and > 0
    opt = optimal_depth(robot, 10.0, 0.05)
    assert 0.0 < opt.depth < robot.length
    assert opt.delta_y_max > 0.005


# --------------------------------------------------------------------------- Fig 14
@pytest.mark.parametrize(("tension", "depth", "target"), [
    (6.0, 0.0, 0.0), (8.0, 0.06, 0.0), (10.0, 0.16, 0.0), (10.0, 0.08, 0.02),
    (7.0, 0.11, -0.01), ([6.0, 0.0, 0.0, 4.0], 0.05, 0.0)])
def test_load_capacity_resolves_to_the_target(robot, tension, depth, target):
    lc = load_capacity(robot, tension, depth, target_y=target)
    assert lc.reached and lc.mass > 0
    tau = tendon_tensions(robot, tension, 1)

    def y(mass):
        res = robot.solve(tau, depth, tip_force=[0.0, -mass * 9.81, 0.0])
        assert res.converged
        return res.tip_position[1]

    assert y(lc.mass) == pytest.approx(target, abs=1e-6)
    # the largest such mass: a little more falls below, a little less stays above
    assert y(lc.mass * 1.01) < target < y(lc.mass * 0.99)
    assert lc.y_tip_unloaded == pytest.approx(y(0.0), abs=1e-12)


def test_load_capacity_unreachable_target_gives_zero_with_a_message(robot):
    lc = load_capacity(robot, 2.0, 0.0)
    assert not lc.reached and lc.mass == 0.0
    assert "target" in lc.message
    assert lc.y_tip_unloaded < 0


def test_load_capacity_peaks_inside_the_depth_range(robot):
    # Fig 14: capacity grows with insertion up to an optimum, then falls
    depths = np.linspace(0.0, 0.16, 9)
    mass = np.array([load_capacity(robot, 10.0, d).mass for d in depths])
    k = int(np.argmax(mass))
    assert 0 < k < len(depths) - 1
    assert mass[k] > 1.1 * mass[0]


def test_load_capacity_bad_input(robot):
    with pytest.raises(ValueError, match="depth"):
        load_capacity(robot, 5.0, 0.5)
    with pytest.raises(ValueError, match="target_y"):
        load_capacity(robot, 5.0, 0.05, target_y=float("nan"))
    with pytest.raises(ValueError, match="tendon"):
        load_capacity(robot, 5.0, 0.05, tendon=0)
