"""The tip controller driving the simulated rig (every node its own process, as tdct-bringup
starts them), judged by the rig's measured shape, not by the controller's model.

Faults are real ones: the FBGS process or the force sensor process is stopped (SIGSTOP) and
continued afterwards.
"""

from __future__ import annotations

import math
import os
import re
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Vector3
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tdct_msgs.action import MoveTip
from tdct_msgs.msg import RobotShape, TensionSetpoint

from tdct_model import TDCTModel, load_params
from tdct_model.tip_control import angle_between, measure_tip
from tdct_ros import conversions as conv
from tdct_ros.action_calls import ActionCaller
from tdct_ros.bringup import DEFAULT_PARAMS, Suite
from tdct_ros.tip_controller_node import DRIVER_PREFIXES, TipControllerNode, goal_from_pose

from .conftest import _reserve_domain
from .ros_helpers import Spinner, stopped_cleanly

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


class Probe(Node):
    """The test's view of the rig: measured shapes, tendon states, the setpoints sent."""

    def __init__(self, **kw) -> None:
        super().__init__("tip_probe", namespace="/tdct", **kw)
        self.cond = threading.Condition()
        self.shapes: list[tuple[float, np.ndarray, np.ndarray]] = []  # receipt, s, p
        self.tendons: list[tuple[float, np.ndarray, float]] = []  # receipt, effort, stamp
        self.setpoints: list[tuple[float, float, np.ndarray]] = []  # receipt, stamp, tau
        self.truth: list[tuple[float, float]] = []  # receipt, the rig's true tip angle
        self.truth_pos: list[np.ndarray] = []
        self.truth_dir: list[tuple[float, np.ndarray]] = []  # receipt, the rig's tangent
        self.create_subscription(RobotShape, "shape/measured", self._on_shape, QOS)
        self.create_subscription(JointState, "tendons/joint_states", self._on_tendons, QOS)
        self.create_subscription(TensionSetpoint, "tendons/tension_setpoint", self._on_sp, 100)
        self.create_subscription(PoseStamped, "sim/true_tip", self._on_truth, 50)
        self.pub_sp = self.create_publisher(TensionSetpoint, "tendons/tension_setpoint", 10)
        self.pub_target = self.create_publisher(PoseStamped, "tip/target", 10)
        self.client = ActionCaller(self, MoveTip, "tip_controller/move_tip")
        self.controller_ready = False
        self.drivers: dict[str, tuple[bytes, float]] = {}  # status name -> level, receipt
        self.tendon_errors: list[tuple[float, float]] = []  # receipt, stamp of ERRORs
        self.controller_status: list[tuple[float, str]] = []  # receipt, its message
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def destroy_node(self) -> None:
        self.client.destroy()  # (Node.destroy_node leaves it, and it holds the node)
        super().destroy_node()

    def _on_diag(self, msg) -> None:
        now = time.monotonic()
        for st in msg.status:
            if st.name.startswith(DRIVER_PREFIXES):
                with self.cond:
                    self.drivers[st.name] = (st.level, now)
                    if (st.name.startswith("tdct/tendon_driver")
                            and st.level == DiagnosticStatus.ERROR):
                        self.tendon_errors.append((now, conv.stamp_seconds(msg.header.stamp)))
                    self.cond.notify_all()
            if st.name == "tdct/tip_controller" and "waiting for" not in st.message:
                with self.cond:
                    self.controller_ready = True
                    self.controller_status.append((now, st.message))
                    self.cond.notify_all()

    def _on_shape(self, msg) -> None:
        s, p = conv.shape_arrays(msg)
        with self.cond:
            self.shapes.append((time.monotonic(), s, p))
            del self.shapes[:-500]
            self.cond.notify_all()

    def _on_tendons(self, msg) -> None:
        with self.cond:
            self.tendons.append((time.monotonic(), np.asarray(msg.effort, float),
                                 conv.stamp_seconds(msg.header.stamp)))
            del self.tendons[:-500]
            self.cond.notify_all()

    def _on_sp(self, msg) -> None:
        with self.cond:
            self.setpoints.append((time.monotonic(), conv.stamp_seconds(msg.header.stamp),
                                   np.asarray(msg.tensions, float)))
            self.cond.notify_all()

    def _on_truth(self, msg) -> None:
        q = msg.pose.orientation
        x, y, z, w = q.x, q.y, q.z, q.w
        t = (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))  # R e3
        p = msg.pose.position
        with self.cond:
            now = time.monotonic()
            self.truth.append((now, math.atan2(t[1], t[2])))
            self.truth_pos.append(np.array([p.x, p.y, p.z]))
            self.truth_dir.append((now, np.array(t)))
            self.cond.notify_all()

    def true_angle(self, n: int = 5, timeout: float = 20.0) -> float:
        """The simulated rig's true tip angle: the mean of its next ``n`` publications."""
        with self.cond:
            t0 = time.monotonic()
        assert self.wait(lambda: sum(1 for t, _ in self.truth if t > t0) >= n, timeout)
        with self.cond:
            return float(np.mean([a for t, a in self.truth if t > t0][:n]))

    def true_direction(self, n: int = 5, timeout: float = 20.0) -> np.ndarray:
        """The simulated rig's true tip tangent: the mean of its next ``n`` publications."""
        with self.cond:
            t0 = time.monotonic()
        assert self.wait(lambda: sum(1 for t, _ in self.truth_dir if t > t0) >= n, timeout)
        with self.cond:
            t = np.mean([d for t, d in self.truth_dir if t > t0][:n], axis=0)
        return t / np.linalg.norm(t)

    def wait(self, predicate, timeout: float) -> bool:
        with self.cond:
            return self.cond.wait_for(predicate, timeout)

    def fresh_shapes(self, n: int, timeout: float = 20.0) -> list:
        """The next ``n`` measured shapes from now."""
        with self.cond:
            t0 = time.monotonic()
        assert self.wait(lambda: sum(1 for x in self.shapes if x[0] > t0) >= n, timeout)
        with self.cond:
            return [x for x in self.shapes if x[0] > t0][:n]

    def send(self, goal: MoveTip.Goal, timeout: float = 20.0):
        """Send a goal; returns (handle, result future, done event). Sends go through
        tdct_ros.action_calls (on the executor's thread: rclpy's ActionClient drops a
        response that arrives before it registers the request, seen in CI)."""
        assert self.client.wait_for_server(timeout)
        done = threading.Event()
        fut = self.client.send_goal_async(goal)
        fut.add_done_callback(lambda _f: done.set())
        assert done.wait(timeout), "goal response not received"
        handle = fut.result()
        if not handle.accepted:
            return handle, None, None
        rdone = threading.Event()
        rfut = self.client.get_result_async(handle)
        rfut.add_done_callback(lambda _f: rdone.set())
        return handle, rfut, rdone

    def move(self, goal: MoveTip.Goal, timeout: float = 60.0):
        handle, rfut, rdone = self.send(goal)
        assert handle.accepted
        assert rdone.wait(timeout), "no result"
        return rfut.result().result


