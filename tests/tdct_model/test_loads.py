"""One home for a payload's weight and the mass of a tip force, and the slack-noise clamp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdct_model.loads import mass_from_force, weight
from tdct_model.tensions import TENSION_NOISE_FLOOR, clamp_slack_noise

G = (0.0, -9.81, 0.0)


def test_weight_is_mass_times_the_gravity_vector():
    assert weight(0.05, G).tolist() == [0.0, -0.05 * 9.81, 0.0]
    assert weight(0.02, (0.0, 0.0, -9.80665)).tolist() == [0.0, 0.0, -0.02 * 9.80665]
    with pytest.raises(ValueError, match="mass"):
        weight(-0.01, G)
    with pytest.raises(ValueError, match="gravity"):
        weight(0.01, (0.0, math.nan, 0.0))


def test_mass_from_force_is_the_component_along_gravity_over_g():
    # 0.49 N straight down is 50 g; a sideways component is no mass; upward is negative
    assert mass_from_force((0.3, -0.05 * 9.81, 0.2), G) == pytest.approx(0.05, rel=1e-15)
    assert mass_from_force((1.0, 0.0, 0.0), G) == 0.0
    assert mass_from_force((0.0, 0.0981, 0.0), G) == pytest.approx(-0.01)
    # a tilted rig: gravity along (0, -3, -4)/5 * 9.81, a 20 g weight along it
    g = np.array([0.0, -3.0, -4.0]) / 5.0 * 9.81
    assert mass_from_force(weight(0.02, g), g) == pytest.approx(0.02)
    assert math.isnan(mass_from_force((0.0, -1.0, 0.0), (0.0, 0.0, 0.0)))


def test_slack_noise_counts_as_zero_only_within_the_floor():
    assert TENSION_NOISE_FLOOR == 0.2
    assert clamp_slack_noise([3.0, -0.15, 0.0, -0.2]).tolist() == [3.0, 0.0, 0.0, 0.0]
    # one reading beyond the floor: nothing is clamped (the solver rejects it with a reason)
    assert clamp_slack_noise([3.0, -0.15, -0.25, 0.0]).tolist() == [3.0, -0.15, -0.25, 0.0]
    out = clamp_slack_noise([3.0, math.nan, -0.1, 0.0])  # a NaN: left as it is, all of it
    assert math.isnan(out[1])
    assert out[2] == -0.1
    assert clamp_slack_noise([1.0, -0.4], floor=0.5).tolist() == [1.0, 0.0]


def test_finite_float_names_what_is_wrong():
    from tdct_model.number_checks import finite_float

    assert finite_float("0.25", "depth") == 0.25
    assert finite_float(3, "tension") == 3.0
    for bad, why in (("abc", "depth must be a number, got 'abc'"), (None, "must be a number"),
                     (True, "must be a number"), (math.nan, "depth must be finite"),
                     ("-inf", "depth must be finite")):
        with pytest.raises(ValueError, match=why):
            finite_float(bad, "depth")
