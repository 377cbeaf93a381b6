"""When the controller's inputs are too old to act on.

A closed loop that keeps commanding on an old measurement drives the robot blind, so the
tip controller stops when any input is older than its timeout. :class:`Watchdog` holds the
receipt times of the inputs on one monotonic clock (the caller's) and names what expired;
checked every control period, it stops the loop at most ``timeout + period`` after the last
receipt.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["Watchdog"]


class Watchdog:
    """Receipt times of named inputs, each with its timeout (s).

    Raises:
        ValueError: a timeout that is not finite and > 0 (named).
    """

    def __init__(self, timeouts: Mapping[str, float]) -> None:
        for name, t in timeouts.items():
            if not (math.isfinite(t) and t > 0):
                msg = f"timeout of {name} must be finite and > 0 s, got {t!r}"
                raise ValueError(msg)
        self.timeouts = dict(timeouts)
        self._last: dict[str, float] = {}

    def feed(self, name: str, t: float) -> None:
        """``name`` was received at ``t`` (s)."""
        if name not in self.timeouts:
            msg = f"unknown input {name!r} (known: {', '.join(self.timeouts)})"
            raise KeyError(msg)
        self._last[name] = float(t)

    def age(self, name: str, now: float) -> float:
        """Seconds since ``name`` was last received (inf: never)."""
        t = self._last.get(name)
        return math.inf if t is None else now - t

    def missing(self) -> list[str]:
        """The inputs never received, in the order the timeouts were given."""
        return [n for n in self.timeouts if n not in self._last]

    def expired(self, now: float) -> list[tuple[str, float, float]]:
        """(name, age s, timeout s) of every input older than its timeout, in the order the
        timeouts were given."""
        return [(n, a, t) for n, t in self.timeouts.items() if (a := self.age(n, now)) > t]
