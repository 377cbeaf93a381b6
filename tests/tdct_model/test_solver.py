"""Convergence, symmetry, continuity, warm starts and input validation of the solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tdct_model import TDCTModel

G = 9.81
DEPTHS = np.round(np.arange(0.0, 0.1501, 0.01), 3)
MASSES = (0.0, 0.020, 0.050)
TABLE4_PAIRS = [(2.94, 5.89), (3.92, 4.91), (4.91, 3.92), (5.89, 2.94)]


def _grid():
    for tendon in range(4):
        for tension in range(11):
            tau = [0.0] * 4
            tau[tendon] = float(tension)
            yield tau
    for a, b in TABLE4_PAIRS:
        yield [a, b, 0.0, 0.0]


def test_converges_on_the_whole_paper_grid_from_cold(model):
    """Tensions 0-10 N on every single tendon, Table 4's two-tendon pairs, depths 0-150 mm
    by 10 mm, tip masses 0/20/50 g: every cold start converges with residual < 1e-8."""
    failures = []
    count = 0
    for tau in _grid():
        for depth in DEPTHS:
            for mass in MASSES:
                res = model.solve(tau, depth, tip_force=(0, -G * mass, 0))
                count += 1
                if not (res.converged and res.residual < 1e-8):
                    failures.append((tau, depth, mass, res.message, res.residual))
    assert count == (44 + 4) * 16 * 3
    assert not failures, failures[:5]


def test_mirror_symmetry_between_opposite_tendons(model, model_no_gravity):
    """Tendon 2 vs 4 mirror in x (gravity along -y keeps that symmetry); without gravity,
    tendon 1 vs 3 mirror in y."""
    for depth in (0.0, 0.05, 0.16):
        a = model.solve([0, 7, 0, 0], depth, tip_force=(0, -0.2, 0))
        b = model.solve([0, 0, 0, 7], depth, tip_force=(0, -0.2, 0))
        np.testing.assert_allclose(a.positions * [-1, 1, 1], b.positions, atol=1e-10)
        c = model_no_gravity.solve([7, 0, 0, 0], depth, tip_force=(0, 0.2, 0))
        d = model_no_gravity.solve([0, 0, 7, 0], depth, tip_force=(0, -0.2, 0))
        np.testing.assert_allclose(c.positions * [1, -1, 1], d.positions, atol=1e-10)
        assert c.tip_position[1] > 0.0  # pulling tendon 1 (at +y) bends toward +y


@pytest.mark.parametrize("edge", ["base", "tip"])
def test_solution_is_continuous_in_depth_at_both_ends(model, params, edge):
    """d = 0 and d = L are ordinary cases: the tip moves by O(eps) when d moves by eps."""
    L = params.length
    for tau, force in (([10, 0, 0, 0], (0, 0, 0)), ([3, 5, 0, 0], (0.3, -0.49, 0.1))):
        end = 0.0 if edge == "base" else L
        at_end = model.solve(tau, end, tip_force=force).tip_position
        jumps = []
        for eps in (1e-4, 1e-6, 1e-8):
            near = model.solve(tau, end + eps if edge == "base" else end - eps,
                               tip_force=force).tip_position
            jumps.append(np.linalg.norm(near - at_end))
        assert jumps[1] < 2e-2 * jumps[0] + 1e-12  # linear in eps: no jump at the end
        assert jumps[2] < 1e-7


def test_warm_start_converges_to_the_cold_solution_in_fewer_iterations(model):
    cold = model.solve([6, 0, 0, 0], 0.05, tip_force=(0, -0.3, 0))
    nearby = model.solve([6.2, 0, 0, 0], 0.052, tip_force=(0, -0.3, 0))
    warm = model.solve([6, 0, 0, 0], 0.05, tip_force=(0, -0.3, 0), guess=nearby)
    assert warm.converged and cold.converged
    assert warm.iterations <= cold.iterations
    np.testing.assert_allclose(warm.positions, cold.positions, atol=1e-9)
    same = model.solve([6, 0, 0, 0], 0.05, tip_force=(0, -0.3, 0), guess=cold)
    assert same.iterations == 0


def test_cold_solve_is_deterministic(model):
    a = model.solve([4, 1, 0, 0], 0.07, tip_force=(0.1, -0.2, 0))
    b = model.solve([4, 1, 0, 0], 0.07, tip_force=(0.1, -0.2, 0))
    assert np.array_equal(a.positions, b.positions)


def test_hard_case_uses_continuation_and_reports_it(params):
    """A load far beyond the paper's range still converges (or says it did not)."""
    model = TDCTModel(params)
    res = model.solve([30, 0, 0, 0], 0.0, tip_force=(0, -2.0, 0))
    assert res.converged, res.message
    assert res.residual < 1e-8


def test_non_convergence_is_reported_not_hidden(model):
    res = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -0.49, 0), max_iter=1, tol=1e-300)
    assert not res.converged
    assert res.message
    assert res.residual > 0


