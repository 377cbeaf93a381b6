"""Tendon tension control: force reading -> lead-screw position, as the paper's rig did.

A PI law on the tension error gives a pull *velocity* (limited to ``max_speed``); the
velocity is integrated into the axis position target, which is clamped to the axis travel.
The position integration already removes steady-state error against a spring-like tendon;
the integral term rejects drifts (creep of the silicone body). Anti-windup: the integrator
is frozen while the velocity saturates or the target sits on a travel limit. A reading above
``max_tension`` stops the axis and raises :class:`TensionCutoff`; the controller stays
tripped until :meth:`TensionController.reset`.

:class:`TensionLoop` is the arm/trip state of one tendon around its controller, as a driver
runs it from a streaming setpoint: a new setpoint arms the loop, a stale force (watchdog), the
cut-off or a failure of the axis disarms it, and only the next setpoint re-arms it.

Depends only on the :class:`~hw_drivers.interfaces.LinearAxis` protocol and anything with a
``read(timeout) -> ForceSample`` method.
"""

from __future__ import annotations

import enum
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hw_drivers.errors import ConfigError, DeviceFault, DriverTimeout, LimitError
from hw_drivers.interfaces import ForceSample, LinearAxis

__all__ = ["ForceStale", "LoopOutcome", "LoopStep", "PIGains", "TensionController",
           "TensionCutoff", "TensionLoop", "pi_step"]


DELAY_MEMORY = 2.0  # s: the time constant with which a long loop delay is forgotten


class TensionCutoff(DeviceFault):
    """The measured tension exceeded ``max_tension``; the axis was stopped."""


class ForceStale(DriverTimeout):
    """No force sample newer than the watchdog time (the reader's ``max_age``)."""


class ForceReader(Protocol):
    def read(self, timeout: float | None = None) -> ForceSample: ...


@dataclass(frozen=True, kw_only=True)
class PIGains:
    """``kp`` (m/s per N), ``ki`` (m/s per N·s), ``max_speed`` (m/s), ``integral_band`` (N):
    the integrator runs only while |error| is below it (integral separation, so a setpoint
    step does not wind it up)."""

    kp: float = 0.004
    ki: float = 0.0005
    max_speed: float = 0.01
    integral_band: float = 0.2

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "max_speed", "integral_band"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                msg = f"{name} must be finite and >= 0, got {value!r}"
                raise ConfigError(msg)
        if self.max_speed == 0:
            msg = "max_speed must be > 0"
            raise ConfigError(msg)


def pi_step(error: float, integral: float, dt: float, gains: PIGains, *,
            frozen: bool = False, scale: float = 1.0) -> tuple[float, float]:
    """One PI update. Returns ``(velocity, integral)``; velocity limited to ±max_speed.

    The integral is not advanced when ``frozen`` (a travel limit), when the output is
    saturated in the direction the error pushes (conditional integration anti-windup), or
    when |error| exceeds ``integral_band``. ``scale`` (0, 1] multiplies both gains (the
    controller's delay scheduling).
    """
    candidate = integral + error * dt
    v_raw = scale * (gains.kp * error + gains.ki * candidate)
    saturated = abs(v_raw) > gains.max_speed and math.copysign(1.0, v_raw) == math.copysign(
        1.0, error)
    if frozen or saturated or abs(error) > gains.integral_band:
        candidate = integral
        v_raw = scale * (gains.kp * error + gains.ki * candidate)
    velocity = min(max(v_raw, -gains.max_speed), gains.max_speed)
    return velocity, candidate


