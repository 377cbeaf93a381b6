"""Tension loop through the real axis drivers, their simulators and a spring tendon."""

from __future__ import annotations

import pytest

from hw_drivers.axes.tmcl import MST
from hw_drivers.errors import ConfigError, LimitError
from hw_drivers.interfaces import AxisState, ForceSample
from hw_drivers.sim.tendon_spring import TendonSpring
from hw_drivers.tension_control import PIGains, TensionController, TensionCutoff, pi_step

SETPOINTS = [0.5, 2.0, 5.0, 10.0, 1.0, 0.0]


def _loop(rig, **spring):
    scale = rig.axis.config.counts_per_m
    sensor = TendonSpring(lambda: rig.device.position_counts / scale, **spring)
    return sensor, TensionController(rig.axis, sensor, max_tension=12.0)


@pytest.mark.parametrize("backend", ["canopen402", "tmcl"])
def test_settles_within_0_05_newton(make_rig, backend):
    rig = make_rig(backend, max_position=0.01)
    sensor, ctl = _loop(rig)
    for setpoint in SETPOINTS:
        mean = ctl.run_until_settled(setpoint, tolerance=0.05, timeout=10.0)
        assert mean == pytest.approx(setpoint, abs=0.05)
        assert sensor.true_force() == pytest.approx(setpoint, abs=0.05)


def test_cutoff_stops_axis_and_latches(make_rig):
    rig = make_rig("tmcl", max_position=0.01)
    sensor, ctl = _loop(rig)
    ctl.run_until_settled(2.0)
    sensor.stiffness *= 10  # the tendon jams: 2 N becomes 20 N
    with pytest.raises(TensionCutoff, match="cut-off"):
        for _ in range(5):
            ctl.step()
    assert ctl.tripped
    assert rig.device.requests[-1][0] == MST  # the axis was stopped, nothing sent after
    motor = rig.device.motor
    assert abs(motor.target - motor.position) < 200  # at most the deceleration distance
    with pytest.raises(TensionCutoff):
        ctl.step()
    ctl.reset()
    sensor.stiffness /= 10
    assert ctl.run_until_settled(1.0) == pytest.approx(1.0, abs=0.05)


def test_reset_while_over_the_cutoff_releases_the_tendon(make_rig):
    """After a trip the tension may still be above the cut-off (the jam persists); a reset
    must then let the tendon go instead of tripping again, until it is back in range."""
    rig = make_rig("tmcl", max_position=0.01)
    sensor, ctl = _loop(rig)
    ctl.run_until_settled(2.0)
    sensor.stiffness *= 10  # 2 N becomes 20 N and stays so while the axis holds
    with pytest.raises(TensionCutoff):
        for _ in range(5):
            ctl.step()
    ctl.reset()
    ctl.set_setpoint(1.0)
    forces = [ctl.step() for _ in range(400)]
    assert forces[0] > ctl.max_tension  # started above the cut-off ...
    assert not ctl.tripped  # ... and was released, not tripped again
    assert ctl.run_until_settled(1.0) == pytest.approx(1.0, abs=0.05)


def test_setpoint_limits(make_rig):
    rig = make_rig("tmcl")
    _, ctl = _loop(rig)
    for bad in (-0.1, 12.0, float("nan")):
        with pytest.raises(LimitError):
            ctl.set_setpoint(bad)


def test_travel_limit_freezes_integrator():
    class Axis:
        class config:  # noqa: N801
            min_position, max_position = 0.0, 0.001

        def __init__(self):
            self.targets = []

        def read_state(self):
            return AxisState(0.001, 0.0, False, False, 0.0)

        def move_to(self, position, *, wait=False, timeout=None):
            self.targets.append(position)

        def stop(self):
            pass

    class Slack:  # never any tension: the loop pulls to the travel end
        t = 0.0

        def read(self, timeout=None):
            self.t += 0.01
            return ForceSample(0.0, self.t)

    axis = Axis()
    ctl = TensionController(axis, Slack(), max_tension=5.0)
    ctl.set_setpoint(4.0)
    for _ in range(50):
        ctl.step()
    assert all(t <= 0.001 for t in axis.targets)
    assert ctl._integral == 0.0


def test_pi_step_saturation_and_band():
    gains = PIGains(kp=1.0, ki=1.0, max_speed=0.5, integral_band=10.0)
    v, i = pi_step(2.0, 0.0, 0.1, gains)
    assert v == 0.5
    assert i == 0.0  # saturated in the error's direction: no integration
    v, i = pi_step(0.1, 0.0, 0.1, gains)
    assert v == pytest.approx(0.1 + 0.01)
    assert i == pytest.approx(0.01)
    _, i = pi_step(0.1, 0.0, 0.1, PIGains(kp=1.0, ki=1.0, integral_band=0.05))
    assert i == 0.0


