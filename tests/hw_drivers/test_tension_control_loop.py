"""TensionLoop (one tendon's arm/trip state) through its public API, on the real TMCL driver
and its wire-level simulator with a spring tendon: what each step reports, and what the
simulated drive did (its motor position and the last request it received)."""

from __future__ import annotations

import math

import pytest

from hw_drivers.axes.tmcl import MST, MVP
from hw_drivers.interfaces import ForceSample
from hw_drivers.sim.tendon_spring import TendonSpring
from hw_drivers.tension_control import (
    ForceStale,
    LoopOutcome,
    TensionController,
    TensionLoop,
)


class Reader:
    """The spring's readings, or silence (the force topic went quiet): ForceStale, and
    ``latest()`` NaN, as the driver's topic reader does."""

    def __init__(self, spring: TendonSpring) -> None:
        self.spring = spring
        self.silent = False

    def read(self, timeout: float | None = None) -> ForceSample:
        if self.silent:
            msg = "last force sample 0.6 s old"
            raise ForceStale(msg)
        return self.spring.read(timeout)

    def latest(self) -> float:
        return math.nan if self.silent else self.spring.true_force()


def make_loop(rig, max_tension: float = 12.0) -> tuple[TensionLoop, Reader]:
    scale = rig.axis.config.counts_per_m
    spring = TendonSpring(lambda: rig.device.position_counts / scale)
    reader = Reader(spring)
    ctl = TensionController(rig.axis, reader, max_tension=max_tension)
    return TensionLoop(ctl, reader.latest), reader


def run(loop: TensionLoop, n: int) -> list:
    return [loop.step() for _ in range(n)]


def settle(loop: TensionLoop, reader: Reader, tension: float, limit: int = 2000) -> None:
    """Step until the true spring force is within 0.05 N for 20 steps in a row."""
    streak = 0
    for _ in range(limit):
        assert loop.step().outcome is LoopOutcome.RUNNING
        streak = streak + 1 if abs(reader.spring.true_force() - tension) < 0.05 else 0
        if streak >= 20:
            return
    pytest.fail(f"not settled at {tension} N (at {reader.spring.true_force():.3f} N)")


def test_disarmed_until_a_setpoint_then_drives_to_it(make_rig):
    rig = make_rig("tmcl", max_position=0.01)
    loop, reader = make_loop(rig)
    assert {s.outcome for s in run(loop, 5)} == {LoopOutcome.IDLE}
    assert not loop.armed and rig.device.motor.position == 0
    loop.command(2.0)
    assert loop.commands == 1
    settle(loop, reader, 2.0)
    assert loop.armed
    step = loop.step()
    assert step.force == pytest.approx(2.0, abs=0.1)  # the reading it stepped on


def test_stale_force_stops_the_axis_and_recovery_waits_for_a_setpoint(make_rig):
    rig = make_rig("tmcl", max_position=0.01)
    loop, reader = make_loop(rig)
    loop.command(5.0)
    for _ in range(40):  # mid-pull
        loop.step()
    reader.silent = True
    step = loop.step()
    assert step.outcome is LoopOutcome.STALE and "force watchdog" in step.message
    assert rig.device.requests[-1][0] == MST  # the drive was told to stop
    assert not loop.armed
    assert {s.outcome for s in run(loop, 5)} == {LoopOutcome.IDLE}  # still silent
    reader.silent = False
    before = len(rig.device.requests)
    outcomes = [s.outcome for s in run(loop, 5)]
    assert outcomes == [LoopOutcome.RECOVERED] + [LoopOutcome.IDLE] * 4  # said once
    assert all(r[0] != MVP for r in rig.device.requests[before:])  # no MVP: nothing moved it
    loop.command(1.0)  # the next setpoint re-arms
    settle(loop, reader, 1.0)


