"""How a node's services are coping: request rate, queue depth, p99 time (pure: no ROS).

Each answered request is recorded with when it was received (the middleware's receive
stamp), when its handler started and when it finished; over a sliding window
:class:`ServiceStats` gives the request rate, the deepest queue seen (requests waiting when
one was taken), and the 99th percentile of the time from receipt to answer, the figure a
caller waits. ``problem()`` names an overload (p99 above a threshold) for /diagnostics.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

__all__ = ["ServiceStats"]


class ServiceStats:
    """Answered requests over the last ``window`` seconds.

    Args:
        p99_limit: a p99 receipt-to-answer time above this [s] is an overload (0: never).
        window: seconds of history judged.
        clock: monotonic seconds (when a record is kept).
    """

    def __init__(self, p99_limit: float, window: float = 5.0, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not (p99_limit >= 0.0 and window > 0.0):
            msg = f"p99_limit must be >= 0 and window > 0, got {p99_limit!r}, {window!r}"
            raise ValueError(msg)
        self.p99_limit = float(p99_limit)
        self.window = float(window)
        self._clock = clock
        self._lock = threading.Lock()
        self._records: deque[tuple[float, float, int]] = deque()  # kept at, latency, queued

    def record(self, latency: float, queued: int = 0) -> None:
        """One answered request: ``latency`` s from receipt to answer; ``queued``: requests
        still waiting when it was taken."""
        now = self._clock()
        with self._lock:
            self._records.append((now, float(latency), int(queued)))
            self._trim(now)

    def _trim(self, now: float) -> None:
        while self._records and self._records[0][0] < now - self.window:
            self._records.popleft()

    def figures(self) -> dict[str, float]:
        """requests_per_s, queue_depth (deepest), p99_latency and max_latency [s] (NaN:
        no request in the window)."""
        now = self._clock()
        with self._lock:
            self._trim(now)
            recs = list(self._records)
        if not recs:
            return {"requests_per_s": 0.0, "queue_depth": 0, "p99_latency": float("nan"),
                    "max_latency": float("nan")}
        lat = np.array([r[1] for r in recs])
        return {"requests_per_s": round(len(recs) / self.window, 2),
                "queue_depth": max(r[2] for r in recs),
                "p99_latency": round(float(np.percentile(lat, 99)), 4),
                "max_latency": round(float(lat.max()), 4)}

    def problem(self) -> str:
        """Why the services are overloaded now ('' = fine)."""
        if self.p99_limit <= 0.0:
            return ""
        f = self.figures()
        if not f["p99_latency"] > self.p99_limit:  # (NaN: no requests: fine)
            return ""
        return (f"services slow: p99 {f['p99_latency']:.3f} s from receipt to answer "
                f"(limit {self.p99_limit:g} s), {f['requests_per_s']:g} requests/s, "
                f"queue up to {f['queue_depth']}")
