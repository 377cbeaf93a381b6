"""The recorder writes a readable MCAP bag and publishes Eq. (39) shape error."""

from __future__ import annotations

import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from tdct_msgs.msg import RobotShape, ShapeError  # noqa: E402

from tdct_model import TDCTModel, load_params  # noqa: E402
from tdct_model.shape_error import shape_error  # noqa: E402
from tdct_ros.bag_io import BagReader  # noqa: E402
from tdct_ros.conversions import shape_from_arrays  # noqa: E402
from tdct_ros.recorder_node import RecorderNode  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402


def test_records_shapes_and_publishes_shape_error(ros_context, tmp_path):
    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("bag_name", value="run1")])
    client = Node("feeder", context=ros_context)
    model = TDCTModel(load_params())
    pred = model.solve([5, 0, 0, 0], 0.05)
    meas_pos = pred.positions + np.array([0.0, 0.001, 0.0])  # a known 1 mm offset
    header = Header(frame_id="tdct_base")
    pred_msg = shape_from_arrays(header, pred.s, pred.positions, pred.rotations)
    meas_msg = shape_from_arrays(header, pred.s, meas_pos, None)
    errors = Collector()
    client.create_subscription(ShapeError, "/tdct/shape/error", errors, 10)
    pub_p = client.create_publisher(RobotShape, "/tdct/shape/predicted", 10)
    pub_m = client.create_publisher(RobotShape, "/tdct/shape/measured", 10)
    stop = threading.Event()
    with Spinner(ros_context, node, client):
        def feed():
            while not stop.is_set():
                pub_p.publish(pred_msg)
                pub_m.publish(meas_msg)
                stop.wait(0.05)

        t = threading.Thread(target=feed, daemon=True)
        t.start()
        try:
            errors.wait_for(lambda m: len(m) >= 3)
        finally:
            stop.set()
            t.join()
    node.destroy_node()  # writes what is queued, closes the bag
    counts = node.counts
    client.destroy_node()
    err = errors.messages[-1]
    expected = shape_error(pred.s, meas_pos, pred.s, pred.positions)
    assert err.rmse == pytest.approx(expected.rmse) == pytest.approx(0.001)
    assert err.tip_error == pytest.approx(0.001)
    assert err.point_count == len(pred.s)
    # the bag holds what was counted, readable with the same types
    bag = BagReader(tmp_path / "run1")
    topics = bag.topics()
    assert topics["/tdct/shape/predicted"] == counts["/tdct/shape/predicted"] > 0
    assert topics["/tdct/shape/error"] >= 1
    first = next(m for topic, _, m in bag.messages(["/tdct/shape/measured"]))
    got = np.array([[p.position.x, p.position.y, p.position.z] for p in first.poses])
    np.testing.assert_allclose(got, meas_pos)
    assert (tmp_path / "run1" / "metadata.yaml").exists()
    assert list((tmp_path / "run1").glob("*.mcap"))


def test_a_frame_is_compared_with_the_prediction_for_the_inputs_in_force(ros_context,
                                                                       tmp_path):
    """Pairing by stamps, not arrival: predictions A (t = 1 s) and B (t = 2 s) arrive before
    a frame measured at t = 1.5 s that equals A's shape: it is compared with A (error 0),
    although B was the newest prediction when it arrived; a frame at t = 2.5 s waits for a
    prediction stamped after it (C, t = 3 s) and is then compared with B."""
    from builtin_interfaces.msg import Time  # noqa: PLC0415

    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("bag_name", value="pair"),
        Parameter("max_prediction_age", value=5.0)])
    client = Node("feeder_pair", context=ros_context)
    model = TDCTModel(load_params())
    a, b = model.solve([0, 0, 0, 0], 0.05), model.solve([8, 0, 0, 0], 0.05)

    def shape(res, sec, nsec=0):
        header = Header(frame_id="tdct_base", stamp=Time(sec=sec, nanosec=nsec))
        return shape_from_arrays(header, res.s, res.positions, res.rotations)

    errors = Collector()
    client.create_subscription(ShapeError, "/tdct/shape/error", errors, 10)
    qos = 50
    pub_p = client.create_publisher(RobotShape, "/tdct/shape/predicted", qos)
    pub_m = client.create_publisher(RobotShape, "/tdct/shape/measured", qos)
    with Spinner(ros_context, node, client):
        ticker, deadline = threading.Event(), 200
        while min(pub_p.get_subscription_count(), pub_m.get_subscription_count()) < 1:
            assert deadline > 0, "the recorder never subscribed"
            deadline -= 1
            ticker.wait(0.05)  # (discovery: no message to wait on yet)
        pub_p.publish(shape(a, 1))
        pub_p.publish(shape(b, 2))
        pub_m.publish(shape(a, 1, 500_000_000))
        errors.wait_for(lambda m: len(m) >= 1)
        pub_m.publish(shape(b, 2, 500_000_000))
        pub_p.publish(shape(a, 3))
        errors.wait_for(lambda m: len(m) >= 2)
    node.destroy_node()
    client.destroy_node()
    first, second = errors.messages[:2]
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (1, 500_000_000)
    assert first.rmse == pytest.approx(0.0, abs=1e-12)
    assert (second.header.stamp.sec, second.header.stamp.nanosec) == (2, 500_000_000)
    assert second.rmse == pytest.approx(0.0, abs=1e-12)
    gap = shape_error(a.s, a.positions, b.s, b.positions).rmse
    assert gap > 1e-3  # (pairing by arrival would have reported this)


