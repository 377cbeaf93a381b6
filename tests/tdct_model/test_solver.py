"""Convergence, symmetry, continuity, warm starts, stability and input validation of the
solver."""

from __future__ import annotations

import copy
import dataclasses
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
    by 10 mm, tip masses 0/20/50 g: every cold start converges with residual < 1e-8 to a
    shape that the conjugate-point test calls stable."""
    failures = []
    count = 0
    for tau in _grid():
        for depth in DEPTHS:
            for mass in MASSES:
                res = model.solve(tau, depth, tip_force=(0, -G * mass, 0))
                count += 1
                # stable, and found directly (no continuation needed to stay on that branch)
                if not (res.converged and res.residual < 1e-8 and res.stable is True
                        and "continu" not in res.message):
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


@pytest.fixture(scope="module")
def model_kink(params):
    return TDCTModel(params.replace(transition_model="tendon_kink"))


@pytest.mark.parametrize(("edge", "transition"),
                         [("base", "paper"), ("base", "tendon_kink"), ("tip", "tendon_kink")])
def test_solution_is_continuous_in_depth_at_both_ends(params, edge, transition):
    """d = 0 and d = L are ordinary cases: the tip moves by O(eps) when d moves by eps (into
    d = L only with ``tendon_kink``: the paper's Eq. (31) drops the tendon's kink force,
    which Eqs. (37)-(38) at d = L do not, see the next test)."""
    L = params.length
    model = TDCTModel(params.replace(transition_model=transition))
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


def test_full_insertion_is_the_papers_tip_condition_for_both_transition_models(model,
                                                                              model_kink):
    """At d = L both models use Eqs. (37)-(38) with the composite section's strains: the
    same shape, strains[-1] without shear and with u = M / (E1 I1 + E2 I2) (body frame);
    d -> L is continuous for tendon_kink (L - 0.8 mm within 0.01 mm of L) and jumps by
    millimetres for the paper's transition under a sideways load (the dropped kink force)."""
    tau, f = [10, 0, 0, 0], (0.5, 0.0, 0.0)
    p = model.params
    L = p.length
    a = model.solve(tau, L, tip_force=f)
    b = model_kink.solve(tau, L, tip_force=f)
    assert a.converged and b.converged
    np.testing.assert_array_equal(a.positions, b.positions)
    v, u = a.strains[-1, :3], a.strains[-1, 3:]
    assert v[0] == 0.0 and v[1] == 0.0
    mb = a.rotations[-1].T @ a.internal_moment[-1]
    ei2 = p.body_youngs_modulus * p.body_inertia + p.backbone_youngs_modulus * p.backbone_inertia
    np.testing.assert_allclose(u[:2], mb[:2] / ei2, rtol=1e-9, atol=1e-12)
    near = model_kink.solve(tau, L - 0.0008, tip_force=f)
    assert np.linalg.norm(near.tip_position - b.tip_position) < 1e-5
    jump = np.linalg.norm(model.solve(tau, L - 1e-6, tip_force=f).tip_position - a.tip_position)
    assert jump > 1e-3


def _integration_work(monkeypatch, model, *args, **kwargs):
    """The solve's result and its integration work: shooting passes weighted by their
    measured cost (a pass with the 6 base-wrench tangent columns and the stability
    Jacobians costs about 2.5 residual-only passes: 170 vs 70 us here). The compiled
    Broyden loop's passes are residual-only: its first one and one per step."""
    from tdct_model import kernels

    # the real kernels compiled first, on a model of their own: one compiled while patched
    # would resolve its callee to the counting wrapper and fail to type
    TDCTModel(model.params).solve(*args, **kwargs)
    calls = []
    shoot, broyden = kernels.shoot, kernels.broyden

    def counted(*a):
        calls.append(a[1].shape[1])  # tangent columns
        return shoot(*a)

    def counted_broyden(*a):
        out = broyden(*a)
        calls.extend([0] * (out[1] + 1))
        return out
    monkeypatch.setattr(kernels, "shoot", counted)
    monkeypatch.setattr(kernels, "broyden", counted_broyden)
    res = model.solve(*args, **kwargs)
    monkeypatch.setattr(kernels, "shoot", shoot)
    monkeypatch.setattr(kernels, "broyden", broyden)
    return res, sum(1.0 if nc == 0 else 2.5 for nc in calls)