def angle_goal(deg: float, depth: float, **kw) -> MoveTip.Goal:
    return MoveTip.Goal(use_angle=True, target_angle=math.radians(deg), insertion_mode="fixed",
                        insertion_depth=depth, **kw)


def direction_goal(direction: Vector3, depth: float, **kw) -> MoveTip.Goal:
    return MoveTip.Goal(use_direction=True, target_direction=direction, insertion_mode="fixed",
                        insertion_depth=depth, **kw)


def measured_angle(shapes) -> float:
    """theta_tip of the shapes, model-free (a quadratic over the last 40 mm), averaged."""
    return float(np.mean([measure_tip(s, p).angle for _, s, p in shapes]))


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """The simulated suite (tdct-bringup's nodes, config/sim.yaml) and a probe on its domain."""
    out = tmp_path_factory.mktemp("tipctl")
    with _reserve_domain() as did:
        env = dict(os.environ, ROS_DOMAIN_ID=str(did), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   PYTHONUNBUFFERED="1")
        env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        suite = Suite(Path(DEFAULT_PARAMS), out, True, env)
        suite.start(bag_name="bag")
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=did)
        probe = Probe(context=ctx)
        spinner = Spinner(ctx, probe)
        try:
            assert probe.client.wait_for_server(60), suite.tail("tip_controller_node")
            probe.fresh_shapes(10, timeout=60)  # the FBGS stream is coupled to the rig
            # and the controller has its own first shape (it refuses goals until then)
            assert probe.wait(lambda: probe.controller_ready, 60), suite.tail(
                "tip_controller_node")
            yield suite, probe
        finally:
            for p in suite.procs.values():  # never leave a stopped process behind
                if p.poll() is None:
                    p.send_signal(signal.SIGCONT)
            spinner.close()
            probe.destroy_node()
            rclpy.try_shutdown(context=ctx)
            codes = suite.stop()
            logs = suite.tail("tip_controller_node", 40)
            assert stopped_cleanly(codes.get("tip_controller_node"),
                                   suite.log("tip_controller_node")), logs
            assert "Traceback" not in (out / "logs" / "tip_controller_node.log").read_text()


