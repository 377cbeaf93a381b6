"""Inverse solves: round trips, bounds, unreachable targets, the stiffest / least-tension
modes against brute force, warm starts and the CLI functions."""

from __future__ import annotations

import argparse
import io
import json
import math
import re

import numpy as np
import pytest

from tdct_model import TDCTModel
from tdct_model.inverse import (
    MESSAGES,
    InverseSolver,
    TendonMap,
    solve_inverse,
)
from tdct_model.cli.inverse import add_inverse_parser, run_inverse

TOL_M = 1e-6
TOL_RAD = 1e-6


@pytest.fixture(scope="module")
def inv(model):
    s = InverseSolver(model)
    s.seed_table()  # build the seed table once, outside the timed checks
    return s


def _check_bounds(res, tau_max, lo=0.0, hi=0.16):
    assert np.all(res.tensions >= 0.0)
    assert np.all(res.tensions <= tau_max + 1e-12)
    assert lo - 1e-15 <= res.depth <= hi + 1e-15


# ----------------------------------------------------------------------------- tendon map
def test_tendon_map_pair_rule_and_inverse(params):
    tm = TendonMap(params, 10.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        beta = rng.uniform(-1, 1, 2)
        c = rng.uniform(0, 5)
        tau = tm.tensions(beta, c)
        assert np.all(tau >= 0) and np.all(tau <= 10.0 + 1e-12)
        # antagonistic pairs (1,3) and (2,4) share exactly the preload
        assert min(tau[0], tau[2]) == pytest.approx(c, abs=1e-12)
        assert min(tau[1], tau[3]) == pytest.approx(c, abs=1e-12)
        # net pull vector is the bending vector
        b = tm.u.T @ tau
        assert np.allclose(b, tm.bending(beta, c), atol=1e-12)
        beta2, c2 = tm.from_tensions(tau)
        assert np.allclose(tm.tensions(beta2, c2), tau, atol=1e-12)
    # the box edge is exactly tau_max
    assert tm.tensions(np.array([1.0, 0.3]), 2.0).max() == pytest.approx(10.0)


def test_tendon_map_three_tendons(params):
    p3 = params.replace(tendon_angles=(math.pi / 2, math.pi / 2 + 2 * math.pi / 3,
                                       math.pi / 2 + 4 * math.pi / 3))
    tm = TendonMap(p3, 10.0)
    assert tm.preload_ok
    rng = np.random.default_rng(2)
    for _ in range(100):
        beta = rng.uniform(-1, 1, 2)
        tau = tm.tensions(beta, 1.0)
        assert np.all(tau >= 1.0 - 1e-12) and tau.max() <= 10.0 + 1e-9
        assert np.allclose(tm.u.T @ tau, tm.bending(beta, 1.0), atol=1e-9)


def test_tendon_layout_must_span(params):
    with pytest.raises(ValueError, match="positively span"):
        TendonMap(params.replace(tendon_angles=(0.0, 0.5, 1.0)), 10.0)


# ----------------------------------------------------------------------------- sensitivities
@pytest.mark.parametrize(("d", "transition"),
                         [(0.0, "paper"), (0.08, "paper"), (0.16, "tendon_kink")])
def test_depth_sensitivity_of_the_model_at_ends_and_interior(params, d, transition):
    """The inverse relies on model.tip_sensitivities; check dp/dd against Richardson-
    extrapolated one-sided differences of full forward solves (at d = L with tendon_kink,
    whose tip is continuous into d = L; the paper's transition jumps there)."""
    model = TDCTModel(params.replace(transition_model=transition))
    L = model.length
    tau = [5.0, 0.0, 0.0, 0.0]
    r = model.solve(tau, d)
    s = model.tip_sensitivities(r)
    sign = 1.0 if d < L else -1.0

    def fd(h):
        a = model.solve(tau, d + sign * h, guess=r, tol=1e-13)
        return sign * (a.tip_position - r.tip_position) / h

    ref = 2 * fd(1e-4) - fd(2e-4)
    assert np.allclose(s["dp_dd"], ref, atol=2e-5), (s["dp_dd"], ref)


# ----------------------------------------------------------------------------- round trips
def _random_configs(tm, n, seed, preload=False, planar=False):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        beta = rng.uniform(-1, 1, 2)
        if planar:
            beta[0] = 0.0
        c = rng.uniform(0.0, 3.0) if (preload and rng.random() < 0.5) else 0.0
        d = rng.uniform(0.0, 0.16)
        out.append((tm.tensions(beta, c), d))
    return out


def test_round_trip_free_200(model, inv):
    worst = 0.0
    for tau, d in _random_configs(inv.map, 200, seed=10):
        fr = model.solve(tau, d)
        assert fr.converged
        res = inv.solve(fr.tip_position, mode="free", warm=False)
        assert res.converged, (tau, d, res.message)
        _check_bounds(res, inv.max_tension)
        again = model.solve(res.tensions, res.depth)
        err = float(np.linalg.norm(again.tip_position - fr.tip_position))
        assert err <= TOL_M
        worst = max(worst, err)
    assert worst < TOL_M


def test_round_trip_fixed_recovers_tensions_200(model, inv):
    for tau, d in _random_configs(inv.map, 200, seed=11, preload=True):
        fr = model.solve(tau, d)
        res = inv.solve(fr.tip_position, mode="fixed", depth=d, warm=False)
        assert res.converged, (tau, d, res.message)
        _check_bounds(res, inv.max_tension)
        assert res.depth == d
        assert np.allclose(res.tensions, tau, atol=1e-5), (res.tensions, tau)
        assert res.position_error <= TOL_M


def test_round_trip_with_direction(model, inv):
    for tau, d in _random_configs(inv.map, 40, seed=12):
        fr = model.solve(tau, d)
        for mode, dep in (("free", None), ("fixed", d)):
            res = inv.solve(fr.tip_position, direction=fr.tip_direction, mode=mode, depth=dep,
                            warm=False)
            assert res.converged, (tau, d, mode, res.message)
            assert res.position_error <= TOL_M
            assert res.direction_error <= TOL_RAD
            again = model.solve(res.tensions, res.depth)
            cosang = float(np.clip(again.tip_direction @ fr.tip_direction, -1, 1))
            assert math.acos(cosang) <= TOL_RAD + 1e-8


def test_round_trip_planar_pose_with_tip_angle(model, inv):
    """(y, z, theta_tip) in the y-z plane with tendons 1 and 3: free mode uses the preload."""
    for tau, d in _random_configs(inv.map, 30, seed=13, preload=True, planar=True):
        fr = model.solve(tau, d)
        res = inv.solve(fr.tip_position, tip_angle=fr.tip_angle, mode="free", warm=False)
        assert res.converged, (tau, d, res.message)
        assert res.position_error <= TOL_M and res.angle_error <= TOL_RAD
        assert res.tensions[1] == pytest.approx(res.tensions[3], abs=1e-9)


def test_round_trip_with_tip_force(model, inv):
    f = [0.0, -0.4905, 0.0]  # 50 g
    for tau, d in _random_configs(inv.map, 20, seed=14):
        fr = model.solve(tau, d, tip_force=f)
        res = inv.solve(fr.tip_position, mode="free", tip_force=f, warm=False)
        assert res.converged, res.message
        again = model.solve(res.tensions, res.depth, tip_force=f)
        assert np.linalg.norm(again.tip_position - fr.tip_position) <= TOL_M


def test_scipy_trf_backend_round_trip(model):
    """The scipy least_squares (trf) backend of bench_inverse solves an interior target (no
    bound active) to the same inputs; a backend name it does not know is refused."""
    inv = InverseSolver(model, least_squares="trf")
    fr = model.solve([3.0, 1.5, 0.0, 0.0], 0.05)
    res = inv.solve(fr.tip_position, mode="free", warm=False)
    assert res.converged and res.status == 0, res.message
    again = model.solve(res.tensions, res.depth)
    assert np.linalg.norm(again.tip_position - fr.tip_position) <= TOL_M
    with pytest.raises(ValueError, match="least_squares"):
        InverseSolver(model, least_squares="lbfgs")


def test_stateless_function(model):
    fr = model.solve([3.0, 0.0, 0.0, 1.0], 0.05)
    res = solve_inverse(model, fr.tip_position, mode="fixed", depth=0.05)
    assert res.converged
    assert np.allclose(res.tensions, [3.0, 0.0, 0.0, 1.0], atol=1e-6)


# ----------------------------------------------------------------------------- warm starts
def test_warm_start_tracks_a_path(model):
    inv = InverseSolver(model)
    fr = model.solve([4.0, 0.0, 0.0, 0.0], 0.06)
    start = fr.tip_position
    cold = inv.solve(start, mode="free")
    assert cold.converged
    its = []
    for k in range(1, 21):
        tgt = start + np.array([0.0, 0.0005 * k, -0.0002 * k])
        res = inv.solve(tgt, mode="free")
        assert res.converged, res.message
        its.append(res.iterations)
    assert np.median(its) <= 3


# ----------------------------------------------------------------------------- bounds
def test_bounds_never_violated(model):
    lo, hi = 0.02, 0.12
    inv = InverseSolver(model, max_tension=6.0, depth_range=(lo, hi))
    rng = np.random.default_rng(20)
    for _ in range(25):
        tgt = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.1, 0.08),
                        rng.uniform(0.05, 0.17)])
        mode = rng.choice(["free", "fixed"])
        res = inv.solve(tgt, mode=mode, depth=0.07 if mode == "fixed" else None, warm=False)
        _check_bounds(res, 6.0, lo, hi)
        if not res.converged:
            assert res.message
    with pytest.raises(ValueError, match="depth must be in"):
        inv.solve([0, 0, 0.15], mode="fixed", depth=0.15)


