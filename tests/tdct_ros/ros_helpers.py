"""Helpers for the ROS tests: spin an executor in a thread, wait on events, call services; the
harness of the axis driver tests (``DriverGraph``, ``AXIS_TEST_PARAMS``)."""

from __future__ import annotations

import contextlib
import signal
import threading
import time
import warnings
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tdct_ros import teardown_watchdog


def cut_by_watchdog(code: int | None, log: str) -> bool:
    """The node's rclpy teardown was cut by the watchdog after its own shutdown (Fast DDS
    2.14's participant-deletion livelock, tdct_ros/teardown_watchdog.py): exit 1 and the
    watchdog's dump in its log. Warned, so a run shows it, not failed."""
    if code == 1 and teardown_watchdog.cut_in(log):
        warnings.warn("rclpy's teardown cut by the watchdog (Fast-DDS#6513)", stacklevel=3)
        return True
    return False


def stopped_cleanly(code: int | None, log: str) -> bool:
    """A node process stopped by a signal ended as it should: exit 0 (or killed by the SIGINT
    itself, in the first moment of its start), or :func:`cut_by_watchdog`."""
    return code in (0, -signal.SIGINT) or cut_by_watchdog(code, log)


class Spinner:
    """An executor spinning the given nodes on a background thread.

    Single-threaded by default: rclpy's MultiThreadedExecutor drops most of a fast stream
    here (see tdct_ros/node_support.py), which made test probes miss messages."""

    def __init__(self, context, *nodes: Node, threads: int = 1) -> None:
        self.executor = (SingleThreadedExecutor(context=context) if threads <= 1
                         else MultiThreadedExecutor(num_threads=threads, context=context))
        for n in nodes:
            self.executor.add_node(n)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # (its own loop, not Executor.spin: close() ends it before the executor is shut down;
        # rclpy's shutdown() under a spin in progress let an action client's result callback
        # schedule a task on the destroyed guard condition, AttributeError in the thread)
        with contextlib.suppress(ExternalShutdownException):
            while not self._stop.is_set() and self.executor.context.ok():
                self.executor.spin_once(timeout_sec=0.1)

    def add(self, node: Node) -> None:
        self.executor.add_node(node)

    def close(self) -> None:
        self._stop.set()
        self.executor.wake()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=5.0)

    def __enter__(self) -> Spinner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def call(client, request, timeout: float = 20.0):
    """Call a service from a node spun elsewhere; wait on the future's done event."""
    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not up"
    done = threading.Event()
    future = client.call_async(request)
    future.add_done_callback(lambda _f: done.set())
    assert done.wait(timeout), f"no answer from {client.srv_name} within {timeout} s"
    return future.result()


class Collector:
    """Subscription callback that keeps messages and wakes waiters when a predicate holds."""

    def __init__(self) -> None:
        self.messages: list = []
        self._cond = threading.Condition()

    def __call__(self, msg) -> None:
        with self._cond:
            self.messages.append(msg)
            self._cond.notify_all()

    def holds_within(self, predicate: Callable[[list], bool], timeout: float) -> bool:
        """Whether ``predicate`` holds within ``timeout`` s (returns as soon as it does)."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.messages), timeout)

    def wait_for(self, predicate: Callable[[list], bool] = bool, timeout: float = 20.0) -> list:
        with self._cond:
            ok = self._cond.wait_for(lambda: predicate(self.messages), timeout)
        assert ok, f"condition not met within {timeout} s ({len(self.messages)} messages)"
        return self.messages


# What an axis driver test runs with on top of its own parameters: the simulated drives, and
# timeouts generous for a loaded machine (the in-process simulator shares the GIL) but
# backoffs and diagnostics fast enough that a reconnect or a status change shows at once.
AXIS_TEST_PARAMS = {
    "simulate": True,
    "timeout": 2.0,
    "state_timeout": 3.0,
    "heartbeat_period": 0.05,
    "diagnostics_period": 0.1,
    "reconnect_delay": 0.05,
    "reconnect_max_delay": 0.4,
}


class DriverGraph:
    """The harness of an axis driver test: a helper node in a single-threaded executor that
    the test spins (``spin_until``), keeping the driver's joint states (``states``) and the
    latest /diagnostics status per name (``diagnostics``), and streaming ``setpoint`` every
    0.05 s while it is not None. A subclass names the topics (``STATES``) and publishes a
    setpoint (``_publish_setpoint``); ``close`` destroys the nodes under test (``nodes``) and
    the helper's action clients (``action_clients``: Node.destroy_node leaves them, and each
    holds its node, and the participant, on the domain until the garbage collector runs)."""

    STATES = ""

    def __init__(self, context, name: str) -> None:
        self.context = context
        self.executor = SingleThreadedExecutor(context=context)
        self.helper = Node(name, namespace="/tdct", context=context)
        self.executor.add_node(self.helper)
        self.nodes: list = []
        self.action_clients: list = []
        self.states: list = []
        self.diagnostics: dict = {}
        self.setpoint = None
        self.helper.create_subscription(JointState, self.STATES, self._on_state, 10)
        self.helper.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.helper.create_timer(0.05, self._stream_setpoint)

    def _on_state(self, msg) -> None:
        self.states.append(msg)

    def _on_diag(self, msg) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = status

    def _stream_setpoint(self) -> None:
        if self.setpoint is not None:
            self._publish_setpoint(self.setpoint)

    def _publish_setpoint(self, value) -> None:
        raise NotImplementedError

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin the helper until ``predicate()`` holds (True) or ``timeout`` s pass (False)."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def status_level(self, name: str) -> bytes | None:
        status = self.diagnostics.get(name)
        return status.level if status is not None else None

    def close(self) -> None:
        for node in self.nodes:
            node.destroy_node()
        for client in self.action_clients:
            client.destroy()
        self.helper.destroy_node()
        self.executor.shutdown()
