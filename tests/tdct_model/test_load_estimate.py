"""Tip-load estimation from shape, against shapes of an independent, perturbed robot.

The truth is a second TDCTModel at the simulated rig's perturbed parameters (body E +2 %,
tendon offset -0.1 mm) and a 4x finer discretisation, never the estimator's own model; the
measurement is that shape at 50 points with 0.2 mm noise per coordinate.
"""

from __future__ import annotations

import numpy as np
import pytest

from tdct_model import TDCTModel
from tdct_model.load_estimate import estimate_tip_load, shape_sensitivity

G = 9.81
N_POINTS = 50
NOISE = 2e-4


@pytest.fixture(scope="module")
def truth(params):
    return TDCTModel(params.with_overrides([
        f"body_youngs_modulus={params.body_youngs_modulus * 1.02!r}",
        f"tendon_offset={params.tendon_offset - 1e-4!r}", "steps=200"]))


def measured(truth, tensions, depth, mass, rng, n=N_POINTS, noise=NOISE):
    res = truth.solve(tensions, depth, tip_force=(0.0, -G * mass, 0.0))
    assert res.converged
    s = np.linspace(0.0, truth.length, n)
    pos = np.column_stack([np.interp(s, res.s, res.positions[:, i]) for i in range(3)])
    return s, pos + rng.normal(0.0, noise, pos.shape)


def test_shape_sensitivity_is_exact_against_finite_differences(model):
    f = np.array([0.0, -0.3, 0.05])
    res = model.solve([6, 0, 0, 0], 0.06, tip_force=f)
    nodes, S = shape_sensitivity(model, res)
    assert np.allclose(nodes, res.positions)
    assert np.allclose(S[-1], model.compliance_matrix(res), atol=1e-12)
    h = 1e-5
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        up = model.solve([6, 0, 0, 0], 0.06, tip_force=f + e, tol=1e-13).positions
        dn = model.solve([6, 0, 0, 0], 0.06, tip_force=f - e, tol=1e-13).positions
        assert np.allclose(S[:, :, j], (up - dn) / (2 * h), atol=1e-7)


@pytest.mark.parametrize("depth", [0.0, 0.04, 0.08, 0.12])
def test_payload_mass_within_2_g_over_the_issue_grid(model, truth, depth):
    rng = np.random.default_rng(int(depth * 1e3))
    for tension in (0.0, 5.0, 10.0):
        for mass in (0.0, 0.02, 0.04, 0.06):
            tau = [tension, 0.0, 0.0, 0.0]
            s, pos = measured(truth, tau, depth, mass, rng)
            est = estimate_tip_load(model, s, pos, tau, depth, noise=NOISE, load="mass",
                                    moment=True)
            assert est.converged, (depth, tension, mass, est.message)
            assert est.tip_mass == pytest.approx(mass, abs=2e-3), (depth, tension, mass)
            assert est.tip_force[0] == 0.0 and est.tip_force[2] == 0.0  # along gravity
            # the fit leaves noise-sized residuals: the model explains the shape
            assert est.rmse < 3 * NOISE * np.sqrt(3)


def test_force_estimate_covariance_is_consistent_with_its_scatter(model, truth):
    """Three components; with no model error (the model's own robot, the stiffness taken as
    known) the reported std matches the scatter over noise draws; against the perturbed
    robot it is larger than the scatter (it covers the model error too, which no scatter
    shows) and covers the bias."""
    tau, depth = [4.0, 0.0, 0.0, 0.0], 0.08
    s = np.linspace(0.0, truth.length, N_POINTS)
    rng = np.random.default_rng(7)
    for robot, stiffness_std in ((model, 0.0), (truth, 0.03)):
        res = robot.solve(tau, depth, tip_force=(0.05, -0.2, 0.0))
        clean = np.column_stack([np.interp(s, res.s, res.positions[:, i]) for i in range(3)])
        ests = [estimate_tip_load(model, s, clean + rng.normal(0, NOISE, clean.shape), tau,
                                  depth, stiffness_std=stiffness_std) for _ in range(30)]
        assert all(e.converged for e in ests)
        f = np.array([e.tip_force for e in ests])
        assert np.abs(f.mean(axis=0)[:2] - [0.05, -0.2]).max() < 0.01  # lateral: 10 mN
        scatter = f.std(axis=0)
        reported = np.mean([e.force_std for e in ests], axis=0)
        if robot is model:
            assert np.all(scatter < 2.0 * reported) and np.all(scatter > 0.4 * reported)
        else:
            assert np.all(reported > scatter)
            bias = np.abs(f.mean(axis=0) - [0.05, -0.2, 0.0])
            assert np.all(bias[:2] <= 2 * reported[:2])
    assert ests[0].covariance.shape == (3, 3)
    assert np.allclose(ests[0].covariance, ests[0].covariance.T)


