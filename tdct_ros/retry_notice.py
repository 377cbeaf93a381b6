"""When to tell the log that a device is (still) missing: once, clearly, then rarely.

A rig started with nothing attached used to print the same line for every axis every 5 s.
:class:`RetryNotice` says what to log: the first failure at once (with its cause and fix),
the same failure again only after ``first`` seconds, then at doubling intervals up to
``cap``; a new reason at once; a success after failures once. No ROS here.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["RetryNotice"]


class RetryNotice:
    """Feed it every attempt's outcome; it returns the line to log, or None."""

    def __init__(self, first: float = 30.0, cap: float = 600.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.first, self.cap = first, cap
        self._clock = clock
        self._reason: str | None = None
        self._failures = 0
        self._since = 0.0
        self._next = 0.0
        self._interval = first

    def failed(self, reason: str, retry_every: float) -> str | None:
        """An attempt failed for ``reason``; ``retry_every``: the current retry delay [s]."""
        now = self._clock()
        self._failures += 1
        if reason != self._reason:
            first = self._reason is None
            self._reason, self._since = reason, now
            self._interval, self._next = self.first, now + self.first
            return reason + ("" if first else " (changed)") + \
                f"; retrying every {retry_every:.2g} s (next notice in {self.first:g} s)"
        if now < self._next:
            return None
        self._interval = min(self.cap, self._interval * 2)
        self._next = now + self._interval
        return (f"still failing after {self._failures} attempts in {now - self._since:.0f} s: "
                f"{reason}; retrying every {retry_every:.2g} s")

    def succeeded(self) -> str | None:
        """The device answered; a line to log if it had been failing."""
        if self._reason is None:
            return None
        n, self._reason, self._failures = self._failures, None, 0
        return f"connected after {n} failed attempt(s)"