def test_unknown_topic_is_a_clear_error(ros_context, tmp_path):
    with pytest.raises(ValueError, match="unknown topic"):
        RecorderNode(context=ros_context, parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path)),
            Parameter("topics", value=["shape/measured", "/chatter"])])


def test_an_existing_bag_is_refused_by_name_and_left_as_it_was(ros_context, tmp_path):
    """A bag is never written over: the recorder refuses at start with the field and the
    path (a ValueError: run_node prints it on one line and exits 2), the old bag untouched."""
    old = tmp_path / "bag"
    old.mkdir()
    (old / "metadata.yaml").write_text("an earlier run\n")
    with pytest.raises(ValueError, match=r"output_dir/bag_name: .*bag exists already"):
        RecorderNode(context=ros_context, parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path)), Parameter("bag_name", value="bag")])
    assert sorted(p.name for p in old.iterdir()) == ["metadata.yaml"]
    assert (old / "metadata.yaml").read_text() == "an earlier run\n"


def test_subscribes_with_the_qos_its_publishers_offer(ros_context, tmp_path):
    """As ``ros2 bag record``: a topic whose publishers are all reliable is recorded
    reliably, a best-effort one best effort (a reliable request would match nothing), and a
    later publisher the recording cannot match is reported, not ignored."""
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415
    from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415
    from std_msgs.msg import Float64  # noqa: PLC0415

    from tdct_ros.node_support import LATCHED_QOS  # noqa: PLC0415

    feeder = Node("qos_feeder", context=ros_context)
    reliable = feeder.create_publisher(Float64, "/tdct/insertion/setpoint", 10)
    sensor = feeder.create_publisher(
        WrenchStamped, "/tdct/force/tendon_1",
        QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    # a latched value published once, before the recorder exists: recorded all the same
    latched = feeder.create_publisher(WrenchStamped, "/tdct/model/tip_wrench", LATCHED_QOS)
    latched.publish(WrenchStamped())
    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("bag_name", value="qos"),
        Parameter("topics", value=["insertion/setpoint", "force/tendon_1",
                                   "model/tip_wrench"])])
    diags = Collector()
    feeder.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)

    def recorder_reliability(topic: str):
        infos = [i for i in feeder.get_subscriptions_info_by_topic(topic)
                 if i.node_name == "recorder"]
        return infos[0].qos_profile.reliability if infos else None

    stop = threading.Event()
    with Spinner(ros_context, node, feeder):
        def feed():
            while not stop.is_set():
                reliable.publish(Float64(data=0.01))
                sensor.publish(WrenchStamped())
                stop.wait(0.02)

        t = threading.Thread(target=feed, daemon=True)
        t.start()
        try:
            assert diags.wait_for(lambda _m: node.counts.get("/tdct/insertion/setpoint", 0) >= 5
                                  and node.counts.get("/tdct/force/tendon_1", 0) >= 5
                                  and node.counts.get("/tdct/model/tip_wrench", 0) == 1)
            assert recorder_reliability("/tdct/insertion/setpoint") == ReliabilityPolicy.RELIABLE
            assert recorder_reliability("/tdct/force/tendon_1") == ReliabilityPolicy.BEST_EFFORT
            # a best-effort publisher joins the reliable recording: named on /diagnostics
            feeder.create_publisher(Float64, "/tdct/insertion/setpoint", QoSProfile(
                depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))

            def warned(msgs) -> bool:
                return any(st.name == "tdct/recorder" and st.level == b"\x01"
                           and "does not match" in st.message
                           for m in msgs for st in m.status)

            assert diags.wait_for(warned)
        finally:
            stop.set()
            t.join()
    node.destroy_node()
    feeder.destroy_node()
    topics = BagReader(tmp_path / "qos").topics()
    assert topics["/tdct/insertion/setpoint"] >= 5 and topics["/tdct/force/tendon_1"] >= 5
    assert topics["/tdct/model/tip_wrench"] == 1


