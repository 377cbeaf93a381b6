"""Robots described by their mechanics (issue 23): the section keys, tendons anywhere,
robots without a sliding backbone, and the TDCT's own results unchanged bit for bit."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tdct_model import TDCTModel, compliance, load_params, paper_analyses
from tdct_model.calibration import calibrate, synthetic_cases
from tdct_model.inverse import InverseSolver
from tdct_model.load_estimate import estimate_tip_load
from tdct_model.params import SECTION_KEYS, RobotParams

DATA = Path(__file__).parent / "data"

# A spacer-disk TDCR: a 0.7 mm NiTi wire (E 54 GPa, nu 0.3), tendons 10 mm out, no backbone.
E_WIRE, R_WIRE = 54e9, 0.7e-3
I_WIRE = math.pi / 4 * R_WIRE**4
A_WIRE = math.pi * R_WIRE**2
G_WIRE = E_WIRE / 2.6
WIRE = {
    "length": 0.4,
    "body_diameter": 2 * R_WIRE,  # drawn only: the section is given below
    "channel_diameter": 0.0,
    "body_bending_stiffness": E_WIRE * I_WIRE,
    "body_torsional_stiffness": 2 * G_WIRE * I_WIRE,
    "body_axial_stiffness": E_WIRE * A_WIRE,
    "body_shear_stiffness": G_WIRE * A_WIRE,
    "tendon_offset": 0.010,
    "tendon_angles": (math.pi / 2, -math.pi / 6, 7 * math.pi / 6),
    "body_linear_density": 0.0,
    "backbone_linear_density": 0.0,
    "gravity": (0.0, 0.0, 0.0),
    "steps": 400,
    "max_depth": 0.0,
}


@pytest.fixture(scope="module")
def wire():
    return TDCTModel(RobotParams(**WIRE))


# ----------------------------------------------------------------------------- bitwise
def _hex(a) -> list[str]:
    return [float(x).hex() for x in np.ravel(a)]


def test_tdct_table3_as_before():
    """The paper's file gives what main gave before the section keys existed (values
    recorded at main d6cc4be with the same calls: Table 3, tip x, y, z, angle). Bit for bit
    until the secant warm start: Table 3 is a warm-started sweep, so its solves now start
    elsewhere and stop elsewhere inside the solver's tolerance (1e-10 N), in fewer steps."""
    ref = json.loads((DATA / "main_d6cc4be.json").read_text())
    model = TDCTModel(load_params())
    rows = paper_analyses.table3(model)
    got = np.array([[r.tip_x, r.tip_y, r.tip_z, r.tip_angle] for r in rows])
    before = np.array([[float.fromhex(x) for x in row] for row in ref["table3"]])
    np.testing.assert_allclose(got, before, rtol=0, atol=1e-9)  # (m, rad; measured 3.6e-10)
    assert sum(r.iterations for r in rows) <= sum(ref["table3_iterations"])  # (274 vs 288)


def test_tdct_solve_compliance_analyses_as_before():
    ref = json.loads((DATA / "main_d6cc4be.json").read_text())
    p = load_params()
    model = TDCTModel(p)
    res = model.solve([6, 0, 2, 0], 0.05, tip_force=[0.1, -0.2, 0.05])
    assert _hex(res.positions) == ref["solve_positions"]
    # (bit for bit until the strains' Jacobian was factorised by Cholesky instead of LU: the
    # same matrix, its solves rounded differently, a few ulps; measured 3 ulps, 2e-16 rel.;
    # then Newton's last pass carried the depth column too: its tangents round differently,
    # measured 3.3e-13 rel.)
    np.testing.assert_allclose(np.ravel(compliance(model, result=res).matrix),
                               [float.fromhex(x) for x in ref["compliance"]], rtol=1e-12,
                               atol=0)
    # (warm-started searches: within the solver's tolerance since the secant warm start)
    assert paper_analyses.load_capacity(model, 8.0, 0.08).mass == pytest.approx(
        float.fromhex(ref["capacity_mass"]), rel=1e-10)
    od = paper_analyses.optimal_depth(model, 8.0, 0.02)
    # the optimum is flat in depth: its height is the figure, the depth within the search's
    # own tolerance, a few of its xatol 1e-6 m (measured 1.5e-6 m off; the height 1.6e-12 m)
    assert od.y_tip == pytest.approx(float.fromhex(ref["optimal_depth"][1]), abs=1e-10)
    assert od.depth == pytest.approx(float.fromhex(ref["optimal_depth"][0]), abs=5e-6)
    kink = TDCTModel(p.with_overrides(["transition_model=tendon_kink"]))
    r2 = kink.solve([10, 0, 0, 0], 0.08, tip_force=[0, -0.2, 0])
    assert _hex(r2.tip_position) == ref["tendon_kink_tip"]


