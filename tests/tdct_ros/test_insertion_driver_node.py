"""insertion_driver_node against its simulators, in process (own Context, real DDS on loopback)
and once as a console script."""

from __future__ import annotations

import math
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from action_msgs.msg import GoalStatus  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from tdct_msgs.action import MoveAxis  # noqa: E402

from tdct_ros.insertion_driver_node import InsertionDriverNode  # noqa: E402

from .ros_helpers import AXIS_TEST_PARAMS, DriverGraph  # noqa: E402

DIAG = "tdct/insertion_driver/insertion"
FAST = {**AXIS_TEST_PARAMS, "max_velocity": 0.05, "acceleration": 1.0}
SCRIPT = Path(__file__).resolve().parents[2] / ".venv" / "bin" / "insertion_driver_node"


class Graph(DriverGraph):
    """The node under test alone in a multi-threaded executor on a thread of its own (as
    ``run_node`` spins it: its MoveAxis execute blocks), and the helper node in a
    single-threaded executor spun by the test. (One MultiThreadedExecutor for both kept
    rclpy's spin loop busy on the helper's 50 Hz joint-state subscription: a full core,
    starving the driver's axis thread to 2 joint states/s.)"""

    STATES = "insertion/joint_states"

    def __init__(self, context: Any) -> None:
        super().__init__(context, "insertion_test")
        self.node_executor = MultiThreadedExecutor(num_threads=4, context=context)
        self._spinning = threading.Thread(target=self._spin_nodes, daemon=True)
        self._stopped = False
        self._setpoint_pub = self.helper.create_publisher(Float64, "insertion/setpoint", 10)

    def _publish_setpoint(self, value: float) -> None:
        self._setpoint_pub.publish(Float64(data=value))

    def start(self, **params: Any) -> InsertionDriverNode:
        """The node, once its axis is connected (diagnostics OK) and its state arrives."""
        overrides = [Parameter(k, value=v) for k, v in {**FAST, **params}.items()]
        node = InsertionDriverNode(context=self.context, parameter_overrides=overrides)
        self.nodes.append(node)
        self.node_executor.add_node(node)
        if not self._spinning.is_alive():
            self._spinning.start()
        # OK shows at the next periodic /diagnostics: allow a few periods
        period = float({**FAST, **params}["diagnostics_period"])
        assert self.spin_until(lambda: self.level() == DiagnosticStatus.OK
                               and math.isfinite(self.position()), timeout=10.0 + 3 * period)
        return node

    def _spin_nodes(self) -> None:
        while self.context.ok() and not self._stopped:
            self.node_executor.spin_once(timeout_sec=0.1)

    def position(self) -> float:
        return self.states[-1].position[0] if self.states else math.nan

    def level(self, name: str = DIAG) -> bytes | None:
        return self.status_level(name)

    def close(self) -> None:
        self._stopped = True
        self.node_executor.wake()
        if self._spinning.is_alive():
            self._spinning.join(timeout=10)
        super().close()
        self.node_executor.shutdown()


@pytest.fixture
def graph(ros_context: Any) -> Any:
    g = Graph(ros_context)
    yield g
    g.close()


def sim_position(node: InsertionDriverNode) -> float:
    """The simulated device's own position in m (not the driver's view)."""
    assert node.simulator is not None
    return node.simulator.device.position_counts / node.axis.config.counts_per_m


def send_goal(graph: Graph, position: float, max_velocity: float = 0.0,
              feedback: list[Any] | None = None, accepted: bool = True) -> Any:
    client = ActionClient(graph.helper, MoveAxis, "insertion_driver/move")
    graph.action_clients.append(client)
    assert graph.spin_until(client.server_is_ready)
    goal = MoveAxis.Goal(position=position, max_velocity=max_velocity)
    future = client.send_goal_async(goal, feedback_callback=(
        None if feedback is None else (lambda fb: feedback.append(fb.feedback.position))))
    assert graph.spin_until(future.done)
    handle = future.result()
    assert handle.accepted == accepted
    return handle


def wait_result(graph: Graph, handle: Any, timeout: float = 10.0) -> Any:
    future = handle.get_result_async()
    assert graph.spin_until(future.done, timeout)
    return future.result()


@pytest.mark.parametrize("backend", ["canopen402", "zaber"])
def test_publishes_state_and_follows_setpoint(graph: Graph, backend: str) -> None:
    node = graph.start(backend=backend)
    assert graph.states[-1].name == ["insertion"]
    assert graph.position() == pytest.approx(0.0, abs=1e-6)

    graph.setpoint = 0.03
    assert graph.spin_until(lambda: abs(graph.position() - 0.03) < 1e-4
                            and graph.states[-1].velocity[0] == 0.0)
    assert sim_position(node) == pytest.approx(0.03, abs=1e-4)