def test_warm_start_gives_the_same_estimate(model, truth):
    rng = np.random.default_rng(3)
    tau = [8.0, 0.0, 0.0, 0.0]
    s, pos = measured(truth, tau, 0.04, 0.05, rng)
    cold = estimate_tip_load(model, s, pos, tau, 0.04, load="mass", moment=True)
    warm = estimate_tip_load(model, s, pos, tau, 0.04, load="mass", moment=True, guess=cold)
    assert warm.converged and warm.tip_mass == pytest.approx(cold.tip_mass, abs=2e-4)
    assert warm.iterations <= cold.iterations


@pytest.mark.parametrize(("s", "pos", "reason"), [
    (np.array([0.0, 0.1]), np.zeros((2, 3)), "too few points"),
    (np.linspace(0, 0.16, 10), np.full((10, 3), np.nan), "non-finite"),
    (np.linspace(0, 0.16, 10), np.zeros((9, 3)), "10 arc lengths for 9 positions"),
    (np.linspace(0, 0.3, 10), np.zeros((10, 3)), "outside [0, L"),
    (np.linspace(0, 0.16, 10), np.zeros((10, 2)), "N x 3"),
])
def test_bad_shapes_are_refused_with_a_reason(model, s, pos, reason):
    est = estimate_tip_load(model, s, pos, [0, 0, 0, 0], 0.0)
    assert not est.converged
    assert reason in est.message
    assert np.all(np.isnan(est.tip_force))


def test_bad_actuation_is_refused_with_a_reason(model, truth):
    s, pos = measured(truth, [0, 0, 0, 0], 0.0, 0.0, np.random.default_rng(0))
    est = estimate_tip_load(model, s, pos, [-1.0, 0, 0, 0], 0.0)
    assert not est.converged and "bad actuation" in est.message and "tension" in est.message
    est = estimate_tip_load(model, s, pos, [0, 0, 0, 0], 0.0, noise=0.0)
    assert not est.converged and "noise" in est.message


def test_a_shape_that_cannot_see_the_load_says_unidentifiable(model, truth):
    """Only the first 8 mm of the backbone measured: the tip load barely moves it."""
    res = truth.solve([0, 0, 0, 0], 0.12, tip_force=(0, -0.3, 0))
    s = np.linspace(0.0, 0.008, 20)
    pos = np.column_stack([np.interp(s, res.s, res.positions[:, i]) for i in range(3)])
    pos += np.random.default_rng(1).normal(0, 1e-3, pos.shape)  # and a noisy sensor
    est = estimate_tip_load(model, s, pos, [0, 0, 0, 0], 0.12, noise=1e-3, prior_std=0.5)
    assert not est.converged
    assert "unidentifiable" in est.message


