"""A small /diagnostics publisher shared by every tdct node.

Each node keeps one status (level, message, key values) current and this helper publishes it
on ``/diagnostics`` at a fixed period, as diagnostic_aggregator expects, and at once on the
node's first executor turn, whenever the level changes (a node that comes up or recovers
says so without waiting up to a period: each such wait was ~1 s of the suite's start-up) and
when a new subscriber matches (it hears the current status at once, not a period later).
On top of the status a node can hold *conditions* (a problem with a key, e.g. an input it
cannot read: WARN until cleared) and *rate watches* (:class:`~tdct_ros.rate_watch.RateWatch`:
WARN while a stream is below its minimum); the published level is the worst of them, the
message names each. A publish that comes late (the node itself stalled: descheduled, stopped,
blocked) says so for one period: the node cannot report while stalled, but it reports that it
was.
"""

from __future__ import annotations

import contextlib
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.node import Node

from .conversions import diagnostic_status
from .rate_watch import RateWatch

__all__ = ["ERROR", "OK", "STALE", "WARN", "DiagnosticsUpdater", "RateWatch"]

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE
# a publish this many periods after the last one reports a stall
STALL_PERIODS = 2.5
# a level change is published at once unless the last publish is more recent than this
# (a status flapping at a stream's rate stays at a bounded rate; the period catches up)
MIN_CHANGE_INTERVAL = 0.05


class DiagnosticsUpdater:
    """Publishes the node's current status on /diagnostics every ``period`` seconds."""

    def __init__(self, node: Node, name: str, hardware_id: str = "", period: float = 1.0,
                 callback_group=None) -> None:
        self._node = node
        self._name = name
        self._hardware_id = hardware_id
        self._lock = threading.Lock()
        self._level = STALE
        self._message = "starting"
        self._values: dict[str, object] = {}
        self._conditions: dict[str, tuple[bytes, str]] = {}
        self._watches: list[RateWatch] = []
        self._period = period
        self._last_publish: float | None = None
        # a subscriber that matches (a monitor, or a node, started later than this one) gets
        # the current status at once: one published before the match was not for it (volatile),
        # and the next period is up to a second away (measured: 1 s of a node's first status
        # seen from outside, discovery still under way when it published)
        self._pub = node.create_publisher(
            DiagnosticArray, "/diagnostics", 10, callback_group=callback_group,
            event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        self._timer = node.create_timer(period, self.publish, callback_group=callback_group)
        # publish_soon(): another thread asks, the executor publishes (no publishing from
        # worker threads while the node may be shutting down)
        self._soon = node.create_guard_condition(self.publish, callback_group=callback_group)
        self._published_level: bytes | None = None
        # a change held back by MIN_CHANGE_INTERVAL goes out when the interval is over
        self._catch_up = node.create_timer(MIN_CHANGE_INTERVAL, self._publish_held,
                                           callback_group=callback_group)
        self._catch_up.cancel()
        self._soon.trigger()  # the first status on the first executor turn

    def publish_soon(self) -> None:
        """Publish now from the executor (a new problem must not wait for the period)."""
        with contextlib.suppress(Exception):  # destroyed at shutdown: nothing to report to
            self._soon.trigger()

    def update(self, level: bytes, message: str, **values: object) -> None:
        """Set the status; a level other than the one last published goes out at once."""
        with self._lock:
            self._level = level
            self._message = message
            self._values.update(values)
            changed = self._published_level is not None and level != self._published_level
            held = changed and self._published_recently()
        if held:
            self._publish_later()
        elif changed:
            self.publish_soon()

    def _on_matched(self, info: QoSPublisherMatchedInfo) -> None:
        if info.current_count_change <= 0:  # (a subscriber went away)
            return
        with self._lock:
            held = self._published_recently()
        if held:  # (many matched at once: one publish after the interval serves them all)
            self._publish_later()
        else:
            self.publish()

    def _published_recently(self) -> bool:
        """The last publish is less than MIN_CHANGE_INTERVAL ago (caller holds the lock)."""
        last = self._last_publish
        return last is not None and time.monotonic() - last < MIN_CHANGE_INTERVAL

    def _publish_later(self) -> None:
        """Publish once MIN_CHANGE_INTERVAL is over (the catch-up one-shot timer)."""
        with contextlib.suppress(Exception):  # (destroyed at shutdown)
            self._catch_up.reset()

    def _publish_held(self) -> None:
        self._catch_up.cancel()
        self.publish()

    def set_values(self, **values: object) -> None:
        """Update key values without changing the status."""
        with self._lock:
            self._values.update(values)

    def set_condition(self, key: str, level: bytes, message: str) -> None:
        """Hold a problem (``level`` > OK) under ``key`` until :meth:`clear_condition`; a new
        one is published at once."""
        with self._lock:
            new = self._conditions.get(key) != (level, message)
            self._conditions[key] = (level, message)
        if new:
            self.publish_soon()

    def clear_condition(self, key: str) -> bool:
        """Drop the condition ``key``; returns whether there was one."""
        with self._lock:
            had = self._conditions.pop(key, None) is not None
        if had:
            self.publish_soon()
        return had

    def watch_rate(self, what: str, min_rate: float, window: float = 1.0) -> RateWatch:
        """A rate watch judged at each publish (WARN while slow). ``tick()`` it per event."""
        watch = RateWatch(what, min_rate, window)
        with self._lock:
            self._watches.append(watch)
        return watch

    def _current(self, now: float) -> tuple[bytes, str]:
        """The worst of the status, the conditions, the watches and a stall; caller locks."""
        level, parts = self._level, [self._message]
        problems = list(self._conditions.values())
        problems += [(WARN, why) for why in (w.problem() for w in self._watches) if why]
        last = self._last_publish
        if last is not None and now - last > STALL_PERIODS * self._period:
            problems.append((WARN, f"stalled: {now - last:.1f} s since the last status "
                                   f"(period {self._period:g} s)"))
        for lvl, why in problems:
            level = max(level, lvl)
            parts.append(why)
        return level, "; ".join(p for p in parts if p)

    def publish(self) -> None:
        with self._lock:
            now = time.monotonic()
            # stamped as it is judged: a status computed before a stall carries a stamp from
            # before it, whenever it goes out (a reader orders the statuses by their stamps)
            stamp = self._node.get_clock().now().to_msg()
            level, message = self._current(now)
            self._last_publish = now
            self._published_level = self._level  # (the status's own: conditions say theirs)
            st = diagnostic_status(self._name, level, message, dict(self._values),
                                   self._hardware_id)
        msg = DiagnosticArray()
        msg.header.stamp = stamp
        msg.status = [st]
        self._pub.publish(msg)
