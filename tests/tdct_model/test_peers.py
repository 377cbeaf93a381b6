"""Cross-checks against two peers' own code, as published facts (issue 23).

The reference tip positions below were computed by the peers' programs, built and run
outside this repository (nothing of theirs is vendored); each case says which program,
which commit, which parameters and which tolerance. Both peers integrate the classic
Cosserat rod + tendon ODEs in differentiated form (states p, R, v, u; Rucker & Webster
2011), with a tendon wrench at the tip; ``tdct_model`` at d = 0 integrates the same rod in
undifferentiated form (rod + tendon wrench N, M; local Newton for v, u), so agreement is a
check of the equations, not of shared code.

Till, ``JohnDTill/ContinuumRobotExamples`` @ 064f593e1ceb5c725481e3a6669bdcbe90f1e43f,
``01_Statics/05_Tendon_Robot/Cpp/main.cpp``: its robot (E 200 GPa, G 80 GPa, a 1 mm radius
rod, rho 8000 kg/m^3, L 0.5 m, four tendons 15.06 mm out at 0, 90, 180, 270 deg), its
tensions and gravity changed per case; RK4 on 2001 nodes (template N; default 100) and the
Levenberg-Marquardt stop at sum of squares 1e-20 (default 1e-12). At its defaults the tip
differs from the tight run by up to 3.3e-7 m (case T3).

Rao et al., ``SvenLilge/tdcr-modeling`` @ 379d34a68c47d95629eb59e8d8ad9965f66947c0,
``c++/src/cosseratrodmodel.cpp`` (the ``CosseratRod`` model) with the robot of its
``c++/main.cpp`` (two segments of 0.2 m, E 54 GPa, G = E / 2.6, a 0.7 mm radius wire, 10
disks per segment, tendons 10 mm out at 90, -30, 210 deg in both segments), no gravity;
only the tendons to the tip (4-6) pulled, so it is one 0.4 m robot with three tendons; GSL
RKF45 with ``gsl_odeiv2_control_y_new(1e-11, 1e-11)`` (default (1e-6, 1e-3)), its LM stops
unchanged. At its defaults the tip differs by up to 8e-9 m (R2-R4).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdct_model import TDCTModel
from tdct_model.params import RobotParams

# ------------------------------------------------------------------------------ Till
TILL_E, TILL_G, TILL_RAD, TILL_RHO = 200e9, 80e9, 0.001, 8000.0
TILL_A = math.pi * TILL_RAD**2
TILL_I = math.pi * TILL_RAD**4 / 4


def till_robot(gravity: tuple[float, float, float]) -> RobotParams:
    return RobotParams(
        length=0.5, body_diameter=2 * TILL_RAD, channel_diameter=0.0,
        body_bending_stiffness=TILL_E * TILL_I, body_torsional_stiffness=TILL_G * 2 * TILL_I,
        body_axial_stiffness=TILL_E * TILL_A, body_shear_stiffness=TILL_G * TILL_A,
        tendon_offset=0.01506, tendon_angles=(0.0, math.pi / 2, math.pi, 3 * math.pi / 2),
        body_linear_density=TILL_RHO * TILL_A, backbone_linear_density=0.0, gravity=gravity,
        steps=400, max_depth=0.0)


# (case, tensions N, gravity m/s^2, tip [x, y, z] m from Till's program, tight tolerance)
TILL_CASES = [
    ("T1 (its own example)", (15, 0, 0, 0), (9.81, 0, 0),
     (0.18221169453605221, 0.0, 0.45322927093586479)),
    ("T2", (6, 3, 0, 0), (0, -9.81, 0),
     (0.071418900674975583, 0.023465221138429818, 0.49228651775529619)),
    ("T3", (5, 0, 0, 8), (0, -9.81, 0),
     (0.058545522652275965, -0.10578283105136138, 0.48028801354432404)),
    ("T4 (no gravity)", (0, 0, 20, 0), (0, 0, 0),
     (-0.2218736358395291, 0.0, 0.42683084721088277)),
]


@pytest.mark.parametrize(("case", "tau", "gravity", "tip"), TILL_CASES,
                         ids=[c[0].split()[0] for c in TILL_CASES])
def test_till_tendon_robot(case, tau, gravity, tip):
    """Tip within 1e-9 m (1e-6 mm) of Till's; his own residual floor is ~1e-10 N."""
    model = TDCTModel(till_robot(gravity))
    res = model.solve(tau, 0.0)
    assert res.converged and res.stable, res.message
    np.testing.assert_allclose(res.tip_position, tip, rtol=0, atol=1e-9, err_msg=case)


