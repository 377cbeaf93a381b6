"""ThreadServedGroup: a worker thread serves its subscriptions, the executor never does."""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from tdct_ros.client import SERVICE_QOS  # noqa: E402
from tdct_ros.thread_served import ThreadServedGroup  # noqa: E402

from .ros_helpers import Spinner  # noqa: E402


class Worker:
    """Calls ``group.spin_once`` until stopped, as the model node's stream thread does."""

    def __init__(self, group: ThreadServedGroup) -> None:
        self.group = group
        self.stop = False
        self.taken = 0
        self.errors: list[Exception] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop:
            try:
                self.taken += self.group.spin_once(5.0)
            except Exception as exc:
                self.errors.append(exc)

    def close(self) -> None:
        self.stop = True
        self.group.wake()
        self.thread.join(timeout=5.0)
        assert not self.thread.is_alive(), "wake() did not end a 5 s spin_once"


def wait_matched(pub, timeout: float = 10.0) -> None:
    """Until the publisher has a subscriber (discovery), at most ``timeout`` seconds."""
    idle = threading.Event()  # never set: a bounded pause between looks
    deadline = time.monotonic() + timeout
    while pub.get_subscription_count() == 0:
        assert time.monotonic() < deadline, f"no subscriber on {pub.topic_name} in {timeout} s"
        idle.wait(0.01)


@pytest.fixture
def node(ros_context):
    n = Node("served", context=ros_context)
    yield n
    n.destroy_node()


def test_messages_are_served_by_the_worker_and_never_by_the_executor(node, ros_context):
    group = ThreadServedGroup(ros_context)
    seen, threads = [], set()
    done = threading.Event()

    def on_msg(msg):
        seen.append(msg.data)
        threads.add(threading.get_ident())
        if len(seen) == 200:
            done.set()

    sub = group.subscribe(node, Float64, "x", on_msg, QoSProfile(depth=500))
    pub = node.create_publisher(Float64, "x", QoSProfile(depth=500))
    spinner = Spinner(ros_context, node)  # an executor spins the same node meanwhile
    worker = Worker(group)
    try:
        assert not spinner.executor.can_execute(sub)
        assert all(not spinner.executor.can_execute(h) for h in sub.event_handlers)
        wait_matched(pub)
        for i in range(200):
            pub.publish(Float64(data=float(i)))
        assert done.wait(10), f"only {len(seen)} of 200 messages served"
    finally:
        worker.close()
        spinner.close()
        group.destroy()
    assert seen == [float(i) for i in range(200)]  # reliable: all, in order
    assert threads == {worker.thread.ident}