def test_a_streamed_pose_is_a_tip_angle_or_a_direction():
    """tip/target: R e3 of the quaternion is the tip tangent (here 30 deg toward +y, a turn
    of -30 deg about x); as theta_tip with the position, or as a direction alone."""
    msg = PoseStamped()
    msg.header.frame_id = "tdct_base"
    msg.pose.position.z = 0.15
    a = math.radians(-30.0)
    msg.pose.orientation.x, msg.pose.orientation.w = math.sin(a / 2), math.cos(a / 2)
    tol = {"position_tolerance": 5e-4, "angle_tolerance": 0.003}
    g = goal_from_pose(msg, "free", 0.0, tol)
    assert g.angle == pytest.approx(math.radians(30.0))
    assert g.position == pytest.approx([0.0, 0.0, 0.15])
    g = goal_from_pose(msg, "free", 0.0, tol, orientation="direction")
    assert g.position is None and g.angle is None
    assert g.direction == pytest.approx([0.0, 0.5, math.sqrt(3) / 2])
    msg.pose.orientation.x = msg.pose.orientation.w = 0.0
    g = goal_from_pose(msg, "free", 0.0, tol, orientation="direction")
    assert g.direction is None and g.position is not None  # all zeros: position only
    msg.pose.orientation.w = math.nan
    with pytest.raises(ValueError, match="orientation must be finite"):
        goal_from_pose(msg, "free", 0.0, tol)
    msg.header.frame_id = "world"
    with pytest.raises(ValueError, match="must be in 'tdct_base'"):
        goal_from_pose(msg, "free", 0.0, tol)


@pytest.mark.parametrize(("name", "value", "match"), [
    ("feedback", "pid", "feedback must be one of jacobian, resolve, got 'pid'"),
    ("stream_orientation", "euler", "stream_orientation must be one of angle, direction"),
    ("stream_insertion_mode", "deepest", "stream_insertion_mode must be one of"),
    ("max_frames", 4, r"max_frames \(4\) must be >= frames \(12\)"),
])
def test_bad_parameters_are_refused_by_name(ros_context, name, value, match):
    with pytest.raises(ValueError, match=match):
        TipControllerNode(context=ros_context,
                          parameter_overrides=[Parameter(name, value=value)])


def test_idle_only_once_every_input_arrived(ros_context):
    """Until shapes, tendon and insertion states have all arrived a goal can only fail as
    stale: /diagnostics name what is still awaited, then say 'idle'."""
    from std_msgs.msg import Header  # noqa: PLC0415

    node = TipControllerNode(context=ros_context)
    feeder = Node("tip_feeder", context=ros_context)
    diags: list[str] = []
    cond = threading.Condition()

    def on_diag(msg) -> None:
        with cond:
            diags.extend(st.message for st in msg.status if st.name == "tdct/tip_controller")
            cond.notify_all()

    feeder.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    shapes = feeder.create_publisher(RobotShape, "/tdct/shape/measured", 10)
    tendons = feeder.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
    insertion = feeder.create_publisher(JointState, "/tdct/insertion/joint_states", 10)
    fr = TDCTModel(load_params()).solve([2.0, 0, 0, 0], 0.0)
    shape = conv.shape_from_arrays(Header(frame_id="tdct_base"), fr.s, fr.positions, None)
    names = [f"tendon_{k}" for k in range(1, 5)]

    def publish_until(pubs, text: str) -> None:
        stop = threading.Event()  # never set: a bounded wait between publications
        for _ in range(400):
            for pub, msg in pubs:
                pub.publish(msg)
            with cond:
                if any(text in m for m in diags):
                    return
            stop.wait(0.05)
        raise AssertionError(f"no diagnostics saying {text!r}: {diags[-3:]}")

    spinner = Spinner(ros_context, node, feeder)
    try:
        publish_until([(shapes, shape)],
                      "waiting for tendons/joint_states, insertion/joint_states")
        publish_until([(shapes, shape), (tendons, JointState(
            name=names, position=[0.0] * 4, effort=[2.0, 0, 0, 0]))],
            "waiting for insertion/joint_states")
        with cond:
            assert "idle" not in diags
        publish_until([(shapes, shape), (tendons, JointState(
            name=names, position=[0.0] * 4, effort=[2.0, 0, 0, 0])), (insertion, JointState(
                name=["gripper", "insertion"], position=[0.5, 0.0]))], "idle")
    finally:
        spinner.close()
        node.destroy_node()
        feeder.destroy_node()