# ------------------------------------------------------------------------------ Rao
RAO_E, RAO_RO = 54e9, 0.7e-3
RAO_G = RAO_E / 2.6
RAO_I = 0.25 * math.pi * RAO_RO**4
RAO_A = math.pi * RAO_RO**2

RAO_ROBOT = RobotParams(
    length=0.4, body_diameter=2 * RAO_RO, channel_diameter=0.0,
    body_bending_stiffness=RAO_E * RAO_I, body_torsional_stiffness=2 * RAO_G * RAO_I,
    body_axial_stiffness=RAO_E * RAO_A, body_shear_stiffness=RAO_G * RAO_A,
    tendon_offset=0.010, tendon_angles=(math.pi / 2, -math.pi / 6, 7 * math.pi / 6),
    body_linear_density=0.0, backbone_linear_density=0.0, gravity=(0.0, 0.0, 0.0), steps=400,
    max_depth=0.0)

# (case, tensions of tendons 4-6 N, tip force N, tip moment N m, tip from Rao's program)
RAO_CASES = [
    ("R2", (2, 0, 1), (0.1, 0, 0), (0, 0, 0),
     (0.12399471921284708, 0.10701962946668209, 0.35503985976925384)),
    ("R3", (1, 1, 0), (0, 0, -0.5), (0, 0, 0.01),
     (-0.032839811201610426, -0.024324643348001777, 0.39755332125215509)),
    ("R4 (cantilever)", (0, 0, 0), (0.2, 0, 0), (0, 0, 0),
     (0.24590402167668987, 0.0, 0.29353058160020906)),
]


@pytest.mark.parametrize(("case", "tau", "force", "moment", "tip"), RAO_CASES,
                         ids=[c[0].split()[0] for c in RAO_CASES])
def test_rao_cosserat_rod(case, tau, force, moment, tip):
    """Tip within 2e-9 m of Rao's: his runs at RKF45 tolerances 1e-10..1e-12 scatter by
    ~3e-10 m (its LM stops on xtol 1e-10 with a finite-difference Jacobian)."""
    model = TDCTModel(RAO_ROBOT)
    res = model.solve(tau, 0.0, tip_force=force, tip_moment=moment)
    assert res.converged and res.stable, res.message
    np.testing.assert_allclose(res.tip_position, tip, rtol=0, atol=2e-9, err_msg=case)


def test_rao_single_tendon_is_the_arc():
    """Rao's R1 (3 N on tendon 4, no load) is left out above: his LM stops short there
    (x_tip 3e-8 m where symmetry says 0; y_tip moves by 1e-5 m between ODE tolerances
    1e-8..1e-13). The closed form stands in: an arc of curvature tau r / EI."""
    model = TDCTModel(RAO_ROBOT)
    res = model.solve([3, 0, 0], 0.0)
    p = RAO_ROBOT
    kappa = 3 * p.tendon_offset / p.body_bending_stiffness
    stretch = 1 - 3 / p.body_axial_stiffness
    expected = [0.0, stretch * (1 - math.cos(kappa * p.length)) / kappa,
                stretch * math.sin(kappa * p.length) / kappa]
    np.testing.assert_allclose(res.tip_position, expected, rtol=0, atol=1e-9)


def test_the_shipped_spacer_disk_file_is_raos_robot():
    """config/spacer_disk_tdcr.yaml (200 RK4 steps) gives Rao's R2 tip from the CLI."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    cfg = Path(__file__).resolve().parents[2] / "config" / "spacer_disk_tdcr.yaml"
    out = subprocess.run([sys.executable, "-m", "tdct_model", "solve", "--params", str(cfg),
                          "--tensions", "2,0,1", "--depth", "0", "--tip-force", "0.1,0,0",
                          "--json"], capture_output=True, text=True, check=True).stdout
    tip = json.loads(out)["tip_position"]
    np.testing.assert_allclose(tip, RAO_CASES[0][4], rtol=0, atol=2e-9)
