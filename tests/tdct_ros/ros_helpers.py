"""Helpers for the ROS tests: spin an executor in a thread, wait on events, call services."""

from __future__ import annotations

import threading
from collections.abc import Callable

from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node


class Spinner:
    """An executor spinning the given nodes on a background thread.

    Single-threaded by default: rclpy's MultiThreadedExecutor drops most of a fast stream
    here (see tdct_ros/node_support.py), which made test probes miss messages."""

    def __init__(self, context, *nodes: Node, threads: int = 1) -> None:
        self.executor = (SingleThreadedExecutor(context=context) if threads <= 1
                         else MultiThreadedExecutor(num_threads=threads, context=context))
        for n in nodes:
            self.executor.add_node(n)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def add(self, node: Node) -> None:
        self.executor.add_node(node)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)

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
