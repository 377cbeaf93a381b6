"""The simulated rig's world (hw_drivers.sim.rig.SimRig), without ROS.

The truth is checked against independent statements: the spring law, a separately built
model at the same perturbed parameters, the weight of a mass along gravity, the statistics
of the noise.
"""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
import pytest

from hw_drivers.sim.rig import SimRig, TendonSpring, apply_overrides
from tdct_model import TDCTModel, load_params

PARAMS = load_params()
OVERRIDES = ["body_youngs_modulus*=1.02", "tendon_offset+=-0.0001"]


def test_overrides_relative_and_absolute():
    p = apply_overrides(PARAMS, ["body_youngs_modulus*=1.05", "tendon_offset+=-0.0003",
                                 "max_tension=12"])
    assert p.body_youngs_modulus == pytest.approx(PARAMS.body_youngs_modulus * 1.05)
    assert p.tendon_offset == pytest.approx(PARAMS.tendon_offset - 0.0003)
    assert p.max_tension == 12.0
    with pytest.raises(ValueError, match="no_such"):
        apply_overrides(PARAMS, ["no_such=1"])
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(PARAMS, ["body_youngs_modulus"])


def test_tensions_are_the_spring_of_the_axis_positions_and_nan_keeps_the_last():
    rig = SimRig(PARAMS, spring=TendonSpring(1500.0, 0.001), force_noise=0.0)
    for i, x in enumerate([0.003, 0.0005, 0.001, 0.011]):
        rig.set_tendon_position(i, x)
    assert rig.tensions() == pytest.approx([3.0, 0.0, 0.0, 15.0])
    rig.set_tendon_position(0, math.nan)
    assert rig.tensions()[0] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="index"):
        rig.set_tendon_position(4, 0.0)
    with pytest.raises(ValueError, match="stiffness"):
        TendonSpring(-1.0)


def test_true_shape_is_the_perturbed_robot_not_the_nominal():
    rig = SimRig(PARAMS, overrides=OVERRIDES, shape_noise=0.0)
    rig.set_tendon_position(0, 3.0 / 2000.0)
    rig.set_depth(0.08)
    s, pos = rig.shape()
    true = TDCTModel(apply_overrides(PARAMS, OVERRIDES)).solve([3.0, 0, 0, 0], 0.08)
    nominal = TDCTModel(PARAMS).solve([3.0, 0, 0, 0], 0.08)
    assert np.allclose(pos, true.positions, atol=1e-9)
    assert np.linalg.norm(pos[-1] - nominal.positions[-1]) > 3e-4


def test_payload_moves_the_shape_and_is_its_weight_along_gravity():
    rig = SimRig(PARAMS, shape_noise=0.0)
    rig.set_tendon_position(0, 0.005)
    _, bare = rig.shape()
    rig.set_payload_mass(0.05)
    force, moment = rig.payload
    assert force == pytest.approx([0.0, -0.05 * 9.81, 0.0])
    assert moment == pytest.approx([0.0, 0.0, 0.0])
    _, loaded = rig.shape()
    assert loaded[-1, 1] < bare[-1, 1] - 5e-3  # 50 g pulls the tip down by mm
    rig.set_payload((0.1, 0.0, 0.0))
    assert rig.shape()[1][-1, 0] > 1e-3
    for bad in ((math.nan, 0, 0), (0, 0)):
        with pytest.raises(ValueError, match="payload force"):
            rig.set_payload(bad)
    with pytest.raises(ValueError, match="payload_mass"):
        rig.set_payload_mass(-0.01)


def test_depth_is_clamped_to_the_body():
    rig = SimRig(PARAMS)
    rig.set_depth(0.5)
    assert rig.depth == PARAMS.length
    rig.set_depth(-0.1)
    assert rig.depth == 0.0


def test_measured_tensions_carry_the_force_noise():
    rig = SimRig(PARAMS, force_noise=0.01, seed=3)
    rig.set_tendon_position(0, 0.002)
    samples = np.array([rig.measured_tensions() for _ in range(2000)])
    assert samples[:, 0].mean() == pytest.approx(4.0, abs=0.002)
    assert samples.std(axis=0) == pytest.approx([0.01] * 4, rel=0.1)


def test_a_failed_solve_keeps_the_last_shape_and_is_counted():
    rig = SimRig(PARAMS)
    rig.set_tendon_position(0, 0.001)
    before = rig.shape()[1]
    real = rig.model.solve

    def diverging(*args, **kwargs):
        return dataclasses.replace(real(*args, **kwargs), converged=False, message="diverged")

    rig.model.solve = diverging  # type: ignore[method-assign]
    rig.set_tendon_position(0, 0.004)
    after = rig.shape()[1]
    assert rig.solve_failures == 1 and rig.last_failure == "diverged"
    assert np.array_equal(after, before)


def test_a_robot_that_does_not_solve_at_rest_is_refused_at_construction(monkeypatch):
    """No first shape to fall back on: the constructor says so, it never serves None."""
    real = TDCTModel.solve

    def diverging(self, *args, **kwargs):
        return dataclasses.replace(real(self, *args, **kwargs), converged=False,
                                   message="diverged")

    monkeypatch.setattr(TDCTModel, "solve", diverging)
    with pytest.raises(ValueError, match="does not solve at rest: diverged"):
        SimRig(PARAMS)


def test_the_tensions_never_wait_for_a_shape_solve():
    """The force sensors' reading (a spring at the axis position) is answered while the
    shape is being solved: under load a solve held the rig for 0.7 s, and the tendon driver's
    tension loop pulled on the stale reading past its cut-off. An input set during the solve
    makes the next shape a new solve."""
    rig = SimRig(PARAMS, spring=TendonSpring(1500.0, 0.001), force_noise=0.0)
    solve = rig.model.solve
    entered, release = threading.Event(), threading.Event()

    def held_solve(*args, **kwargs):
        entered.set()
        release.wait(10.0)
        return solve(*args, **kwargs)

    rig.model.solve = held_solve
    rig.set_tendon_position(0, 0.003)
    shaper = threading.Thread(target=rig.result)
    shaper.start()
    read: list[float] = []
    try:
        assert entered.wait(10.0)  # the solve for 3 N is running (held)
        reader = threading.Thread(target=lambda: (rig.set_tendon_position(0, 0.004),
                                                  read.append(rig.measured_tensions()[0])))
        reader.start()
        reader.join(5.0)  # (a bound on a hang: it takes microseconds unless it waits)
        assert not reader.is_alive(), "the tension waited for the shape's solve"
        assert read == [pytest.approx(4.5)]
    finally:
        release.set()
        shaper.join(10.0)
    assert not shaper.is_alive()
    rig.model.solve = solve
    solves = rig.solves
    res = rig.result()  # the input set meanwhile: solved anew, for 4.5 N
    assert rig.solves == solves + 1
    assert res.tensions[0] == pytest.approx(4.5)
