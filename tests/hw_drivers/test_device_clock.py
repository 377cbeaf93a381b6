"""DeviceClock: a device's timestamps on this host's clock, against latencies chosen here."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hw_drivers.device_clock import DeviceClock

OFFSET = 1234.5  # host clock minus device clock, s


def test_a_constant_latency_stamps_each_measurement_at_its_time_plus_that_latency() -> None:
    clock = DeviceClock()
    for k in range(20):
        measured = 0.02 * k
        stamp = clock.to_host(measured, measured + OFFSET + 0.003)
        assert stamp == pytest.approx(measured + OFFSET + 0.003, abs=1e-12)
    assert clock.latency == pytest.approx(0.0, abs=1e-12)


def test_a_frame_read_late_keeps_its_measurement_time() -> None:
    """The least latency seen sets the offset; a frame 0.4 s late is stamped when it was
    measured (plus that least latency), not when it came."""
    clock = DeviceClock()
    for k in range(10):
        clock.to_host(0.02 * k, 0.02 * k + OFFSET + 0.002)
    late = clock.to_host(0.2, 0.2 + OFFSET + 0.4)
    assert late == pytest.approx(0.2 + OFFSET + 0.002, abs=1e-12)
    assert clock.latency == pytest.approx(0.398, abs=1e-12)


def test_the_first_frames_all_late_are_stamped_at_receipt_until_a_faster_one_comes() -> None:
    clock = DeviceClock()
    assert clock.to_host(0.0, OFFSET + 0.3) == pytest.approx(OFFSET + 0.3)  # all it knows
    assert clock.to_host(0.02, OFFSET + 0.02 + 0.001) == pytest.approx(OFFSET + 0.021)
    assert clock.to_host(0.04, OFFSET + 0.04 + 0.2) == pytest.approx(OFFSET + 0.041)


def test_the_offset_is_forgotten_after_the_window() -> None:
    """A fast frame long ago does not bias the stamps for ever (clock drift)."""
    clock = DeviceClock(window=1.0)
    clock.to_host(0.0, OFFSET + 0.001)
    for k in range(1, 200):  # 2 s at a slower but steady latency of 5 ms
        stamp = clock.to_host(0.01 * k, 0.01 * k + OFFSET + 0.005)
    assert stamp == pytest.approx(1.99 + OFFSET + 0.005, abs=1e-12)


def test_a_device_clock_set_back_starts_a_new_estimate() -> None:
    clock = DeviceClock()
    for k in range(5):
        clock.to_host(100.0 + 0.02 * k, 0.02 * k + OFFSET + 0.002)
    stamp = clock.to_host(40.0, 0.2 + OFFSET + 0.002)  # the device PC's clock stepped 60 s back
    assert clock.resets == 1
    assert stamp == pytest.approx(0.2 + OFFSET + 0.002)


def test_a_device_clock_set_forward_is_followed_at_once() -> None:
    clock = DeviceClock()
    for k in range(5):
        clock.to_host(0.02 * k, 0.02 * k + OFFSET + 0.002)
    stamp = clock.to_host(3600.2, 0.2 + OFFSET + 0.002)  # an hour forward: smaller offset
    assert stamp == pytest.approx(0.2 + OFFSET + 0.002)
    assert clock.resets == 0


@given(st.lists(st.tuples(st.floats(0.0, 0.05), st.floats(0.0, 1.0)), min_size=1, max_size=60))
def test_a_stamp_is_never_after_its_receipt_nor_before_its_measurement(steps) -> None:
    """Whatever the latencies: stamp in [measured, received] on the host clock."""
    clock = DeviceClock(window=0.5)
    t = 0.0
    for gap, latency in steps:
        t += gap
        stamp = clock.to_host(t, t + OFFSET + latency)
        assert t + OFFSET - 1e-9 <= stamp <= t + OFFSET + latency + 1e-9


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -1.0])
def test_a_window_that_is_not_a_positive_time_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="window"):
        DeviceClock(bad)


def test_a_time_that_is_not_finite_is_refused() -> None:
    with pytest.raises(ValueError, match="finite"):
        DeviceClock().to_host(math.nan, 1.0)
