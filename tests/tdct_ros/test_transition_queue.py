"""TransitionQueue: every lifecycle transition handed to a device's thread is answered."""

from __future__ import annotations

import threading

import pytest

pytest.importorskip("rclpy")

from tdct_ros.managed_driver import TransitionQueue  # noqa: E402


def test_each_request_wakes_the_thread_and_is_answered_in_order():
    woken = threading.Event()
    q = TransitionQueue("axis", woken.set)
    seen = []
    first, second = q.request("configure"), q.request("activate")
    assert woken.is_set() and not first.done()
    served = q.serve({"configure": lambda: (seen.append("c"), (True, "opened"))[1],
                      "activate": lambda: (seen.append("a"), (True, "enabled"))[1]})
    assert served == 2 and seen == ["c", "a"]
    assert first.result(0) == (True, "opened") and second.result(0) == (True, "enabled")
    assert q.serve({}) == 0


def test_a_failing_or_unknown_transition_is_a_failure_with_the_reason():
    q = TransitionQueue("fbgs", lambda: None)

    def broken():
        raise OSError("port vanished")

    bad, unknown = q.request("configure"), q.request("shutdown")
    q.serve({"configure": broken})
    ok, why = bad.result(0)
    assert not ok and why.startswith("fbgs: configure failed: ") and "port vanished" in why
    ok, why = unknown.result(0)
    assert not ok and "shutdown failed" in why


def test_what_is_left_at_shutdown_is_refused_with_the_reason():
    q = TransitionQueue("tendon_1", lambda: None)
    pending = [q.request("activate"), q.request("cleanup")]
    q.refuse_all("driver shutting down")
    assert [f.result(0) for f in pending] == [(False, "tendon_1: driver shutting down")] * 2


def test_a_request_after_the_thread_ended_is_refused_at_once():
    """Nobody serves the queue any more: a transition asked then (an autostart configure in
    flight while the node is destroyed) is refused with the reason, not left to time out."""
    woken = []
    q = TransitionQueue("force_1", lambda: woken.append(1))
    q.refuse_all("node shutting down")
    late = q.request("configure")
    assert late.done() and late.result(0) == (False, "force_1: node shutting down")
    assert not woken