def test_cli_estimate_load_reads_a_csv_and_prints_the_json_keys(truth, tmp_path, capsys):
    import json  # noqa: PLC0415

    from tdct_model.cli import main  # noqa: PLC0415

    s, pos = measured(truth, [6.0, 0, 0, 0], 0.08, 0.03, np.random.default_rng(5))
    f = tmp_path / "shape.csv"
    f.write_text("s,x,y,z\n" + "\n".join(f"{a},{b},{c},{d}" for a, (b, c, d) in zip(s, pos,
                                                                                     strict=True)))
    assert main(["estimate-load", "--shape", str(f), "--tensions", "6,0,0,0", "--depth",
                 "0.08", "--noise", "0.0002", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("tip_force", "tip_mass", "tip_mass_std", "model_error", "covariance", "rmse",
                "converged"):
        assert key in out
    assert out["converged"] is True
    # the default is the payload mode (mass + tendon-moment nuisance): within its std
    assert abs(out["tip_mass"] - 0.03) <= 2 * out["tip_mass_std"] <= 2e-3
    assert out["model_error"]  # the perturbed robot's residual is above the noise: said
    assert np.asarray(out["covariance"]).shape == (3, 3)
    f.write_text("s,x,y,z\n0,0,0,0\n0.1,0,0,0.1\n")
    assert main(["estimate-load", "--shape", str(f), "--tensions", "0,0,0,0", "--depth", "0",
                 "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["converged"] is False and "too few points" in out["message"]
    f.write_text("s,x,y\n0,0,0\n")
    assert main(["estimate-load", "--shape", str(f), "--tensions", "0,0,0,0",
                 "--depth", "0"]) == 2
    assert "s,x,y,z" in capsys.readouterr().err


@pytest.mark.parametrize(("tension", "depth", "mass"),
                         [(0.0, 0.0, 0.0), (5.0, 0.04, 0.02), (10.0, 0.08, 0.05)])
def test_a_stream_of_frames_reuses_the_linearisation_and_equals_full_fits(
        model, truth, tension, depth, mass):
    """The FBGS stream's case: frames at the same actuation (tensions jittering by the
    force sensors' few mN) are estimated from the previous estimate's linearisation, one
    linear step each, and give the full fit's estimate to far below its deviation."""
    rng = np.random.default_rng(7)
    kw = {"noise": NOISE, "load": "mass", "moment": True}
    prev = None
    reused = 0
    for _ in range(12):
        tau = list(np.maximum(0.0, np.array([tension, 0, 0, 0]) + rng.normal(0, 0.005, 4)))
        s, pos = measured(truth, [tension, 0, 0, 0], depth, mass, rng)
        est = estimate_tip_load(model, s, pos, tau, depth, guess=prev, **kw)
        full = estimate_tip_load(model, s, pos, tau, depth, **kw)
        assert est.converged and full.converged
        reused += est.reused
        std = float(np.sqrt(full.covariance_full[0, 0]))
        assert abs(est.tip_mass - full.tip_mass) <= 0.1 * std, (est.tip_mass, full.tip_mass)
        np.testing.assert_allclose(est.covariance_full, full.covariance_full, rtol=0.02)
        prev = est
    assert reused >= 10  # (the first is a full fit, then the stream reuses it)


def test_the_linearisation_is_not_reused_across_a_change_of_actuation(model, truth):
    rng = np.random.default_rng(8)
    kw = {"noise": NOISE, "load": "mass", "moment": True}
    s, pos = measured(truth, [5.0, 0, 0, 0], 0.04, 0.02, rng)
    first = estimate_tip_load(model, s, pos, [5.0, 0, 0, 0], 0.04, **kw)
    s, pos = measured(truth, [6.0, 0, 0, 0], 0.04, 0.02, rng)
    moved = estimate_tip_load(model, s, pos, [6.0, 0, 0, 0], 0.04, guess=first, **kw)
    assert first.converged and moved.converged and not moved.reused
    full = estimate_tip_load(model, s, pos, [6.0, 0, 0, 0], 0.04, **kw)
    assert abs(moved.tip_mass - full.tip_mass) < 1e-5


GRID_DEPTHS = (0.0, 0.04, 0.08, 0.12, 0.16)
GRID_TENSIONS = (1.0, 4.0, 7.0, 10.0)
GRID_MASSES = (0.0, 0.02, 0.04, 0.06)


@pytest.fixture(scope="module")
def grid_shapes(truth):
    """The issue's grid on the perturbed robot (E +2 %, offset -0.1 mm), 0.2 mm noise."""
    rng = np.random.default_rng(11)
    return [(t, d, m, *measured(truth, [t, 0, 0, 0], d, m, rng))
            for d in GRID_DEPTHS for t in GRID_TENSIONS for m in GRID_MASSES]


@pytest.mark.parametrize(("load", "moment"), [("mass", True), ("mass", False),
                                              ("force", False), ("force", True)])
def test_the_reported_std_covers_the_model_error_over_the_grid(model, grid_shapes, load,
                                                               moment):
    """Honest uncertainty in every mode: against a robot that differs from the model, the
    true mass lies within 2 reported std in >= 95 % of the converged cases, and where the
    std is <= 1 g the error is <= 2 g. (Before: the 3-component default covered 67 %,
    2-5 g off at a reported ~1 g; mass without the nuisance 15 %.)"""
    z, small = [], []
    for t, d, m, s, pos in grid_shapes:
        est = estimate_tip_load(model, s, pos, [t, 0, 0, 0], d, noise=NOISE, load=load,
                                moment=moment)
        if not est.converged:
            continue  # refused, with a reason: never a wrong number
        err = abs(est.tip_mass - m)
        z.append(err / est.tip_mass_std)
        if est.tip_mass_std <= 1e-3:
            small.append(err)
    assert len(z) >= 0.9 * len(grid_shapes)
    assert np.mean(np.asarray(z) <= 2.0) >= 0.95, sorted(z)[-8:]
    assert max(small, default=0.0) <= 2e-3


def test_no_model_error_is_reported_for_a_robot_the_model_knows(model):
    """The 'model error' word is about the model, not the noise: shapes of the model's own
    robot (plus noise) fit to the noise and carry no such note."""
    rng = np.random.default_rng(12)
    notes = 0
    for t, d, m in ((1.0, 0.0, 0.02), (7.0, 0.08, 0.04), (10.0, 0.16, 0.0)):
        s, pos = measured(model, [t, 0, 0, 0], d, m, rng)
        est = estimate_tip_load(model, s, pos, [t, 0, 0, 0], d, noise=NOISE, load="mass",
                                moment=True, stiffness_std=0.0)
        assert est.converged
        notes += bool(est.model_error)
        assert abs(est.tip_mass - m) <= 3 * est.tip_mass_std
    assert notes == 0