def test_tdct_derived_section_is_the_annulus(params):
    """Without the keys the section is Eqs. (29)-(30)'s silicone annulus."""
    p = params
    d, c = p.body_diameter, p.channel_diameter
    assert not p.section_given
    assert p.bending_stiffness == pytest.approx(p.body_youngs_modulus * math.pi / 64 * (d**4 - c**4))
    assert p.axial_stiffness == pytest.approx(p.body_youngs_modulus * math.pi / 4 * (d**2 - c**2))
    g = p.body_youngs_modulus / (2 * (1 + p.body_poisson_ratio))
    assert p.shear_stiffness == pytest.approx(g * math.pi / 4 * (d**2 - c**2))
    assert p.torsional_stiffness == pytest.approx(g * math.pi / 32 * (d**4 - c**4))
    assert p.depth_limit == p.length


# ----------------------------------------------------------------------------- validation
def test_section_keys_all_or_none():
    with pytest.raises(ValueError, match="without body_axial_stiffness, body_shear_stiffness"):
        RobotParams(body_bending_stiffness=1.0, body_torsional_stiffness=1.0)


@pytest.mark.parametrize("key", SECTION_KEYS)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, "soft"])
def test_section_key_must_be_positive_number(key, bad):
    kw = dict.fromkeys(SECTION_KEYS, 1.0)
    kw[key] = bad
    with pytest.raises(ValueError, match=key):
        RobotParams(**kw)


def test_tendons_outside_the_body_need_the_section():
    with pytest.raises(ValueError, match=r"tendon_offset \(0.015\) must lie inside the body"):
        RobotParams(tendon_offset=0.015)
    p = RobotParams(**WIRE)
    assert p.tendon_offset > p.body_diameter / 2
    assert p.section_given


def test_tendon_offsets_one_per_tendon():
    with pytest.raises(ValueError, match="tendon_offsets must have 4 entries"):
        RobotParams(tendon_offsets=(0.005, 0.006))
    with pytest.raises(ValueError, match=r"tendon_offsets\[1\] must be >= 0"):
        RobotParams(tendon_offsets=(0.005, -0.006, 0.005, 0.005))
    with pytest.raises(ValueError, match=r"tendon_offsets\[2\] \(0.012\) must lie inside"):
        RobotParams(tendon_offsets=(0.005, 0.005, 0.012, 0.005))
    p = RobotParams(tendon_offsets=(0.001, 0.002, 0.003, 0.004))
    np.testing.assert_allclose(np.linalg.norm(p.tendon_positions, axis=1), [0.001, 0.002, 0.003, 0.004])


def test_max_depth_bounds_the_insertion(wire):
    with pytest.raises(ValueError, match=r"max_depth \(0.2\) must be <= length \(0.16\)"):
        RobotParams(max_depth=0.2)
    with pytest.raises(ValueError, match=r"depth must be in \[0, max_depth\] = \[0, 0.0\] m"):
        wire.solve([1, 0, 0], 0.01)
    model = TDCTModel(RobotParams(max_depth=0.1))
    with pytest.raises(ValueError, match="max_depth"):
        model.solve([1, 0, 0, 0], 0.12)
    assert model.solve([1, 0, 0, 0], 0.1).converged