def test_warm_start_converges_to_the_cold_solution_with_less_work(model, monkeypatch):
    args = ([6, 0, 0, 0], 0.05)
    kw = {"tip_force": (0, -0.3, 0)}
    cold, cold_work = _integration_work(monkeypatch, model, *args, **kw)
    nearby = model.solve([6.2, 0, 0, 0], 0.052, **kw)
    warm, warm_work = _integration_work(monkeypatch, model, *args, guess=nearby, **kw)
    assert warm.converged and cold.converged
    assert warm.stable is True
    assert warm_work <= 0.6 * cold_work  # (Broyden on residual-only passes)
    np.testing.assert_allclose(warm.positions, cold.positions, atol=1e-9)
    # the derivatives a warm solve skipped are exact when asked for
    np.testing.assert_allclose(warm.jacobian, cold.jacobian, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(model.compliance_matrix(warm), model.compliance_matrix(cold),
                               rtol=1e-7, atol=1e-12)
    same = model.solve([6, 0, 0, 0], 0.05, tip_force=(0, -0.3, 0), guess=cold)
    assert same.iterations == 0


@pytest.mark.parametrize("depth", [0.0, 0.06, 0.15])
def test_a_residual_only_pass_integrates_the_shape_of_a_full_pass(model, depth):
    """A residual-only pass (Broyden's) solves the strains at each RK4 stage with one
    factorisation and a chord step, and skips the slack tendons' tangents; a full pass runs
    exact Newton. Both must integrate the same shape and tip wrench, to rounding."""
    from tdct_model import kernels

    tau = np.array([4.0, 0.0, 1.5, 0.0])  # two slack tendons
    w = model.solve(tau, depth, tip_force=(0.05, -0.2, 0)).base_wrench
    n2, n1 = model.split(depth)
    out = []
    for seed_w, seed_t in ((model._seed_w0, model._seed_t0), (model._seed_w, model._seed_t)):
        traj = np.zeros((n2 + n1 + 1, 18))
        vus = np.zeros((n2 + n1 + 1, 6))
        ok, y_tip, _ = kernels.shoot(w, seed_w, seed_t, tau, model._r, model._c, model._g,
                                     depth, model.length, n2, n1, traj, vus, -1, None,
                                     model._kink, None)
        assert ok
        kernels.node_strains(traj, vus, n2, tau, model._r, model._c)
        out.append((traj, vus, y_tip))
    (t0, v0, y0), (t1, v1, y1) = out
    assert seed_w.shape[1] == 6 and model._seed_w0.shape[1] == 0
    np.testing.assert_allclose(t0[:, :3], t1[:, :3], rtol=0, atol=1e-15)  # (m)
    np.testing.assert_allclose(y0[12:], y1[12:], rtol=0, atol=1e-13)  # (N, N m)
    np.testing.assert_allclose(v0, v1, rtol=0, atol=1e-12)


@pytest.mark.parametrize("depth", [0.0, 0.06, 0.15])
@pytest.mark.parametrize("moved", [1e-3, 1e-6, 0.0])
def test_a_pass_that_recalls_the_last_ones_stages_integrates_the_shape_of_a_full_pass(
        model, depth, moved):
    """A Broyden pass after the first starts each RK4 stage's strains from the same stage of
    the pass before (its strains and factors: chord steps, no factorisation). From a base
    wrench ``moved`` (relative) away, and from the very same one, it must integrate the full
    pass' shape and tip wrench, to rounding, as a fresh pass does."""
    from tdct_model import kernels

    tau = np.array([4.0, 0.0, 1.5, 0.0])  # two slack tendons
    w = model.solve(tau, depth, tip_force=(0.05, -0.2, 0)).base_wrench
    n2, n1 = model.split(depth)
    mem_f, mem_v = np.empty((4 * n1, 6, 6)), np.empty((4 * n1, 12))
    args = (tau, model._r, model._c, model._g, depth, model.length, n2, n1)

    def run(w0, seed_w, seed_t, recall=None):
        traj, vus = np.zeros((n2 + n1 + 1, 18)), np.zeros((n2 + n1 + 1, 6))
        mem = (None, None, False) if recall is None else (mem_f, mem_v, recall)
        ok, y_tip, _ = kernels.shoot(w0, seed_w, seed_t, *args, traj, vus, -1, None,
                                     model._kink, None, *mem)
        assert ok
        kernels.node_strains(traj, vus, n2, tau, model._r, model._c)
        return traj, vus, y_tip

    run(w * (1 + moved * np.array([1, -1, 1, 1, -1, 1])), model._seed_w0, model._seed_t0,
        recall=False)  # the pass before, at the moved wrench: it fills the memory
    before = np.tril(mem_f).copy()
    t0, v0, y0 = run(w, model._seed_w0, model._seed_t0, recall=True)
    kept = np.all(np.tril(mem_f) == before, axis=(1, 2))  # a stage solved afresh writes its
    assert kept.mean() > 0.5, kept.mean()  # factors: most stages were recalled
    t1, v1, y1 = run(w, model._seed_w, model._seed_t)  # the full pass, exact Newton
    # (m; the local solves' tolerance, ~1e-14 in the strains, is ~2e-15 m over the length)
    np.testing.assert_allclose(t0[:, :3], t1[:, :3], rtol=0, atol=5e-15)
    np.testing.assert_allclose(y0[12:], y1[12:], rtol=0, atol=1e-13)  # (N, N m)
    np.testing.assert_allclose(v0, v1, rtol=0, atol=1e-12)


def test_a_ramp_warm_starts_on_the_secant_with_fewer_passes(model, monkeypatch):
    """A stream of inputs along one line (tension 1 ramping by 0.4 N, as the model node gets
    them): the next solve starts from the secant through the last two results, so it needs
    fewer residual passes than from the shift predictor alone, and lands on the cold
    solution, as a change partly off that line does."""
    kw = {"tip_force": (0, -0.2, 0), "stability": False}
    total = {"secant": 0.0, "shift": 0.0}
    for d in (0.0, 0.04, 0.08, 0.12):
        first = model.solve([5.0, 0, 0, 0], d, **kw)
        last = model.solve([5.4, 0, 0, 0], d, guess=first, **kw)  # knows where it came from
        # the same result with its predecessor forgotten: only the shift is left to it
        forgot = copy.copy(last._derivs)
        forgot.origin = None
        alone = dataclasses.replace(last, _derivs=forgot)
        cold = model.solve([5.8, 0, 0, 0], d, **kw)
        secant, work = _integration_work(monkeypatch, model, [5.8, 0, 0, 0], d, guess=last, **kw)
        total["secant"] += work
        _, work = _integration_work(monkeypatch, model, [5.8, 0, 0, 0], d, guess=alone, **kw)
        total["shift"] += work
        assert secant.converged
        np.testing.assert_allclose(secant.positions, cold.positions, atol=1e-9)
        # off the ramp's line (tendon 2 too, 2 mm deeper): the secant takes the part
        # along it, the shift the rest, and the solve lands on the cold solution
        off = model.solve([5.8, 0.3, 0, 0], d + 0.002, guess=last, **kw)
        np.testing.assert_allclose(off.positions, model.solve([5.8, 0.3, 0, 0], d + 0.002,
                                                              **kw).positions, atol=1e-9)
    assert total["secant"] < total["shift"], total


def test_after_a_newton_solve_a_depth_change_warm_starts_to_first_order(model, monkeypatch):
    """A Newton solve's last pass carries the depth column (d residual / d depth): the warm
    start after a depth change predicts the base wrench to first order in it, so its error
    quarters when the change halves (the shift predictor's only halves), and the solves
    need fewer passes than from the same results without it, landing on the cold ones."""
    from tdct_model.forward_model import _inputs

    tau, f, mt = np.array([5.0, 0, 0, 0]), np.array([0.0, -0.2, 0.0]), np.zeros(3)
    total = {"rate": 0.0, "shift": 0.0}
    for depth in (0.0, 0.02, 0.06, 0.11, 0.15):
        first = model.solve(tau, depth, tip_force=f)
        assert first._derivs.depth_rate is not None  # (Newton predicted its last pass)
        forgot = copy.copy(first._derivs)
        forgot.depth_rate = None
        alone = dataclasses.replace(first, _derivs=forgot)
        x1 = _inputs(tau, depth, f, mt)
        err = {"rate": [], "shift": []}
        for dd in (2e-3, 1e-3):
            truth = model.solve(tau, depth + dd, tip_force=f).base_wrench
            for name, prev in (("rate", first), ("shift", alone)):
                w0 = model._predict(prev, x1, tau, depth + dd, f, mt, model._g)
                err[name].append(float(np.abs(w0 - truth).max()))
        assert err["rate"][1] < 0.35 * err["rate"][0], (depth, err)  # (second order: 0.25)
        assert err["shift"][1] > 0.4 * err["shift"][0], (depth, err)  # (first order: 0.5)
        assert err["rate"][0] < 0.2 * err["shift"][0], (depth, err)
        cold = model.solve(tau, depth + 1e-3, tip_force=f)
        for name, prev in (("rate", first), ("shift", alone)):
            warm, work = _integration_work(monkeypatch, model, tau, depth + 1e-3, tip_force=f,
                                           guess=prev)
            total[name] += work
            np.testing.assert_allclose(warm.positions, cold.positions, atol=1e-9)
    assert total["rate"] < total["shift"], total


def test_cold_solve_is_deterministic(model):
    a = model.solve([4, 1, 0, 0], 0.07, tip_force=(0.1, -0.2, 0))
    b = model.solve([4, 1, 0, 0], 0.07, tip_force=(0.1, -0.2, 0))
    assert np.array_equal(a.positions, b.positions)


def test_hard_case_uses_continuation_and_reports_it(params):
    """A load far beyond the paper's range: Newton alone fails from the cold start, load
    continuation reaches it, and the result says that it took continuation."""
    model = TDCTModel(params)
    direct = model.solve([30, 0, 0, 0], 0.0, tip_force=(0, -2.0, 0), continuation=False)
    assert not direct.converged and "continuation" not in direct.message
    res = model.solve([30, 0, 0, 0], 0.0, tip_force=(0, -2.0, 0))
    assert res.converged, res.message
    assert "after load continuation" in res.message
    assert res.residual < 1e-8 and res.stable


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
    d = res.to_dict()
    assert d["converged"] and len(d["positions"]) == n
    assert d["stable"] is True and d["conjugate_point"] is None


def _base_balance(res, params, tau, f, mt):
    """The base wrench that the free body of the whole robot needs: tip wrench, the weight of
    body and tube (summed over the solved shape's elements) and the tendons' pull at the
    base (along the backbone e3 at r_i; segment 2 has no shear)."""
    d, L = res.depth, params.length
    g = np.asarray(params.gravity)
    e3 = np.array([0.0, 0.0, 1.0])
    ds = np.diff(res.s)
    w_el = np.where(res.s[:-1] < d, params.body_linear_density + params.backbone_linear_density,
                    params.body_linear_density) * ds
    assert w_el.sum() == pytest.approx(params.body_linear_density * L
                                       + params.backbone_linear_density * d)
    mid = 0.5 * (res.positions[:-1] + res.positions[1:])
    r = np.asarray(params.tendon_positions)
    n0 = f + w_el.sum() * g - tau.sum() * e3
    m0 = (mt + np.cross(res.tip_position, f) + np.cross(mid, np.outer(w_el, g)).sum(axis=0)
          + np.cross(r, -np.outer(tau, e3)).sum(axis=0))
    return n0, m0


@pytest.mark.parametrize("depth", [0.04, 0.08, 0.12])
def test_global_balance_of_the_robot_at_the_base(params, model, model_kink, depth):
    """Free body of the whole robot cut at the base (not the solver's own residual): with
    tendon_kink the rod's base wrench balances the loads exactly (the weight's moment to
    the O(h^2) of an element-midpoint sum); with the paper's Eq. (31) it misses the force
    the tendons exert where they turn at d, tau_i (R e3 - t_i), with t_i from the reported
    segment-1 strains at d."""
    tau = np.array([6.0, 0.0, 2.0, 0.0])
    f, mt = np.array([0.05, -0.3, 0.02]), np.array([0.0, 0.003, -0.001])
    res = model_kink.solve(tau, depth, tip_force=f, tip_moment=mt)
    assert res.converged
    n0, _ = _base_balance(res, params, tau, f, mt)
    np.testing.assert_allclose(res.internal_force[0], n0, atol=1e-9)
    # the moment in a planar case (y-z plane, no torsion): the paper's Eq. (26) lacks the
    # tendons' torsion term u_z R sum tau r_i, so under torsion segment 2 does not conserve
    # the rod + tendon moment (a property of the paper's equations, not of the solver)
    fp, mp = np.array([0.0, -0.3, 0.02]), np.array([0.003, 0.0, 0.0])
    res = model_kink.solve(tau, depth, tip_force=fp, tip_moment=mp)
    assert np.abs(res.strains[:, 5]).max() < 1e-12
    n0, m0 = _base_balance(res, params, tau, fp, mp)
    np.testing.assert_allclose(res.internal_force[0], n0, atol=1e-9)
    np.testing.assert_allclose(res.internal_moment[0], m0, atol=2e-6)
    res = model.solve(tau, depth, tip_force=f, tip_moment=mt)
    n0, _ = _base_balance(res, params, tau, f, mt)
    k = int(np.searchsorted(res.s, depth))  # the transition node (segment-1 strains at d+)
    R, v, u = res.rotations[k], res.strains[k, :3], res.strains[k, 3:]
    kink = np.zeros(3)
    for ti, ri in zip(tau, np.asarray(params.tendon_positions), strict=True):
        q = v + np.cross(u, ri)
        kink += ti * (R[:, 2] - R @ q / np.linalg.norm(q))
    assert np.linalg.norm(kink) > 1e-3  # the paper's model really drops something here
    np.testing.assert_allclose(res.internal_force[0], n0 + kink, atol=1e-9)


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


@pytest.mark.parametrize(("depth", "transition"), [(0.0, "paper"), (0.05, "paper"),
                                                   (0.1, "paper"), (0.05, "tendon_kink"),
                                                   (0.16, "tendon_kink")])
def test_exact_sensitivities_match_finite_differences(params, depth, transition):
    """Tension and depth derivatives of the tip from the propagated tangents equal central
    differences of re-solved tips (interior), and second-order one-sided ones at the ends
    (at d = L with tendon_kink, whose tip is continuous into d = L; the paper's jumps
    there)."""
    model = TDCTModel(params.replace(transition_model=transition))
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
