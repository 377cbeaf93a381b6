"""The model node over real DDS: services, the prediction stream, bad requests, shutdown."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Point, PoseStamped, Vector3, Wrench  # noqa: E402
from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tdct_msgs.msg import Actuation, RobotShape  # noqa: E402
from tdct_msgs.srv import ComputeCompliance, SolveForward, SolveInverse  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from tdct_model import TDCTModel, compliance, load_params  # noqa: E402
from tdct_ros.conversions import shape_arrays  # noqa: E402
from tdct_ros.model_node import ModelNode  # noqa: E402

from .ros_helpers import Collector, Spinner, call  # noqa: E402

VENV_BIN = Path(sys.executable).parent


@pytest.fixture
def graph(ros_context):
    node = ModelNode(context=ros_context)
    client = Node("test_client", context=ros_context)
    with Spinner(ros_context, node, client) as spinner:
        yield node, client, spinner
    client.destroy_node()
    node.destroy_node()


def forward_request(tensions, depth, force=(0, 0, 0)):
    req = SolveForward.Request()
    req.tendon_tensions = [float(t) for t in tensions]
    req.insertion_depth = float(depth)
    req.tip_wrench = Wrench(force=Vector3(x=float(force[0]), y=float(force[1]),
                                          z=float(force[2])))
    return req


def test_forward_service_equals_the_library_bit_for_bit(graph):
    _, client, _ = graph
    cli = client.create_client(SolveForward, "/tdct/model/solve_forward")
    resp = call(cli, forward_request([6, 0, 1, 0], 0.07, (0, -0.2, 0)))
    assert resp.success, resp.message
    expected = TDCTModel(load_params()).solve([6, 0, 1, 0], 0.07, tip_force=(0, -0.2, 0))
    s, pos = shape_arrays(resp.shape)
    assert np.array_equal(s, expected.s)
    assert np.array_equal(pos, expected.positions)
    assert resp.shape.header.frame_id == "tdct_base"
    assert resp.residual == expected.residual and resp.iterations == expected.iterations
    assert resp.tip_pose.position.y == expected.tip_position[1]
    assert resp.stable is True and expected.stable is True


def test_forward_service_returns_the_stable_branch_and_says_so(graph):
    """200 g at 10 N, d = 0: a cold Newton alone lands on a curled-back unstable shape; the
    service answers the stable hanging one, stable true, and the message says it continued."""
    _, client, _ = graph
    cli = client.create_client(SolveForward, "/tdct/model/solve_forward")
    resp = call(cli, forward_request([10, 0, 0, 0], 0.0, (0, -1.962, 0)))
    assert resp.success and resp.stable, resp.message
    assert resp.tip_pose.position.y < 0 and "continued in load" in resp.message


@pytest.mark.parametrize(
    ("tensions", "depth", "reason"),
    [
        ([math.nan, 0, 0, 0], 0.05, "finite"),
        ([-2, 0, 0, 0], 0.05, ">= 0"),
        ([1, 0, 0], 0.05, "4 entries"),
        ([1, 0, 0, 0], 0.5, "depth must be in"),
        ([1, 0, 0, 0], math.inf, "depth must be finite"),
    ],
)
def test_bad_forward_requests_fail_with_a_reason_and_the_node_lives(graph, tensions, depth,
                                                                   reason):
    _, client, _ = graph
    cli = client.create_client(SolveForward, "/tdct/model/solve_forward")
    resp = call(cli, forward_request(tensions, depth))
    assert not resp.success
    assert reason in resp.message
    ok = call(cli, forward_request([1, 0, 0, 0], 0.05))
    assert ok.success


def test_compliance_service(graph):
    _, client, _ = graph
    cli = client.create_client(ComputeCompliance, "/tdct/model/compute_compliance")
    req = ComputeCompliance.Request()
    req.tendon_tensions = [0.0, 0.0, 0.0, 0.0]
    req.insertion_depth = 0.15
    resp = call(cli, req)
    assert resp.success, resp.message
    expected = compliance(TDCTModel(load_params()), [0, 0, 0, 0], 0.15)
    np.testing.assert_allclose(np.reshape(resp.matrix, (3, 3)), expected.matrix, rtol=1e-12)
    assert list(resp.eigenvalues) == sorted(resp.eigenvalues)
    assert resp.eigenvalues[2] == pytest.approx(expected.major)
    bad = ComputeCompliance.Request()
    bad.tendon_tensions = [0.0, 0.0, 0.0, 0.0]
    bad.insertion_depth = -1.0
    resp = call(cli, bad)
    assert not resp.success and "depth" in resp.message


def test_inverse_service_round_trip_and_unreachable(graph):
    _, client, _ = graph
    model = TDCTModel(load_params())
    truth = model.solve([5, 0, 0, 0], 0.06)
    cli = client.create_client(SolveInverse, "/tdct/model/solve_inverse")
    req = SolveInverse.Request()
    p = truth.tip_position
    req.target_position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
    req.insertion_mode = "fixed"
    req.insertion_depth = 0.06
    resp = call(cli, req, timeout=60)
    assert resp.success, resp.message
    assert resp.position_error < 1e-6
    np.testing.assert_allclose(resp.tendon_tensions, [5, 0, 0, 0], atol=1e-4)
    far = SolveInverse.Request()
    far.target_position = Point(x=0.0, y=0.0, z=0.5)
    far.insertion_mode = "free"
    resp = call(cli, far, timeout=60)
    assert not resp.success and resp.message
    bad = SolveInverse.Request()
    bad.target_position = Point(x=math.nan, y=0.0, z=0.1)
    bad.insertion_mode = "fixed"
    bad.insertion_depth = 0.05
    resp = call(cli, bad)
    assert not resp.success and "bad request" in resp.message
    mode = SolveInverse.Request()
    mode.target_position = Point(x=0.0, y=0.0, z=0.15)
    mode.insertion_mode = "sideways"
    resp = call(cli, mode)
    assert not resp.success and "mode" in resp.message


def test_stream_publishes_shape_path_markers_and_diagnostics(graph):
    node, client, spinner = graph
    shapes, paths, markers, diags = Collector(), Collector(), Collector(), Collector()
    tips = Collector()
    client.create_subscription(RobotShape, "/tdct/shape/predicted", shapes, 10)
    client.create_subscription(PoseStamped, "/tdct/shape/predicted_tip", tips, 10)
    client.create_subscription(PathMsg, "/tdct/shape/predicted_path", paths, 10)
    client.create_subscription(MarkerArray, "/tdct/shape/markers", markers, 10)
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 10)
    pub_t = client.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
    pub_d = client.create_publisher(JointState, "/tdct/insertion/joint_states", 10)
    tendons = JointState(name=["tendon_1", "tendon_2", "tendon_3", "tendon_4"],
                         position=[0.0] * 4, effort=[4.0, -0.01, 0.0, 0.0])  # noise: slack
    insertion = JointState(name=["insertion"], position=[0.05])
    expected = TDCTModel(load_params()).solve([4, 0, 0, 0], 0.05)

    def got_expected(msgs):
        if not msgs:
            return False
        _, pos = shape_arrays(msgs[-1])
        return np.allclose(pos[-1], expected.tip_position, atol=1e-9)

    stop = threading.Event()

    def publish_until_seen():
        while not stop.is_set():
            pub_d.publish(insertion)
            pub_t.publish(tendons)
            stop.wait(0.05)

    t = threading.Thread(target=publish_until_seen, daemon=True)
    t.start()
    try:
        shapes.wait_for(got_expected)
        paths.wait_for()
        markers.wait_for()
        diags.wait_for(lambda m: any(s.name == "tdct/model" and s.level == DiagnosticStatus.OK
                                     for a in m for s in a.status))
    finally:
        stop.set()
        t.join()
    assert len(markers.messages[-1].markers) == 2  # tube + compliance ellipsoid
    assert len(paths.messages[-1].poses) == len(expected.s)
    # the stream's hand-written CDR (tdct_ros.cdr) reads back as the model's shape
    shape = shapes.messages[-1]
    assert shape.header.frame_id == "tdct_base"
    assert shape.header.stamp.sec > 0
    np.testing.assert_allclose(shape.arc_length, expected.s, atol=1e-12)
    _, pos = shape_arrays(shape)
    np.testing.assert_allclose(pos, expected.positions, atol=1e-9)
    same = [t for t in tips.wait_for(
        lambda m: any(t.header.stamp == shape.header.stamp for t in m))
        if t.header.stamp == shape.header.stamp]
    tip = same[0]
    assert tip.pose == shape.poses[-1]
    assert tip.header.frame_id == "tdct_base"


def test_bad_stream_input_is_rejected_without_publishing(graph):
    """A negative tension beyond the noise floor is rejected (a WARN naming it, counted) and
    nothing is predicted from it: no shape or tip on the streams, whose subscriptions were
    matched before the first bad input, over two of the node's statuses saying so."""
    _, client, _ = graph
    diags, shapes, tips = Collector(), Collector(), Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 10)
    subs = [client.create_subscription(RobotShape, "/tdct/shape/predicted", shapes, 10),
            client.create_subscription(PoseStamped, "/tdct/shape/predicted_tip", tips, 10)]
    pub = client.create_publisher(Actuation, "/tdct/actuation",
                                  QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    bad = Actuation(tendon_tensions=[-1.0, 0.0, 0.0, 0.0], insertion_depth=0.05)
    stop = threading.Event()
    deadline = time.monotonic() + 20.0
    while not all(sub.get_publisher_count() for sub in subs):  # a prediction would arrive
        assert not stop.wait(0.05) and time.monotonic() < deadline, "streams never matched"

    def spam():
        while not stop.is_set():
            pub.publish(bad)
            stop.wait(0.05)

    def rejections(msgs) -> list[DiagnosticStatus]:
        return [s for a in msgs for s in a.status
                if s.name == "tdct/model" and "rejected" in s.message]

    t = threading.Thread(target=spam, daemon=True)
    t.start()
    try:
        # the second status comes a period after the first: a shape or tip published from
        # the bad input would have arrived by then
        diags.wait_for(lambda m: len(rejections(m)) >= 2)
    finally:
        stop.set()
        t.join()
    seen = rejections(diags.messages)
    assert all(s.level == DiagnosticStatus.WARN for s in seen)
    assert int({kv.key: kv.value for kv in seen[-1].values}["rejected"]) >= 1
    assert not shapes.messages and not tips.messages  # nothing was predicted from the bad input


def test_console_script_serves_streams_and_exits_cleanly_on_sigint(ros_env, ros_context):
    exe = VENV_BIN / "model_node"
    assert exe.exists(), f"{exe} missing: run scripts/bootstrap"
    proc = subprocess.Popen([str(exe)], env=ros_env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    client = Node("xproc_client", context=ros_context)
    try:
        with Spinner(ros_context, client):
            shapes = Collector()
            client.create_subscription(RobotShape, "/tdct/shape/predicted", shapes, 10)
            fwd = client.create_client(SolveForward, "/tdct/model/solve_forward")
            resp = call(fwd, forward_request([3, 0, 0, 0], 0.1), timeout=60)
            assert resp.success
            cc = client.create_client(ComputeCompliance, "/tdct/model/compute_compliance")
            req = ComputeCompliance.Request()
            req.tendon_tensions = [3.0, 0.0, 0.0, 0.0]
            req.insertion_depth = 0.1
            assert call(cc, req).success
            inv = client.create_client(SolveInverse, "/tdct/model/solve_inverse")
            ireq = SolveInverse.Request()
            ireq.target_position = resp.tip_pose.position
            ireq.insertion_mode = "fixed"
            ireq.insertion_depth = 0.1
            assert call(inv, ireq, timeout=60).success
            pub = client.create_publisher(Actuation, "/tdct/actuation", 10)
            stop = threading.Event()

            def spam():
                while not stop.is_set():
                    pub.publish(Actuation(tendon_tensions=[2.0, 0.0, 0.0, 0.0],
                                          insertion_depth=0.03))
                    stop.wait(0.05)

            t = threading.Thread(target=spam, daemon=True)
            t.start()
            try:
                shapes.wait_for()
            finally:
                stop.set()
                t.join()
    finally:
        client.destroy_node()
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
            pytest.fail(f"model_node did not exit within 5 s of SIGINT:\n{out}")
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out


def test_bad_parameter_file_exits_2_with_one_line(ros_env, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot:\n  length: -1\n")
    proc = subprocess.run([str(VENV_BIN / "model_node"), "--ros-args", "-p",
                           f"robot_params_file:={bad}"], env=ros_env, capture_output=True,
                          text=True, timeout=60, check=False)
    assert proc.returncode == 2
    lines = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
    assert lines == ["model_node: length must be > 0, got -1.0"], lines  # one line, the field


def test_quaternions_match_an_independent_implementation():
    from scipy.spatial.transform import Rotation

    from tdct_ros.conversions import quaternions

    mats = Rotation.random(500, random_state=3).as_matrix()
    ref = Rotation.from_matrix(mats).as_quat()
    ref[ref[:, 3] < 0] *= -1
    np.testing.assert_allclose(quaternions(mats), ref, atol=1e-12)


def test_an_interrupt_inside_compiled_code_counts_as_an_interrupt():
    """Ctrl-C during a numba call arrives as SystemError caused by KeyboardInterrupt."""
    from tdct_ros.node_support import _caused_by_interrupt

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as inner:
            raise SystemError("returned a result with an exception set") from inner
    except SystemError as exc:
        assert _caused_by_interrupt(exc)
    assert not _caused_by_interrupt(SystemError("something else"))


@pytest.mark.parametrize("config", ["sim.yaml", "rig.yaml"])
def test_config_section_is_the_node_s_parameters(ros_context, config):
    """Every key of the /tdct/model section is a declared parameter and is taken as given."""
    path = Path(__file__).resolve().parents[2] / "config" / config
    section = yaml.safe_load(path.read_text())["/tdct/model"]["ros__parameters"]
    node = ModelNode(context=ros_context, parameter_overrides=[
        rclpy.parameter.Parameter(k, value=v) for k, v in section.items()])
    try:
        for key, value in section.items():
            assert node.has_parameter(key), f"{config}: {key} is not a model_node parameter"
            assert node.get_parameter(key).value == value, key
    finally:
        node.destroy_node()


def test_diagnostics_report_the_stream_rate_and_latency(graph):
    """Stamped actuation at 100 Hz: /diagnostics carries predictions_per_s, the rate of
    predictions published, and the worst input-stamp-to-publish latency of the last window,
    which cannot exceed the input-stamp-to-receipt latency seen here.

    The published rate is bounded by two independent counts over the same 1 s windows: it
    cannot exceed the rate of inputs this test sent, and cannot fall below the rate this
    subscriber received (a keep-last writer may overwrite what a starved reader has not
    acknowledged, so beside a second suite the subscriber can see fewer than were
    published, never more)."""
    _, client, _ = graph
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)
    received: list[tuple[int, int]] = []  # (receipt ns, input stamp ns) of each prediction
    seen = Collector()

    def on_shape(msg):
        received.append((client.get_clock().now().nanoseconds,
                         msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))
        seen(msg)

    client.create_subscription(RobotShape, "/tdct/shape/predicted", on_shape, 1000)
    pub = client.create_publisher(Actuation, "/tdct/actuation", 10)

    sent: list[int] = []  # publish time (ns) of each input

    def tick():
        msg = Actuation(tendon_tensions=[3.0, 0.0, 0.5, 0.0], insertion_depth=0.04)
        now = client.get_clock().now()
        msg.header.stamp = now.to_msg()
        pub.publish(msg)
        sent.append(now.nanoseconds)

    timer = client.create_timer(0.01, tick)
    try:
        # 3.5 s of predictions received: the node's ~1 s windows since then are full ones
        seen.wait_for(lambda m: len(m) > 1 and received[-1][0] - received[0][0] > 3.5e9,
                      timeout=60.0)
        t_report = client.get_clock().now().nanoseconds

        def after(msgs):
            return [a for a in msgs if _stamp_ns(a) > t_report and _model_status([a])]

        st = _model_status(after(diags.wait_for(after, 10.0)))
    finally:
        client.destroy_timer(timer)
    def window_rates(times: list[int]) -> tuple[float, float]:
        """(min, max) of the 1 s window rates ending within the 3 s before the report: the
        node's last ~1 s window lies among them (it closed up to a period before the
        report), and under load the rate differs from one window to the next."""
        t = np.asarray(times, dtype=np.int64)
        ends = t[(t >= t_report - 3e9) & (t <= t_report) & (t >= t[0] + 1e9)]
        counts = np.searchsorted(t, ends, side="right") - np.searchsorted(t, ends - 1e9,
                                                                         side="right")
        return float(counts.min()), float(counts.max())

    _, sent_max = window_rates(sent)
    received_min, received_max = window_rates([t for t, _ in received])
    reported = float(st["predictions_per_s"])
    print(f"\nmodel stream: sent <= {sent_max:.0f} /s, reported {reported} /s, received "
          f"{received_min:.0f}-{received_max:.0f} /s; max_latency {st['max_latency']} s")
    assert received_min * 0.8 <= reported <= sent_max * 1.2
    worst_received = max(t - s for t, s in received) * 1e-9
    assert 0.0 <= float(st["max_latency"]) <= worst_received


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _model_status(diags: list) -> dict[str, str] | None:
    for msg in reversed(diags):
        for st in msg.status:
            if st.name == "tdct/model":
                return {"level": st.level, "message": st.message,
                        **{kv.key: kv.value for kv in st.values}}
    return None


def test_diagnostics_report_dropped_inputs_and_a_stopped_stream(ros_context):
    """A burst into a queue of 1: the inputs the stream never took are reported as dropped
    (published - predicted: a keep-last queue always keeps the newest); when the
    inputs stop, the rate goes to 0 with a WARN instead of repeating the last figure."""
    from rclpy.parameter import Parameter

    node = ModelNode(context=ros_context, parameter_overrides=[
        Parameter("input_queue_depth", value=1), Parameter("diagnostics_period", value=0.1)])
    client = Node("burst", context=ros_context)
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)
    shapes = Collector()
    client.create_subscription(RobotShape, "/tdct/shape/predicted", shapes, 1000)
    pub = client.create_publisher(Actuation, "/tdct/actuation", 1000)
    n = 400
    try:
        with Spinner(ros_context, node, client):
            # one input first, until it is predicted: both ends have matched
            prime = Actuation(tendon_tensions=[2.0, 0.0, 0.0, 0.0], insertion_depth=0.01)
            primed = 0
            for _ in range(100):
                pub.publish(prime)
                primed += 1
                if shapes.holds_within(bool, 0.1):  # returns at the first prediction
                    break
            shapes.wait_for(bool)
            for i in range(n):
                pub.publish(Actuation(tendon_tensions=[2.0, 0.0, 0.0, 0.0],
                                      insertion_depth=0.02 + 0.1 * i / n))
            diags.wait_for(lambda m: (_model_status(m) or {}).get("message", "")
                           .startswith("stream stopped"), timeout=30.0)
            st = _model_status(diags.messages)
            solves = int(st["solves"])
    finally:
        client.destroy_node()
        node.destroy_node()
    assert st["level"] == DiagnosticStatus.WARN
    assert float(st["predictions_per_s"]) == 0.0
    dropped = int(st["dropped"])
    # every input after the first one taken (a prime: those before it may have gone out
    # before discovery matched) was either predicted or counted as dropped
    assert n + 1 - solves <= dropped <= primed + n - solves
    assert 1 <= solves < primed + n
    print(f"\nburst of {n} into a queue of 1: {solves} predicted, {dropped} reported dropped")


WIRE_YAML = """robot:
  length: 0.4
  body_diameter: 0.0014
  channel_diameter: 0.0
  body_bending_stiffness: 0.0101
  body_torsional_stiffness: 0.0078
  body_axial_stiffness: 83000
  body_shear_stiffness: 32000
  tendon_offset: 0.010
  tendon_angles_deg: [90, 210, 330]
  body_linear_density: 0.0
  backbone_linear_density: 0.0
  gravity: [0, 0, 0]
  max_depth: 0.0
"""


def test_another_robot_is_served_from_its_parameter_file(ros_context, tmp_path):
    """A spacer-disk robot (a wire given by its section, three tendons 10 mm out, no
    sliding backbone): the service answers the arc of curvature tau r / EI at d = 0 and
    refuses a depth the robot does not have."""
    from rclpy.parameter import Parameter

    f = tmp_path / "wire.yaml"
    f.write_text(WIRE_YAML)
    node = ModelNode(context=ros_context, parameter_overrides=[
        Parameter("robot_params_file", value=str(f)),
        Parameter("tendon_joints", value=["t1", "t2", "t3"])])
    client = Node("wire_client", context=ros_context)
    try:
        with Spinner(ros_context, node, client):
            cli = client.create_client(SolveForward, "/tdct/model/solve_forward")
            resp = call(cli, forward_request([2.0, 0, 0], 0.0))
            assert resp.success, resp.message
            k = 2.0 * 0.010 / 0.0101
            stretch = 1 - 2.0 / 83000
            assert resp.tip_pose.position.y == pytest.approx(
                stretch * (1 - math.cos(k * 0.4)) / k, abs=1e-8)
            assert resp.tip_pose.position.z == pytest.approx(
                stretch * math.sin(k * 0.4) / k, abs=1e-8)
            bad = call(cli, forward_request([2.0, 0, 0], 0.05))
            assert not bad.success and "max_depth" in bad.message
    finally:
        client.destroy_node()
        node.destroy_node()


def test_every_input_of_a_burst_gets_its_own_prediction_in_order(graph):
    """Actuation sent back to back (a burst the stream thread takes in one wake): one
    prediction per input, stamped with it, in order, each for that input's tension; none
    coalesced into the newest."""
    from builtin_interfaces.msg import Time  # noqa: PLC0415
    from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: PLC0415
    from tdct_msgs.msg import Actuation  # noqa: PLC0415

    node, client, _ = graph
    tips = Collector()
    client.create_subscription(PoseStamped, "/tdct/shape/predicted_tip", tips,
                               QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    pub = client.create_publisher(Actuation, "/tdct/actuation",
                                  QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    idle = threading.Event()
    for _ in range(200):  # discovery both ways
        if (pub.get_subscription_count() and
                node.count_publishers("/tdct/shape/predicted_tip") and
                client.count_publishers("/tdct/shape/predicted_tip")) or idle.wait(0.05):
            break
    # a first input, so the stream's subscription and the probe's are known to work
    pub.publish(Actuation(tendon_tensions=[1.0, 0, 0, 0], insertion_depth=0.05))
    tips.wait_for(lambda m: len(m) >= 1)
    start = len(tips.messages)
    model = TDCTModel(load_params())
    tensions = [2.0 + 0.25 * k for k in range(20)]
    for k, t in enumerate(tensions):
        msg = Actuation(tendon_tensions=[t, 0.0, 0.0, 0.0], insertion_depth=0.05)
        msg.header.stamp = Time(sec=1000 + k, nanosec=0)
        pub.publish(msg)
    tips.wait_for(lambda m: len(m) >= start + len(tensions))
    got = tips.messages[start:start + len(tensions)]
    assert [m.header.stamp.sec for m in got] == [1000 + k for k in range(len(tensions))]
    for m, t in zip(got, tensions, strict=True):
        tip = model.solve([t, 0, 0, 0], 0.05).tip_position
        assert np.allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], tip,
                           atol=1e-8)
