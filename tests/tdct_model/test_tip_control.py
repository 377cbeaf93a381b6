"""Tip control law (tdct_model.tip_control) against truths it does not use: closed-form arcs
for the tip estimate, and a robot at other parameters than the controller's model (the
simulated rig's kind of error) for the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdct_model import TDCTModel
from tdct_model.tip_control import (
    ControlLimits,
    Inputs,
    TipControlLaw,
    TipGoal,
    TipServo,
    Unreachable,
    Watchdog,
    angle_between,
    measure_tip,
    slew,
)

GRID = np.append(np.arange(0.0, 0.16, 0.002), 0.16)


def arc(kappa: float, s: np.ndarray = GRID) -> np.ndarray:
    """Circular arc from the base along +z bending toward +y: tangent angle kappa * s."""
    return np.column_stack([np.zeros_like(s), (1 - np.cos(kappa * s)) / kappa,
                            np.sin(kappa * s) / kappa])


@pytest.fixture(scope="module")
def truth(params):
    """The robot: stiffer body and tendons closer to the axis than the controller's model."""
    return TDCTModel(params.with_overrides(["body_youngs_modulus=892500.0",
                                            "tendon_offset=0.0067"]))


def test_tip_of_an_arc_matches_the_closed_form():
    for kappa in (2.0, 6.0, 9.0):
        tip = measure_tip(GRID, arc(kappa))
        assert tip.angle == pytest.approx(kappa * 0.16, abs=math.radians(0.1))
        # a quadratic over 40 mm of a strongly bent arc: tens of micrometres, no more
        assert tip.position == pytest.approx(arc(kappa)[-1], abs=5e-5)


def test_tip_from_the_residual_to_a_prior_recovers_the_true_arc(model_no_gravity):
    # prior: the model's shape of one tendon without gravity (nearly an arc); measured: an
    # arc of 10 % more curvature. The residual fit must give the arc's tangent, not the
    # prior's (which is 10 % off).
    prior = model_no_gravity.solve([4.0, 0, 0, 0], 0.0)
    kappa = prior.tip_angle / 0.16 * 1.1
    tip = measure_tip(GRID, arc(kappa), prior=prior)
    assert tip.angle == pytest.approx(kappa * 0.16, abs=math.radians(0.1))


def test_tip_estimate_noise_is_averaged_not_biased(model, truth):
    fr = truth.solve([6.0, 0, 0, 0], 0.04)
    prior = model.solve([6.0, 0, 0, 0], 0.04)
    pts = np.column_stack([np.interp(GRID, fr.s, fr.positions[:, i]) for i in range(3)])
    rng = np.random.default_rng(3)
    angles = [measure_tip(GRID, pts + rng.normal(0, 2e-4, pts.shape), prior=prior).angle
              for _ in range(200)]
    assert np.mean(angles) == pytest.approx(fr.tip_angle, abs=math.radians(0.15))
    assert math.radians(0.05) < np.std(angles) < math.radians(0.6)


