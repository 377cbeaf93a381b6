"""The reconnect loop the streaming drivers share: delays double up to the max, a close
stops the waiting, the last error is raised."""

from __future__ import annotations

import threading

import pytest

from hw_drivers.backoff import check_backoff, retry_with_backoff
from hw_drivers.errors import ConfigError, DeviceDisconnected, DriverTimeout


class _Closing(threading.Event):
    """A closing event that records the waits asked of it instead of sleeping."""

    def __init__(self, close_after: int | None = None) -> None:
        super().__init__()
        self.waits: list[float] = []
        self._close_after = close_after

    def wait(self, timeout: float | None = None) -> bool:
        self.waits.append(timeout)
        if self._close_after is not None and len(self.waits) >= self._close_after:
            self.set()
        return self.is_set()


def _failing(n: int, errors=(DeviceDisconnected, DriverTimeout)):
    calls = []

    def attempt() -> None:
        calls.append(len(calls))
        if len(calls) <= n:
            raise errors[len(calls) % len(errors)](f"try {len(calls)}")

    return attempt, calls


def test_delays_double_up_to_the_max_and_success_returns():
    attempt, calls = _failing(4)
    closing = _Closing()
    dropped = []
    retry_with_backoff(attempt, (0.1, 0.5), attempts=6, closing=closing,
                       after_failure=lambda: dropped.append(1))
    assert len(calls) == 5
    assert closing.waits == pytest.approx([0.1, 0.2, 0.4, 0.5])
    assert len(dropped) == 4


def test_the_last_error_is_raised_after_the_last_attempt_without_a_wait():
    attempt, calls = _failing(10)
    closing = _Closing()
    with pytest.raises((DeviceDisconnected, DriverTimeout), match="try 3"):
        retry_with_backoff(attempt, (0.05, 1.0), attempts=3, closing=closing)
    assert len(calls) == 3
    assert closing.waits == pytest.approx([0.05, 0.1])


def test_a_close_stops_the_retries():
    attempt, calls = _failing(10)
    closing = _Closing(close_after=1)
    with pytest.raises(DriverTimeout, match="try 1"):
        retry_with_backoff(attempt, (0.05, 1.0), attempts=5, closing=closing)
    assert len(calls) == 1


def test_other_errors_are_not_retried():
    def attempt() -> None:
        raise ValueError("a bug, not a lost link")

    with pytest.raises(ValueError):
        retry_with_backoff(attempt, (0.05, 1.0), attempts=5, closing=_Closing())


@pytest.mark.parametrize("bad", [(0.0, 1.0), (2.0, 1.0), (0.1,), "fast", (0.1, None)])
def test_check_backoff_refuses(bad):
    with pytest.raises(ConfigError, match="reconnect_backoff"):
        check_backoff(bad)
    assert check_backoff([0.1, 2]) == (0.1, 2.0)