def test_config_errors(make_rig):
    rig = make_rig("tmcl")
    with pytest.raises(ConfigError, match="max_tension"):
        TensionController(rig.axis, TendonSpring(lambda: 0.0), max_tension=0.0)
    with pytest.raises(ConfigError, match="kp"):
        PIGains(kp=-1.0)


class _DelayedSpringRig:
    """A tendon (2 kN/m, the paper's) on an axis that goes where it is sent, read by a
    sensor sampling every 20 ms whose readings arrive ``delay`` s after they were measured,
    all in virtual time (``clock``): the test's own physics, independent of the controller."""

    class config:  # noqa: N801
        min_position, max_position = 0.0, 0.01

    def __init__(self, delay: float, stiffness: float = 2000.0, period: float = 0.02) -> None:
        self.delay, self.k, self.period = delay, stiffness, period
        self.t = 0.0
        self.position = 0.0
        self.history: list[tuple[float, float]] = []  # (t, position) after each move
        self.n = 0  # samples delivered

    def clock(self) -> float:
        return self.t

    # -- the axis
    def read_state(self):
        return AxisState(self.position, 0.0, False, False, 0.0)

    def move_to(self, position, *, wait=False, timeout=None):
        self.position = position
        self.history.append((self.t, position))

    def stop(self):
        pass

    # -- the sensor
    def _position_at(self, t: float) -> float:
        pos = 0.0
        for when, where in self.history:
            if when > t:
                break
            pos = where
        return pos

    def read(self, timeout=None) -> ForceSample:
        measured = self.n * self.period
        self.n += 1
        self.t = measured + self.delay  # it arrives now
        force = self.k * self._position_at(measured)
        return ForceSample(force, measured)


def _run_delayed(delay: float, seconds: float = 30.0, **kwargs) -> tuple[list[float], object]:
    rig = _DelayedSpringRig(delay)
    ctl = TensionController(rig, rig, max_tension=12.0, clock=rig.clock, **kwargs)
    ctl.set_setpoint(3.0)
    forces = [ctl.step() for _ in range(int(seconds / rig.period))]
    return forces, ctl


def test_a_long_loop_delay_slows_the_tension_loop_instead_of_making_it_oscillate():
    """0.3 s from measurement to action (a starved machine; the fixed gains' loop is
    unstable beyond ~0.2 s at 2 kN/m): the fixed-gain loop swings, the delay-scheduled one
    settles on the setpoint and stays there."""
    fixed, _ = _run_delayed(0.3, delay_reference=100.0)  # (no scheduling: the old loop)
    last = fixed[-250:]  # the last 5 s
    assert max(last) - min(last) > 1.0  # it oscillates (the test can tell)
    scheduled, ctl = _run_delayed(0.3)
    last = scheduled[-250:]
    assert max(abs(f - 3.0) for f in last) <= 0.05, (min(last), max(last))
    assert ctl.delay == pytest.approx(0.3)
    assert ctl.gain_scale == pytest.approx(0.05 / 0.3)


def test_a_short_loop_delay_leaves_the_gains_as_they_are():
    """A quiet machine's delay (10 ms, below delay_reference): the same steps as unscheduled."""
    scheduled, ctl = _run_delayed(0.01, seconds=5.0)
    fixed, _ = _run_delayed(0.01, seconds=5.0, delay_reference=100.0)
    assert scheduled == fixed
    assert ctl.gain_scale == 1.0
    assert abs(scheduled[-1] - 3.0) <= 0.05


def test_a_relayed_samples_latency_counts_in_the_delay():
    """A force topic's reading: arrived now (its stamp) but measured ``latency`` before."""
    rig = _DelayedSpringRig(0.0)

    class Relayed:
        def read(self, timeout=None):
            s = rig.read()
            return ForceSample(s.force, rig.t, latency=0.25)

    ctl = TensionController(rig, Relayed(), max_tension=12.0, clock=rig.clock)
    ctl.set_setpoint(1.0)
    ctl.step()
    assert ctl.delay == pytest.approx(0.25)
    assert ctl.gain_scale == pytest.approx(0.2)
    with pytest.raises(ConfigError, match="delay_reference"):
        TensionController(rig, Relayed(), max_tension=12.0, delay_reference=0.0)