# trials of a claim before a starved stream's refusal is taken as its outcome (a fresh-clone
# CI beside a second suite, load average 15-23: the pre-emption's trials 1 and 2 both ended on
# 0.31-0.33 s gaps in the shape stream, so 3 left one trial between a pass and a failure)
TRIES = 5


def _retry_starved(trial, starved, what: str, before):
    """``trial()`` run again (up to ``TRIES`` in all, each retry warned with ``what`` and
    the reason) while ``starved(result)`` gives a reason: the stale-shape guard (or the
    controller's own starved stream) ended it before the claim under test could show.
    That is right, not wrong, on a starved machine (CI beside a second suite: the shape
    stream paused 0.33-0.35 s and the controller refused to steer on it, stale_timeout
    0.3 s, test_stale_measurement_aborts_the_goal), and not the callers' claims, which are
    judged on a trial that ran on fresh shapes. ``before()`` runs before each trial (e.g.
    wait for fresh shapes). Returns the last trial's result: after ``TRIES`` the caller's
    assertions stand on it."""
    for attempt in range(TRIES):
        before()
        result = trial()
        why = starved(result)
        if not why or attempt == TRIES - 1:
            return result
        warnings.warn(f"{what} trial {attempt + 1} ended on a starved stream, run again: "
                      f"{why}", stacklevel=2)
    return result


def _stale_reason(res) -> str:
    """The result's reason if the stale-shape guard ended it, else ''."""
    return res.reason if res.reason.startswith("measurement stale") else ""


def _move_on_fresh_shapes(probe, goal):
    """``probe.move(goal)``, sent again on fresh shapes while it ended on the stale-shape
    guard (:func:`_retry_starved`)."""
    return _retry_starved(lambda: probe.move(goal), _stale_reason, "goal",
                          before=lambda: probe.fresh_shapes(10, timeout=30))


def test_closed_loop_reaches_the_angle_the_model_alone_misses(rig):
    _, probe = rig
    model = TDCTModel(load_params())
    want = 35.0
    res = _move_on_fresh_shapes(probe, angle_goal(want, 0.03))
    assert res.success, res.reason
    assert res.reason == "settled"
    assert res.corrections >= 1
    # judged by the rig's truth (sim/true_tip), not by the controller's estimate
    closed = math.degrees(probe.true_angle())
    assert abs(closed - want) < 0.3
    # setpoints were streamed at the control rate (their own stamps)
    with probe.cond:
        stamps = [st for _, st, _ in probe.setpoints]
    periods = np.diff(stamps[-100:])
    # at the rate, never faster (20 ms on a quiet machine); a starved machine stretches the
    # periods (CI beside a second suite, host at a third of its speed: median 29.7 ms), and
    # the schedule catches up with short ones after, so only the median is bounded
    assert 0.017 <= np.median(periods) <= 0.05, np.median(periods)
    # open loop: the feed-forward (the model's answer) alone, on the same rig, is off more
    ff = model.solve(list(res.feedforward_tensions), res.feedforward_depth)
    assert math.degrees(ff.tip_angle) == pytest.approx(want, abs=1e-3)
    probe.pub_sp.publish(TensionSetpoint(tensions=list(res.feedforward_tensions)))

    def arrived() -> bool:
        return bool(probe.tendons) and bool(np.allclose(
            probe.tendons[-1][1], res.feedforward_tensions, atol=0.03))

    assert probe.wait(arrived, 20.0)
    opened = math.degrees(probe.true_angle())
    print(f"true tip angle for {want} deg: closed loop {closed:.3f}, open loop {opened:.3f}")
    assert abs(opened - want) > 3 * abs(closed - want)
    assert abs(opened - want) > 0.5