# ----------------------------------------------------------------------------- unreachable
def test_unreachable_far_target_gets_a_reason(inv):
    # (how long it takes is in bench/bench_inverse.py, not asserted here)
    res = inv.solve([0.0, 0.0, 0.30], mode="free", warm=False)
    assert not res.converged
    assert "outside the workspace" in res.message
    assert res.status == 2 and "outside the workspace" in MESSAGES[res.status]
    assert res.position_error > 0.1
    _check_bounds(res, inv.max_tension)


def test_unreachable_needs_more_tension(model, inv):
    # reached with 12 N on tendon 1 at 10 mm depth: beyond tau_max = 10 N everywhere
    big = InverseSolver(model, max_tension=20.0)
    fr = model.solve([12.0, 0.0, 0.0, 0.0], 0.0)
    res = inv.solve(fr.tip_position, mode="free", warm=False)
    assert not res.converged
    m = re.search(r"needs tension ([0-9.]+) N on tendon 1 > tau_max 10 N", res.message)
    assert m, res.message
    assert float(m.group(1)) > 10.0
    assert res.status == 1 and "tau_max" in MESSAGES[res.status]
    _check_bounds(res, 10.0)
    assert big.solve(fr.tip_position, mode="free", warm=False).converged


def test_unreachable_fixed_depth_reports_closest(inv):
    res = inv.solve([0.0, 0.03, 0.16], mode="fixed", depth=0.08, warm=False)
    assert not res.converged
    assert "outside the workspace at depth 80.0 mm (closest" in res.message
    assert res.depth == 0.08


