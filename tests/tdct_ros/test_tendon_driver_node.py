"""tendon_driver_node against its simulators, in process (own Context, real DDS on loopback).

The tension loop is closed across the ROS graph as on the simulated rig: this test plays the
force sensor node, publishing ``force/tendon_<i>`` from a spring model of the positions the
driver publishes on ``tendons/joint_states`` (the axis positions come from the real driver
talking to the simulated drives).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time import Time  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from tdct_msgs.msg import TensionSetpoint  # noqa: E402

from hw_drivers.errors import DriverTimeout  # noqa: E402
from tdct_ros.tendon_driver_node import ForceStale, TendonDriverNode, TopicForceReader  # noqa: E402

from .ros_helpers import AXIS_TEST_PARAMS, DriverGraph  # noqa: E402

STIFFNESS = 2000.0  # N/m, the force sensor node's documented default spring
FAST = {**AXIS_TEST_PARAMS, "max_velocity": 0.02, "acceleration": 0.5}


def diag_name(i: int) -> str:
    return f"tdct/tendon_driver/tendon_{i}"


class Graph(DriverGraph):
    """The node under test and the helper node playing the force sensor, in one executor
    (single-threaded, as the node runs in production: see tdct_ros/node_support.py)."""

    STATES = "tendons/joint_states"

    def __init__(self, context: Any) -> None:
        super().__init__(context, "tendon_test")
        self.spring = False  # publish spring forces from the joint states
        self.stiffening = 1.0  # times STIFFNESS: a tendon that stiffens pulls harder
        self.stamp_lag = 0.0  # s: the forces' header stamps this much before the states'
        self._force_pubs = [self.helper.create_publisher(WrenchStamped, f"force/tendon_{i}", 10)
                            for i in range(1, 5)]
        self._setpoint_pub = self.helper.create_publisher(
            TensionSetpoint, "tendons/tension_setpoint", 10)

    def _on_state(self, msg: JointState) -> None:
        super()._on_state(msg)
        if not self.spring:
            return
        for pub, x in zip(self._force_pubs, msg.position, strict=False):
            if math.isfinite(x):
                out = WrenchStamped()
                out.header.stamp = (Time.from_msg(msg.header.stamp)
                                    - Duration(seconds=self.stamp_lag)).to_msg()
                out.wrench.force.z = STIFFNESS * self.stiffening * max(0.0, x)
                pub.publish(out)

    def _publish_setpoint(self, value: list[float]) -> None:
        self._setpoint_pub.publish(TensionSetpoint(tensions=value))

    def start(self, **params: Any) -> TendonDriverNode:
        """The node, once every axis is connected (diagnostics OK) and states arrive."""
        overrides = [Parameter(k, value=v) for k, v in {**FAST, **params}.items()]
        node = TendonDriverNode(context=self.context, parameter_overrides=overrides)
        self.nodes.append(node)
        self.executor.add_node(node)
        assert self.spin_until(lambda: all(self.level(i) == DiagnosticStatus.OK
                                           for i in range(1, node.count + 1))
                               and bool(self.states)
                               and all(math.isfinite(x) for x in self.states[-1].position))
        return node

    def level(self, i: int) -> bytes | None:
        return self.status_level(diag_name(i))

    def message(self, i: int) -> str:
        return self.diagnostics[diag_name(i)].message


@pytest.fixture
def graph(ros_context: Any) -> Any:
    g = Graph(ros_context)
    yield g
    g.close()


def sim_position(node: TendonDriverNode, i: int) -> float:
    """Tendon ``i``'s (1-based) simulated drive position in m, from the simulator itself."""
    return node.simulators[i - 1].device.position_counts / node.axes[i - 1].config.counts_per_m


@pytest.mark.parametrize("backend", ["canopen402", "tmcl"])
def test_publishes_positions_even_without_force(graph: Graph, backend: str) -> None:
    graph.start(backend=backend)
    msg = graph.states[-1]
    assert msg.name == ["tendon_1", "tendon_2", "tendon_3", "tendon_4"]
    assert msg.position == pytest.approx([0.0] * 4, abs=1e-6)
    assert msg.velocity == pytest.approx([0.0] * 4, abs=1e-6)
    assert all(math.isnan(e) for e in msg.effort)  # no force topic yet


def test_tension_loop_settles_through_the_ros_graph(graph: Graph) -> None:
    # cut-off above the highest setpoint by more than the loop's overshoot on a loaded machine
    node = graph.start(max_tension=12.0)
    graph.spring = True
    target = [1.0, 3.0, 6.0, 9.5]
    graph.setpoint = target
    window = 10

    def settled() -> bool:
        recent = graph.states[-window:]
        return len(recent) == window and all(
            abs(STIFFNESS * max(0.0, x) - t) < 0.05
            for msg in recent for x, t in zip(msg.position, target, strict=True))

    assert graph.spin_until(settled, timeout=15.0)
    effort = graph.states[-1].effort
    assert effort == pytest.approx(target, abs=0.1)  # the forces it reads, one sample late
    for i, t in enumerate(target, start=1):
        assert STIFFNESS * sim_position(node, i) == pytest.approx(t, abs=0.05)
        assert graph.level(i) == DiagnosticStatus.OK