def test_a_direction_goal_points_the_tip_out_of_the_tendon_1_plane(rig):
    """A tip direction 25 deg off the axis, 60 deg from +y toward +x: two tendons pull (and
    tendon 1 also holds the robot up against gravity); judged by the rig's true tangent."""
    _, probe = rig
    a, b = math.radians(60.0), math.radians(25.0)
    want = np.array([math.sin(b) * math.sin(a), math.sin(b) * math.cos(a), math.cos(b)])
    res = _move_on_fresh_shapes(probe, direction_goal(
        Vector3(x=want[0] * 2, y=want[1] * 2, z=want[2] * 2), 0.03))
    assert res.success, res.reason
    true = probe.true_direction()
    print(f"direction goal: the rig's tangent {math.degrees(angle_between(true, want)):.3f} deg "
          f"off after {res.corrections} corrections")
    assert math.degrees(angle_between(true, want)) < 0.3
    meas = np.array([res.measured_direction.x, res.measured_direction.y,
                     res.measured_direction.z])
    assert math.degrees(angle_between(meas, want)) < 0.3
    assert res.angle_error == pytest.approx(angle_between(meas, want), abs=1e-4)
    assert res.tendon_tensions[0] > 0.5 and res.tendon_tensions[3] > 0.5  # tendons 1 and 4
    assert res.tendon_tensions[1] == 0.0 and res.tendon_tensions[2] == 0.0


def test_unreachable_target_is_aborted_with_a_reason_and_the_robot_holds(rig):
    _, probe = rig
    res = _move_on_fresh_shapes(probe, angle_goal(20.0, 0.03))
    assert res.success, res.reason
    with probe.cond:
        before = probe.tendons[-1][1].copy()
        n_sp = len(probe.setpoints)
        held = probe.setpoints[-1][2].copy()
    res = probe.move(angle_goal(89.0, 0.10))
    assert not res.success
    assert "outside the workspace" in res.reason
    assert "tau_max" in res.reason
    probe.fresh_shapes(10)
    with probe.cond:
        after = probe.tendons[-1][1]
        sent = [tau for _, _, tau in probe.setpoints[n_sp:]]
    # nothing new was commanded: every setpoint since is the pose held before
    assert all(np.allclose(tau, held) for tau in sent)
    assert np.allclose(after, before, atol=0.1)


def test_bad_goal_is_refused_with_its_reason_and_nothing_moves(rig):
    """A bad goal is accepted and aborted at once with the reason in the result (what a
    client, e.g. ``ros2 action send_goal``, can read); nothing is commanded."""
    _, probe = rig
    with probe.cond:
        n_sp = len(probe.setpoints)
    nan = angle_goal(10.0, 0.03)
    nan.target_angle = math.nan
    for goal, why in [
            (MoveTip.Goal(), "needs a target position, a target orientation"),
            (nan, "angle must be finite"),
            (angle_goal(10.0, 0.5), "insertion_depth 0.5 m outside the depth limits"),
            (angle_goal(10.0, 0.03, use_direction=True, target_direction=Vector3(z=1.0)),
             "a target tip angle or a target direction, not both"),
            (direction_goal(Vector3(), 0.03), "direction must be a nonzero vector"),
            (MoveTip.Goal(use_angle=True, target_angle=0.1, insertion_mode="deepest"),
             "mode must be one of")]:
        result = probe.move(goal, timeout=20.0)
        assert not result.success
        assert result.reason.startswith("bad goal: ") and why in result.reason, result.reason
    with probe.cond:
        assert len(probe.setpoints) == n_sp  # nothing was commanded