class TensionController:
    """Closes the loop from a force reading to a linear axis.

    Args:
        axis: the tendon axis (connected and enabled by the caller).
        sensor: the force sensor in series with the tendon (started by the caller).
        max_tension: cut-off, N (> 0); setpoints must lie in [0, max_tension).
        gains: PI gains and speed limit.
        min_position, max_position: travel the controller may use, m (default: the axis
            config's soft limits when it has them).
        read_timeout: maximum wait for one force sample, s.
        delay_reference: the loop's delay (s) up to which the gains hold in full; see below.
        clock: the clock of the samples' stamps (``time.monotonic``).

    Delay. The loop integrates the error into the axis target, so with a tendon of
    stiffness k it is an integrator of gain ``K = kp k`` behind the delay ``T`` from a
    tension's measurement to the step that acts on it; its phase margin is
    ``pi/2 - K T``, and it oscillates once ``K T`` nears pi/2 (the paper's tendons at
    ~2 kN/m: ``K`` = 8/s, ``T`` ~ 0.2 s). A starved machine makes ``T`` that long: beside a
    second suite tendon 1 swung between 0 and 8 N for a 3 N setpoint. The controller measures
    ``T`` on every step (the sample's age plus its ``latency``), keeps its recent peak
    (forgotten with a ``DELAY_MEMORY`` s time constant) and, beyond ``delay_reference``,
    scales both gains by ``delay_reference / T``: ``K T`` stays what it is at
    ``delay_reference`` (0.4 rad at the defaults: a 67 deg margin), slower but stable.
    ``delay`` and ``gain_scale`` say what it did last.
    """

    def __init__(
        self,
        axis: LinearAxis,
        sensor: ForceReader,
        *,
        max_tension: float,
        gains: PIGains | None = None,
        min_position: float | None = None,
        max_position: float | None = None,
        read_timeout: float = 0.5,
        delay_reference: float = 0.05,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(max_tension) and max_tension > 0):
            msg = f"max_tension must be finite and > 0, got {max_tension!r}"
            raise ConfigError(msg)
        cfg = getattr(axis, "config", None)
        lo = min_position if min_position is not None else getattr(cfg, "min_position", None)
        hi = max_position if max_position is not None else getattr(cfg, "max_position", None)
        if lo is None or hi is None or not lo < hi:
            msg = "min_position/max_position must be given (or come from axis.config), min < max"
            raise ConfigError(msg)
        if not (math.isfinite(delay_reference) and delay_reference > 0):
            msg = f"delay_reference must be finite and > 0, got {delay_reference!r}"
            raise ConfigError(msg)
        self.axis = axis
        self.sensor = sensor
        self.delay_reference = float(delay_reference)
        self._clock = clock
        self.delay = 0.0  # the loop's delay (s), its recent peak
        self.gain_scale = 1.0
        self.max_tension = float(max_tension)
        self.gains = gains or PIGains()
        self.min_position, self.max_position = float(lo), float(hi)
        self.read_timeout = read_timeout
        self.setpoint = 0.0
        self.tripped = False
        self._releasing = False
        self.last_force: float | None = None
        self._integral = 0.0
        self._target: float | None = None
        self._last_stamp: float | None = None

    def set_setpoint(self, tension: float) -> None:
        """Raises: LimitError outside [0, max_tension)."""
        if not (math.isfinite(tension) and 0.0 <= tension < self.max_tension):
            msg = f"tension setpoint {tension!r} N outside [0, {self.max_tension}) N"
            raise LimitError(msg)
        self.setpoint = float(tension)

    def reset(self) -> None:
        """Clear a cut-off trip and the integrator (re-reads the axis position next step).

        While the tension is still above the cut-off after a reset, :meth:`step` only
        releases the tendon (backs the axis off at the speed limit) instead of tripping
        again, so an over-tensioned tendon can always be let go."""
        self.tripped = False
        self._releasing = True
        self._integral = 0.0
        self._target = None
        self._last_stamp = None

    def step(self) -> float:
        """Wait for one force sample, update the axis target; returns the force (N).

        Raises:
            TensionCutoff: force above max_tension (axis stopped), or already tripped.
            DriverError subclasses from the axis or sensor.
        """
        if self.tripped:
            msg = "tension cut-off active; call reset()"
            raise TensionCutoff(msg)
        sample = self.sensor.read(self.read_timeout)
        force = sample.force
        self.last_force = force
        if force > self.max_tension and not self._releasing:
            self.tripped = True
            self.axis.stop()
            msg = f"tension {force:.3f} N above cut-off {self.max_tension} N; axis stopped"
            raise TensionCutoff(msg)
        if self._target is None:
            self._target = self.axis.read_state().position
        dt = 0.0 if self._last_stamp is None else max(0.0, sample.stamp - self._last_stamp)
        dt = min(dt, 0.1)  # a stalled sensor must not produce one huge step
        self._last_stamp = sample.stamp
        self._schedule(max(0.0, self._clock() - sample.stamp) + max(0.0, sample.latency), dt)
        if force > self.max_tension:  # released after a reset: only let the tendon go
            target = max(self._target - self.gains.max_speed * max(dt, 0.01), self.min_position)
            if target != self._target:
                self._target = target
                self.axis.move_to(target)
            return force
        self._releasing = False
        error = self.setpoint - force
        at_limit = (self._target <= self.min_position and error < 0) or (
            self._target >= self.max_position and error > 0)
        velocity, self._integral = pi_step(error, self._integral, dt, self.gains,
                                           frozen=at_limit, scale=self.gain_scale)
        target = min(max(self._target + velocity * dt, self.min_position), self.max_position)
        if target != self._target:
            self._target = target
            self.axis.move_to(target)
        return force

    def _schedule(self, delay: float, dt: float) -> None:
        """The delay's recent peak and the gain scale it leaves (see the class)."""
        if not math.isfinite(delay):
            delay = self.delay
        self.delay = max(delay, self.delay * math.exp(-dt / DELAY_MEMORY))
        self.gain_scale = min(1.0, self.delay_reference / self.delay) if self.delay > 0 else 1.0

    def run_until_settled(self, tension: float, *, tolerance: float = 0.05, samples: int = 20,
                          timeout: float = 10.0) -> float:
        """Drive to ``tension`` until the mean of the last ``samples`` readings is within
        ``tolerance`` N of it; returns that mean.

        Raises:
            LimitError (bad setpoint), TensionCutoff, DriverTimeout (not settled in time).
        """
        from hw_drivers.errors import DriverTimeout  # noqa: PLC0415

        self.set_setpoint(tension)
        window: deque[float] = deque(maxlen=samples)
        half = samples // 2
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            window.append(self.step())
            if len(window) == samples:
                values = list(window)
                mean = sum(values) / samples
                # settled: on target and no trend between the two halves of the window
                trend = sum(values[half:]) / (samples - half) - sum(values[:half]) / half
                if abs(mean - tension) <= tolerance / 2 and abs(trend) <= tolerance / 2:
                    return mean
        msg = f"tension did not settle at {tension} N within {timeout} s (last {self.last_force})"
        raise DriverTimeout(msg)


