"""RateWatch (tdct_ros.rate_watch) on a clock the test turns: slow is WARN, back is fine."""

from __future__ import annotations

import pytest

from tdct_ros.rate_watch import RateWatch


class Clock:
    t = 0.0

    def __call__(self) -> float:
        return self.t


def feed(w: RateWatch, clock: Clock, rate: float, seconds: float) -> None:
    for _ in range(round(rate * seconds)):
        clock.t += 1.0 / rate
        w.tick()


def test_a_slow_stream_is_named_and_recovers():
    clock = Clock()
    w = RateWatch("shape/measured frames", 20.0, 1.0, clock=clock)
    assert w.problem() == ""  # not judged before a full window
    feed(w, clock, 50.0, 2.0)
    assert w.problem() == "" and w.rate() == pytest.approx(50.0, abs=1.0)
    feed(w, clock, 14.0, 2.0)
    assert w.problem() == "shape/measured frames at 14.0 Hz, below 20 Hz"
    feed(w, clock, 50.0, 1.1)
    assert w.problem() == ""


def test_a_silent_stream_is_slow_and_a_gated_one_only_while_expected():
    clock = Clock()
    w = RateWatch("predictions", 20.0, 1.0, clock=clock)
    clock.t = 5.0
    assert "at 0.0 Hz" in w.problem()
    w.expect(False)  # e.g. no input arrives: no output is owed
    assert w.problem() == ""
    w.expect(True)
    clock.t += 0.5
    assert w.problem() == ""  # a full window after it became expected
    clock.t += 0.6
    assert "below 20 Hz" in w.problem()


def test_the_window_covers_two_events_and_bad_settings_are_named():
    assert RateWatch("x", 0.5, 1.0).window == 4.0
    assert RateWatch("x", 0.0).problem() == ""
    with pytest.raises(ValueError, match="x: min_rate must be >= 0"):
        RateWatch("x", -1.0)
