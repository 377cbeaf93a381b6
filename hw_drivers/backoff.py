"""Reconnect with exponential backoff: one loop for every streaming device driver.

A driver whose link dropped reopens it with :func:`retry_with_backoff`: try, wait ``first``
s, try again, doubling the wait up to ``max`` s, at most ``attempts`` times; a ``close()``
meanwhile (the driver's ``closing`` event) ends the waiting at once. The FBGS client
(:mod:`hw_drivers.fbgs`) and the Go Direct driver (:mod:`hw_drivers.godirect_hid`) use it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

from hw_drivers.errors import ConfigError, DeviceDisconnected, DriverError, DriverTimeout

__all__ = ["check_backoff", "retry_with_backoff"]


def check_backoff(backoff: Sequence[float]) -> tuple[float, float]:
    """``(first, max)`` delays in s, ``0 < first <= max``.

    Raises:
        ConfigError: anything else (named ``reconnect_backoff``).
    """
    try:
        first, most = (float(x) for x in backoff)
    except (TypeError, ValueError):
        msg = f"reconnect_backoff must be (first, max), 0 < first <= max: {backoff}"
        raise ConfigError(msg) from None
    if not 0 < first <= most:
        msg = f"reconnect_backoff must be (first, max), 0 < first <= max: {backoff}"
        raise ConfigError(msg)
    return first, most


def retry_with_backoff(attempt: Callable[[], None], backoff: tuple[float, float], *,
                       attempts: int, closing: threading.Event,
                       after_failure: Callable[[], None] | None = None) -> None:
    """Call ``attempt()`` until it returns, at most ``attempts`` (>= 1) times, waiting
    ``backoff[0]`` s after the first failure and doubling up to ``backoff[1]`` s; a set
    ``closing`` stops the waiting. ``after_failure()`` tidies up after each failed attempt.

    Raises:
        DeviceDisconnected / DriverTimeout: the last attempt's error.
    """
    delay, max_delay = backoff
    last: DriverError | None = None
    for i in range(max(1, attempts)):
        try:
            attempt()
            return
        except (DeviceDisconnected, DriverTimeout) as exc:
            last = exc
            if after_failure is not None:
                after_failure()
        if i + 1 < attempts and closing.wait(delay):
            break
        delay = min(2 * delay, max_delay)
    assert last is not None
    raise last