def test_a_rearmed_loop_forgets_the_force_watchdog(make_rig):
    """Samples back while setpoints keep streaming: the loop re-arms straight to RUNNING; a
    later stop for another reason (the cut-off) keeps its own report, not the watchdog's
    recovery (a review found the recovery WARN replacing the cut-off's ERROR)."""
    rig = make_rig("tmcl", max_position=0.01)
    loop, reader = make_loop(rig)
    loop.command(2.0)
    settle(loop, reader, 2.0)
    reader.silent = True
    assert loop.step().outcome is LoopOutcome.STALE
    reader.silent = False
    loop.command(2.0)
    assert loop.step().outcome is LoopOutcome.RUNNING
    reader.spring.stiffness *= 10  # the tendon jams: 2 N becomes 20 N
    outcomes = [s.outcome for s in run(loop, 5)]
    assert LoopOutcome.CUTOFF in outcomes
    assert outcomes[outcomes.index(LoopOutcome.CUTOFF) + 1:] == \
        [LoopOutcome.IDLE] * (4 - outcomes.index(LoopOutcome.CUTOFF))
    assert rig.device.requests[-1][0] == MST


def test_drop_forgets_the_pending_setpoint(make_rig):
    rig = make_rig("tmcl", max_position=0.01)
    loop, _reader = make_loop(rig)
    loop.command(3.0)
    loop.drop()  # a halt or a deactivate between the message and the next cycle
    assert {s.outcome for s in run(loop, 10)} == {LoopOutcome.IDLE}
    assert rig.device.motor.position == 0 and rig.device.motor.target == 0


def test_setpoint_above_a_lowered_cutoff_is_refused(make_rig):
    rig = make_rig("tmcl", max_position=0.01)
    loop, reader = make_loop(rig)
    loop.command(3.0)
    settle(loop, reader, 3.0)
    loop.controller.max_tension = 4.0  # lowered after the setpoint message was accepted
    loop.command(4.5)
    step = loop.step()
    assert step.outcome is LoopOutcome.REFUSED and "outside [0, 4.0)" in step.message
    assert not loop.armed
    assert loop.step().outcome is LoopOutcome.IDLE


def test_clear_cut_off_says_whether_a_cut_off_stopped_the_loop(make_rig):
    """clear_cut_off (the driver's ~/enable) is true once after a cut-off, false otherwise
    (and after a re-arm); the loop's next step reports ACKNOWLEDGED once (from the axis'
    own thread, after its CUTOFF report); it moves nothing: the next setpoint re-arms, and
    the tendon still above the cut-off is let go first."""
    rig = make_rig("tmcl", max_position=0.01)
    loop, reader = make_loop(rig, max_tension=6.0)
    assert not loop.clear_cut_off()  # never armed
    loop.command(3.0)
    settle(loop, reader, 3.0)
    assert not loop.clear_cut_off()  # running
    reader.spring.stiffness *= 3  # the tendon jams: 3 N becomes 9 N
    assert LoopOutcome.CUTOFF in [s.outcome for s in run(loop, 5)]
    before = len(rig.device.requests)
    assert loop.clear_cut_off()
    assert not loop.clear_cut_off()  # once
    steps = run(loop, 5)
    assert [s.outcome for s in steps] == [LoopOutcome.ACKNOWLEDGED] + [LoopOutcome.IDLE] * 4
    assert steps[0].force > 6.0 and "below 6.0 N" in steps[0].message  # the reading it stopped at
    assert f"acknowledged at {steps[0].force:.3f} N" in steps[0].message
    assert all(r[0] != MVP for r in rig.device.requests[before:])  # nothing moved it
    held = rig.device.motor.position
    loop.command(3.0)  # re-armed: released below 6 N, then driven to 3 N
    settle(loop, reader, 3.0)
    assert rig.device.motor.position < held
    reader.spring.stiffness *= 3
    assert LoopOutcome.CUTOFF in [s.outcome for s in run(loop, 5)]
    loop.command(1.0)  # a setpoint re-arms too: the cut-off is no longer pending
    loop.step()
    assert not loop.clear_cut_off()
    assert LoopOutcome.ACKNOWLEDGED not in [s.outcome for s in run(loop, 5)]
