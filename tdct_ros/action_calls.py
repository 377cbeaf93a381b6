"""Action goals sent from a worker thread without losing their responses.

Why: rclpy's ``ActionClient`` (Jazzy) sends a goal, result or cancel request first and only
then registers its future (``_pending_goal_requests`` etc.), with no lock. When the request
is sent from a thread other than the executor's, a response the executor takes in between
is dropped ("Ignoring unexpected goal response") and the caller's future never completes
(ros2/rclpy#1123; the fix, ros2/rclpy#1308, is not in this build).
:class:`ActionCaller` closes that window: every request is sent *by the executor*, from a
guard condition's callback, so no response of this client can be taken between the send
and the registration. The guard condition lives in the client's callback group, a
mutually exclusive one by default, and rclpy takes an entity's data only once its group
admits it, so this holds under a multi-threaded executor too; with a reentrant group
(shared with other callbacks) it holds only under a single-threaded executor.

Use (``node`` spun by an executor on another thread; never call :meth:`ActionCaller.call`
from an executor callback: it blocks until the executor has run the send)::

    move = ActionCaller(node, MoveAxis, "insertion_driver/move")
    out = move.call(MoveAxis.Goal(position=0.05), accept_timeout=10.0, result_timeout=30.0,
                    stop=stop_event)
    if out.accepted and out.result is not None: ...   # else out.reason says why
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, NamedTuple

from rclpy.action import ActionClient
from rclpy.callback_groups import CallbackGroup, MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.task import Future

__all__ = ["ActionCaller", "ActionOutcome", "ExecutorCalls"]

# How often a wait for a result looks at the stop event [s] (the wait itself is on an event).
_STOP_POLL = 0.05


class ActionOutcome(NamedTuple):
    """What became of a goal: ``accepted`` and the action's ``result`` message, or
    ``result`` None and ``reason`` saying why ("rejected", a timeout, "stopped")."""

    accepted: bool
    result: Any
    reason: str


class ExecutorCalls:
    """Runs callables on the thread of the executor spinning ``node`` (through a guard
    condition in ``callback_group``), for the code whose thread-safety rests on it."""

    def __init__(self, node: Node, callback_group: CallbackGroup | None = None) -> None:
        self._lock = threading.Lock()
        self._calls: list[tuple[Callable[[], Any], dict, threading.Event]] = []
        self._guard = node.create_guard_condition(self._run_calls, callback_group)

    def post(self, fn: Callable[[], Any]) -> None:
        """Have the executor run ``fn()`` soon; returns at once (any value or error is
        dropped). Safe from any thread, an executor callback included."""
        with self._lock:
            self._calls.append((fn, {}, threading.Event()))
        self._guard.trigger()

    def run(self, fn: Callable[[], Any], timeout: float) -> Any:
        """``fn()`` run by the executor; its value, or its exception re-raised here.
        TimeoutError when the executor has not run it within ``timeout`` seconds (not
        spinning, or blocked); ``fn`` then never runs."""
        box: dict = {}
        ran = threading.Event()
        entry = (fn, box, ran)
        with self._lock:
            self._calls.append(entry)
        self._guard.trigger()
        if not ran.wait(timeout):
            with self._lock:
                queued = [e for e in self._calls if e is not entry]
                if len(queued) < len(self._calls):  # still queued: withdraw it
                    self._calls = queued
                    msg = f"the executor did not run the call within {timeout} s"
                    raise TimeoutError(msg)
            # taken just now: it is running (a send is short); bounded all the same
            if not ran.wait(timeout):
                msg = f"the executor's call still runs after {2 * timeout} s"
                raise TimeoutError(msg)
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def _run_calls(self) -> None:
        with self._lock:
            calls, self._calls = self._calls, []
        for fn, box, ran in calls:
            try:
                box["value"] = fn()
            except Exception as exc:  # handed to the caller
                box["error"] = exc
            ran.set()


class ActionCaller:
    """An ``ActionClient`` of ``action_type`` at ``name`` on ``node`` whose requests are
    all sent on the executor's thread (see the module docstring).

    ``callback_group``: the client's and the guard condition's group (default: a new
    mutually exclusive one, which makes the sends safe under any executor);
    ``client_kwargs`` go to ``ActionClient`` (QoS profiles: a burst of goals beyond the
    default keep-last-10 service history needs keep-all on both sides, as
    ``tdct_ros.client.SERVICE_QOS``)."""

    def __init__(self, node: Node, action_type: type, name: str, *,
                 callback_group: CallbackGroup | None = None,
                 call_timeout: float = 10.0, **client_kwargs: Any) -> None:
        group = callback_group or MutuallyExclusiveCallbackGroup()
        self.name = name
        self.client = ActionClient(node, action_type, name, callback_group=group,
                                   **client_kwargs)
        self._executor = ExecutorCalls(node, group)
        self._call_timeout = call_timeout  # for the executor to run a send

    def wait_for_server(self, timeout: float) -> bool:
        return self.client.wait_for_server(timeout_sec=timeout)

    def destroy(self) -> None:
        """Destroy the action client; a node's ``destroy_node`` does not (rclpy Jazzy), and
        the client's handle keeps the node, and its participant, in the graph until the
        garbage collector finalises it."""
        self.client.destroy()

    def send_goal_async(self, goal, feedback_callback=None) -> Future:
        """Send ``goal`` (on the executor's thread); the future completes with the goal
        handle. TimeoutError if the executor did not run the send (nothing was sent)."""
        return self._executor.run(
            lambda: self.client.send_goal_async(goal, feedback_callback=feedback_callback),
            self._call_timeout)

    def get_result_async(self, handle) -> Future:
        """Request the result of the accepted goal ``handle`` (on the executor's thread)."""
        return self._executor.run(handle.get_result_async, self._call_timeout)

    def cancel_goal_async(self, handle) -> Future:
        """Ask the server to cancel goal ``handle`` (on the executor's thread)."""
        return self._executor.run(handle.cancel_goal_async, self._call_timeout)

    def call(self, goal, *, accept_timeout: float, result_timeout: float,
             stop: threading.Event | None = None, server_timeout: float | None = None,
             feedback_callback=None) -> ActionOutcome:
        """Send ``goal``, wait up to ``accept_timeout`` s for the server to accept it, then
        up to ``result_timeout`` s (or until ``stop`` is set) for its result.

        A goal given up on (timeout, stop) is cancelled, best effort, once it is accepted:
        a server still running it would otherwise go on acting for nobody."""
        wait = accept_timeout if server_timeout is None else server_timeout
        if not self.wait_for_server(wait):
            return ActionOutcome(False, None, f"{self.name} action server not available")
        try:
            fut = self.send_goal_async(goal, feedback_callback)
        except TimeoutError as exc:
            return ActionOutcome(False, None, f"{self.name} goal not sent: {exc}")
        if not _wait(fut, accept_timeout, stop):
            self._cancel_when_accepted(fut)
            why = "stopped" if _stopped(stop) else \
                f"{self.name} goal not acknowledged within {accept_timeout} s"
            return ActionOutcome(False, None, why)
        handle = fut.result()
        if not handle.accepted:
            return ActionOutcome(False, None, "rejected")
        return self._result(handle, result_timeout, stop)

    def _result(self, handle, timeout: float, stop: threading.Event | None) -> ActionOutcome:
        """The result of the accepted goal ``handle`` (cancelled when given up on)."""
        try:
            rfut = self.get_result_async(handle)
        except TimeoutError as exc:
            why = f"{self.name} result not requested: {exc}"
        else:
            if _wait(rfut, timeout, stop):
                return ActionOutcome(True, rfut.result().result, "")
            why = "stopped" if _stopped(stop) else \
                f"{self.name} result not received within {timeout} s"
        self._cancel(handle)
        return ActionOutcome(True, None, why)

    def _cancel(self, handle) -> None:
        """Ask for the goal's cancellation without waiting (from the executor's thread)."""
        self._executor.post(handle.cancel_goal_async)

    def _cancel_when_accepted(self, fut: Future) -> None:
        """A goal given up on before its answer came: cancel it if it is accepted later."""
        def done(f: Future) -> None:
            if not f.cancelled() and f.exception() is None and f.result().accepted:
                self._cancel(f.result())
        fut.add_done_callback(done)


def _stopped(stop: threading.Event | None) -> bool:
    return stop is not None and stop.is_set()


def _wait(fut: Future, timeout: float, stop: threading.Event | None) -> bool:
    """Wait (bounded) for ``fut`` to complete; False on timeout or when ``stop`` is set."""
    if fut.done():
        return True
    done = threading.Event()
    fut.add_done_callback(lambda _f: done.set())
    t_end = time.monotonic() + timeout
    while not (done.is_set() or fut.done()):
        left = t_end - time.monotonic()
        if left <= 0.0 or _stopped(stop):
            return False
        done.wait(min(left, _STOP_POLL) if stop is not None else left)
    return True