def test_a_new_goal_preempts_the_running_one(rig):
    _, probe = rig

    def trial():
        with probe.cond:
            n_sp = len(probe.setpoints)
        h1, r1, d1 = probe.send(angle_goal(50.0, 0.06))
        assert h1.accepted
        assert probe.wait(lambda: len(probe.setpoints) > n_sp + 5, 20.0)  # it runs
        h2, r2, d2 = probe.send(angle_goal(25.0, 0.03))
        assert h2.accepted
        assert d1.wait(10.0)
        assert d2.wait(60.0)
        return r1.result().result, r2.result().result

    # the pre-emption is this test's claim, not the stale-shape guard ending either goal
    first, second = _retry_starved(
        trial, lambda results: next(filter(None, map(_stale_reason, results)), ""),
        "pre-emption", before=lambda: probe.fresh_shapes(10, timeout=30))
    assert not first.success
    assert "pre-empted" in first.reason, first.reason
    assert second.success, second.reason


def _stream_on_fresh_shapes(probe, msg, near) -> None:
    """Publish the target ``msg`` until ``near()`` holds; published again on fresh shapes
    (:func:`_retry_starved`) when the controller stopped tracking it on the stale-shape
    guard, as a teleoperation stream's next target would re-arm it."""
    def trial() -> str:
        """The controller's stale-guard stop heard after the publish, or '' once near."""
        with probe.cond:
            t_sent = time.monotonic()
        probe.pub_target.publish(msg)

        def stale_stop() -> str:
            """A stale-guard stop of this target: heard after a status of it running (the
            controller republishes its last status, an earlier target's stop among them; a
            level change goes out at once, so a run shows before its stop)."""
            running = False
            for t, m in probe.controller_status:
                if t <= t_sent:
                    continue
                if running and m.startswith("stopped: measurement stale"):
                    return m
                running = running or not m.startswith("stopped: ")
            return ""

        outcome: list[str] = []

        def ended() -> bool:  # (under the probe's lock: judged once, on what it heard)
            if near():
                outcome.append("")
            elif why := stale_stop():
                outcome.append(why)
            return bool(outcome)

        assert probe.wait(ended, 30.0), (probe.truth_pos[-1], msg)
        return outcome[0]

    _retry_starved(trial, str, "stream target", before=lambda: probe.fresh_shapes(10, 30))
    assert near(), (probe.truth_pos[-1], msg, probe.controller_status[-3:])


def test_streamed_targets_are_tracked_each_replacing_the_last(rig):
    _, probe = rig
    model = TDCTModel(load_params())
    for tau, depth in ((4.0, 0.03), (6.0, 0.03)):
        target = model.solve([tau, 0, 0, 0], depth).tip_position
        msg = PoseStamped()
        msg.header.frame_id = "tdct_base"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, target)
        msg.pose.orientation.w = 0.0  # all-zero quaternion: a position-only target

        def near(target=target) -> bool:  # the last 1 s of the rig's true tip (10 Hz)
            last = probe.truth_pos[-10:]
            return len(last) == 10 and all(np.linalg.norm(p - target) < 1e-3 for p in last)

        _stream_on_fresh_shapes(probe, msg, near)
    # a target in another frame is refused: the last one stays tracked
    bad = PoseStamped()
    bad.header.frame_id = "world"
    bad.pose.position.z = 0.15
    probe.pub_target.publish(bad)
    probe.true_angle(10)
    assert near()


def _stop_and_time(probe, suite, name: str, goal: MoveTip.Goal, seen) -> tuple:
    """Start ``goal``, SIGSTOP process ``name`` while it runs; returns (result, seconds from
    the fault becoming visible to the probe, ``seen(t_stop)``, to the result)."""
    handle, rfut, rdone = probe.send(goal)
    assert handle.accepted
    probe.fresh_shapes(5)
    proc = suite.procs[name]
    t_stop = time.monotonic()
    proc.send_signal(signal.SIGSTOP)
    try:
        assert rdone.wait(20.0), "the goal did not end after the fault"
        t_result = time.monotonic()
    finally:
        proc.send_signal(signal.SIGCONT)
    return rfut.result().result, t_result - seen(t_stop)


def _drivers_back(probe) -> None:
    """Wait until every driver's status, heard after now, is not an ERROR."""
    t_back = time.monotonic()
    assert probe.wait(lambda: probe.drivers and all(
        level != DiagnosticStatus.ERROR and t > t_back for level, t in probe.drivers.values()),
        30.0), probe.drivers