def test_yaml_and_set_take_the_section(tmp_path):
    f = tmp_path / "wire.yaml"
    f.write_text("robot:\n  length: 0.4\n  body_bending_stiffness: 0.0101\n"
                 "  body_torsional_stiffness: 0.0078\n  body_axial_stiffness: 83000\n"
                 "  body_shear_stiffness: 32000\n  tendon_offset: 0.01\n"
                 "  tendon_angles_deg: [90, 210, 330]\n  max_depth: 0\n")
    p = load_params(f)
    assert (p.bending_stiffness, p.torsional_stiffness, p.axial_stiffness, p.shear_stiffness) \
        == (0.0101, 0.0078, 83000.0, 32000.0)
    assert p.n_tendons == 3 and p.depth_limit == 0.0
    p2 = load_params(f, ["body_bending_stiffness=0.02", "tendon_offsets=0.01,0.012,0.014"])
    assert p2.bending_stiffness == 0.02
    assert p2.offsets == (0.01, 0.012, 0.014)
    with pytest.raises(ValueError, match="body_shear_stiffness must be > 0"):
        load_params(f, ["body_shear_stiffness=0"])
    # taking the section away again puts the tendons back under the body rule
    with pytest.raises(ValueError, match="without body_bending_stiffness"):
        load_params(f, ["body_bending_stiffness=none"])


# ----------------------------------------------------------------------------- closed forms
def _arc_tip(kappa: float, stretch: float, length: float, angle: float) -> np.ndarray:
    radial = stretch * (1 - math.cos(kappa * length)) / kappa
    return np.array([radial * math.cos(angle), radial * math.sin(angle),
                     stretch * math.sin(kappa * length) / kappa])


@pytest.mark.parametrize("tendon", [0, 1, 2])
@pytest.mark.parametrize("tension", [0.5, 2.0, 5.0])
def test_pure_tendon_moment_is_an_arc(wire, tendon, tension):
    """One tendon 10 mm out on the wire: an arc of curvature tau r / EI (to 90+ degrees),
    stretch 1 - tau / EA, bending toward the tendon."""
    p = wire.params
    tau = np.zeros(3)
    tau[tendon] = tension
    res = wire.solve(tau, 0.0)
    assert res.converged and res.stable, res.message
    kappa = tension * p.tendon_offset / p.body_bending_stiffness
    stretch = 1 - tension / p.body_axial_stiffness
    expected = _arc_tip(kappa, stretch, p.length, p.tendon_angles[tendon])
    np.testing.assert_allclose(res.tip_position, expected, rtol=0, atol=1e-9)
    # tip tangent turned by kappa L about the axis normal to the tendon
    cos_turn = float(res.tip_direction @ np.array([0, 0, 1.0]))
    assert cos_turn == pytest.approx(math.cos(kappa * p.length), abs=1e-9)


def test_cantilever_tip_load_and_twist(wire):
    """Straight, no tension: lateral compliance L^3/(3 EI) + L/GA, axial L/EA; a tip moment
    about z twists the tip by M L / GJ (exact for a straight rod)."""
    p = wire.params
    L = p.length
    cm = compliance(wire, [0, 0, 0], 0.0).matrix
    lateral = L**3 / (3 * p.body_bending_stiffness) + L / p.body_shear_stiffness
    np.testing.assert_allclose(np.diag(cm), [lateral, lateral, L / p.body_axial_stiffness],
                               rtol=1e-9)
    assert np.abs(cm - np.diag(np.diag(cm))).max() < 1e-9 * lateral
    mz = 2e-3
    res = wire.solve([0, 0, 0], 0.0, tip_moment=[0, 0, mz])
    R = res.tip_rotation
    assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(mz * L / p.body_torsional_stiffness,
                                                         rel=1e-9)
    np.testing.assert_allclose(res.tip_position, [0, 0, L], atol=1e-12)


