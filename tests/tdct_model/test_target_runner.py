"""The tip controller's target state machine (tdct_model.tip_control.TargetRunner), through
its public API, on a plant that is not the controller's model (a stiffer robot with tendons
closer to the axis: the simulated rig's kind of error) with ideal actuators."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tdct_model import TDCTModel
from tdct_model.tip_control import ControlLimits, Inputs, Request, TargetRunner, TipControlLaw, TipGoal

GRID = np.append(np.arange(0.0, 0.16, 0.002), 0.16)


@pytest.fixture(scope="module")
def truth(params):
    return TDCTModel(params.with_overrides(["body_youngs_modulus=892500.0",
                                            "tendon_offset=0.0067"]))


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def runner(model):
    clock = Clock()
    ended: list[Request] = []
    r = TargetRunner(TipControlLaw(model, ControlLimits()), ControlLimits(),
                     servo_options={"frames": 8}, on_finish=ended.append, clock=clock)
    r.clock, r.ended = clock, ended
    return r


def run(runner, truth, rng, steps=600, dt=0.02, fault=lambda k: ""):
    """Tick the runner on the plant: each command arrives at once (ideal actuators) and a
    noisy shape of the plant at that command follows it."""
    cmd = None
    commands = 0
    for k in range(steps):
        runner.clock.t = k * dt
        shapes, actuation = [], None
        if cmd is not None:
            actuation = (cmd.tensions, cmd.depth, k * dt)
            fr = truth.solve(cmd.tensions, cmd.depth)
            pts = np.column_stack([np.interp(GRID, fr.s, fr.positions[:, i]) for i in range(3)])
            shapes = [(GRID, pts + rng.normal(0, 2e-4, pts.shape), k * dt + dt / 2)]
        step = runner.tick(dt, fault(k), shapes, actuation=actuation)
        if step.command is not None:
            cmd, commands = step.command, commands + 1
        if not runner.running:
            return step, cmd, commands
    return step, cmd, commands


def start(runner, goal, timeout=math.inf, source="goal"):
    req = Request(goal, timeout, source, started=runner.clock.t)
    runner.submit(req)
    taken = runner.take()
    assert taken is req and runner.take() is None
    runner.start(taken, runner.held(None, None))
    return req


def test_a_goal_settles_on_the_plant_within_tolerance(runner, truth, model):
    want = model.solve([6.0, 0, 0, 0], 0.03).tip_angle
    req = start(runner, TipGoal(angle=want, mode="fixed", depth=0.03,
                                angle_tolerance=math.radians(0.3)))
    step, cmd, commands = run(runner, truth, np.random.default_rng(3))
    assert req.done.is_set() and req.success and req.reason == "settled", req.reason
    assert step.settled and commands > 10
    assert abs(truth.solve(cmd.tensions, cmd.depth).tip_angle - want) < math.radians(0.5)
    assert runner.ended == [req]


def test_a_new_target_pre_empts_the_pending_and_the_running_one(runner, truth):
    g = TipGoal(angle=0.3, mode="fixed", depth=0.03)
    first = Request(g, math.inf)
    runner.submit(first)
    second = Request(g, math.inf)
    runner.submit(second)  # replaces the pending one
    assert first.done.is_set() and first.reason == "pre-empted by a new target"
    runner.start(runner.take(), runner.held(None, None))
    assert runner.running and not second.done.is_set()
    third = start(runner, g)
    assert second.done.is_set() and not second.success
    assert second.reason == "pre-empted by a new target"
    assert runner.running and not third.done.is_set()


@pytest.mark.parametrize("what", ["fault", "cancel", "timeout"])
def test_a_running_goal_ends_with_its_reason_and_nothing_more_is_sent(runner, truth, what):
    req = start(runner, TipGoal(angle=0.5, mode="fixed", depth=0.05), timeout=1.0)
    rng = np.random.default_rng(1)
    step, _, commands = run(runner, truth, rng, steps=5)  # running: commanding
    assert commands == 5 and runner.running
    if what == "cancel":
        req.cancel = True
    fault = "measurement stale: shape/measured 0.40 s old" if what == "fault" else ""
    if what == "timeout":
        runner.clock.t = 1.5
    step = runner.tick(0.02, fault, [])
    assert step.command is None and not runner.running
    assert req.done.is_set() and not req.success
    expected = {"fault": fault, "cancel": "canceled", "timeout": "timeout after 1 s"}[what]
    assert req.reason.startswith(expected), req.reason
    assert step.stopped == ("" if what == "cancel" else req.reason)
    assert runner.tick(0.02, "", []).command is None  # and stays still


def test_an_unreachable_goal_or_a_fault_at_start_ends_at_once(runner):
    req = start(runner, TipGoal(angle=math.radians(170.0), mode="fixed", depth=0.0))
    assert req.done.is_set() and not req.success and req.reason and not runner.running
    req = Request(TipGoal(angle=0.2, mode="fixed", depth=0.02), math.inf)
    runner.start(req, runner.held(None, None), "halted")
    assert req.reason == "halted" and not runner.running


def test_a_stream_target_is_held_after_it_settles(runner, truth, model):
    want = model.solve([4.0, 0, 0, 0], 0.02).tip_angle
    req = start(runner, TipGoal(angle=want, mode="fixed", depth=0.02), source="stream")
    _, _, commands = run(runner, truth, np.random.default_rng(5), steps=400)
    assert runner.running and not req.done.is_set() and commands == 400
    runner.close("controller shutting down")
    assert req.reason == "controller shutting down" and not runner.running


def test_held_inputs_are_the_last_command_else_the_measured_within_limits(runner):
    held = runner.held([1.0, math.nan, 50.0, -1.0], math.nan)
    assert held.tensions == pytest.approx([1.0, 0.0, ControlLimits().max_tension, 0.0])
    assert held.depth == 0.0
    assert runner.held(None, 0.5).depth == ControlLimits().max_depth
    start(runner, TipGoal(angle=0.3, mode="fixed", depth=0.03))
    assert isinstance(runner.held(None, None), Inputs)
    assert runner.held([9.0] * 4, 0.1) is runner.servo.command


def test_a_request_names_a_bad_source():
    with pytest.raises(ValueError, match="source must be one of goal, stream"):
        Request(None, 1.0, "teleop")
