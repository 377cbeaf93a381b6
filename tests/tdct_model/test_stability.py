"""The stability verdict (conjugate-point test, Till & Rucker 2017) and staying on the stable
branch: buckling loads against closed forms, the issue's wrong-branch shapes, warm starts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from tdct_model import TDCTModel


def _buckling(params, full: bool) -> tuple[float, callable]:
    """Critical axial tip load of the straight cantilever and its wavenumber k(P).

    Linearised about the straight shape under -P e3 (gravity off): with a small rotation
    theta, the body-frame shear force is P theta, so x' = theta (1 + P/GA - P/EA) and
    EI theta'' = -P x'. d = 0 (silicone, shearable): k^2 = P (1 + P/GA - P/EA) / EI1;
    d = L (segment 2 has no shear): k^2 = P (1 - P/EA) / (E1 I1 + E2 I2). Cantilever:
    k L = pi / 2."""
    p = params
    EA = p.body_youngs_modulus * p.body_area
    GA = p.body_shear_modulus * p.body_area
    if full:
        EI = p.body_youngs_modulus * p.body_inertia + p.backbone_youngs_modulus * p.backbone_inertia

        def k(P):
            return math.sqrt(P * (1 - P / EA) / EI)
    else:
        EI = p.body_youngs_modulus * p.body_inertia

        def k(P):
            return math.sqrt(P * (1 + P / GA - P / EA) / EI)
    Pc = brentq(lambda P: k(P) * p.length - math.pi / 2, 1e-6, 0.5 * EA)
    return Pc, k


@pytest.mark.parametrize("full", [False, True], ids=["d=0", "d=L"])
def test_buckling_load_of_the_straight_robot_matches_the_closed_form(model_no_gravity, params,
                                                                     full):
    """Gravity off, axial push: stable up to the closed-form critical load, unstable beyond
    it; the conjugate point sits where k s = pi/2 (within one RK4 step). The straight shape
    converges in both cases: only the verdict tells them apart."""
    Pc, k = _buckling(params, full)
    d = params.length if full else 0.0
    assert 0.5 < Pc < 2.0  # the 0.64 N and 1.53 N
    for frac in (0.5, 0.98, 0.999):
        res = model_no_gravity.solve([0, 0, 0, 0], d, tip_force=(0, 0, -frac * Pc))
        assert res.converged and res.stable is True, (frac, res.message)
    for frac in (1.001, 1.02, 2.0):
        res = model_no_gravity.solve([0, 0, 0, 0], d, tip_force=(0, 0, -frac * Pc))
        assert res.converged and res.stable is False, (frac, res.message)
        assert np.allclose(res.tip_position[:2], 0.0)  # still the straight shape
        assert "UNSTABLE" in res.message
        s_star = math.pi / 2 / k(frac * Pc)
        assert abs(res.conjugate_point - s_star) <= params.length / params.steps


def test_pushed_robot_under_gravity_hangs_down(model):
    """1 N axial push with gravity on: Newton from the straight robot finds the shape
    buckled upward against gravity (unstable); the solve continues in load and returns the
    stable one, hanging down, and says so."""
    raw = model.solve([0, 0, 0, 0], 0.0, tip_force=(0, 0, -1.0), stability=False)
    assert raw.converged and raw.stable is None
    assert raw.tip_position[1] > 0.05
    assert model.check_stability(raw)[0] is False
    res = model.solve([0, 0, 0, 0], 0.0, tip_force=(0, 0, -1.0))
    assert res.converged and res.stable is True
    assert res.tip_position[1] == pytest.approx(-0.1308, abs=5e-4)
    assert "unstable equilibrium: continued in load" in res.message
    assert model.check_stability(res) == (True, None)


def test_curled_back_branch_is_unstable_and_avoided(model):
    """200 g at 10 N, d = 0: the cold Newton lands on a curled-back equilibrium (tip
    angle ~ -180 deg), which the verdict rejects; the load-continued stable shape hangs."""
    raw = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -1.962, 0), stability=False)
    assert raw.converged
    assert raw.tip_position[1] == pytest.approx(0.0794, abs=5e-4)
    assert abs(math.degrees(raw.tip_angle)) > 170
    stable, s = model.check_stability(raw)
    assert not stable and 0 < s < model.length
    res = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -1.962, 0))
    assert res.stable is True
    np.testing.assert_allclose(res.tip_position[1:], [-0.1089, 0.1029], atol=5e-4)


def test_loads_just_below_the_wrong_branch_stay_stable_and_direct(model):
    """150 g at 10 N is still found directly, stable, without continuation."""
    res = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -9.81 * 0.15, 0))
    assert res.stable is True and res.message == "converged"
    assert res.tip_position[1] < 0


def test_warm_start_branch_jump_is_detected_and_undone(model):
    """A stream-like warm start from the unloaded 10 N shape to 200 g: Newton alone jumps to
    an unstable branch; the solve notices (the guess was stable, the result is not) and
    continues in the inputs from the guess instead."""
    prev = model.solve([10, 0, 0, 0], 0.0)
    assert prev.stable
    jumped = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -1.962, 0), guess=prev,
                         stability=False)
    assert jumped.tip_position[1] > 0 and not model.check_stability(jumped)[0]
    res = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -1.962, 0), guess=prev)
    assert res.stable is True and res.tip_position[1] < 0
    assert "warm start jumped to an unstable branch" in res.message


def test_no_stable_branch_is_reported_not_hidden(model_no_gravity):
    """Gravity off, 2 N push: every branch the continuation can follow from the straight
    robot is unstable past the buckling load; the result says UNSTABLE with its conjugate
    point, converged (the equilibrium is real) but stable False."""
    res = model_no_gravity.solve([0, 0, 0, 0], 0.0, tip_force=(0, 0, -2.0))
    assert res.converged and res.stable is False
    assert res.to_dict()["stable"] is False
    assert 0 < res.conjugate_point < model_no_gravity.length


def test_unchecked_solve_has_no_verdict_and_checking_needs_convergence(model):
    res = model.solve([3, 0, 0, 0], 0.05, stability=False)
    assert res.stable is None and res.to_dict()["stable"] is None
    bad = model.solve([10, 0, 0, 0], 0.0, tip_force=(0, -0.49, 0), max_iter=1, tol=1e-300)
    assert bad.stable is None
    with pytest.raises(ValueError, match="converged"):
        model.check_stability(bad)


def test_tendon_kink_model_is_stable_on_the_paper_grid_corners(params):
    model = TDCTModel(params.replace(transition_model="tendon_kink"))
    for tau in ([0, 0, 0, 0], [10, 0, 0, 0], [0, 10, 0, 0]):
        for d in (0.0, 0.08, 0.15, 0.16):
            res = model.solve(tau, d, tip_force=(0, -9.81 * 0.05, 0))
            assert res.converged and res.stable is True, (tau, d, res.message)


@pytest.mark.parametrize("full", [False, True], ids=["d=0", "d=L"])
def test_a_warm_ramp_through_the_buckling_load_gets_the_closed_form_verdict(
        model_no_gravity, params, full):
    """Warm solves carry a stable verdict from the last full check only while its margin
    allows (stability.py, solver._VerdictRef): pushed in 1 % steps through the closed-form
    critical load, every step's verdict is the closed form's, and the carried ones agree
    with a full check of the same shape."""
    Pc, _ = _buckling(params, full)
    d = params.length if full else 0.0
    prev = None
    for frac in np.arange(0.5, 1.06, 0.01):
        if abs(frac - 1.0) < 0.005:
            continue  # (at the critical load itself either verdict is right)
        res = model_no_gravity.solve([0, 0, 0, 0], d, tip_force=(0, 0, -frac * Pc),
                                     guess=prev, continuation=False)
        assert res.converged
        assert res.stable is bool(frac < 1.0), (frac, res.message)
        assert model_no_gravity.check_stability(res)[0] is res.stable
        prev = res


def test_carried_verdicts_agree_with_a_full_check_along_a_random_walk(model):
    """A stream of warm solves (tension, depth and tip load wandering over the paper's
    range): each verdict, carried or not, is the full conjugate-point check's."""
    rng = np.random.default_rng(3)
    tau, d, m = 5.0, 0.08, 0.02
    prev = None
    for _ in range(150):
        tau = float(np.clip(tau + rng.normal(0, 0.3), 0, 10))
        d = float(np.clip(d + rng.normal(0, 0.004), 0, 0.16))
        m = float(np.clip(m + rng.normal(0, 0.003), 0, 0.06))
        res = model.solve([tau, 0, 0, 0], d, tip_force=(0, -9.81 * m, 0), guess=prev)
        assert res.converged
        assert model.check_stability(res)[0] is res.stable
        prev = res
