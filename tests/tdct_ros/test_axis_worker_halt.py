"""AxisWorker under the halt latch, with a fake axis and fake diagnostics (no DDS): a halt
stops the axis from the worker thread without waiting out the period, no control step runs
while halted, a move handed over meanwhile is failed with ``halted``, enable is refused; a
release clears HALTED and control resumes."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("rclpy")

from hw_drivers.halt import REASON, HaltLatch  # noqa: E402
from hw_drivers.interfaces import AxisState  # noqa: E402
from tdct_ros.axis_worker import AxisWorker  # noqa: E402
from tdct_ros.diagnostics import ERROR, OK, WARN  # noqa: E402
from tdct_ros.node_support import Backoff  # noqa: E402


class FakeAxis:
    connected = True

    def __init__(self) -> None:
        self.stopped = threading.Event()
        self.stops = 0

    def connect(self) -> None: ...
    def enable(self) -> None: ...
    def close(self) -> None: ...

    def stop(self) -> None:
        self.stops += 1
        self.stopped.set()

    def read_state(self) -> AxisState:
        import time  # noqa: PLC0415

        return AxisState(position=0.0, velocity=0.0, moving=False, fault=False,
                         stamp=time.monotonic())


class FakeDiag:
    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.level, self.message = OK, ""

    def update(self, level, message, **_values) -> None:
        with self.cond:
            self.level, self.message = level, message
            self.cond.notify_all()

    def publish_soon(self) -> None: ...

    def wait(self, predicate, timeout: float = 10.0) -> bool:
        with self.cond:
            return self.cond.wait_for(predicate, timeout)


class FakeLog:
    def info(self, *_a, **_k) -> None: ...
    def warning(self, *_a, **_k) -> None: ...
    def error(self, *_a, **_k) -> None: ...


def _worker(period: float, latch: HaltLatch, axis: FakeAxis, diag: FakeDiag, control,
            on_failure) -> AxisWorker:
    return AxisWorker(axis=axis, name="t1", diag=diag, logger=FakeLog(), period=period,
                      state_timeout=120.0, backoff=Backoff(0.1, 1.0), control=control,
                      on_failure=on_failure, halt=latch)


def test_halt_stops_at_once():
    """A period of 60 s: the stop must come from the latch waking the worker."""
    latch, axis, diag = HaltLatch(), FakeAxis(), FakeDiag()
    ran = threading.Event()
    failures: list[str] = []
    worker = _worker(60.0, latch, axis, diag, lambda _a, _s: ran.set(), failures.append)
    worker.start()
    try:
        assert ran.wait(10.0)  # the first cycle ran control
        latch.set(True)
        assert axis.stopped.wait(10.0), "the halt did not stop the axis"
        assert diag.wait(lambda: diag.level == WARN and "HALTED" in diag.message)
        assert failures[-1] == REASON
    finally:
        worker.shutdown()


def test_no_control_no_enable_while_halted_and_release_rearms():
    latch, axis, diag = HaltLatch(), FakeAxis(), FakeDiag()
    cond = threading.Condition()
    counts = {"control": 0, "halted": 0}

    def count(key: str) -> None:
        with cond:
            counts[key] += 1
            cond.notify_all()

    def wait_count(key: str, n: int) -> bool:
        with cond:
            return cond.wait_for(lambda: counts[key] >= n, 10.0)

    worker = _worker(0.01, latch, axis, diag, lambda _a, _s: count("control"),
                     lambda reason: count("halted") if reason == REASON else None)
    worker.start()
    try:
        assert wait_count("control", 3)
        latch.set(True)
        assert axis.stopped.wait(10.0)
        with cond:
            before, seen = counts["control"], counts["halted"]
        assert wait_count("halted", seen + 20)  # 20 more halted cycles ...
        assert counts["control"] == before  # ... without one control step
        assert worker.request_enable().result(timeout=10.0) == (False, f"t1: {REASON}")
        latch.set(False)
        assert wait_count("control", before + 3), "control did not resume after the release"
        assert diag.wait(lambda: "HALTED" not in diag.message)
        assert axis.stops == 1
    finally:
        worker.shutdown()


def test_a_halted_axis_with_a_worse_problem_still_says_halted():
    """An ERROR condition (a force reading timed out, as under load) leads the status, and
    the HALTED warning is still in its message (the CI beside a second suite: tendon_3's
    status showed only its ERROR, so a user could not see the axis was halted)."""
    latch, axis, diag = HaltLatch(), FakeAxis(), FakeDiag()
    worker = _worker(0.01, latch, axis, diag, lambda _a, _s: None, lambda _r: None)
    worker.start()
    try:
        latch.set(True)
        assert axis.stopped.wait(10.0)
        worker.set_condition("force", ERROR, "no tension reading for 0.5 s")
        assert diag.wait(lambda: diag.level == ERROR and diag.message.startswith(
            "no tension reading") and "(also: HALTED" in diag.message), diag.message
        latch.set(False)
        assert diag.wait(lambda: diag.level == ERROR and "HALTED" not in diag.message)
    finally:
        worker.shutdown()
