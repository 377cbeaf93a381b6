"""tdct_ros.action_calls against real action servers on the test's own domain.

The client node is spun by an executor on a thread of its own and the goals are sent from
the test's thread, as the experiment runner's worker does. What is checked is what comes
back over DDS: every goal answered and its own result (the server echoes the goal's
position), a rejection reported as such, silence and slowness reported as timeouts, and a
goal given up on cancelled at the server."""

from __future__ import annotations

import sys
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.action import ActionServer, CancelResponse, GoalResponse  # noqa: E402
from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: E402
from rclpy.node import Node  # noqa: E402
from tdct_msgs.action import MoveAxis  # noqa: E402

from tdct_ros.action_calls import ActionCaller  # noqa: E402

from .ros_helpers import Spinner  # noqa: E402

ACTION = "probe/move"


class EchoServer(Node):
    """Accepts a goal of position >= 0 (rejects the others) and succeeds at once with the
    goal's position as final_position."""

    def __init__(self, context) -> None:
        super().__init__("echo_server", context=context)
        self.received = 0
        self._server = ActionServer(self, MoveAxis, ACTION, self._execute,
                                    goal_callback=self._on_goal)

    def destroy_node(self) -> None:
        self._server.destroy()  # (Node.destroy_node leaves it, and it holds the node)
        super().destroy_node()

    def _on_goal(self, goal) -> GoalResponse:
        self.received += 1
        return GoalResponse.ACCEPT if goal.position >= 0.0 else GoalResponse.REJECT

    def _execute(self, handle) -> MoveAxis.Result:
        handle.succeed()
        return MoveAxis.Result(success=True, message="echo",
                               final_position=handle.request.position)


class HangingServer(Node):
    """Accepts every goal and runs it until a cancel request arrives (then ends it)."""

    def __init__(self, context) -> None:
        super().__init__("hanging_server", context=context)
        self.started = threading.Event()
        self.cancelled = threading.Event()
        self._server = ActionServer(self, MoveAxis, ACTION, self._execute,
                                    cancel_callback=self._on_cancel,
                                    callback_group=ReentrantCallbackGroup())

    def destroy_node(self) -> None:
        self._server.destroy()  # (Node.destroy_node leaves it, and it holds the node)
        super().destroy_node()

    def _on_cancel(self, _handle) -> CancelResponse:
        self.cancelled.set()
        return CancelResponse.ACCEPT

    def _execute(self, handle) -> MoveAxis.Result:
        self.started.set()
        self.cancelled.wait(30.0)  # bounded: the test fails on the cancel it did not get
        if handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return MoveAxis.Result(success=False, message="cancelled")


@pytest.fixture
def caller(ros_context):
    node = Node("caller", context=ros_context)
    move = ActionCaller(node, MoveAxis, ACTION)
    with Spinner(ros_context, node) as spinner:
        yield move, spinner
    move.destroy()
    node.destroy_node()


@pytest.fixture
def fast_switching():
    """The GIL handed between threads every microsecond (default 5 ms): the window
    between rclpy's send and its registration of the request is then often open when the
    executor thread takes the response. Sending directly from this thread (handle.
    get_result_async), 8 of 1000 results were lost so; the helper lost none."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    yield
    sys.setswitchinterval(old)


@pytest.mark.parametrize("group", ["own", "reentrant"])
def test_goals_back_to_back_from_a_worker_thread_all_answered(ros_context, group,
                                                                fast_switching):
    """300 goals, each sent and its result requested from this (non-executor) thread, as
    the runner does; the client in its own mutually exclusive group (default) or, as the
    runner's, in a reentrant group shared with other callbacks (single-threaded executor)."""
    server = EchoServer(ros_context)
    node = Node("caller", context=ros_context)
    kw = {"callback_group": ReentrantCallbackGroup()} if group == "reentrant" else {}
    move = ActionCaller(node, MoveAxis, ACTION, **kw)
    n = 300
    with Spinner(ros_context, server), Spinner(ros_context, node):
        outcomes = [move.call(MoveAxis.Goal(position=i * 1e-3), accept_timeout=10.0,
                              result_timeout=10.0, server_timeout=20.0) for i in range(n)]
    move.destroy()
    node.destroy_node()
    server.destroy_node()
    lost = [(i, o.reason) for i, o in enumerate(outcomes) if o.result is None]
    assert not lost, f"{len(lost)} of {n} goals without a result: {lost[:5]}"
    assert [o.result.final_position for o in outcomes] == [i * 1e-3 for i in range(n)]
    assert all(o.accepted and o.reason == "" for o in outcomes)
    assert server.received == n