def _set_rig_parameter(probe, name: str, value) -> None:
    """Set a parameter of the simulated rig node (its fault injection) and wait for the ack."""
    client = probe.create_client(SetParameters, "sim_rig/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0)
    done = threading.Event()
    future = client.call_async(SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]))
    future.add_done_callback(lambda _f: done.set())
    assert done.wait(20.0), f"sim_rig did not answer setting {name}"
    assert future.result().results[0].successful, future.result().results[0].reason
    probe.destroy_client(client)


def _stall_trial(probe):
    """A goal, then the simulated interrogator stalled until the goal ends: (result, the
    shape age the controller stopped at, s from the probe's newest shape to the result,
    the stall's time, the probe's newest shape's receipt)."""
    handle, rfut, rdone = probe.send(angle_goal(40.0, 0.09))
    assert handle.accepted
    probe.fresh_shapes(5)
    t_stall = time.monotonic()
    _set_rig_parameter(probe, "fbgs_stalled", True)
    try:
        assert rdone.wait(20.0), "the goal did not end after the stream went stale"
        t_result = time.monotonic()
    finally:
        _set_rig_parameter(probe, "fbgs_stalled", False)
    res = rfut.result().result
    assert not res.success
    assert "measurement stale" in res.reason, res.reason
    with probe.cond:
        last = max(t for t, _, _ in probe.shapes if t <= t_result)
    age = float(re.search(r"shape/measured ([0-9.]+) s old", res.reason).group(1))
    return res, age, t_result - last, t_stall, last


def test_stale_measurement_aborts_the_goal(rig):
    """The FBGS interrogator goes silent (the simulated rig stalls it; its client stays
    connected), as on a rig: the goal aborts as 'measurement stale'."""
    _, probe = rig

    def own_stream(trial) -> str:
        """The controller judged a shape older than the newest this probe had seen: its own
        stream paused (a starved machine: CI beside a second suite, age 0.31 s with the
        probe's newest 0.14 s old), so the stall is not what it stopped on."""
        _, age, latency, _, _ = trial
        return (f"the controller's own stream (age {age:.2f} s, the probe's newest shape "
                f"{latency:.2f} s old)" if age > latency + 0.05 else "")

    res, age, latency, t_stall, last = _retry_starved(
        lambda: _stall_trial(probe), own_stream, "stall",
        before=lambda: probe.fresh_shapes(10, timeout=30))
    assert last >= t_stall - 0.5  # the stream ran until the stall
    print(f"stale FBGS: goal aborted {latency:.3f} s after the last measured shape")
    # the configured timeout is the one in force, and the age the controller judged by
    assert "(stale_timeout 0.3 s)" in res.reason, res.reason
    print(f"stale FBGS: the controller decided at a shape age of {age:.2f} s")
    # The figure promised (module docstring, Watchdog): it stops once the newest shape is
    # older than stale_timeout, at the first control tick after that (rate 50 Hz): the age
    # it judged by (its own receipt stamps, 2 decimals) is at least 0.3 s and at most the
    # timeout + one period + 0.2 s of scheduling slack; and it was judged before the result
    # reached here, on a shape not older than the last one seen here.
    stale_timeout, period = 0.3, 1.0 / 50.0
    assert stale_timeout - 0.005 <= age <= stale_timeout + period + 0.2, res.reason
    assert age <= latency + 0.05  # (two receipts of one shape, a few ms apart)
    # the spread over many stalls is measured by bench/bench_tip_faults.py
    probe.fresh_shapes(10, timeout=30)  # the stream comes back


def _silent_for(probe, seconds: float, timeout: float = 20.0) -> float:
    """Wait (on the probe's shape events) until it has heard no shape for ``seconds``;
    returns its newest shape's receipt (monotonic)."""
    deadline = time.monotonic() + timeout
    with probe.cond:
        while True:
            newest = probe.shapes[-1][0]
            left = newest + seconds - time.monotonic()
            if left <= 0:
                return newest
            assert time.monotonic() < deadline, "the shape stream did not fall silent"
            probe.cond.wait(left)