class LoopOutcome(enum.Enum):
    """What one :meth:`TensionLoop.step` did."""

    IDLE = "idle"            # disarmed, nothing new to say
    RUNNING = "running"      # one control step; ``force`` is the tension it read
    REFUSED = "refused"      # the setpoint no longer fits the cut-off (lowered since)
    STALE = "stale"          # the force watchdog stopped the axis
    CUTOFF = "cutoff"        # the tension cut-off stopped the axis
    RECOVERED = "recovered"  # samples are back after a watchdog stop; still disarmed
    ACKNOWLEDGED = "acknowledged"  # a cut-off acknowledged (clear_cut_off); still disarmed


@dataclass(frozen=True)
class LoopStep:
    outcome: LoopOutcome
    message: str = ""
    force: float = math.nan


class TensionLoop:
    """One tendon's tension loop as a streaming driver runs it: armed by setpoints.

    ``command(tension)`` (any thread) hands over a new setpoint; ``step()`` (the axis' own
    thread, once per cycle) applies it and runs one :meth:`TensionController.step`. A new
    setpoint arms a disarmed loop (controller reset); a stale force sample (``ForceStale``
    from the reader: the axis is stopped), the cut-off, ``disarm()`` (a failed axis) or
    ``drop()`` (halt, deactivate: the pending setpoint is forgotten too) disarm it, and it stays
    disarmed until the next ``command``. After a watchdog stop, the first step that sees a
    fresh sample again (``latest()`` finite) reports RECOVERED once: the cause is gone but the
    axis waits for a commander.

    Args:
        controller: the tendon's controller (its axis and force reader).
        latest: the newest tension, NaN when there is none fresh (the reader's watchdog).
    """

    def __init__(self, controller: TensionController, latest: Callable[[], float]) -> None:
        self.controller = controller
        self._latest = latest
        self._lock = threading.Lock()
        self._pending: float | None = None  # a setpoint not applied yet
        self._armed = False
        self._tripped = False  # the watchdog stopped the axis; its report is still due
        self._cut_off = False  # the cut-off stopped the axis; cleared by a re-arm or clear
        self._acknowledged = False  # clear_cut_off() took it; the next step reports it
        self.commands = 0  # setpoints handed over so far

    @property
    def armed(self) -> bool:
        return self._armed

    def command(self, tension: float) -> None:
        """A new setpoint (the caller validated it); the next step applies it."""
        with self._lock:
            self._pending = float(tension)
            self.commands += 1

    def drop(self) -> None:
        """Forget the pending setpoint and disarm (the caller stops the axis)."""
        with self._lock:
            self._pending = None
        self._armed = False

    def disarm(self) -> None:
        """The axis failed (fault, lost link, halt): the next setpoint re-arms."""
        self._armed = False

    def clear_cut_off(self) -> bool:
        """Acknowledge a cut-off (an operator's deliberate action: the driver's ``~/enable``;
        any thread): returns whether the loop was stopped by one. The next :meth:`step` (the
        axis' thread, after the CUTOFF it reported, so its report never overwrites this one)
        reports ACKNOWLEDGED once. The axis stays stopped and disarmed; the next setpoint
        re-arms it, and its controller's reset first releases a tendon still above the
        cut-off (:meth:`TensionController.reset`)."""
        with self._lock:
            was, self._cut_off = self._cut_off, False
            self._acknowledged = self._acknowledged or was
        return was

    def step(self) -> LoopStep:
        """One cycle. Raises: DriverError from the axis (the caller handles the link)."""
        ctl = self.controller
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            if not self._armed:
                ctl.reset()
                self._armed = True
                self._tripped = False  # re-armed: a later stop has its own reason
                with self._lock:
                    self._cut_off = False
                    self._acknowledged = False
            try:
                ctl.set_setpoint(pending)
            except LimitError as exc:  # max_tension lowered since the setpoint was accepted
                self._armed = False
                return LoopStep(LoopOutcome.REFUSED, str(exc))
        if not self._armed:
            with self._lock:
                acknowledged, self._acknowledged = self._acknowledged, False
            if acknowledged:
                force = ctl.last_force if ctl.last_force is not None else math.nan
                return LoopStep(LoopOutcome.ACKNOWLEDGED,
                                f"cut-off acknowledged at {force:.3f} N: the axis stays "
                                "stopped until the next tension setpoint, which first lets "
                                f"the tendon go below {ctl.max_tension} N if it is still "
                                "above", force=force)
            if self._tripped and math.isfinite(self._latest()):
                self._tripped = False
                return LoopStep(LoopOutcome.RECOVERED,
                                "force samples are back after the force watchdog stopped the "
                                "axis; the next tension setpoint re-arms it")
            return LoopStep(LoopOutcome.IDLE)
        try:
            force = ctl.step()
        except ForceStale as exc:
            self._armed = False
            self._tripped = True
            ctl.axis.stop()
            return LoopStep(LoopOutcome.STALE, f"force watchdog: {exc}; axis stopped")
        except TensionCutoff as exc:
            self._armed = False
            with self._lock:
                self._cut_off = True
            return LoopStep(LoopOutcome.CUTOFF, str(exc))
        return LoopStep(LoopOutcome.RUNNING, force=force)
