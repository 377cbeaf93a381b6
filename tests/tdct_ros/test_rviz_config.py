"""share/tdct_ros/rviz/tdct.rviz against the nodes that feed it (RViz2 is not installable here).

The .rviz file is YAML: every display's topic must be one the suite's nodes really publish
(asked from the node objects themselves, not from a list in this test), with the message type
the RViz display class takes, and a QoS RViz can subscribe with; the fixed frame must be the
frame the nodes stamp (tdct_base, their frame_id parameter). The tip target has no publisher
in the suite (a user or the runner sends it), so it is checked against DESIGN.md's contract.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    HistoryPolicy,
    QoSCompatibility,
    QoSProfile,
    ReliabilityPolicy,
    qos_check_compatible,
)

from .conftest import _reserve_domain  # noqa: E402

pytestmark = pytest.mark.ros

RVIZ = Path(sys.prefix) / "share" / "tdct_ros" / "rviz" / "tdct.rviz"
# message type of each rviz_default_plugins display class used (RViz2's own)
DISPLAY_TYPES = {
    "rviz_default_plugins/Path": "nav_msgs/msg/Path",
    "rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
    "rviz_default_plugins/Marker": "visualization_msgs/msg/Marker",
    "rviz_default_plugins/Pose": "geometry_msgs/msg/PoseStamped",
}
# DESIGN.md: "tip/target | geometry_msgs/PoseStamped | user / runner -> tip controller"
CONTRACT = {"/tdct/tip/target": "geometry_msgs/msg/PoseStamped"}


def _type_name(cls: type) -> str:
    module = cls.__module__.split(".")
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def _displays() -> list[dict]:
    config = yaml.safe_load(RVIZ.read_text())
    return config["Visualization Manager"]["Displays"]


def _rviz_qos(topic: dict) -> QoSProfile:
    return QoSProfile(
        depth=int(topic["Depth"]),
        history={"Keep Last": HistoryPolicy.KEEP_LAST,
                 "Keep All": HistoryPolicy.KEEP_ALL}[topic["History Policy"]],
        reliability={"Reliable": ReliabilityPolicy.RELIABLE,
                     "Best Effort": ReliabilityPolicy.BEST_EFFORT}[topic["Reliability Policy"]],
        durability={"Volatile": DurabilityPolicy.VOLATILE,
                    "Transient Local": DurabilityPolicy.TRANSIENT_LOCAL}[
                        topic["Durability Policy"]])


@pytest.fixture(scope="module")
def published(request):
    """topic -> (type, QoS) of every publisher of the model and FBGS nodes (built, not run)."""
    from tdct_ros.fbgs_node import FbgsNode
    from tdct_ros.model_node import ModelNode

    ctx = rclpy.context.Context()
    nodes = []
    # (a domain of its own: a module fixture runs before the test's ROS_DOMAIN_ID is set, and
    # rclpy's default domain is 0, a lab's own)
    with _reserve_domain() as did:
        rclpy.init(context=ctx, domain_id=did)
        try:
            nodes.append(ModelNode(context=ctx))
            # no simulator and nothing listening on the port: the publishers exist all the same
            nodes.append(FbgsNode(context=ctx, parameter_overrides=[
                Parameter("simulate", value=False), Parameter("port", value=9)]))
            out = {"frame_ids": {n.get_name(): n.get_parameter("frame_id").value
                                 for n in nodes}}
            for n in nodes:
                for pub in n.publishers:
                    out[pub.topic_name] = (_type_name(pub.msg_type), pub.qos_profile)
            yield out
        finally:
            for n in nodes:
                n.destroy_node()
            rclpy.try_shutdown(context=ctx)


def test_the_fixed_frame_is_the_frame_the_nodes_stamp(published):
    config = yaml.safe_load(RVIZ.read_text())
    assert config["Visualization Manager"]["Global Options"]["Fixed Frame"] == "tdct_base"
    assert set(published["frame_ids"].values()) == {"tdct_base"}, published["frame_ids"]


def test_the_shapes_markers_and_tip_target_are_shown():
    topics = {d["Topic"]["Value"] for d in _displays() if "Topic" in d}
    assert {"/tdct/shape/predicted_path", "/tdct/shape/measured_path", "/tdct/shape/markers",
            "/tdct/tip/target"} <= topics


@pytest.mark.parametrize("display", [d for d in _displays() if "Topic" in d],
                         ids=lambda d: d["Name"])
def test_every_display_subscribes_to_a_published_topic_of_its_type(display, published):
    topic = display["Topic"]["Value"]
    expected = DISPLAY_TYPES[display["Class"]]
    if topic in CONTRACT:
        assert CONTRACT[topic] == expected
        return
    assert topic in published, f"{display['Name']}: no node publishes {topic}"
    msg_type, pub_qos = published[topic]
    assert msg_type == expected, f"{display['Name']}: {topic} is {msg_type}, display {expected}"
    # (WARNING = a policy left at system_default, which cannot be judged offline)
    compat, reason = qos_check_compatible(pub_qos, _rviz_qos(display["Topic"]))
    assert compat != QoSCompatibility.ERROR, f"{display['Name']}: {reason}"


def test_the_qos_check_catches_a_display_that_would_stay_empty():
    """A best-effort publisher and RViz's default reliable subscription never connect."""
    display = next(d for d in _displays() if d["Class"] == "rviz_default_plugins/Path")
    best_effort = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    compat, _ = qos_check_compatible(best_effort, _rviz_qos(display["Topic"]))
    assert compat == QoSCompatibility.ERROR
