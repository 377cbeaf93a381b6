"""Subscriptions and services that a node's own worker thread serves, outside the executor.

Why: rclpy's Python executor rebuilds a wait set over every entity of the node (services,
parameter services, timers, QoS event handlers) and wraps each callback in a Task for
every message. At 500 Hz actuation that costs more CPU than the model solve itself
(py-spy on ``bench/bench_ros.py``: about 1 ms of executor per input on the CI machine),
and handing each input from the executor thread to a solver thread adds a GIL hand-off.
A :class:`ThreadServedGroup` keeps its subscriptions out of the executor (it is a callback
group that never lets the executor take them) and lets the worker wait on a small wait set
of just those subscriptions, take the messages and run their callbacks in its own thread.
The subscriptions' QoS event handlers (incompatible-QoS warnings) are served by the worker
too: left in the executor, Fast DDS wakes its wait set on every message of their
subscription, and the executor spun a core rebuilding wait sets (measured: 10 predictions/s
instead of 420).

Services work the same way (take the request, run the callback, send the response in the
worker): a forward solve answered that way skips the executor on the server side of the
round trip.

This mirrors what ``rclpy.wait_for_message`` does with rclpy's implementation module (a
wait set on one subscription); rclpy offers no public wait-set class in Jazzy, and its
``EventsExecutor`` (rclpy.experimental) spins a core at 100% while idle in these wheels.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.service import Service
from rclpy.subscription import Subscription

__all__ = ["ThreadServedGroup"]


class ThreadServedGroup(CallbackGroup):
    """A callback group whose entities one worker thread serves with :meth:`spin_once`.

    Create them with :meth:`subscribe` / :meth:`serve`; call :meth:`spin_once` from exactly
    one thread; :meth:`wake` makes a waiting :meth:`spin_once` return (shutdown); :meth:`destroy`
    after that thread has ended.
    """

    def __init__(self, context: Context) -> None:
        super().__init__()
        self._context = context
        self._subs: list[Subscription] = []
        self._services: list[Service] = []
        self._guard = _rclpy.GuardCondition(context.handle)
        self._wait_set = None
        self._lock = threading.Lock()

    # -- the executor's view: nothing here is the executor's to run ------------------------
    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass

    # -- the worker's side -----------------------------------------------------------------
    def subscribe(self, node: Node, msg_type: type, topic: str,
                  callback: Callable[[object], None], qos: QoSProfile | int, *,
                  event_callbacks: SubscriptionEventCallbacks | None = None) -> Subscription:
        """Create a subscription on ``node`` served by this group's worker thread."""
        sub = node.create_subscription(msg_type, topic, callback, qos, callback_group=self,
                                       event_callbacks=event_callbacks)
        with self._lock:
            self._subs.append(sub)
            self._wait_set = None  # sized for the subscriptions: rebuilt on next spin_once
        return sub

    def serve(self, node: Node, srv_type: type, name: str,
              callback: Callable[[object, object], object]) -> Service:
        """Create a service on ``node`` answered by this group's worker thread."""
        srv = node.create_service(srv_type, name, callback, callback_group=self)
        with self._lock:
            self._services.append(srv)
            self._wait_set = None
        return srv

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` for messages and requests, run the callback of each one
        taken (in this thread; a service's response is sent here too) and return how many
        were taken (0 on timeout or :meth:`wake`)."""
        with self._lock:
            subs = list(self._subs)
            services = list(self._services)
            handlers = [h for sub in subs for h in sub.event_handlers]
            if self._wait_set is None:
                events = sum(h.get_num_entities().num_events for h in handlers)
                self._wait_set = _rclpy.WaitSet(len(subs), 1, 0, 0, len(services), events,
                                                self._context.handle)
            wait_set = self._wait_set
        with contextlib.ExitStack() as held:  # keep the handles alive while waited on
            held.enter_context(self._context.handle)
            live, live_handlers = [], []
            for sub in subs:
                try:
                    held.enter_context(sub.handle)
                    live.append(sub)
                except InvalidHandle:  # destroyed meanwhile: skip it
                    continue
            for handler in handlers:
                try:
                    held.enter_context(handler)
                    live_handlers.append(handler)
                except InvalidHandle:
                    continue
            live_services = []
            for srv in services:
                try:
                    held.enter_context(srv.handle)
                    live_services.append(srv)
                except InvalidHandle:
                    continue
            wait_set.clear_entities()
            for sub in live:
                wait_set.add_subscription(sub.handle)
            for srv in live_services:
                wait_set.add_service(srv.handle)
            for handler in live_handlers:
                handler.add_to_wait_set(wait_set)
            wait_set.add_guard_condition(self._guard)
            wait_set.wait(int(timeout_sec * 1e9))
            ready = set(wait_set.get_ready_entities("subscription"))
            taken = []
            for sub in live:
                if sub.handle.pointer in ready:
                    msg_info = sub.handle.take_message(sub.msg_type, sub.raw)
                    if msg_info is not None:
                        taken.append((sub.callback, msg_info[0]))
            events = [(h, h.take_data()) for h in live_handlers if h.is_ready(wait_set)]
            ready = set(wait_set.get_ready_entities("service"))
            requests = []
            for srv in live_services:
                if srv.handle.pointer in ready:
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                    if header is not None:
                        requests.append((srv, request, header))
        for handler, data in events:
            _run_to_end(handler.execute(data))
        for callback, msg in taken:
            callback(msg)
        for srv, request, header in requests:
            response = srv.callback(request, srv.srv_type.Response())
            with contextlib.suppress(InvalidHandle):  # destroyed meanwhile: nobody to answer
                srv.send_response(response, header)
        return len(taken) + len(requests)

    def wake(self) -> None:
        """Make a :meth:`spin_once` in progress return now."""
        with contextlib.suppress(Exception):
            self._guard.trigger_guard_condition()

    def destroy(self) -> None:
        """Release the wait set and guard condition (after the worker thread has ended)."""
        with self._lock:
            if self._wait_set is not None:
                self._wait_set.destroy_when_not_in_use()
                self._wait_set = None
        self._guard.destroy_when_not_in_use()


def _run_to_end(coroutine) -> None:
    """Run an event handler's ``execute`` coroutine (a plain callback inside: one step)."""
    try:
        coroutine.send(None)
    except StopIteration:
        return
    coroutine.close()
