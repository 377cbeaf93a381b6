"""How fast a stream runs, against the minimum it must keep (pure: no ROS).

A :class:`RateWatch` counts events (messages in or out) and judges, on a monotonic clock,
the rate over the last ``window`` seconds against ``min_rate``. A node's
:class:`~tdct_ros.diagnostics.DiagnosticsUpdater` checks its watches at each publish and
shows WARN while a stream is slow; the status recovers on its own when the rate is back.
A watch can be ``gated``: it judges only while its stream is expected (e.g. predictions
only while inputs arrive), so an idle input is not reported as a slow output.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

__all__ = ["RateWatch"]


class RateWatch:
    """Events of one stream in a sliding window.

    Args:
        what: the stream, as the status names it (e.g. "shape/measured frames").
        min_rate: the lowest healthy rate [Hz] (0: never judged slow).
        window: the judging window [s] (at least 2 / min_rate, so one missed event alone is
            not a slow stream).
        clock: monotonic seconds.
    """

    def __init__(self, what: str, min_rate: float, window: float = 1.0, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (min_rate >= 0.0 and window > 0.0):
            msg = f"{what}: min_rate must be >= 0 and window > 0, got {min_rate!r}, {window!r}"
            raise ValueError(msg)
        self.what = what
        self.min_rate = float(min_rate)
        self.window = max(float(window), 2.0 / min_rate if min_rate > 0 else 0.0)
        self._clock = clock
        self._lock = threading.Lock()
        self._times: deque[float] = deque()
        self._started = clock()
        self.expected_since: float | None = self._started  # None: not expected now

    def tick(self, count: int = 1) -> None:
        """``count`` events now (any thread; e.g. the messages a sequence gap says were
        sent)."""
        now = self._clock()
        with self._lock:
            self._times.extend([now] * max(0, int(count)))
            self._trim(now)

    def expect(self, expected: bool) -> None:
        """Say whether the stream should run now (a gated stream is judged only then)."""
        with self._lock:
            if not expected:
                self.expected_since = None
            elif self.expected_since is None:
                self.expected_since = self._clock()

    def _trim(self, now: float) -> None:
        while self._times and self._times[0] < now - self.window:
            self._times.popleft()

    def rate(self) -> float:
        """Events per second over the last window."""
        now = self._clock()
        with self._lock:
            self._trim(now)
            return len(self._times) / self.window

    def problem(self) -> str:
        """Why the stream is slow now ('' = fine, not expected, or not judged yet: a full
        window must have passed since it became expected)."""
        if self.min_rate <= 0.0:
            return ""
        now = self._clock()
        with self._lock:
            since = self.expected_since
            if since is None or now - since < self.window:
                return ""
            self._trim(now)
            rate = len(self._times) / self.window
        if rate >= self.min_rate:
            return ""
        return f"{self.what} at {rate:.1f} Hz, below {self.min_rate:g} Hz"
