"""The stiffness scheduler commands depths the model says give the asked stiffness."""

from __future__ import annotations

import threading

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from tdct_model import TDCTModel, load_params  # noqa: E402
from tdct_model.stiffness import depth_for_compliance  # noqa: E402
from tdct_ros.stiffness_scheduler_node import StiffnessSchedulerNode  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402


def test_compliance_mode_holds_the_depth_for_the_target(ros_context):
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="compliance"), Parameter("target_compliance", value=0.12),
        Parameter("max_speed", value=1.0), Parameter("rate", value=50.0)])
    client = Node("feeder", context=ros_context)
    setpoints = Collector()
    client.create_subscription(Float64, "/tdct/insertion/setpoint", setpoints, 10)
    pub = client.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
    expected = depth_for_compliance(TDCTModel(load_params()), [3, 0, 0, 0], 0.12).depth
    stop = threading.Event()
    with Spinner(ros_context, node, client):
        def feed():
            while not stop.is_set():
                pub.publish(JointState(name=[f"tendon_{i}" for i in range(1, 5)],
                                       position=[0.0] * 4, effort=[3.0, 0.0, 0.0, 0.0]))
                stop.wait(0.05)

        t = threading.Thread(target=feed, daemon=True)
        t.start()
        try:
            setpoints.wait_for(lambda m: m and abs(m[-1].data - expected) < 1e-4)
        finally:
            stop.set()
            t.join()
    node.destroy_node()
    client.destroy_node()


def test_profile_mode_is_slew_limited_and_bad_parameters_are_refused(ros_context):
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="profile"), Parameter("profile_times", value=[0.0, 1.0]),
        Parameter("profile_depths", value=[0.12, 0.12]), Parameter("max_speed", value=0.05),
        Parameter("rate", value=50.0)])
    client = Node("listener", context=ros_context)
    setpoints = Collector()
    client.create_subscription(Float64, "/tdct/insertion/setpoint", setpoints, 10)
    with Spinner(ros_context, node, client):
        msgs = setpoints.wait_for(lambda m: len(m) >= 10)
        values = [m.data for m in msgs]
        steps = [b - a for a, b in zip(values, values[1:], strict=False)]
        assert all(0 <= s <= 0.05 * 0.2 for s in steps)  # never faster than max_speed
        assert values[0] == pytest.approx(0.12)  # first setpoint starts at the goal
        res = node.set_parameters([Parameter("mode", value="sideways")])
        assert not res[0].successful and "mode must be one of" in res[0].reason
        res = node.set_parameters([Parameter("d_max", value=0.5)])
        assert not res[0].successful and "d_max" in res[0].reason
    node.destroy_node()
    client.destroy_node()
