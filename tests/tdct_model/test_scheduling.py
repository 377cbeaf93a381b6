"""Payload depth planning, hysteresis and slew, against brute force on the model."""

from __future__ import annotations

import numpy as np
import pytest

from tdct_model.paper_analyses import tip_weight
from tdct_model.scheduling import Hysteresis, payload_depth, slew


def test_payload_depth_lifts_highest_on_a_fine_grid(model):
    plan = payload_depth(model, [10, 0, 0, 0], 0.05)
    assert plan.ok
    ys = [model.solve([10, 0, 0, 0], d, tip_force=tip_weight(0.05)).tip_position[1]
          for d in np.arange(0.0, model.length + 1e-9, 0.004)]
    assert plan.y_tip >= max(ys) - 1e-6


def test_payload_depth_is_clamped_and_bad_input_is_not_ok(model):
    free = payload_depth(model, [10, 0, 0, 0], 0.05)
    clamped = payload_depth(model, [10, 0, 0, 0], 0.05, d_max=free.depth / 2)
    assert clamped.ok and clamped.depth == pytest.approx(free.depth / 2)
    assert "clamped" in clamped.reason
    bad = payload_depth(model, [10, 0, 0, 0], float("nan"))
    assert not bad.ok and "tip_mass" in bad.reason
    bad = payload_depth(model, [-1, 0, 0, 0], 0.05)
    assert not bad.ok and "tension" in bad.reason


def test_payload_compliance_target_is_the_shallowest_depth_meeting_it(model):
    plan = payload_depth(model, [3, 0, 0, 0], 0.03, target_compliance=0.12)
    assert plan.ok and plan.major_compliance == pytest.approx(0.12, rel=1e-4)
    assert payload_depth(model, [3, 0, 0, 0], 0.03, target_compliance=0.12,
                         d_max=plan.depth * 0.5).major_compliance > 0.12


def test_hysteresis_ignores_noise_and_follows_real_changes():
    h = Hysteresis(mass_band=0.002, tension_band=0.2, depth_band=0.001)
    assert h.needs_plan([5, 0, 0, 0], 0.05)
    h.planned([5, 0, 0, 0], 0.05)
    assert not h.needs_plan([5.1, 0, 0, 0], 0.0515)
    assert h.needs_plan([5, 0, 0, 0], 0.0525)
    assert h.needs_plan([5.3, 0, 0, 0], 0.05)
    assert not h.accept(0.080, 0.0805) and h.accept(0.080, 0.082) and h.accept(None, 0.0)


def test_slew_never_exceeds_the_speed():
    assert slew(0.0, 0.1, 0.01, 0.5) == pytest.approx(0.005)
    assert slew(0.1, 0.0, 0.01, 0.5) == pytest.approx(0.095)
    assert slew(0.05, 0.0501, 0.01, 0.5) == pytest.approx(0.0501)
    assert slew(0.05, 0.1, 0.01, -1.0) == 0.05
