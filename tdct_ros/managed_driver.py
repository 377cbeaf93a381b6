"""The ROS 2 lifecycle of the tdct driver nodes (tendon, insertion, force sensor, FBGS).

A driver is an ``rclpy.lifecycle.LifecycleNode`` whose transitions are handed to the worker
threads that own its devices (each worker answers ``request(transition)`` with a future of
``(ok, reason)``), so the one thread that talks to a device also opens, enables, stops and
closes it:

* ``configure``: open every device and read its identity; a device that cannot be opened
  fails the transition (the reason in the log and on that device's /diagnostics status) and
  leaves the node unconfigured with every device closed again;
* ``activate``: enable the power stage / start the streams; ``deactivate``: stop every axis
  and switch its stage off / stop the streams; ``cleanup``: close the devices; ``shutdown``
  (from any state) closes whatever is open.

Parameter ``autostart`` (default true) walks the node to active on its own once it spins, as
nav2's lifecycle manager does for its nodes: a configure that fails (nothing attached yet) is
retried with the node's reconnect backoff, so a device plugged in later is picked up. With
``autostart: false`` the node waits in unconfigured for ``ros2 lifecycle set``.
/diagnostics and the state topics publish in every state.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from typing import Any, Protocol

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .node_support import Backoff, descriptor

__all__ = ["DeviceWorker", "ManagedDriver", "TransitionQueue"]

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
TRANSITION_TIMEOUT = 20.0  # s a worker may take for one transition (connect timeouts)


class TransitionQueue:
    """Lifecycle transitions handed from the executor to the one thread that owns a device.

    ``request`` (any thread) queues a transition and wakes that thread; ``serve`` (that
    thread) runs each queued transition's handler and answers its future with ``(ok,
    reason)`` whatever happens (an unknown transition or a handler's exception is a failed
    transition with the reason); ``refuse_all`` answers what is left when the thread ends.
    """

    def __init__(self, name: str, wake: Callable[[], None]) -> None:
        self.name = name
        self._wake = wake
        self._queue: queue.SimpleQueue[tuple[str, Future[tuple[bool, str]]]] = \
            queue.SimpleQueue()
        self._lock = threading.Lock()
        self._closed = ""  # why the thread ended ('' while it serves)

    def request(self, transition: str) -> Future[tuple[bool, str]]:
        """A future of the transition's ``(ok, reason)``; refused at once once the thread
        has ended (nobody would answer it: its caller waited out the transition timeout)."""
        future: Future[tuple[bool, str]] = Future()
        with self._lock:
            if self._closed:
                future.set_result((False, f"{self.name}: {self._closed}"))
                return future
            self._queue.put((transition, future))
        self._wake()
        return future

    def serve(self, handlers: Mapping[str, Callable[[], tuple[bool, str]]]) -> int:
        """Answer every queued transition; returns how many were served."""
        served = 0
        while True:
            try:
                transition, future = self._queue.get_nowait()
            except queue.Empty:
                return served
            try:
                future.set_result(handlers[transition]())
            except Exception as exc:  # a transition must answer, whatever happened
                future.set_result((False, f"{self.name}: {transition} failed: {exc!r}"))
            served += 1

    def refuse_all(self, why: str) -> None:
        """Answer every queued transition, and every later one, with ``(False, "<name>:
        <why>")``: the thread ends."""
        with self._lock:
            self._closed = why
        while True:
            try:
                _, future = self._queue.get_nowait()
            except queue.Empty:
                return
            future.set_result((False, f"{self.name}: {why}"))


class DeviceWorker(Protocol):
    def request(self, transition: str) -> Future[tuple[bool, str]]: ...


class ManagedDriver(LifecycleNode):
    """Lifecycle plumbing shared by the driver nodes.

    A subclass calls ``_declare_autostart()`` with its parameters, builds its workers, and
    calls ``_start_lifecycle(backoff)`` last in its ``__init__``; it overrides
    ``_device_workers()`` and, where the node itself must react (drop setpoints, end moves),
    ``_on_transition(transition)`` (called before the workers get it).
    """

    lifecycle_state = "unconfigured"  # the primary state: unconfigured/inactive/active/finalized

    def _declare_autostart(self) -> None:
        self.autostart = bool(self.declare_parameter("autostart", True, descriptor(
            "Configure and activate on start (configure retried with the reconnect backoff "
            "until the devices open); false: wait for `ros2 lifecycle set`",
            read_only=True)).value)
        self._autostart_timer: Any = None
        self._autostart_lock = threading.RLock()  # (destroy_node waits for a step in flight)
        self._destroyed = False
        self.last_transition_error = ""  # why the last transition failed ('' = it did not)
        self._logged_failure = ""

    def _device_workers(self) -> Sequence[DeviceWorker]:
        raise NotImplementedError

    def _on_transition(self, transition: str) -> None:
        """The node's own part of ``transition``, before the workers'."""

    def _autostart_may_configure(self) -> bool:
        """False while a configure could only fail for a reason that is no fault (the FBGS
        node waiting for the simulated rig's endpoint): autostart then waits quietly."""
        return True

    @property
    def active(self) -> bool:
        return self.lifecycle_state == "active"

    def destroy_node(self) -> None:
        """Node's teardown, then the lifecycle state machine's: rclpy's LifecycleNode (Jazzy)
        leaves it, and it holds the node handle, so a destroyed driver stayed in the graph,
        its participant on the domain, until the garbage collector finalised it (measured
        here: a destroyed ForceSensorNode's domain held until ``gc.collect()``)."""
        with self._autostart_lock:  # (an autostart transition in flight ends first)
            self._destroyed = True
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    # -- autostart -------------------------------------------------------------------------
    def _start_lifecycle(self, backoff: Backoff) -> None:
        self._autostart_backoff = backoff
        if self.autostart:
            self._autostart_timer = self.create_timer(0.0, self._autostart_step)

    def _autostart_step(self) -> None:
        with self._autostart_lock:
            if not self._destroyed:
                self._autostart_transition()

    def _autostart_transition(self) -> None:
        timer, self._autostart_timer = self._autostart_timer, None
        if timer is not None:
            self.destroy_timer(timer)
        state = self.lifecycle_state
        if state == "unconfigured":
            ok = self._autostart_may_configure() and self.trigger_configure() == SUCCESS
        elif state == "inactive":
            ok = self.trigger_activate() == SUCCESS
        else:  # active, or shut down meanwhile
            return
        if ok:
            self._autostart_backoff.succeeded()
            delay = 0.0
        else:
            delay = self._autostart_backoff.failed()
        self._autostart_timer = self.create_timer(delay, self._autostart_step)

    # -- transitions -----------------------------------------------------------------------
    def _fan_out(self, transition: str) -> list[str]:
        """Every worker's part of ``transition`` at once; returns the failures' reasons."""
        futures = [w.request(transition) for w in self._device_workers()]
        failures = []
        for future in futures:
            try:
                ok, reason = future.result(timeout=TRANSITION_TIMEOUT)
            except TimeoutError:
                ok, reason = False, f"no answer from a device worker within " \
                                    f"{TRANSITION_TIMEOUT:g} s"
            if not ok:
                failures.append(reason)
        return failures

    def _failed(self, transition: str, failures: list[str]) -> TransitionCallbackReturn:
        """The reasons go to ``last_transition_error`` and each device's /diagnostics status;
        the log gets one line per device cause from its worker (then rarely, however often
        autostart retries) and this summary once until the transition succeeds."""
        self.last_transition_error = f"{transition} failed: {'; '.join(failures)}"
        summary = (f"{transition} failed: {len(failures)} of {len(self._device_workers())} "
                   "devices (the cause of each is logged once and on /diagnostics)"
                   + ("; autostart retries with backoff" if self.autostart else ""))
        if summary != self._logged_failure:
            self._logged_failure = summary
            self.get_logger().error(summary)
        return FAILURE

    def _succeeded(self) -> None:
        self.last_transition_error = ""
        self._logged_failure = ""

    def _autostart_now(self) -> None:
        """A device became reachable (e.g. an endpoint announced): retry without waiting
        out the backoff."""
        if self._autostart_timer is not None:
            self.destroy_timer(self._autostart_timer)
            self._autostart_timer = self.create_timer(0.0, self._autostart_step)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._on_transition("configure")
        if failures := self._fan_out("configure"):
            self._fan_out("cleanup")  # the devices that did open are closed again
            return self._failed("configure", failures)
        self.lifecycle_state = "inactive"
        self._succeeded()
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._on_transition("activate")
        if failures := self._fan_out("activate"):
            self._fan_out("deactivate")
            return self._failed("activate", failures)
        self.lifecycle_state = "active"
        self._succeeded()
        self.get_logger().info("active")
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.lifecycle_state = "inactive"  # setpoints are refused from here on
        self._on_transition("deactivate")
        if failures := self._fan_out("deactivate"):
            self.get_logger().error(f"deactivate: {'; '.join(failures)}")
        self.get_logger().info("inactive")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.lifecycle_state = "unconfigured"
        self._on_transition("cleanup")
        self._fan_out("cleanup")
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.lifecycle_state = "finalized"
        timer, self._autostart_timer = self._autostart_timer, None
        if timer is not None:
            self.destroy_timer(timer)
        self._on_transition("cleanup")
        self._fan_out("cleanup")
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: close everything, back to unconfigured."""
        self.get_logger().error(f"transition from {state.label} raised; closing the devices")
        self.lifecycle_state = "unconfigured"
        self._on_transition("cleanup")
        self._fan_out("cleanup")
        return SUCCESS