def test_the_force_messages_stamps_set_the_loop_delay_and_its_gain_scale(graph: Graph) -> None:
    """Forces measured 0.25 s before they arrive (their header stamps; a starved sensor node
    or link): the loop counts that delay, scales its gains to delay_reference / delay, says
    both on /diagnostics, and still settles on the setpoint (slower)."""
    node = graph.start(max_tension=12.0, force_timeout=1.0)
    graph.spring = True
    graph.stamp_lag = 0.25
    target = [2.0, 0.0, 0.0, 0.0]
    graph.setpoint = target

    def delay_seen() -> bool:
        values = graph.diagnostics.get(diag_name(1))
        kv = {} if values is None else {v.key: v.value for v in values.values}
        return float(kv.get("loop_delay_ms", "0")) >= 250.0 and \
            float(kv.get("gain_scale", "1")) <= 0.2

    assert graph.spin_until(delay_seen, timeout=15.0), graph.diagnostics.get(diag_name(1))
    assert node.controllers[0].gain_scale == pytest.approx(0.05 / node.controllers[0].delay)
    assert graph.spin_until(lambda: abs(STIFFNESS * sim_position(node, 1) - 2.0) < 0.05,
                            timeout=30.0)


def test_bad_setpoints_are_refused_with_a_warning(graph: Graph) -> None:
    node = graph.start()
    graph.spring = True
    for bad, reason in (([11.0, 0.0, 0.0, 0.0], "outside [0, 10.0) N"),
                        ([math.nan, 0.0, 0.0, 0.0], "outside"),
                        ([-1.0, 0.0, 0.0, 0.0], "outside"),
                        ([1.0], "expected 4 tensions, got 1")):
        graph.setpoint = bad
        assert graph.spin_until(lambda r=reason: graph.level(1) == DiagnosticStatus.WARN
                                and r in graph.message(1)), graph.message(1)
        assert "refused tension setpoint" in graph.message(1)
    assert [sim_position(node, i) for i in range(1, 5)] == pytest.approx([0.0] * 4, abs=1e-6)
    graph.setpoint = [0.5, 0.5, 0.5, 0.5]  # a good setpoint clears the warning
    assert graph.spin_until(lambda: all(graph.level(i) == DiagnosticStatus.OK
                                        for i in range(1, 5)))


def _quiet(graph: Graph, node: TendonDriverNode) -> None:
    """Stop the setpoint stream and let the ones in flight land (one landing later would
    re-arm the loop): no new one over 10 states (0.2 s; they came at 20 Hz)."""
    graph.setpoint = None
    last = [node.loops[0].commands, len(graph.states)]

    def quiet() -> bool:
        if node.loops[0].commands != last[0]:
            last[:] = [node.loops[0].commands, len(graph.states)]
        return len(graph.states) > last[1] + 10

    assert graph.spin_until(quiet)


def test_stale_force_stops_the_axis(graph: Graph) -> None:
    node = graph.start(force_timeout=0.2)
    graph.spring = True
    graph.setpoint = [8.0, 0.0, 0.0, 0.0]  # 4 mm of pull
    assert graph.spin_until(lambda: sim_position(node, 1) > 0.001)
    graph.spring = False  # the force sensor goes silent mid-pull
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.ERROR)
    assert "force watchdog" in graph.message(1)
    assert graph.spin_until(lambda: not node.simulators[0].device.moving)
    assert sim_position(node, 1) < 0.0035
    # (the ERROR goes out the moment the watchdog trips; the next state carries the NaN)
    assert graph.spin_until(lambda: math.isnan(graph.states[-1].effort[0]))
    # the samples come back with nobody commanding: a WARN, the axis still stopped; the next
    # setpoint re-arms the loop (OK). The setpoints in flight land first (one landing after
    # the samples are back would re-arm the loop straight to OK)
    _quiet(graph, node)
    graph.spring = True
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.WARN)
    assert "re-arms" in graph.message(1)
    assert not node.simulators[0].device.moving
    graph.setpoint = [8.0, 0.0, 0.0, 0.0]
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.OK)