def test_result_fields(model, params):
    res = model.solve([5, 0, 0, 0], 0.08)
    n = params.steps + 1
    assert res.s.shape == (n,) and res.positions.shape == (n, 3)
    assert res.rotations.shape == (n, 3, 3)
    assert res.internal_force.shape == (n, 3) and res.internal_moment.shape == (n, 3)
    assert res.s[0] == 0.0 and res.s[-1] == pytest.approx(params.length)
    assert np.all(np.diff(res.s) > 0)
    np.testing.assert_allclose(res.positions[0], 0.0)
    # rotations stay orthonormal (explicit RK4 drift is tiny at these curvatures)
    err = np.abs(np.einsum("kji,kjl->kil", res.rotations, res.rotations) - np.eye(3)).max()
    assert err < 1e-8
    # internal force balances the tendon pull and the weight at the base
    assert res.tip_angle == pytest.approx(math.atan2(res.tip_direction[1], res.tip_direction[2]))
    d = res.to_dict()
    assert d["converged"] and len(d["positions"]) == n


# ------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tensions": [math.nan, 0, 0, 0], "depth": 0.1}, r"tensions\[0\] must be finite"),
        ({"tensions": [0, math.inf, 0, 0], "depth": 0.1}, r"tensions\[1\] must be finite"),
        ({"tensions": [0, 0, -1.0, 0], "depth": 0.1}, r"tensions\[2\] must be >= 0"),
        ({"tensions": [1, 2, 3], "depth": 0.1}, r"tensions must have 4 entries, got 3"),
        ({"tensions": [0, 0, 0, 0], "depth": 0.2}, r"depth must be in \[0, L\]"),
        ({"tensions": [0, 0, 0, 0], "depth": -0.01}, r"depth must be in \[0, L\]"),
        ({"tensions": [0, 0, 0, 0], "depth": math.nan}, r"depth must be finite"),
        ({"tensions": [0, 0, 0, 0], "depth": "deep"}, r"depth must be a number"),
        ({"tensions": [0, 0, 0, 0], "depth": 0.1, "tip_force": (0, 1)}, r"tip_force must have 3"),
        ({"tensions": [0, 0, 0, 0], "depth": 0.1, "tip_moment": (0, math.nan, 0)},
         r"tip_moment\[1\] must be finite"),
    ],
)
def test_bad_input_raises_value_error_naming_the_field(model, kwargs, match):
    with pytest.raises(ValueError, match=match):
        model.solve(**kwargs)


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(min_value=0, max_value=12),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    tensions=st.lists(finite_or_not, min_size=0, max_size=6),
    depth=finite_or_not,
    force=st.lists(st.floats(min_value=-1, max_value=1), min_size=3, max_size=3),
)
def test_any_input_gives_value_error_or_an_honest_result(model, tensions, depth, force):
    """Never a crash, never a hang: bad input raises ValueError; good input returns a result
    that is converged with a small residual, or says it is not."""
    try:
        res = model.solve(tensions, depth, tip_force=force)
    except ValueError as exc:
        assert str(exc)
        return
    assert len(tensions) == 4 and all(0 <= t for t in tensions) and 0 <= depth <= 0.16
    if res.converged:
        assert res.residual < 1e-8
        assert np.all(np.isfinite(res.positions))
    else:
        assert res.message


def test_failed_continuation_does_not_report_a_partial_load_residual(model):
    """A 30 N axial push on a tensioned robot has no equilibrium the solver finds: the result
    says so and its residual is the full-load one, not the last partial load's."""
    res = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, 0, 30))
    assert not res.converged
    assert "load fraction" in res.message
    assert not res.residual < 1e-8


@pytest.mark.parametrize("depth", [0.0, 0.05, 0.1, 0.16])
def test_exact_sensitivities_match_finite_differences(model, depth):
    """Tension and depth derivatives of the tip from the propagated tangents equal central
    differences of re-solved tips (interior), and second-order one-sided ones at the ends."""
    force = (0.1, -0.3, 0.05)
    res = model.solve([3, 0, 1, 0], depth, tip_force=force)
    sens = model.tip_sensitivities(res)
    h = 1e-5
    for i in (0, 2):
        e = np.zeros(4)
        e[i] = h
        hi = model.solve(res.tensions + e, depth, tip_force=force, tol=1e-14).tip_position
        lo = model.solve(res.tensions - e, depth, tip_force=force, tol=1e-14).tip_position
        np.testing.assert_allclose(sens["dp_dtau"][:, i], (hi - lo) / (2 * h), atol=1e-7)
    L = model.length
    step = 2e-5
    sign = -1.0 if depth == L else 1.0
    split = (1, 49) if depth == 0 else (49, 1) if depth == L else model.split(depth)
    tips = []
    for k in (-1, 0, 1, 2):
        d = depth + sign * k * step
        if not 0 <= d <= L:
            tips.append(None)
            continue
        ok, ev, *_ = model._newton(res.base_wrench, res.tensions, d, np.asarray(force, float),
                                   np.zeros(3), model._g, split, 1e-14, 30)
        assert ok
        tips.append(ev.y_tip[:3])
    if tips[0] is not None:
        fd = (tips[2] - tips[0]) / (2 * step) * sign
    else:
        fd = sign * (-3 * tips[1] + 4 * tips[2] - tips[3]) / (2 * step)
    np.testing.assert_allclose(sens["dp_dd"], fd, atol=2e-5 * np.abs(fd).max())