def test_move_action_succeeds_with_feedback_and_ramps_slow_moves(graph: Graph) -> None:
    node = graph.start()
    feedback: list[float] = []
    result = wait_result(graph, send_goal(graph, 0.04, feedback=feedback))
    assert result.status == GoalStatus.STATUS_SUCCEEDED
    assert result.result.success, result.result.message
    assert result.result.final_position == pytest.approx(0.04, abs=1e-4)
    assert sim_position(node) == pytest.approx(0.04, abs=1e-4)
    assert feedback and all(0.0 <= x <= 0.04 + 1e-4 for x in feedback)

    # slower than the profile velocity: the node streams a ramp of set-points, each at most
    # 2 cycles x 0.02 m/s = 0.8 mm on, so a 10 mm move takes more than 12
    before = node.simulator.device.set_points
    result = wait_result(graph, send_goal(graph, 0.03, max_velocity=0.02))
    assert result.result.success, result.result.message
    assert result.result.final_position == pytest.approx(0.03, abs=1e-4)
    assert node.simulator.device.set_points - before > 12


def test_out_of_limit_targets_are_refused_with_a_reason(graph: Graph) -> None:
    node = graph.start(max_position=1.0)  # clamped to L of the packaged robot
    assert node.max_position == pytest.approx(0.16)
    set_points = node.simulator.device.set_points

    # invalid goals are accepted and aborted at once with the reason in the result (the
    # client hears why) and on /diagnostics; nothing moves
    for position, speed, why in ((0.17, 0.0, "outside soft limits"),
                                 (0.5, 0.0, "outside soft limits"),
                                 (math.nan, 0.0, "not a finite number"),
                                 (0.05, -1.0, "max_velocity"),
                                 (0.05, math.nan, "max_velocity")):
        result = wait_result(graph, send_goal(graph, position, max_velocity=speed))
        assert result.status == GoalStatus.STATUS_ABORTED
        assert not result.result.success
        assert result.result.message.startswith("bad goal: ") and why in result.result.message
        assert graph.spin_until(lambda why=why: why in graph.diagnostics[DIAG].message)
        assert graph.level() == DiagnosticStatus.WARN
    assert sim_position(node) == pytest.approx(0.0, abs=1e-6)

    graph.setpoint = -0.01
    assert graph.spin_until(lambda: "refused setpoint" in graph.diagnostics[DIAG].message)
    assert graph.level() == DiagnosticStatus.WARN
    assert node.simulator.device.set_points == set_points  # nothing was sent

    graph.setpoint = 0.01  # an accepted setpoint clears its warning
    assert graph.spin_until(lambda: "refused setpoint" not in graph.diagnostics[DIAG].message
                            and abs(graph.position() - 0.01) < 1e-4)
    graph.setpoint = None
    result = wait_result(graph, send_goal(graph, 0.02))  # an accepted goal clears its own
    assert result.result.success, result.result.message
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.OK)


def test_slow_joint_states_are_a_warn_until_their_rate_is_back(graph: Graph) -> None:
    node = graph.start(rate=50.0, min_state_rate=15.0)
    slow = threading.Event()
    read_state = node.axis.read_state

    def slow_read():  # a stage that answers in 0.2 s: at most 5 cycles per second
        if slow.is_set():
            time.sleep(0.2)
        return read_state()

    node.axis.read_state = slow_read
    slow.set()
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.WARN
                            and "insertion/joint_states at" in graph.diagnostics[DIAG].message)
    assert "below 15 Hz" in graph.diagnostics[DIAG].message
    slow.clear()
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.OK), \
        graph.diagnostics[DIAG].message
    assert "joint_states" not in graph.diagnostics[DIAG].message


def test_cancel_stops_the_axis(graph: Graph) -> None:
    node = graph.start()
    feedback: list[float] = []
    handle = send_goal(graph, 0.15, feedback=feedback)
    assert graph.spin_until(lambda: bool(feedback) and feedback[-1] > 0.005)
    cancel = handle.cancel_goal_async()
    assert graph.spin_until(cancel.done)
    result = wait_result(graph, handle)
    assert result.status == GoalStatus.STATUS_CANCELED
    assert not result.result.success
    assert "canceled" in result.result.message
    assert graph.spin_until(lambda: not node.simulator.device.moving)
    assert 0.005 < sim_position(node) < 0.1


@pytest.mark.parametrize("backend", ["canopen402", "zaber"])
def test_fault_shows_error_and_enable_clears_it(graph: Graph, backend: str) -> None:
    node = graph.start(backend=backend)
    node.simulator.device.inject_fault()
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.ERROR)
    assert "fault" in graph.diagnostics[DIAG].message

    result = wait_result(graph, send_goal(graph, 0.02))  # refused while faulted
    assert not result.result.success
    assert "not ready" in result.result.message

    client = graph.helper.create_client(Trigger, "insertion_driver/enable")
    assert graph.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    assert future.result().success, future.result().message
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.OK)
    result = wait_result(graph, send_goal(graph, 0.02))
    assert result.result.success, result.result.message


