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
import math
import threading
import time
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

__all__ = ["ThreadServedGroup", "received_monotonic"]


class ThreadServedGroup(CallbackGroup):
    """A callback group whose entities one worker thread serves with :meth:`spin_once`.

    Create them with :meth:`subscribe` / :meth:`serve`; call :meth:`spin_once` from exactly
    one thread; :meth:`wake` makes a waiting :meth:`spin_once` return (shutdown); :meth:`destroy`
    after that thread has ended.
    """

    def __init__(self, context: Context, *, event_period: float = 0.5,
                 max_batch: int = 64, min_wake_interval: float = 0.0) -> None:
        """``max_batch``: see below. ``event_period``: the subscriptions' QoS events (incompatible QoS, messages
        lost: status changes a person reads) are looked at this often, not on every wake:
        adding 2 event handlers per subscription to each wait cost the recorder (18
        topics) more than taking its 600 messages/s (py-spy --gil). 0: on every wake.
        ``min_wake_interval`` (s): a blocking :meth:`spin_once` waits until this long after
        the previous one began and then takes everything that arrived meanwhile in one
        wait-set round, for inputs whose reader can wait that long (a wake per message of
        several unsynchronised 50 Hz streams was most of such a thread's CPU); 0 = on every
        message. The subscriptions' queues must hold what comes in that time."""
        super().__init__()
        self.min_wake_interval = min_wake_interval
        self._last_wake = -math.inf
        self._woken = threading.Event()  # wake(): the interval's wait ends at once
        # messages taken per subscription per wake: a burst costs one wait-set round; 1 for a
        # worker that must act on each message before the next (the model's stream)
        self.max_batch = max(1, int(max_batch))
        # told of each answered request: (seconds from its receipt to the answer, requests
        # still queued behind it); e.g. tdct_ros.service_stats.ServiceStats.record
        self.on_answered: Callable[[float, int], None] | None = None
        self._event_period = event_period
        self._events_due = 0.0
        self._context = context
        self._subs: list[Subscription] = []
        self._services: list[Service] = []
        self._guard = _rclpy.GuardCondition(context.handle)
        self._wait_set = None
        self._lock = threading.Lock()

    @property
    def min_wake_interval(self) -> float:
        """See the constructor; set from the worker thread between :meth:`spin_once` calls (a
        node whose inputs may wait while it is idle and not once it acts, the tip controller)."""
        return self._min_wake_interval

    @min_wake_interval.setter
    def min_wake_interval(self, seconds: float) -> None:
        self._min_wake_interval = max(0.0, float(seconds))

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
                  event_callbacks: SubscriptionEventCallbacks | None = None,
                  raw: bool = False) -> Subscription:
        """Create a subscription on ``node`` served by this group's worker thread (``raw``:
        the callback gets the serialized bytes)."""
        sub = node.create_subscription(msg_type, topic, callback, qos, callback_group=self,
                                       event_callbacks=event_callbacks, raw=raw)
        with self._lock:
            self._subs.append(sub)
            self._wait_set = None  # sized for the subscriptions: rebuilt on next spin_once
        return sub

    def serve(self, node: Node, srv_type: type, name: str,
              callback: Callable[[object, object], object],
              qos: QoSProfile | None = None) -> Service:
        """Create a service on ``node`` answered by this group's worker thread (``qos``:
        None = rclpy's default service QoS)."""
        extra = {} if qos is None else {"qos_profile": qos}
        srv = node.create_service(srv_type, name, callback, callback_group=self, **extra)
        with self._lock:
            self._services.append(srv)
            self._wait_set = None
        return srv

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` for messages and requests, run the callback of each one
        taken (in this thread; a service's response is sent here too) and return how many
        were taken (0 on timeout or :meth:`wake`).

        Every item taken is handled even if another one fails; the first error is raised
        after all of them, and a request whose callback failed is answered with the failure.
        """
        if self._min_wake_interval and timeout_sec > 0:  # (a poll, timeout 0, never waits)
            self._woken.wait(max(0.0, self._last_wake + self._min_wake_interval
                                 - time.monotonic()))
            self._woken.clear()  # (a wake() since is still seen: the guard condition holds it)
            self._last_wake = time.monotonic()
        errors = _Errors()
        events, taken, requests = self._take(timeout_sec, errors)
        taken_at = time.time()  # (system clock, as the middleware's receipt stamps)
        for handler, data in events:
            with errors:
                _run_to_end(handler.execute(data))
        for callback, args in taken:
            with errors:
                callback(*args)
        for i, (srv, request, header) in enumerate(requests):
            try:
                response = srv.callback(request, srv.srv_type.Response())
            except Exception as exc:
                errors.add(exc)
                response = _failure(srv.srv_type.Response(), exc)
            with errors, contextlib.suppress(InvalidHandle):  # destroyed: nobody to answer
                srv.send_response(response, header)
            if self.on_answered is not None:
                with errors:
                    self.on_answered(_latency(header, taken_at), len(requests) - 1 - i)
        errors.raise_first()
        return len(taken) + len(requests)

    def _take(self, timeout_sec: float, errors: _Errors) -> tuple[list, list, list]:
        """Wait, then take what is ready: (event handler, data), (callback, args) and
        (service, request, header) lists."""
        with self._lock:
            subs = list(self._subs)
            services = list(self._services)
            handlers = [h for sub in subs for h in sub.event_handlers]
            if self._wait_set is None:
                n_events = sum(h.get_num_entities().num_events for h in handlers)
                self._wait_set = _rclpy.WaitSet(len(subs), 1, 0, 0, len(services), n_events,
                                                self._context.handle)
            wait_set = self._wait_set
        now = time.monotonic()
        if now >= self._events_due:  # (a pending event then ends the wait at once)
            self._events_due = now + self._event_period
        else:
            handlers = []
        with contextlib.ExitStack() as held:  # keep the handles alive while waited on
            held.enter_context(self._context.handle)
            subs = _hold(held, subs, lambda e: e.handle)
            handlers = _hold(held, handlers, lambda e: e)
            services = _hold(held, services, lambda e: e.handle)
            wait_set.clear_entities()
            for sub in subs:
                wait_set.add_subscription(sub.handle)
            for srv in services:
                wait_set.add_service(srv.handle)
            for handler in handlers:
                handler.add_to_wait_set(wait_set)
            wait_set.add_guard_condition(self._guard)
            wait_set.wait(int(timeout_sec * 1e9))
            ready = set(wait_set.get_ready_entities("subscription"))
            taken = []
            for sub in (s for s in subs if s.handle.pointer in ready):
                only = sub._callback_type is Subscription.CallbackType.MessageOnly
                # every message already queued, not one per wake: a burst (or a fast topic)
                # costs one wait-set round, not one each (in arrival order per topic)
                for _ in range(self.max_batch):
                    with errors:
                        msg_info = sub.handle.take_message(sub.msg_type, sub.raw)
                    if msg_info is None:
                        break
                    # (the arguments rclpy's executor passes)
                    taken.append((sub.callback, (msg_info[0],) if only else msg_info))
            events = []
            for handler in handlers:
                with errors:
                    if handler.is_ready(wait_set):
                        events.append((handler, handler.take_data()))
            ready = set(wait_set.get_ready_entities("service"))
            requests = []
            for srv in (s for s in services if s.handle.pointer in ready):
                for _ in range(self.max_batch):  # every request queued: the queue is seen
                    request = header = None
                    with errors:
                        request, header = srv.handle.service_take_request(srv.srv_type.Request)
                    if header is None:
                        break
                    requests.append((srv, request, header))
        return events, taken, requests

    def wake(self) -> None:
        """Make a :meth:`spin_once` in progress return now."""
        self._woken.set()
        with contextlib.suppress(Exception):
            self._guard.trigger_guard_condition()

    def destroy(self) -> None:
        """Release the wait set and guard condition (after the worker thread has ended)."""
        with self._lock:
            if self._wait_set is not None:
                self._wait_set.destroy_when_not_in_use()
                self._wait_set = None
        self._guard.destroy_when_not_in_use()


def _hold(held: contextlib.ExitStack, entities: list, handle) -> list:
    """The entities whose handle could be held for the wait (destroyed ones are skipped)."""
    live = []
    for entity in entities:
        try:
            held.enter_context(handle(entity))
        except InvalidHandle:
            continue
        live.append(entity)
    return live


def received_monotonic(msg_info) -> float:
    """When the middleware received a message, on the monotonic clock: its receipt stamp
    (``msg_info['received_timestamp']``, system clock ns, as rclpy's take passes it to a
    two-argument callback) carried over by the two clocks' offset now, never later than now;
    no stamp: now. For a worker that takes its messages in batches and must still judge their
    age by when they came."""
    received = msg_info.get("received_timestamp", 0) if isinstance(msg_info, dict) else 0
    return time.monotonic() - (_seconds_since(received) if received else 0.0)


def _latency(header, taken_at: float) -> float:
    """Seconds from the middleware's receipt of a request (system clock, ns) to now; without
    a receipt stamp, from when this group took it (the wait behind the requests of its batch
    still counts), rather than NaN, which the service figures would read as no request."""
    received = getattr(header, "received_timestamp", 0) or getattr(header, "source_timestamp",
                                                                    0)
    return _seconds_since(received) if received else max(0.0, time.time() - taken_at)


def _seconds_since(stamp_ns: int) -> float:
    """Seconds from a middleware stamp (system clock, ns) to now, never negative."""
    return max(0.0, time.time() - stamp_ns * 1e-9)


class _Errors:
    """Context manager that keeps the first exception of a block and carries on."""

    def __init__(self) -> None:
        self.first: BaseException | None = None

    def add(self, exc: BaseException) -> None:
        if self.first is None:
            self.first = exc

    def __enter__(self) -> _Errors:
        return self

    def __exit__(self, _t, exc, _tb) -> bool:
        if isinstance(exc, Exception):
            self.add(exc)
            return True
        return False

    def raise_first(self) -> None:
        if self.first is not None:
            raise self.first


def _failure(response, exc: Exception):
    """The response a failed callback sends: ``success = False`` and the error as the
    message where the type has them (every tdct service does), else the default response."""
    if hasattr(response, "success"):
        response.success = False
    if hasattr(response, "message"):
        response.message = f"internal error: {exc!r}"
    return response


def _run_to_end(coroutine) -> None:
    """Run an event handler's ``execute`` coroutine. Its callback is called synchronously
    (a coroutine callback would be cut off at its first await: none is used here)."""
    try:
        coroutine.send(None)
    except StopIteration:
        return
    coroutine.close()


class InputThread:
    """A :class:`ThreadServedGroup` with a thread of its own that takes its messages and
    runs their callbacks, for a node's high-rate inputs: rclpy's executor cost ~0.5 ms of
    Python per callback here (its wait set holds every timer, service and parameter service
    of the node), this ~0.05-0.1 ms. Callbacks run in this thread: they must be
    thread-safe against the executor's (locks, or values replaced whole).

    ``start()`` after creating the subscriptions (more may follow); ``stop()`` ends the
    thread and releases the group (from ``destroy_node``).
    """

    def __init__(self, node: Node, name: str, *, error_label: str = "input failed",
                 min_wake_interval: float = 0.0) -> None:
        """A callback's error goes to the node's log as ``<error_label>: <error>`` (at most
        every 2 s) and the thread goes on. ``min_wake_interval``: the group's
        (:class:`ThreadServedGroup`)."""
        self.group = ThreadServedGroup(node.context, min_wake_interval=min_wake_interval)
        self._node = node
        self._stopping = threading.Event()
        self._error_label = error_label
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def subscribe(self, *args, **kwargs) -> Subscription:
        """:meth:`ThreadServedGroup.subscribe` on this thread's group."""
        sub = self.group.subscribe(self._node, *args, **kwargs)
        self.group.wake()
        return sub

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                self.group.spin_once(0.5)
            except Exception as exc:  # a callback's error must not end the inputs
                if self._stopping.is_set() or not self._node.context.ok():
                    return
                self._node.get_logger().error(f"{self._error_label}: {exc!r}",
                                              throttle_duration_sec=2.0)

    def stop(self, timeout: float = 5.0) -> None:
        self._stopping.set()
        self.group.wake()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        if not self._thread.is_alive():
            self.group.destroy()
