"""Stiffness scheduling against brute force on the model."""

from __future__ import annotations

import numpy as np
import pytest

from tdct_model import compliance
from tdct_model.stiffness import DepthProfile, depth_for_compliance


def test_depth_for_compliance_is_the_shallowest_stiff_enough_depth(model):
    target = 0.120  # m/N, between the d = 0 and d = L compliances
    out = depth_for_compliance(model, [3, 0, 0, 0], target)
    assert out.reachable
    assert out.major == pytest.approx(target, rel=1e-3)
    # brute force on a 2 mm grid: every shallower depth is more compliant than the target
    for d in np.arange(0.0, out.depth - 0.002, 0.002):
        assert compliance(model, [3, 0, 0, 0], d).major > target


def test_unreachable_target_says_so(model):
    out = depth_for_compliance(model, [3, 0, 0, 0], 0.01)
    assert not out.reachable
    assert "no depth" in out.message


def test_profile_interpolates_and_loops():
    prof = DepthProfile(times=(0.0, 10.0, 20.0), depths=(0.0, 0.12, 0.0), loop=True)
    assert prof.depth_at(5.0) == pytest.approx(0.06)
    assert prof.depth_at(25.0) == pytest.approx(0.06)
    with pytest.raises(ValueError, match="start at 0"):
        DepthProfile(times=(1.0, 2.0), depths=(0.0, 0.1))