def test_unplug_shows_error_then_reconnects(graph: Graph) -> None:
    node = graph.start(backend="zaber")
    node.simulator.device.unplug()
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.ERROR)
    assert "disconnected" in graph.diagnostics[DIAG].message
    assert graph.spin_until(lambda: math.isnan(graph.position()))
    node.simulator.device.replug()
    assert graph.spin_until(lambda: graph.level() == DiagnosticStatus.OK)
    assert graph.spin_until(lambda: math.isfinite(graph.position()))


def test_console_script_exits_cleanly_on_sigint(graph: Graph, ros_env: dict[str, str]) -> None:
    proc = subprocess.Popen([str(SCRIPT), "--ros-args", "-p", "simulate:=true"], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert graph.spin_until(lambda: bool(graph.states)
                                and math.isfinite(graph.position()), timeout=20.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out


def _stamp_ns(stamp: Any) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class StampedErrors:
    """The node's stamps of the /diagnostics arrays whose insertion status is an ERROR that
    says ``text``; and the worker's cycles before one, counted by the joint states it
    stamped (the states come reliably and in order: once one stamped after the ERROR is
    here, so are those before it, or they were lost on the way, which only counts fewer)."""

    def __init__(self, graph: Graph, text: str) -> None:
        self.graph, self.text = graph, text
        self.stamps: list[int] = []
        graph.helper.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.stamps.extend(_stamp_ns(msg.header.stamp) for st in msg.status
                           if st.name == DIAG and st.level == DiagnosticStatus.ERROR
                           and self.text in st.message)

    def states_until_first(self) -> list[tuple[int, float]]:
        """(stamp, position) of every joint state received, once the first ERROR and a state
        stamped after it are here."""
        graph = self.graph
        assert graph.spin_until(lambda: bool(self.stamps)), graph.diagnostics.get(DIAG)

        def stamped() -> list[tuple[int, float]]:
            return [(_stamp_ns(m.header.stamp), m.position[0]) for m in graph.states]

        assert graph.spin_until(lambda: any(t > self.stamps[0] for t, _ in stamped()))
        return stamped()

    def cycles_between(self, since: int) -> int:
        """Joint states stamped after ``since`` and before the first ERROR."""
        states = self.states_until_first()
        return sum(1 for t, _ in states if since < t < self.stamps[0])


def test_device_side_stop_fails_the_action_at_once_and_is_reported(graph: Graph) -> None:
    """A stage that stops short with no fault flag (a device-side stop): the action fails
    as soon as the axis is seen stopped, not at its deadline, and /diagnostics say so.

    "At once" is counted in the axis worker's own cycles, by the node's stamps: between
    the first joint state at the final position and the ERROR, the worker publishes at most
    two more states (the device's busy flag may lag its position by a cycle). A loaded
    machine delays the states and the ERROR alike; a debounce or the deadline (7 s away)
    would put tens to hundreds of states in between."""
    node = graph.start(backend="zaber", diagnostics_period=5.0)  # no periodic rescue
    errors = StampedErrors(graph, "stopped short")
    feedback: list[float] = []
    handle = send_goal(graph, 0.15, feedback=feedback)
    assert graph.spin_until(lambda: bool(feedback) and feedback[-1] > 0.005)
    node.simulator.device.motor.stop()  # the device ends the move on its own
    stopped = node.get_clock().now().nanoseconds
    t_stopped = time.monotonic()
    result = wait_result(graph, handle)
    failed_after = time.monotonic() - t_stopped
    assert result.status == GoalStatus.STATUS_ABORTED
    assert "stopped short" in result.result.message
    rest = result.result.final_position
    assert rest < 0.14
    at_rest = min(t for t, x in errors.states_until_first()
                  if t >= stopped and abs(x - rest) <= 1e-7)
    between = errors.cycles_between(at_rest)
    assert between <= 2, (f"{between} worker cycles from the axis at rest to the ERROR "
                          f"({(errors.stamps[0] - at_rest) * 1e-9:.3f} s)")
    print(f"\ndevice-side stop: {between} cycles from rest to the ERROR; action aborted "
          f"{failed_after:.3f} s after the stop here")


def test_failed_setpoint_move_is_reported(graph: Graph) -> None:
    """A streaming setpoint has nobody waiting for its outcome: a stall (FS) during the
    move is an ERROR on /diagnostics naming the setpoint move, sent when it happens: the
    worker reads the fault flag in its next cycle and publishes at once, within 3 of its
    cycles of the stall by the node's stamps (the periodic status is 5 s away: 250)."""
    node = graph.start(backend="zaber", diagnostics_period=5.0)
    errors = StampedErrors(graph, "fault")
    graph.setpoint = 0.15
    assert graph.spin_until(lambda: graph.position() > 0.005)
    node.simulator.device.inject_fault("FS")
    stalled = node.get_clock().now().nanoseconds
    between = errors.cycles_between(stalled)
    assert "setpoint move to 0.15 m failed" in graph.diagnostics[DIAG].message
    assert between <= 3, f"{between} worker cycles from the stall to the ERROR"
    print(f"\nstall during a setpoint move: /diagnostics ERROR {between} cycles after it, "
          f"{(errors.stamps[0] - stalled) * 1e-9:.3f} s by the node's stamps")
