"""The /diagnostics helper every node uses: the first status goes out on the first executor
turn, a change of level at once and the current status to a subscriber that matches later,
not a period later (each wait was ~1 s of the suite's start-up), at a bounded rate when the
level flaps. Truth: the messages' own stamps against a period far longer than the test."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.node import Node  # noqa: E402

from tdct_ros.diagnostics import OK, WARN, DiagnosticsUpdater  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402

PERIOD = 120.0  # no periodic publish can happen within the test


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _mine(msgs) -> list:
    return [m for m in msgs if m.status and m.status[0].name == "test/probe"]


def test_first_status_and_level_changes_go_out_at_once(ros_context):
    watcher = Node("_diag_watcher", context=ros_context)
    diags = Collector()
    watcher.create_subscription(DiagnosticArray, "/diagnostics", diags, 100)
    probe = Node("diag_probe", context=ros_context)
    created = probe.get_clock().now().nanoseconds * 1e-9
    diag = DiagnosticsUpdater(probe, "test/probe", period=PERIOD)
    diag.update(OK, "up")
    try:
        with Spinner(ros_context, watcher, probe):
            first = _mine(diags.wait_for(lambda m: len(_mine(m)) >= 1, timeout=60))[0]
            assert first.status[0].message == "up"
            assert _stamp(first) - created < PERIOD / 2

            diag.update(WARN, "degraded")  # the level changes: at once
            msgs = _mine(diags.wait_for(
                lambda m: any(x.status[0].message.startswith("degraded") for x in _mine(m)),
                timeout=60))
    finally:
        probe.destroy_node()
        watcher.destroy_node()
    texts = [m.status[0].message for m in msgs]
    assert texts[0] == "up"
    last = msgs[-1]
    assert last.status[0].level == WARN
    assert _stamp(last) - created < PERIOD / 2
    # the first, the change, and at most one repeat of the first for the watcher's match
    # (processed on the same executor turn as the first publish: it may have been before)
    assert texts[-1].startswith("degraded") and texts[:-1] in (["up"], ["up", "up"]), texts


def test_a_subscriber_that_matches_later_hears_the_current_status_at_once(ros_context):
    probe = Node("diag_probe3", context=ros_context)
    early = Node("_diag_early", context=ros_context)
    seen_early = Collector()
    early.create_subscription(DiagnosticArray, "/diagnostics", seen_early, 100)
    diag = DiagnosticsUpdater(probe, "test/probe", period=PERIOD)
    diag.update(OK, "up")
    late = Node("_diag_late", context=ros_context)
    seen_late = Collector()
    try:
        with Spinner(ros_context, early, probe, late) as spinner:
            seen_early.wait_for(lambda m: len(_mine(m)) >= 1, timeout=60)  # published once
            subscribed = probe.get_clock().now().nanoseconds * 1e-9
            late.create_subscription(DiagnosticArray, "/diagnostics", seen_late, 100)
            spinner.executor.wake()  # (the new subscription joins the executor's wait set)
            msgs = _mine(seen_late.wait_for(lambda m: len(_mine(m)) >= 1, timeout=60))
    finally:
        for n in (probe, early, late):
            n.destroy_node()
    assert msgs[0].status[0].message == "up"
    # sent for the new subscriber (after it existed), not the next period's (120 s away)
    assert subscribed <= _stamp(msgs[0]) < subscribed + PERIOD / 2


def test_a_status_flapping_at_a_stream_rate_is_published_at_a_bounded_rate(ros_context):
    watcher = Node("_diag_watcher2", context=ros_context)
    diags = Collector()
    watcher.create_subscription(DiagnosticArray, "/diagnostics", diags, 1000)
    probe = Node("diag_probe2", context=ros_context)
    diag = DiagnosticsUpdater(probe, "test/probe", period=PERIOD)
    diag.update(OK, "up")
    try:
        with Spinner(ros_context, watcher, probe):
            diags.wait_for(lambda m: len(_mine(m)) >= 1, timeout=60)
            t0 = time.monotonic()
            for k in range(400):  # OK/WARN flapping at a stream's rate (~1 kHz or less)
                diag.update(WARN if k % 2 else OK, "flap")
                time.sleep(0.001)  # (pacing, not waiting for anything)
            elapsed = time.monotonic() - t0
            diag.update(OK, "done")
            diag.publish_soon()  # (a publish asked for is never held back)
            msgs = _mine(diags.wait_for(
                lambda m: any(x.status[0].message == "done" for x in _mine(m)), timeout=60))
    finally:
        probe.destroy_node()
        watcher.destroy_node()
    # at most one publish per MIN_CHANGE_INTERVAL (0.05 s) of flapping, plus the first and
    # "done" (unthrottled: one per executor turn, ~400)
    assert len(msgs) <= elapsed / 0.05 + 3, (len(msgs), elapsed)