def test_bad_inputs(inv):
    with pytest.raises(ValueError, match="mode"):
        inv.solve([0, 0, 0.15], mode="sideways")
    with pytest.raises(ValueError, match="needs a depth"):
        inv.solve([0, 0, 0.15], mode="fixed")
    with pytest.raises(ValueError, match="target"):
        inv.solve([0, 0], mode="free")
    with pytest.raises(ValueError, match="finite"):
        inv.solve([0, math.nan, 0.15])
    with pytest.raises(ValueError, match="non-zero"):
        inv.solve([0, 0, 0.15], direction=[0, 0, 0])
    with pytest.raises(ValueError, match="not both"):
        inv.solve([0, 0, 0.15], direction=[0, 0, 1], tip_angle=0.0)
    with pytest.raises(ValueError, match="max_tension"):
        InverseSolver(inv.model, max_tension=-1)


# ----------------------------------------------------------------------------- modes vs brute force
@pytest.fixture(scope="module")
def brute(model):
    """A reachable target and fixed-mode solves on a 1 mm depth grid."""
    target = model.solve([3.0, 0.0, 0.0, 0.0], 0.07).tip_position
    inv = InverseSolver(model)
    rows = []
    for d in np.linspace(0.0, 0.16, 161):
        res = inv.solve(target, mode="fixed", depth=float(d))  # warm from the neighbour
        if res.converged:
            major = float(np.linalg.svd(model.compliance_matrix(res.forward),
                                        compute_uv=False).max())
            rows.append((float(d), major, float(res.tensions @ res.tensions)))
    assert len(rows) > 10
    return target, np.array(rows)


