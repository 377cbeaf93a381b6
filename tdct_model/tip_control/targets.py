"""The tip controller's targets: one pending, one running, and how each one ends.

:class:`TargetRunner` is the controller's state machine above the single goal
(:class:`~.servo.TipServo`): a new target pre-empts the pending and the running one; a
cancel, a fault (stale input, a driver fault, a halt), a failed servo, a timeout or settling
ends the running one with its reason; a stream target is held with feedback until the next.
Pure: the caller (the ``tip_controller`` node, or a test with a plant) hands it targets from
any thread, and from one control thread its inputs and :meth:`TargetRunner.tick`, and sends
the command a tick returns.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .goal import ControlLimits, Inputs, TipGoal, Unreachable
from .law import TipControlLaw
from .servo import TipServo

__all__ = ["Request", "Step", "TargetRunner"]

SOURCES = ("goal", "stream")


@dataclass(eq=False)
class Request:
    """One target handed to the runner; ``done`` is set with the outcome.

    ``source`` "goal" ends when settled; "stream" is held until replaced. ``timeout`` [s]
    counts from :attr:`started` (``math.inf``: none)."""

    goal: TipGoal | None
    timeout: float
    source: str = "goal"
    done: threading.Event = field(default_factory=threading.Event)
    cancel: bool = False
    success: bool = False
    reason: str = ""
    servo: TipServo | None = None
    started: float = field(default_factory=time.monotonic)
    elapsed: float = 0.0

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            msg = f"source must be one of {', '.join(SOURCES)}, got {self.source!r}"
            raise ValueError(msg)


@dataclass
class Step:
    """What one tick asks of the caller: send ``command`` (None: send nothing); ``phase`` and
    ``errors`` describe the running target; ``stopped`` is the reason a target that was
    commanding stopped this tick ('' = none); ``settled``: a goal settled this tick."""

    command: Inputs | None = None
    phase: str = ""
    errors: tuple[float, float] = (math.nan, math.nan)
    corrections: int = 0
    stopped: str = ""
    settled: bool = False


class TargetRunner:
    """Pending and running targets, and their ends (thread-safe :meth:`submit`).

    Args:
        law: the control law every target's servo uses.
        limits: what may be commanded (the held inputs are clipped to them).
        servo_options: keyword arguments of :class:`TipServo` (frames, tolerances, ...).
        on_finish: called with each request as it ends (e.g. to log it), in the thread
            that ended it.
        clock: monotonic time [s] (tests may pass their own).
    """

    def __init__(self, law: TipControlLaw, limits: ControlLimits, *,
                 servo_options: dict | None = None,
                 on_finish: Callable[[Request], None] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.law = law
        self.limits = limits
        self._servo_options = dict(servo_options or {})
        self._on_finish = on_finish
        self._clock = clock
        self._lock = threading.Lock()
        self._pending: Request | None = None
        self.active: Request | None = None
        self.servo: TipServo | None = None  # also holds after a goal succeeded (stream)

    # ---------------------------------------------------------------- any thread
    def submit(self, req: Request) -> None:
        """Make ``req`` the next target; a target still pending is pre-empted."""
        with self._lock:
            old, self._pending = self._pending, req
        if old is not None:
            self.finish(old, False, "pre-empted by a new target")

    def take(self) -> Request | None:
        """The pending target, now no longer pending (None: none)."""
        with self._lock:
            req, self._pending = self._pending, None
        return req

    def finish(self, req: Request, success: bool, reason: str) -> None:
        """End ``req`` with its outcome (once: later calls are ignored)."""
        with self._lock:
            if req.done.is_set():
                return
            req.success, req.reason = success, reason
            req.elapsed = self._clock() - req.started
            req.done.set()
        if self._on_finish is not None:
            self._on_finish(req)

    # ---------------------------------------------------------------- control thread
    @property
    def running(self) -> bool:
        """A target is being commanded (faults matter only then)."""
        return self.servo is not None

    def held(self, tensions: Sequence[float] | None, depth: float | None) -> Inputs:
        """The inputs held now: the last command, else the measured actuation (NaN or
        missing -> zero), within the limits."""
        if self.servo is not None:
            return self.servo.command
        lim = self.limits
        tau = (np.zeros(self.law.model.params.n_tendons) if tensions is None
               else np.nan_to_num(np.asarray(tensions, float)))
        d = 0.0 if depth is None or not math.isfinite(depth) else depth
        return Inputs(np.clip(tau, 0.0, lim.max_tension),
                      min(max(d, lim.min_depth), lim.max_depth))

    def start(self, req: Request, held: Inputs, fault: str = "") -> None:
        """Start ``req`` from ``held``: whatever ran ends ("pre-empted"); a fault or an
        unreachable target ends ``req`` at once and leaves the robot still."""
        if self.active is not None:
            self.finish(self.active, False, "pre-empted by a new target")
        self.active = None
        self.servo = None
        if fault:
            self.finish(req, False, fault)
            return
        if req.goal is None:
            self.finish(req, False, "no target")
            return
        try:
            servo = TipServo(self.law, req.goal, held, **self._servo_options)
        except (Unreachable, RuntimeError, ValueError) as exc:
            self.finish(req, False, str(exc))  # the robot holds: nothing new is commanded
            return
        req.servo = servo
        self.servo = servo
        self.active = req

    def stop(self, reason: str) -> bool:
        """Hold still (send nothing more); end the running target with ``reason``.
        Returns whether a target was being commanded."""
        was = self.servo is not None
        if self.active is not None:
            self.finish(self.active, False, reason)
        self.active = None
        self.servo = None
        return was

    def close(self, reason: str) -> None:
        """End every target, pending and running, with ``reason`` (shutdown)."""
        pending = self.take()
        if pending is not None:
            self.finish(pending, False, reason)
        self.stop(reason)

    def tick(self, dt: float, fault: str, shapes: Sequence[tuple], *,
             actuation: tuple[Sequence[float], float, float] | None = None,
             on_bad_shape: Callable[[ValueError], None] | None = None) -> Step:
        """One control period of ``dt`` s.

        Args:
            fault: why the controller must stop now ('' = fine).
            shapes: the measured shapes since the last tick, each (s, positions, stamp, ...).
            actuation: the measured (tensions, depth, stamp), if any.
            on_bad_shape: told of each shape the servo could not use.
        """
        servo, req = self.servo, self.active
        if servo is None:
            return Step()
        if req is not None and req.cancel:
            self.finish(req, False, "canceled")
            self.active = None
            self.servo = None
            return Step()
        if fault:
            self.stop(fault)
            return Step(stopped=fault)
        if actuation is not None:
            tau, depth, stamp = actuation
            servo.actuation(tau, depth, stamp)
        for shape in shapes:
            try:
                servo.measurement(shape[0], shape[1], shape[2])
            except ValueError as exc:
                if on_bad_shape is not None:
                    on_bad_shape(exc)
        if servo.failed:
            reason = servo.failed
            self.stop(reason)
            return Step(stopped=reason)
        if req is not None:
            if servo.settled and req.source == "goal":
                # done: send nothing more, the drivers hold the last setpoints (and other
                # commanders, e.g. the experiment runner, may take over)
                self.finish(req, True, "settled")
                self.active = None
                self.servo = None
                return Step(settled=True, phase="settled", errors=servo.errors)
            if self._clock() - req.started > req.timeout:
                pe, ae = servo.errors
                reason = (f"timeout after {req.timeout:g} s (errors {pe * 1e3:.2f} mm, "
                          f"{math.degrees(ae):.2f} deg)")
                self.stop(reason)
                return Step(stopped=reason)
        cmd = servo.step(dt)
        return Step(command=cmd, phase=servo.phase, errors=servo.last_errors,
                    corrections=servo.corrections)