def test_qos_events_of_the_subscriptions_reach_the_worker(node, ros_context):
    """An incompatible publisher (best effort to a reliable subscription) raises the
    subscription's QoS event; the worker runs its callback."""
    group = ThreadServedGroup(ros_context)
    events, threads = [], set()
    got = threading.Event()

    def on_incompatible(event):
        events.append(event)
        threads.add(threading.get_ident())
        got.set()

    group.subscribe(node, Float64, "y", lambda _m: None,
                    QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
                    event_callbacks=SubscriptionEventCallbacks(incompatible_qos=on_incompatible))
    worker = Worker(group)
    try:
        node.create_publisher(Float64, "y",
                              QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        assert got.wait(10), "no incompatible-QoS event served"
    finally:
        worker.close()
        group.destroy()
    assert events[0].total_count >= 1
    assert threads == {worker.thread.ident}


def test_a_failing_callback_answers_its_request_with_the_failure_and_loses_nothing(
        node, ros_context):
    """A raising service callback: its client gets success=false with the error, the other
    requests and messages taken with it are still handled, the worker sees the exception."""
    group = ThreadServedGroup(ros_context)

    def broken(_req, _resp):
        raise RuntimeError("boom")

    def fine(_req, resp):
        resp.success, resp.message = True, "fine"
        return resp

    got = []
    group.serve(node, Trigger, "broken", broken)
    group.serve(node, Trigger, "fine", fine)
    group.subscribe(node, Float64, "z", lambda m: got.append(m.data), QoSProfile(depth=10))
    client = Node("served_client", context=ros_context)
    spinner = Spinner(ros_context, client)
    worker = Worker(group)
    try:
        pub = client.create_publisher(Float64, "z", QoSProfile(depth=10))
        clients = [client.create_client(Trigger, n) for n in ("broken", "fine", "broken")]
        for c in clients:
            assert c.wait_for_service(timeout_sec=10)
        wait_matched(pub)
        pub.publish(Float64(data=1.0))
        futures = [c.call_async(Trigger.Request()) for c in clients]
        pub.publish(Float64(data=2.0))
        done = threading.Event()
        for f in futures:
            f.add_done_callback(lambda _f: done.set() if all(x.done() for x in futures)
                                else None)
        assert done.wait(10), "a request was never answered"
    finally:
        worker.close()
        spinner.close()
        client.destroy_node()
        group.destroy()
    answers = [f.result() for f in futures]
    assert [a.success for a in answers] == [False, True, False]
    assert "boom" in answers[0].message and answers[1].message == "fine"
    assert got == [1.0, 2.0]
    assert worker.errors and all(isinstance(e, RuntimeError) for e in worker.errors)


def test_a_deep_service_qos_answers_every_request_in_flight(node, ros_context):
    """2,000 requests sent at once to a service served with SERVICE_QOS (keep all): every
    one answered (rclpy's default keep-last-10 service QoS drops most of such a burst)."""
    group = ThreadServedGroup(ros_context)
    calls = []

    def fine(_req, resp):
        calls.append(1)
        resp.success, resp.message = True, str(len(calls))
        return resp

    group.serve(node, Trigger, "deep", fine, SERVICE_QOS)
    client = Node("deep_client", context=ros_context)
    spinner = Spinner(ros_context, client)
    worker = Worker(group)
    n = 2000
    try:
        cli = client.create_client(Trigger, "deep", qos_profile=SERVICE_QOS)
        assert cli.wait_for_service(timeout_sec=10)
        left = threading.Semaphore(0)
        futures = [cli.call_async(Trigger.Request()) for _ in range(n)]
        for f in futures:
            f.add_done_callback(lambda _f: left.release())
        deadline = time.monotonic() + 60.0
        for _ in futures:
            assert left.acquire(timeout=max(0.0, deadline - time.monotonic())), \
                f"{sum(not f.done() for f in futures)} of {n} requests never answered"
    finally:
        worker.close()
        spinner.close()
        client.destroy_node()
        group.destroy()
    assert sorted(int(f.result().message) for f in futures) == list(range(1, n + 1))


def test_an_input_thread_with_a_wake_interval_takes_a_burst_in_few_rounds_and_stops_at_once(
        node):
    """min_wake_interval: a burst of 20 messages 1 ms apart is taken in at most 3 wait-set
    rounds (on every message: ~20), in order, none lost; stop() ends the interval's wait at
    once (a sleep there would keep the thread alive past stop's join)."""
    from tdct_ros.thread_served import InputThread  # noqa: PLC0415

    rounds: list[int] = []
    first = threading.Event()
    got: list[float] = []
    done = threading.Event()

    def on_msg(msg: Float64) -> None:
        got.append(msg.data)
        if len(got) == 20:
            done.set()

    inputs = InputThread(node, "burst-in", min_wake_interval=0.3)
    spin = inputs.group.spin_once

    def counted(timeout: float) -> int:
        n = spin(timeout)
        rounds.append(n)
        first.set()
        return n

    inputs.group.spin_once = counted
    inputs.subscribe(Float64, "burst", on_msg, QoSProfile(depth=50))
    pub = node.create_publisher(Float64, "burst", QoSProfile(depth=50))
    wait_matched(pub)
    inputs.start()
    try:
        assert first.wait(10.0)
        pace = threading.Event()  # never set: 1 ms between messages
        for i in range(20):
            pub.publish(Float64(data=float(i)))
            pace.wait(0.001)
        assert done.wait(10.0), got
    finally:
        slow = InputThread(node, "slow-in", min_wake_interval=30.0)
        slow.start()
        slow.stop()
        inputs.stop()
    assert not slow._thread.is_alive(), "stop() did not end a 30 s wake interval"
    assert got == [float(i) for i in range(20)]
    assert len([n for n in rounds if n]) <= 3, rounds


def test_an_input_threads_failing_callback_is_logged_with_its_label_and_the_thread_goes_on(
        node, monkeypatch):
    """A callback's error reaches the node's log as '<label>: <error>' (never dropped), and
    the next message is still taken."""
    from tdct_ros.thread_served import InputThread  # noqa: PLC0415

    logged: list[str] = []
    said = threading.Event()

    class Logger:
        def error(self, text: str, **_kw) -> None:
            logged.append(text)
            said.set()

    monkeypatch.setattr(node, "get_logger", Logger)
    got: list[float] = []
    second = threading.Event()

    def on_msg(msg: Float64) -> None:
        got.append(msg.data)
        if msg.data == 0.0:
            raise RuntimeError("garbled input")
        second.set()

    inputs = InputThread(node, "failing-in", error_label="probe input")
    inputs.subscribe(Float64, "failing", on_msg, QoSProfile(depth=10))
    pub = node.create_publisher(Float64, "failing", QoSProfile(depth=10))
    wait_matched(pub)
    inputs.start()
    try:
        pub.publish(Float64(data=0.0))
        assert said.wait(10.0), got
        pub.publish(Float64(data=1.0))
        assert second.wait(10.0), got
    finally:
        inputs.stop()
    assert logged == ["probe input: RuntimeError('garbled input')"], logged
    assert got == [0.0, 1.0]