def test_stiffest_beats_every_feasible_grid_depth(model, brute):
    target, rows = brute
    res = solve_inverse(model, target, mode="stiffest")
    assert res.converged, res.message
    assert res.position_error <= TOL_M
    # 1e-7: the boundary depth is found to ~1e-10 m (grid spacing changes it by ~1e-2)
    assert res.compliance_major <= rows[:, 1].min() * (1 + 1e-7), (res.depth, rows[:, :2])
    _check_bounds(res, 10.0)


def test_least_tension_beats_every_feasible_grid_depth(model, brute):
    target, rows = brute
    res = solve_inverse(model, target, mode="least-tension")
    assert res.converged, res.message
    assert float(res.tensions @ res.tensions) <= rows[:, 2].min() * (1 + 1e-7)


def test_modes_without_redundancy_fall_back_to_free(model, inv):
    fr = model.solve([3.0, 0.0, 0.0, 0.0], 0.07)
    res = inv.solve(fr.tip_position, direction=fr.tip_direction, mode="stiffest", warm=False)
    assert res.converged and res.compliance_major is not None


# ----------------------------------------------------------------------------- CLI
def _cli(argv):
    ap = argparse.ArgumentParser(prog="tdct-model")
    sub = ap.add_subparsers(dest="command")
    add_inverse_parser(sub)
    args = ap.parse_args(argv)
    out = io.StringIO()
    code = args.func(args, out)
    return code, out.getvalue()


def test_cli_inverse_json(model):
    fr = model.solve([2.0, 0.0, 0.0, 0.0], 0.04)
    t = ",".join(f"{v:.12g}" for v in fr.tip_position)
    code, text = _cli(["inverse", f"--target={t}", "--mode", "fixed", "--depth", "0.04",
                       "--json"])
    assert code == 0
    out = json.loads(text)
    for key in ("converged", "message", "tensions", "depth", "tip_position", "position_error"):
        assert key in out
    assert out["converged"] is True
    assert out["position_error"] < 1e-6
    assert np.allclose(out["tensions"], [2.0, 0.0, 0.0, 0.0], atol=1e-5)


def test_cli_inverse_unreachable_exit_1(capsys):
    code, text = _cli(["inverse", "--target=0,0,0.3", "--json", "--max-tension", "8",
                       "--set", "steps=40"])
    assert code == 1
    assert json.loads(text)["converged"] is False


@pytest.mark.parametrize("argv, what", [
    (["inverse", "--target=0,0"], "--target"),
    (["inverse", "--target=0,0,0.15", "--mode", "up"], "--mode"),
    (["inverse", "--target=0,0,0.15", "--mode", "fixed"], "--depth"),
    (["inverse", "--target=0,0,0.15", "--max-tension", "-3"], "--max-tension"),
    (["inverse", "--target=0,0,0.15", "--set", "nope=1"], "nope"),
    (["inverse", "--target=0,0,0.15", "--direction", "0,0,0"], "--direction"),
    (["inverse"], "--target"),
])
def test_cli_inverse_bad_input_exit_2(capsys, argv, what):
    code, text = _cli(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert text == ""
    assert err.count("\n") == 1 and what in err