class HeldOpen:
    """rclpy's action-client handle with the window between a request's send and its
    registration held open for ``hold`` seconds (GIL released): a response the executor
    thread takes meanwhile is the one rclpy drops when the send is not on that thread."""

    def __init__(self, handle, hold: float) -> None:
        self._handle, self._hold = handle, hold

    def __getattr__(self, name: str):
        attr = getattr(self._handle, name)
        if name not in ("send_goal_request", "send_result_request"):
            return attr

        def send(request):
            seq = attr(request)
            time.sleep(self._hold)  # not a wait for anything: the window, widened
            return seq
        return send

    def __enter__(self):
        return self._handle.__enter__()

    def __exit__(self, *exc):
        return self._handle.__exit__(*exc)


def test_response_inside_the_send_window_is_not_lost(ros_context):
    """With the window held open 20 ms per request, sending from this thread directly
    (client.send_goal_async) lost the responses of 20 of 20 goals here; through the helper
    the send and the registration run on the executor's thread, so none is lost."""
    server = EchoServer(ros_context)
    node = Node("caller", context=ros_context)
    move = ActionCaller(node, MoveAxis, ACTION)
    move.client._client_handle = HeldOpen(move.client._client_handle, 0.02)
    n = 20
    with Spinner(ros_context, server), Spinner(ros_context, node):
        outcomes = [move.call(MoveAxis.Goal(position=i * 1e-3), accept_timeout=5.0,
                              result_timeout=5.0, server_timeout=20.0) for i in range(n)]
    move.client._client_handle = move.client._client_handle._handle
    move.destroy()
    node.destroy_node()
    server.destroy_node()
    assert [o.reason for o in outcomes] == [""] * n
    assert [o.result.final_position for o in outcomes] == [i * 1e-3 for i in range(n)]


def test_rejected_goal_says_rejected(ros_context, caller):
    move, _ = caller
    server = EchoServer(ros_context)
    with Spinner(ros_context, server):
        out = move.call(MoveAxis.Goal(position=-1.0), accept_timeout=10.0,
                        result_timeout=10.0, server_timeout=20.0)
        ok = move.call(MoveAxis.Goal(position=0.02), accept_timeout=10.0, result_timeout=10.0)
    server.destroy_node()
    assert out == (False, None, "rejected")
    assert ok.accepted and ok.result.final_position == 0.02  # the next goal is served


def test_server_that_never_answers_gives_a_timeout(ros_context, caller):
    move, _ = caller
    silent = EchoServer(ros_context)  # discoverable, but spun by no executor: never answers
    assert move.wait_for_server(20.0)
    out = move.call(MoveAxis.Goal(position=0.01), accept_timeout=0.5, result_timeout=10.0)
    assert not out.accepted and out.result is None
    assert "not acknowledged within 0.5 s" in out.reason
    assert silent.received == 0
    silent.destroy_node()


def test_no_server_at_all(ros_context):
    """(An action name no test serves: another test's server, just destroyed, can still be
    in the graph cache for a moment and answer wait_for_server.)"""
    node = Node("caller_nobody", context=ros_context)
    name = "probe/nobody_serves_this"
    move = ActionCaller(node, MoveAxis, name)
    with Spinner(ros_context, node):
        out = move.call(MoveAxis.Goal(position=0.01), accept_timeout=0.3, result_timeout=1.0)
    move.destroy()
    node.destroy_node()
    assert out == (False, None, f"{name} action server not available")


def test_result_timeout_cancels_the_goal(ros_context, caller):
    move, _ = caller
    server = HangingServer(ros_context)
    with Spinner(ros_context, server, threads=2):
        out = move.call(MoveAxis.Goal(position=0.01), accept_timeout=10.0, result_timeout=0.5,
                        server_timeout=20.0)
        assert out.accepted and out.result is None
        assert "result not received within 0.5 s" in out.reason
        assert server.cancelled.wait(10.0), "the abandoned goal was not cancelled"
    server.destroy_node()


def test_stop_ends_the_wait_and_cancels(ros_context, caller):
    move, _ = caller
    server = HangingServer(ros_context)
    stop = threading.Event()
    with Spinner(ros_context, server, threads=2):
        stopper = threading.Thread(target=lambda: server.started.wait(20.0) and stop.set())
        stopper.start()
        out = move.call(MoveAxis.Goal(position=0.01), accept_timeout=10.0,
                        result_timeout=60.0, stop=stop, server_timeout=20.0)
        stopper.join(5.0)
        # (accepted is False if the stop came before the client saw the acceptance)
        assert out.result is None and out.reason == "stopped"
        assert server.cancelled.wait(10.0), "the abandoned goal was not cancelled"
    server.destroy_node()


def test_executor_not_spinning_is_a_reason_not_a_hang(ros_context):
    server = EchoServer(ros_context)
    node = Node("caller", context=ros_context)
    move = ActionCaller(node, MoveAxis, ACTION, call_timeout=0.3)
    with Spinner(ros_context, server):
        assert move.wait_for_server(20.0)  # the graph is seen without spinning
        out = move.call(MoveAxis.Goal(position=0.01), accept_timeout=5.0, result_timeout=5.0)
    assert not out.accepted and "goal not sent" in out.reason
    assert server.received == 0
    move.destroy()
    node.destroy_node()
    server.destroy_node()