def test_a_cut_off_stays_an_error_until_enable_acknowledges_it(graph: Graph) -> None:
    """A tension cut-off with nobody commanding (a commander that refuses faulted drivers,
    like the tip controller, sends no setpoint): ERROR, the axis stopped, for as long as
    nobody acts; ``~/enable`` acknowledges it (WARN, the axis still stopped), and the next
    setpoint first lets the tendon go below the cut-off, then drives it to the setpoint."""
    node = graph.start(max_tension=6.0)
    graph.spring = True
    graph.setpoint = [4.0, 0.0, 0.0, 0.0]  # 2 mm of pull
    assert graph.spin_until(lambda: abs(graph.states[-1].effort[0] - 4.0) < 0.2)
    _quiet(graph, node)
    graph.stiffening = 2.0  # the reading doubles, above the 6 N cut-off
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.ERROR)
    assert "above cut-off 6.0 N" in graph.message(1) and "~/enable" in graph.message(1)
    assert graph.spin_until(lambda: not node.simulators[0].device.moving)
    held = sim_position(node, 1)
    n = len(graph.states)
    assert graph.spin_until(lambda: len(graph.states) > n + 20)  # 1 s: nobody acts, it stays
    assert graph.level(1) == DiagnosticStatus.ERROR
    assert sim_position(node, 1) == pytest.approx(held, abs=1e-6)

    client = graph.helper.create_client(Trigger, "tendon_driver/enable")
    assert graph.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    assert future.result().success, future.result().message
    assert "tendon_1: cut-off acknowledged" in future.result().message
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.WARN)
    assert "cut-off acknowledged at" in graph.message(1) and "below 6.0 N" in graph.message(1)
    assert sim_position(node, 1) == pytest.approx(held, abs=1e-6)  # still stopped

    graph.setpoint = [4.0, 0.0, 0.0, 0.0]  # re-arms: released below 6 N, then to 4 N
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.OK)
    assert graph.spin_until(lambda: abs(graph.states[-1].effort[0] - 4.0) < 0.2)
    assert sim_position(node, 1) < held - 0.0005  # (the stiffer tendon: 1 mm for 4 N)


def test_fault_and_unplug_show_error_per_axis_then_recover(graph: Graph) -> None:
    node = graph.start()
    node.simulators[0].device.inject_fault()
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.ERROR)
    assert "fault" in graph.message(1)
    assert graph.level(2) == DiagnosticStatus.OK

    client = graph.helper.create_client(Trigger, "tendon_driver/enable")
    assert graph.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert graph.spin_until(future.done)
    assert future.result().success, future.result().message
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.OK)

    node.simulators[1].device.unplug()
    assert graph.spin_until(lambda: graph.level(2) == DiagnosticStatus.ERROR)
    assert "disconnected" in graph.message(2)
    assert graph.spin_until(lambda: math.isnan(graph.states[-1].position[1]))
    node.simulators[1].device.replug()
    assert graph.spin_until(lambda: graph.level(2) == DiagnosticStatus.OK)
    assert graph.spin_until(lambda: math.isfinite(graph.states[-1].position[1]))


def test_slow_joint_states_are_a_warn_until_their_rate_is_back(graph: Graph) -> None:
    node = graph.start(rate=50.0, min_state_rate=15.0)
    slow = threading.Event()
    axis = node.axes[0]  # its worker thread publishes the joint states
    read_state = axis.read_state

    def slow_read():  # a bus that answers in 0.2 s: at most 5 cycles per second
        if slow.is_set():
            time.sleep(0.2)
        return read_state()

    axis.read_state = slow_read
    assert "joint_states" not in graph.message(1)
    slow.set()
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.WARN
                            and "tendons/joint_states at" in graph.message(1))
    assert "below 15 Hz" in graph.message(1), graph.message(1)
    slow.clear()
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.OK)
    assert "joint_states" not in graph.message(1)


def test_bad_parameters_raise_value_error(ros_context: Any) -> None:
    for params, match in (({"node_ids": [1, 2]}, "node_ids needs 4 entries"),
                          ({"node_ids": [1, 1, 2, 3]}, "distinct"),
                          ({"backend": "zaber"}, "backend must be one of"),
                          ({"min_position": 0.03}, "min_position must be < max_position"),
                          ({"rate": 20.0, "min_state_rate": 30.0},
                           "min_state_rate .* must not exceed rate")):
        overrides = [Parameter(k, value=v) for k, v in {**FAST, **params}.items()]
        with pytest.raises(ValueError, match=match):
            TendonDriverNode(context=ros_context, parameter_overrides=overrides)


def test_gains_and_cut_off_change_at_run_time(graph: Graph) -> None:
    node = graph.start()
    graph.spring = True
    assert node.set_parameters([Parameter("kp", value=0.01),
                                Parameter("max_tension", value=5.0)])[0].successful
    assert all(c.gains.kp == 0.01 and c.max_tension == 5.0 for c in node.controllers)
    assert not node.set_parameters([Parameter("max_speed", value=0.0)])[0].successful
    assert not node.set_parameters([Parameter("backend", value="tmcl")])[0].successful
    graph.setpoint = [6.0, 0.0, 0.0, 0.0]  # above the new cut-off: refused
    assert graph.spin_until(lambda: graph.level(1) == DiagnosticStatus.WARN
                            and "outside [0, 5.0) N" in graph.message(1)), graph.message(1)
    assert node.loops[0].commands == 0
    assert sim_position(node, 1) == pytest.approx(0.0, abs=1e-6)


def test_force_reader_watchdog() -> None:
    now = [0.0]
    reader = TopicForceReader(0.2, clock=lambda: now[0])
    with pytest.raises(ForceStale, match="no force sample"):
        reader.read(0.0)
    reader.push(1.5)
    assert reader.read(0.0).force == 1.5
    now[0] = 0.1
    assert reader.read(0.0).force == 1.5  # no newer sample, the last is still fresh
    assert reader.latest() == 1.5
    now[0] = 0.3
    with pytest.raises(DriverTimeout, match="force_timeout"):
        reader.read(0.0)
    assert math.isnan(reader.latest())
