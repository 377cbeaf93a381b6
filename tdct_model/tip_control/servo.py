"""One goal of the tip controller from start to settled, and the slew of its commands.

:class:`TipServo` is the goal's state machine: slew-limited motion to the aim, wait until
the actuators report the command and a shape measured after that arrives, average
``frames`` measurements (more until the average is precise to half the tolerance), then
settle (within tolerance) or correct and repeat.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .estimate import MeasuredTip, average, measure_tip, standard_errors
from .goal import ControlLimits, Inputs, TipGoal, Unreachable
from .law import TipControlLaw

__all__ = ["Phase", "TipServo", "slew"]


def slew(current: Inputs, aim: Inputs, dt: float, limits: ControlLimits) -> Inputs:
    """One step from ``current`` toward ``aim`` within the rate limits (``dt`` s)."""
    dtau = np.clip(aim.tensions - current.tensions, -limits.tension_rate * dt,
                   limits.tension_rate * dt)
    dd = min(max(aim.depth - current.depth, -limits.depth_rate * dt), limits.depth_rate * dt)
    return Inputs(current.tensions + dtau, current.depth + dd)



Phase = Literal["moving", "measuring", "settled"]


class TipServo:
    """One goal from start to settled: feed-forward, then measure-and-correct cycles.

    The caller (the node, or a test with a plant) calls :meth:`step` at its control rate
    with the elapsed time and sends :attr:`command`; calls :meth:`actuation` with each
    measured actuator state (tensions N, depth m, stamp s) and :meth:`measurement` with each
    measured shape (stamp s, on the same clock). Measurements stamped before the actuators
    reported the current command are not used: the shape must be of the robot at that
    command.

    Args:
        law: the control law. goal: the target. start: the inputs held now.
        frames: measurements averaged per check.
        max_frames: a check whose average has a standard error above half the tolerance
            keeps averaging, up to this many (default 4 x frames), before it settles or
            corrects: judged on noise, it would settle off target or chase the noise.
        tension_tolerance / depth_tolerance: when the actuators count as arrived.
        max_corrections: corrections before giving up as saturated (see :attr:`reason`).

    Raises:
        Unreachable: the feed-forward has no solution.
    """

    def __init__(self, law: TipControlLaw, goal: TipGoal, start: Inputs, *, frames: int = 8,
                 tension_tolerance: float = 0.05, depth_tolerance: float = 2e-4,
                 settle_delay: float = 0.0, max_corrections: int = 25,
                 max_frames: int | None = None) -> None:
        if frames < 1:
            msg = f"frames must be >= 1, got {frames!r}"
            raise ValueError(msg)
        self.law = law
        self.goal = goal
        self.frames = int(frames)
        self.max_frames = int(max_frames) if max_frames is not None else 4 * self.frames
        if self.max_frames < self.frames:
            msg = f"max_frames must be >= frames ({self.frames}), got {max_frames!r}"
            raise ValueError(msg)
        self.tension_tolerance = float(tension_tolerance)
        self.depth_tolerance = float(depth_tolerance)
        self.settle_delay = float(settle_delay)
        self.max_corrections = int(max_corrections)
        self.feedforward = law.feed_forward(goal, start)
        self.aim = self.feedforward
        self.aim_goal = goal
        self.command = Inputs(start.tensions, start.depth)
        self.phase: Phase = "moving"
        self.corrections = 0
        self.reached_at: float | None = None
        self.tip: MeasuredTip | None = None  # the latest averaged measurement
        self.errors: tuple[float, float] = (math.nan, math.nan)
        self.last_errors: tuple[float, float] = (math.nan, math.nan)  # latest single frame
        self.failed: str = ""
        self._window: list[MeasuredTip] = []

    def _precise(self) -> bool:
        """True if the average's standard error is at most half the tolerance of each
        component the goal asks for: judged sooner, a check settles on noise or corrects
        on it (which moves the tip away)."""
        if len(self._window) < 2:  # one estimate says nothing of its noise
            return False
        pse, dse, ase = standard_errors(self._window)
        g = self.goal
        ose = ase if g.angle is not None else dse
        return ((g.position is None or pse <= 0.5 * g.position_tolerance)
                and (not g.oriented or ose <= 0.5 * g.angle_tolerance))

    @property
    def settled(self) -> bool:
        return self.phase == "settled"

    def step(self, dt: float) -> Inputs:
        """Advance the slew toward the aim by ``dt`` s; returns the command to send."""
        if self.command.depth != self.aim.depth or not np.array_equal(self.command.tensions,
                                                                      self.aim.tensions):
            self.command = slew(self.command, self.aim, dt, self.law.limits)
            self.reached_at = None
            if self.phase != "settled":
                self.phase = "moving"
        return self.command

    def actuation(self, tensions: ArrayLike, depth: float, stamp: float) -> None:
        """A measured actuator state; marks when the actuators arrived at the aim."""
        if self.reached_at is not None:
            return
        at_aim = self.command.depth == self.aim.depth and np.array_equal(self.command.tensions,
                                                                         self.aim.tensions)
        tau = np.asarray(tensions, dtype=float)
        if not at_aim or tau.shape != self.command.tensions.shape:
            return
        if (np.all(np.abs(tau - self.command.tensions) <= self.tension_tolerance)
                and abs(float(depth) - self.command.depth) <= self.depth_tolerance):
            self.reached_at = float(stamp)
            self._window = []
            if self.phase != "settled":
                self.phase = "measuring"

    def measurement(self, s: ArrayLike, positions: ArrayLike, stamp: float) -> None:
        """A measured shape. Raises: ValueError for a malformed shape."""
        prior = self.law.predict(self.command, self.goal)
        tip = measure_tip(s, positions, prior=prior)
        self.last_errors = self.law.errors(self.goal, tip)
        if self.reached_at is None or stamp < self.reached_at + self.settle_delay:
            return
        self._window.append(tip)
        if len(self._window) < self.frames:
            return
        if len(self._window) < self.max_frames and not self._precise():
            return  # the average is not yet precise enough to judge: average more first
        avg = average(self._window)
        errors = self.law.errors(self.goal, avg)
        self._window = []
        self.tip = avg
        self.errors = errors
        if self.law.within(self.goal, avg):
            self.phase = "settled"
            return
        if self.corrections >= self.max_corrections:
            self.failed = (f"not converging after {self.corrections} corrections (errors "
                           f"{self.errors[0] * 1e3:.2f} mm, {math.degrees(self.errors[1]):.2f} "
                           "deg): the target may need inputs beyond the limits")
            return
        try:
            aim, aim_goal = self.law.correct(self.goal, self.command, self.aim_goal, avg)
        except Unreachable as exc:
            self.failed = f"correction outside the limits: {exc}"
            return
        self.phase = "moving"
        self.corrections += 1
        self.aim, self.aim_goal = aim, aim_goal
        self.reached_at = None