def test_cantilever_small_tip_force_gives_beam_deflection(wire):
    """A small tip force (deflection 1e-4 L): y_tip = F L^3/(3 EI) + F L/GA to the
    geometric nonlinearity, O((y/L)^2)."""
    p = wire.params
    L = p.length
    f = 2e-5
    res = wire.solve([0, 0, 0], 0.0, tip_force=[0, f, 0])
    y = f * L**3 / (3 * p.body_bending_stiffness) + f * L / p.body_shear_stiffness
    assert res.tip_position[1] == pytest.approx(y, rel=1e-6)


# ----------------------------------------------------------------------------- downstream
def test_inverse_reaches_a_target_on_the_wire(wire):
    """The inverse on a robot without a backbone: depth stays 0, the tip lands on target."""
    target = wire.solve([2.0, 0.5, 0.0], 0.0).tip_position
    inv = InverseSolver(wire, max_tension=10.0)
    res = inv.solve(target)
    assert res.converged, res.message
    assert res.depth == 0.0
    fwd = wire.solve(res.tensions, res.depth)
    assert np.linalg.norm(fwd.tip_position - target) < 1e-7


def test_estimate_load_on_the_wire(wire):
    """A tip force on the wire is recovered from the shape it makes (noise-free shape)."""
    truth = np.array([0.05, -0.08, 0.0])
    res = wire.solve([1.0, 0.0, 0.5], 0.0, tip_force=truth)
    est = estimate_tip_load(wire, res.s, res.positions, [1.0, 0.0, 0.5], 0.0, noise=1e-6)
    assert est.converged, est.message
    np.testing.assert_allclose(est.tip_force, truth, atol=1e-5)


def test_analyses_on_a_robot_without_backbone(wire):
    od = paper_analyses.optimal_depth(wire, [3.0, 0.0, 0.0], 0.005)
    assert od.depth == 0.0
    weight = paper_analyses.tip_weight(0.005)
    assert od.y_tip == pytest.approx(wire.solve([3, 0, 0], 0.0, tip_force=weight).tip_position[1])
    cap = paper_analyses.load_capacity(wire, [3.0, 0.0, 0.0], 0.0, target_y=0.1)
    assert cap.reached
    y = wire.solve([3, 0, 0], 0.0, tip_force=paper_analyses.tip_weight(cap.mass)).tip_position[1]
    assert y == pytest.approx(0.1, abs=1e-9)


def test_calibration_fits_a_section_stiffness(wire):
    """Shapes made with EI 5 % stiffer: the fit of body_bending_stiffness finds it; the
    derived-section fields are refused on such a robot (they cannot move it)."""
    truth = TDCTModel(wire.params.replace(body_bending_stiffness=1.05 * WIRE["body_bending_stiffness"]))
    cases = synthetic_cases(truth, [([2.0, 0, 0], 0.0), ([0, 1.5, 1.0], 0.0)], noise=0.0)
    out = calibrate(wire.params, cases, fit=["body_bending_stiffness"])
    assert out.params.body_bending_stiffness == pytest.approx(1.05 * WIRE["body_bending_stiffness"],
                                                              rel=1e-6)
    with pytest.raises(ValueError, match="cannot fit body_youngs_modulus"):
        calibrate(wire.params, cases, fit=["body_youngs_modulus"])


def test_a_stiffer_body_scales_whatever_the_section_is(params, wire):
    """The load estimate's model-error column needs a stiffer body on either kind of robot:
    E1 for the TDCT, all four given stiffnesses for another robot."""
    assert params.body_stiffer(1.02).bending_stiffness == pytest.approx(1.02 * params.bending_stiffness)
    w = wire.params.body_stiffer(1.02)
    for key in SECTION_KEYS:
        assert getattr(w, key) == pytest.approx(1.02 * getattr(wire.params, key))
    # a 2 % stiffer wire under the same load sags 2 % less (linear regime)
    f = [0, -2e-5, 0]
    y0 = wire.solve([0, 0, 0], 0.0, tip_force=f).tip_position[1]
    y1 = TDCTModel(w).solve([0, 0, 0], 0.0, tip_force=f).tip_position[1]
    assert y1 == pytest.approx(y0 / 1.02, rel=1e-6)
