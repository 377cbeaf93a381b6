"""A device's own timestamps mapped onto this host's monotonic clock (pure, no I/O).

A frame stamped when the driver parses it carries every delay of its way here: the device's
send path, the network, a socket the driver read late because its process was starved. A
closed loop that judges "shapes measured after the actuators arrived" by such stamps counts a
frame measured *before* the arrival when it is read late, and settles on a shape that no
longer holds. A device that stamps its measurements (the FBGS interrogator puts its date and
time in every frame) lets the driver stamp the measurement instead.

The two clocks differ by an unknown offset, and the device clock's zone is unknown.
:class:`DeviceClock` estimates the offset passively, as sensor drivers commonly do (E. Olson,
"A passive solution to the sensor synchronization problem", IROS 2010): each frame gives
``received - device_time`` = offset + that frame's latency, latency >= its minimum, so the
smallest value over a recent window is the offset plus the *least* latency seen. A frame's
host stamp is its device time plus that estimate: never later than its receipt, earlier by
however much more than the least latency the frame took. The window (default 10 s) bounds how
long a clock drift (tens of ppm: under a millisecond in 10 s) or a step can bias the estimate;
a device clock that steps back by more than the time between two frames (its PC set back by
NTP or a time zone change) starts a new estimate at once, and a step forward lowers the minimum
at once. A smaller step back goes unseen: stamps are early by that much until the window has
passed it. The estimate is kept across reconnections (the same interrogator, the same clock).
"""

from __future__ import annotations

import math
from collections import deque

__all__ = ["DeviceClock"]


class DeviceClock:
    """Host stamps (``time.monotonic()`` s) for device timestamps (s on any fixed origin).

    Args:
        window: s of host time over which the smallest offset is taken (> 0).
    """

    def __init__(self, window: float = 10.0) -> None:
        if not (math.isfinite(window) and window > 0):
            msg = f"window must be a finite number of seconds > 0, got {window!r}"
            raise ValueError(msg)
        self.window = float(window)
        # (received, offset) with offsets strictly increasing: the front is the window's min
        self._offsets: deque[tuple[float, float]] = deque()
        self._last_device: float | None = None
        self.resets = 0  # device clock steps back seen (each starts a new estimate)
        self.latency = math.nan  # receipt - host stamp of the last frame, s

    def to_host(self, device_time: float, received: float) -> float:
        """The host stamp of a measurement the device stamped ``device_time`` and this host
        received at ``received``; at most ``received``.

        Raises:
            ValueError: a device time or receipt that is not a finite number.
        """
        if not (math.isfinite(device_time) and math.isfinite(received)):
            msg = f"device time {device_time!r} / receipt {received!r} must be finite"
            raise ValueError(msg)
        q = self._offsets
        if self._last_device is not None and device_time < self._last_device:
            q.clear()  # the device clock stepped back: the old offsets no longer hold
            self.resets += 1
        self._last_device = device_time
        offset = received - device_time
        while q and q[-1][1] >= offset:
            q.pop()
        q.append((received, offset))
        while q[0][0] < received - self.window:
            q.popleft()
        stamp = device_time + q[0][1]
        self.latency = received - stamp
        return stamp
