"""RetryNotice with a fake clock: the first failure is said at once, the same one again only
after 30 s, then at doubling intervals; a new reason at once; a success once."""

from __future__ import annotations

from tdct_ros.retry_notice import RetryNotice


def test_first_at_once_then_rarely_and_success_once():
    now = [0.0]
    notice = RetryNotice(first=30.0, cap=120.0, clock=lambda: now[0])
    said = []
    for _ in range(1000):  # an attempt every 0.5 s for 500 s
        if (line := notice.failed("can0: no such interface: ip link set can0 up", 5.0)):
            said.append((now[0], line))
        now[0] += 0.5
    times = [t for t, _ in said]
    assert times[:4] == [0.0, 30.0, 90.0, 210.0]  # then every 120 s (the cap)
    assert all(b - a == 120.0 for a, b in zip(times[3:], times[4:], strict=False))
    assert said[0][1].startswith("can0: no such interface") and "retrying every 5 s" in said[0][1]
    assert said[1][1].startswith("still failing after 61 attempts in 30 s")
    assert notice.failed("node 1 does not answer", 5.0).startswith("node 1 does not answer")
    assert notice.succeeded() == "connected after 1001 failed attempt(s)"
    assert notice.succeeded() is None