def test_default_output_is_ros_home_tdct_bags_never_the_cwd(ros_context, tmp_path,
                                                             monkeypatch):
    """Unless told (output_dir), bags go to $ROS_HOME/tdct_bags/tdct_<UTC time>, ROS_HOME
    defaulting to ~/.ros; two recorders started in the same second get two bags (the clock
    held at one second: two real starts could straddle a second's boundary, as in CI)."""
    import datetime as dt  # noqa: PLC0415

    from tdct_ros import recorder_node  # noqa: PLC0415

    class OneSecond(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return dt.datetime(2026, 12, 24, 8, 17, 19, tzinfo=tz)

    monkeypatch.setattr(recorder_node, "datetime", OneSecond)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("ROS_HOME", str(tmp_path / "ros_home"))
    nodes = [RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("topics", value=["insertion/setpoint"])]) for _ in range(2)]
    monkeypatch.delenv("ROS_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    nodes.append(RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("topics", value=["insertion/setpoint"])]))
    for n in nodes:
        n.destroy_node()
    a, b, c = (n.bag_path for n in nodes)
    assert a.parent == b.parent == tmp_path / "ros_home" / "tdct_bags"
    assert c.parent == tmp_path / "home" / ".ros" / "tdct_bags"
    assert a.name == "tdct_20261224T081719"
    assert a != b and b.name.startswith(a.name)
    assert all((p / "metadata.yaml").is_file() for p in (a, b, c))
    assert not (tmp_path / "bags").exists()


@pytest.mark.parametrize(("name", "value"), [("max_bag_size", -1),
                                              ("max_bag_duration", -5.0),
                                              ("min_free_space", -1)])
def test_split_and_space_parameters_refuse_values_out_of_range(ros_context, tmp_path, name,
                                                               value):
    from rclpy.exceptions import InvalidParameterValueException  # noqa: PLC0415

    with pytest.raises(InvalidParameterValueException):
        RecorderNode(context=ros_context, parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path)), Parameter(name, value=value)])


def test_the_recorder_splits_at_max_bag_size_into_one_bag(ros_context, tmp_path):
    """max_bag_size (as ros2 bag record --max-bag-size): 8 KiB files of ~1.2 kB joint
    states; every file listed in metadata.yaml, the bag read as one holds every message."""
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415

    from tdct_ros.bag_io import mcap_files, read_metadata_yaml  # noqa: PLC0415

    node = RecorderNode(context=ros_context, parameter_overrides=[
        Parameter("output_dir", value=str(tmp_path)), Parameter("bag_name", value="split"),
        Parameter("topics", value=["tendons/joint_states"]),
        Parameter("chunk_size", value=4096), Parameter("max_bag_size", value=8192)])
    feeder = Node("split_feeder", context=ros_context)
    pub = feeder.create_publisher(JointState, "/tdct/tendons/joint_states", 50)
    diags = Collector()
    feeder.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)
    msg = JointState(name=["t1"] * 50, position=[0.0] * 50, velocity=[0.0] * 50,
                     effort=[1.0] * 50)
    stop = threading.Event()
    with Spinner(ros_context, node, feeder):
        def feed():
            while not stop.is_set():
                pub.publish(msg)
                stop.wait(0.005)

        t = threading.Thread(target=feed, daemon=True)
        t.start()
        try:
            assert diags.wait_for(
                lambda _m: node.counts.get("/tdct/tendons/joint_states", 0) >= 200)
        finally:
            stop.set()
            t.join()
    node.destroy_node()
    feeder.destroy_node()
    bag = tmp_path / "split"
    files = mcap_files(bag)
    meta = read_metadata_yaml(bag)
    assert len(files) >= 5
    assert meta["relative_file_paths"] == [f.name for f in files] == [
        f"split_{k}.mcap" for k in range(len(files))]
    recorded = node.counts["/tdct/tendons/joint_states"]
    assert [e["message_count"] for e in meta["files"]].count(0) <= 1  # (the last may be)
    assert meta["message_count"] == sum(e["message_count"] for e in meta["files"]) == recorded
    assert BagReader(bag).topics()["/tdct/tendons/joint_states"] == recorded