def test_a_goal_sent_to_the_idle_controller_after_a_stall_is_refused_at_the_stall_age(rig):
    """While no target runs, the controller takes its inputs in rounds (every 0.1 s) and
    times them by the middleware's receipt stamps: a goal sent once the interrogator has
    been silent 0.5 s is ended as 'measurement stale' at once, judged at the stall's age (as
    this probe saw it, within 0.1 s: the two subscribers' receipts of the last shape differ
    by their scheduling), and nothing is commanded."""
    _, probe = rig
    probe.fresh_shapes(5, timeout=30)
    _set_rig_parameter(probe, "fbgs_stalled", True)
    try:
        newest = _silent_for(probe, 0.5)
        n_sp = len(probe.setpoints)
        t_send = time.monotonic()
        res = probe.move(angle_goal(30.0, 0.09))
    finally:
        _set_rig_parameter(probe, "fbgs_stalled", False)
    assert not res.success
    assert res.reason.startswith("measurement stale"), res.reason
    age = float(re.search(r"shape/measured ([0-9.]+) s old", res.reason).group(1))
    assert age >= t_send - newest - 0.1, (age, t_send - newest)
    assert len(probe.setpoints) == n_sp  # nothing was commanded
    probe.fresh_shapes(10, timeout=30)  # the stream comes back


def test_driver_fault_aborts_the_goal(rig):
    suite, probe = rig
    probe.fresh_shapes(10, timeout=30)

    faults: list[float] = []  # the tendon driver's stamp of its first sign of the fault

    def first_fault(t_stop: float) -> float:
        """Receipt of the first NaN tension or tendon-driver ERROR after ``t_stop`` (either
        may reach the controller first, and this probe later than the controller: waited
        for); its driver stamp goes to ``faults``."""
        def signs() -> list[tuple[float, float]]:
            nan = [(t, st) for t, e, st in probe.tendons
                   if t > t_stop and not np.all(np.isfinite(e))]
            err = [(t, st) for t, st in probe.tendon_errors if t > t_stop]
            return nan[:1] + err[:1]
        probe.wait(lambda: bool(signs()), 20.0)
        with probe.cond:
            got = signs()
        if not got:
            return math.inf
        faults.append(min(st for _, st in got))
        return min(t for t, _ in got)

    def before() -> None:
        """The force sensor back, no driver reporting an ERROR, fresh shapes."""
        faults.clear()
        _drivers_back(probe)
        probe.fresh_shapes(10, timeout=30)

    # right, not wrong, and not this test's claim: on a starved machine (CI beside a second
    # suite) the shape stream paused past stale_timeout (0.3 s) before the force watchdog
    # (0.5 s) fired, and the controller stopped on the first guard that tripped
    res, latency = _retry_starved(
        lambda: _stop_and_time(probe, suite, "force_sensor_node", angle_goal(45.0, 0.0),
                               first_fault),
        lambda trial: _stale_reason(trial[0]), "driver-fault", before)
    assert not res.success
    assert "driver fault" in res.reason
    print(f"driver fault: goal aborted {latency:.3f} s after the probe saw the fault")
    # the tendon driver's force timeout (0.5 s) makes both its joint states' effort NaN and
    # its status ERROR ("force watchdog"), from the same axis thread; whichever reaches the
    # controller first aborts the goal at a control tick (20 ms), before the state_timeout
    # (0.4 s) watchdog on joint states could have (latency < 0; the status came first)
    assert "no tension reading" in res.reason or "force watchdog" in res.reason, res.reason
    # counted at the sources, by stamps (the probe's receipts are late alike under load):
    # the controller sent at most 0.4 s (state_timeout) of 50 Hz setpoints stamped after
    # the tendon driver stamped the fault's first sign (a NaN tension or its ERROR status)
    assert faults, "neither a NaN tension nor a tendon-driver ERROR seen"
    with probe.cond:
        late = [st for _, st, _ in probe.setpoints if st > faults[0]]
    print(f"driver fault: {len(late)} setpoints sent after the fault's first stamp")
    assert len(late) <= 0.4 * 50, f"{len(late)} setpoints after the fault"
    # the force sensor is back: once no driver reports an ERROR, goals succeed again (the
    # tendon driver's watchdog leaves a WARN until the controller's setpoints re-arm it)
    _drivers_back(probe)
    res = _move_on_fresh_shapes(probe, angle_goal(20.0, 0.0))
    assert res.success, res.reason