def test_bad_shape_and_bad_goal_are_named():
    with pytest.raises(ValueError, match="NaN"):
        measure_tip(GRID, np.full((GRID.size, 3), np.nan))
    with pytest.raises(ValueError, match="position, a target orientation"):
        TipGoal()
    with pytest.raises(ValueError, match="not both"):
        TipGoal(angle=0.1, direction=[0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="nonzero"):
        TipGoal(direction=[0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="direction must be 3 finite"):
        TipGoal(direction=[0.0, math.nan, 1.0])
    with pytest.raises(ValueError, match="angle must be finite"):
        TipGoal(angle=math.nan)
    with pytest.raises(ValueError, match="mode must be one of"):
        TipGoal(angle=0.1, mode="sideways")
    with pytest.raises(ValueError, match="'fixed' needs a finite depth"):
        TipGoal(angle=0.1, mode="fixed")
    with pytest.raises(ValueError, match="max_tension"):
        ControlLimits(max_tension=-1.0)
    with pytest.raises(ValueError, match="min_depth/max_depth"):
        ControlLimits(min_depth=0.1, max_depth=0.05)


def test_slew_limits_each_input_rate():
    lim = ControlLimits(tension_rate=10.0, depth_rate=0.005)
    u = slew(Inputs([0, 0, 0, 0], 0.0), Inputs([5, 0.05, 0, 0], 0.1), 0.02, lim)
    assert u.tensions == pytest.approx([0.2, 0.05, 0, 0])
    assert u.depth == pytest.approx(1e-4)


def test_unreachable_angle_is_refused_with_a_reason(model):
    law = TipControlLaw(model, ControlLimits())
    with pytest.raises(Unreachable, match="outside the workspace.*tau_max"):
        law.feed_forward(TipGoal(angle=math.radians(85), mode="fixed", depth=0.12),
                         Inputs(np.zeros(4), 0.0))
    with pytest.raises(Unreachable, match="outside the workspace"):
        law.feed_forward(TipGoal(position=[0.0, 0.0, 0.2]), Inputs(np.zeros(4), 0.0))


def test_stiffest_and_least_tension_use_the_insertion_redundancy(model):
    law = TipControlLaw(model, ControlLimits())
    goal = dict(angle=math.radians(30))
    soft = law.feed_forward(TipGoal(**goal, mode="least-tension"), Inputs(np.zeros(4), 0.0))
    stiff = law.feed_forward(TipGoal(**goal, mode="stiffest"), Inputs(np.zeros(4), 0.0))
    assert soft.depth < stiff.depth
    assert soft.tensions.sum() < stiff.tensions.sum()
    for u in (soft, stiff):  # both reach the angle in the model
        assert model.solve(u.tensions, u.depth).tip_angle == pytest.approx(
            math.radians(30), abs=1e-6)
    # the least-tension depth against a brute-force scan (1 mm): no point of it is better
    # (a small insertion needs less tension than none at this angle)
    best = math.inf
    for d in np.arange(0.0, 0.05, 0.001):
        tau = law.feed_forward(TipGoal(**goal, mode="fixed", depth=float(d)),
                               Inputs(np.zeros(4), float(d))).tensions
        best = min(best, float(tau @ tau))
    assert float(soft.tensions @ soft.tensions) <= best + 1e-6
    assert soft.depth > 0.001


def run_loop(law, truth, goal, start, rng, frames=8, max_steps=400):
    servo = TipServo(law, goal, start, frames=frames)
    servo.command = servo.aim  # ideal actuators: they arrive at once
    k = 0
    while not (servo.settled or servo.failed) and k < max_steps:
        servo.actuation(servo.command.tensions, servo.command.depth, float(k))
        fr = truth.solve(servo.command.tensions, servo.command.depth)
        pts = np.column_stack([np.interp(GRID, fr.s, fr.positions[:, i]) for i in range(3)])
        servo.measurement(GRID, pts + rng.normal(0, 2e-4, pts.shape), k + 0.5)
        servo.command = servo.aim
        k += 1
    return servo


@pytest.mark.parametrize("feedback", ["jacobian", "resolve"])
def test_closed_loop_reaches_angles_the_model_alone_misses(model, truth, feedback):
    law = TipControlLaw(model, ControlLimits(), feedback=feedback)
    rng = np.random.default_rng(7)
    open_err, closed_err = [], []
    for tau, d in [(3.0, 0.0), (7.0, 0.03), (6.0, 0.08)]:
        want = model.solve([tau, 0, 0, 0], d).tip_angle
        goal = TipGoal(angle=want, mode="fixed", depth=d)
        servo = run_loop(law, truth, goal, Inputs(np.zeros(4), 0.0), rng)
        assert servo.settled, servo.failed
        ff = servo.feedforward
        open_err.append(abs(truth.solve(ff.tensions, ff.depth).tip_angle - want))
        closed_err.append(abs(truth.solve(servo.command.tensions, servo.command.depth)
                              .tip_angle - want))
    assert min(open_err) > math.radians(0.8)  # the model's error is real...
    assert max(closed_err) < math.radians(0.4)  # ...and the loop removes it
    assert np.mean(closed_err) < math.radians(0.3)


def test_closed_loop_position_target_with_free_insertion(model, truth):
    law = TipControlLaw(model, ControlLimits())
    target = model.solve([5.0, 0, 0, 0], 0.05).tip_position
    servo = run_loop(law, truth, TipGoal(position=target, mode="free"),
                     Inputs(np.zeros(4), 0.05), np.random.default_rng(1))
    assert servo.settled, servo.failed
    reached = truth.solve(servo.command.tensions, servo.command.depth).tip_position
    assert np.linalg.norm(reached - target) < 1e-3
    assert servo.command.tensions.max() <= law.limits.max_tension


def direction(azimuth_deg: float, tilt_deg: float) -> np.ndarray:
    """Unit tangent ``tilt`` off the robot's axis (+z), toward ``azimuth`` from +y to +x."""
    a, b = math.radians(azimuth_deg), math.radians(tilt_deg)
    return np.array([math.sin(b) * math.sin(a), math.sin(b) * math.cos(a), math.cos(b)])


def test_a_direction_in_the_z_y_plane_is_the_tip_angle(model):
    law = TipControlLaw(model, ControlLimits())
    start = Inputs(np.zeros(4), 0.03)
    by_angle = law.feed_forward(TipGoal(angle=math.radians(30), mode="fixed", depth=0.03), start)
    by_dir = law.feed_forward(TipGoal(direction=direction(0, 30) * 3.0, mode="fixed",
                                      depth=0.03), start)  # not unit: normalised
    assert np.allclose(by_dir.tensions, by_angle.tensions, atol=1e-6)


def test_a_direction_out_of_the_plane_holds_up_against_gravity(model, model_no_gravity):
    """Pointing the tip along +x-ish: the pull is in the x-z plane only without gravity; with
    it (g along -y) tendon 1 must also lift the robot. Judged by the model's own tangent."""
    law = TipControlLaw(model, ControlLimits())
    want = direction(90, 20)
    u = law.feed_forward(TipGoal(direction=want, mode="fixed", depth=0.0), Inputs(np.zeros(4), 0))
    fr = model.solve(u.tensions, u.depth)
    assert angle_between(fr.tip_direction, want) < 1e-5
    assert u.tensions[0] > 0.5  # tendon 1 (+y) lifts against gravity
    u0 = TipControlLaw(model_no_gravity, ControlLimits()).feed_forward(
        TipGoal(direction=want, mode="fixed", depth=0.0), Inputs(np.zeros(4), 0))
    assert u0.tensions[0] == pytest.approx(0.0, abs=1e-6)
    assert u0.tensions[2] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("mode", ["free", "stiffest", "least-tension"])
def test_direction_goals_use_the_insertion_redundancy(model, mode):
    law = TipControlLaw(model, ControlLimits())
    want = direction(35, 25)
    u = law.feed_forward(TipGoal(direction=want, mode=mode), Inputs(np.zeros(4), 0.1))
    assert angle_between(model.solve(u.tensions, u.depth).tip_direction, want) < 1e-5
    assert 0.0 <= u.depth <= law.limits.max_depth
    assert u.tensions.min() >= 0 and u.tensions.max() <= law.limits.max_tension


def test_unreachable_direction_is_refused_with_a_reason(model):
    law = TipControlLaw(model, ControlLimits())
    with pytest.raises(Unreachable, match=r"80\.00 deg off the axis needs more than tau_max"):
        law.feed_forward(TipGoal(direction=direction(30, 80), mode="fixed", depth=0.1),
                         Inputs(np.zeros(4), 0.1))


@pytest.mark.parametrize("feedback", ["jacobian", "resolve"])
def test_closed_loop_reaches_directions_the_model_alone_misses(model, truth, feedback):
    law = TipControlLaw(model, ControlLimits(), feedback=feedback)
    rng = np.random.default_rng(11)
    open_err, closed_err = [], []
    # (the last: 40 mm of soft tip left, the tangent's noise is near the tolerance; the
    # servo averages more before it corrects instead of chasing the noise)
    for az, tilt, d in [(45, 30, 0.03), (135, 20, 0.0), (-60, 15, 0.09), (20, 10, 0.12)]:
        want = direction(az, tilt)
        goal = TipGoal(direction=want, mode="fixed", depth=d)
        servo = run_loop(law, truth, goal, Inputs(np.zeros(4), d), rng)
        assert servo.settled, servo.failed
        ff = servo.feedforward
        open_err.append(angle_between(truth.solve(ff.tensions, ff.depth).tip_direction, want))
        closed_err.append(angle_between(
            truth.solve(servo.command.tensions, servo.command.depth).tip_direction, want))
    assert min(open_err) > math.radians(1.0)
    assert max(closed_err) < math.radians(0.4)


def test_watchdog_names_the_input_that_went_quiet():
    dog = Watchdog({"shape": 0.3, "tendons": 0.5})
    assert [n for n, _, _ in dog.expired(0.0)] == ["shape", "tendons"]  # never received
    assert dog.missing() == ["shape", "tendons"]
    period, t = 0.02, 0.0
    while t < 1.0:  # both streams at 50 Hz
        dog.feed("shape", t)
        dog.feed("tendons", t)
        assert dog.expired(t + period) == []
        t += period
    assert dog.missing() == []
    last = t - period
    ticks = [last + k * period for k in range(1, 40)]
    first = next(k for k in ticks if dog.expired(k))  # the streams stopped after ``last``
    assert first - last == pytest.approx(0.3 + period, abs=period)  # within one tick
    assert dog.expired(first)[0][0] == "shape"
    with pytest.raises(ValueError, match="timeout of shape"):
        Watchdog({"shape": 0.0})
    with pytest.raises(KeyError, match="unknown input"):
        dog.feed("imu", 0.0)


def test_the_servo_averages_more_instead_of_chasing_noise(model, truth):
    """Deep insertion leaves 40 mm of soft tip: the measured tangent's noise over 8 frames is
    near the tolerance. A check keeps averaging until its standard error is half the
    tolerance (or max_frames); judged sooner it chases the noise (measured without the gate,
    max_frames = frames: seed 0 did not settle in 25 corrections, 43 corrections over 8
    seeds; with it 20, every seed settled)."""
    law = TipControlLaw(model, ControlLimits())
    goal = TipGoal(direction=direction(20, 10), mode="fixed", depth=0.12)
    corrections = []
    for seed in range(8):
        servo = run_loop(law, truth, goal, Inputs(np.zeros(4), 0.12),
                         np.random.default_rng(seed), max_steps=600)
        assert servo.settled, (seed, servo.failed)
        corrections.append(servo.corrections)
    assert sum(corrections) <= 3 * len(corrections), corrections
    with pytest.raises(ValueError, match="max_frames must be >= frames"):
        TipServo(law, goal, Inputs(np.zeros(4), 0.12), frames=8, max_frames=4)


@pytest.mark.parametrize(("mode", "start"), [("free", 0.16), ("stiffest", 0.0)])
def test_a_direction_gravity_pulls_out_of_reach_when_deep_is_reached_shallower(model, mode,
                                                                               start):
    """20 deg from +y, 50 deg off the axis: near the deepest depth whose in-plane pull
    reaches the tilt, no pull is left to hold the robot up against gravity (a review found
    'free' from 160 mm refused it). A depth counts as reaching only if the polished
    direction is met there."""
    law = TipControlLaw(model, ControlLimits())
    want = direction(20, 50)
    u = law.feed_forward(TipGoal(direction=want, mode=mode), Inputs(np.zeros(4), start))
    assert angle_between(model.solve(u.tensions, u.depth).tip_direction, want) < 1e-5
    assert u.tensions.max() <= law.limits.max_tension


def test_edge_inputs_of_goals_and_limits(model):
    # a huge direction is normalised, not overflowed into a zero vector
    g = TipGoal(direction=[1e308, 1e308, 1.0])
    assert g.direction == pytest.approx([math.sqrt(0.5), math.sqrt(0.5), 0.0])
    # tension limits too tight for the warm-up targets: the warm-up skips them
    law = TipControlLaw(model, ControlLimits(max_tension=1.0))
    law.warm_up()
    # frames=1: one estimate says nothing of its noise, so the first check waits for a
    # second (the noiseless shape of the model at the command: the goal is met at once)
    law = TipControlLaw(model, ControlLimits())
    goal = TipGoal(angle=model.solve([3.0, 0, 0, 0], 0.0).tip_angle, mode="fixed", depth=0.0)
    servo = TipServo(law, goal, Inputs(np.zeros(4), 0.0), frames=1)
    servo.command = servo.aim
    servo.actuation(servo.command.tensions, 0.0, 0.0)
    fr = model.solve(servo.command.tensions, 0.0)
    servo.measurement(fr.s, fr.positions, 1.0)
    assert not servo.settled
    servo.measurement(fr.s, fr.positions, 2.0)
    assert servo.settled


def test_a_warm_up_asked_to_stop_ends_before_the_next_path(model, monkeypatch):
    """A node shutting down during its warm-up (tip_controller_node's control thread) must
    not wait for every path: ``stop`` is asked before each and ends it there."""
    law = TipControlLaw(model, ControlLimits())
    solves: list[float] = []
    real = model.solve
    monkeypatch.setattr(model, "solve", lambda *a, **k: solves.append(1) or real(*a, **k))
    law.warm_up()
    every = len(solves)
    solves.clear()
    asked: list[int] = []
    law.warm_up(stop=lambda: asked.append(1) or len(asked) > 1)  # stop after the first path
    assert 0 < len(solves) < every, (len(solves), every)
    assert len(asked) == 2  # asked before the first path and before the second
