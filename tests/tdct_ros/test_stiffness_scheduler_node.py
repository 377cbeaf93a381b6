"""The stiffness scheduler commands depths the model says give the asked stiffness."""

from __future__ import annotations

import itertools
import json
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from tdct_model import TDCTModel, load_params  # noqa: E402
from tdct_model.paper_analyses import optimal_depth  # noqa: E402
from tdct_model.stiffness import depth_for_compliance  # noqa: E402
from tdct_ros.stiffness_scheduler_node import StiffnessSchedulerNode  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402

SCHEDULER = "tdct/stiffness_scheduler"


class Feeder:
    """Publishes tensions, the insertion depth and (optionally) a tip-load estimate at 20 Hz."""

    def __init__(self, client: Node, tensions, depth: float | None = None) -> None:
        self.tensions = list(tensions)
        self.depth = depth
        self.force_y: float | None = None
        self._t = client.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
        self._d = client.create_publisher(JointState, "/tdct/insertion/joint_states", 10)
        self._e = client.create_publisher(WrenchStamped, "/tdct/model/tip_wrench_estimate", 10)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._t.publish(JointState(name=[f"tendon_{i}" for i in range(1, 5)],
                                       position=[0.0] * 4, effort=self.tensions))
            if self.depth is not None:
                self._d.publish(JointState(name=["insertion"], position=[self.depth]))
            if self.force_y is not None:
                w = WrenchStamped()
                w.header.frame_id = "tdct_base"
                w.wrench.force.y = self.force_y
                self._e.publish(w)
            self._stop.wait(0.05)

    def matched(self, timeout: float) -> bool:
        """Both joint-state publishers have a subscriber (graph discovery done)."""
        deadline = time.monotonic() + timeout
        while not (self._t.get_subscription_count() and self._d.get_subscription_count()):
            if self._stop.wait(0.05) or time.monotonic() > deadline:
                return False
        return True

    def __enter__(self) -> Feeder:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def test_compliance_mode_holds_the_depth_for_the_target(ros_context):
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="compliance"), Parameter("target_compliance", value=0.12),
        Parameter("max_speed", value=1.0), Parameter("rate", value=50.0)])
    client = Node("feeder", context=ros_context)
    setpoints = Collector()
    client.create_subscription(Float64, "/tdct/insertion/setpoint", setpoints, 10)
    expected = depth_for_compliance(TDCTModel(load_params()), [3, 0, 0, 0], 0.12).depth
    with Spinner(ros_context, node, client), Feeder(client, [3.0, 0, 0, 0]):
        setpoints.wait_for(lambda m: m and abs(m[-1].data - expected) < 1e-4)
    node.destroy_node()
    client.destroy_node()


def test_off_mode_commands_nothing(ros_context):
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("rate", value=50.0)])  # the default mode is off
    assert node.get_parameter("mode").value == "off"
    client = Node("listener", context=ros_context)
    setpoints = Collector()
    client.create_subscription(Float64, "/tdct/insertion/setpoint", setpoints, 10)
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)
    with Spinner(ros_context, node, client), Feeder(client, [3.0, 0, 0, 0], depth=0.02) as f:
        # Mode off with inputs flowing publishes nothing over two of the node's own
        # /diagnostics periods (1 s each, 50 ticks at 50 Hz; its stamps are the clock, not a
        # sleep here); turned on, it publishes (so the silence was the mode, not discovery).
        assert f.matched(10.0), "the scheduler never subscribed to the feeder's topics"
        since = client.get_clock().now().nanoseconds

        def stamps(msgs):
            return [t for t in (_stamp_ns(m) for m in msgs if _scheduler_status(m)) if t > since]

        diags.wait_for(lambda m: len(stamps(m)) >= 2, timeout=15.0)
        assert not setpoints.messages
        assert node.set_parameters([Parameter("mode", value="profile")])[0].successful
        setpoints.wait_for(lambda m: len(m) >= 3)
    node.destroy_node()
    client.destroy_node()


def _stamp_ns(msg: DiagnosticArray) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _scheduler_status(msg: DiagnosticArray) -> bool:
    return any(s.name == SCHEDULER for s in msg.status)


def _statuses(msgs: list[DiagnosticArray]) -> list[DiagnosticStatus]:
    """The scheduler's statuses among the collected /diagnostics, in arrival order."""
    return [st for m in list(msgs) for st in m.status if st.name == SCHEDULER]


def _value(status: DiagnosticStatus, key: str) -> str | None:
    return next((kv.value for kv in status.values if kv.key == key), None)


def _depth(status: DiagnosticStatus) -> float | None:
    """``measured_depth`` on a status (the last readable insertion/joint_states), or None."""
    v = _value(status, "measured_depth")
    return None if v is None else float(v)


def _tensions(status: DiagnosticStatus) -> list[float] | None:
    """``measured_tensions`` on a status (tendon 1 first), or None."""
    v = _value(status, "measured_tensions")
    return None if v is None else json.loads(v)


def test_profile_mode_starts_at_the_measured_depth_and_is_slew_limited(ros_context):
    """The profile asks 0.10 -> 0.16 m; the setpoint may follow at 0.05 m/s only, starting
    from where the axis reports it is (0.03 m), not from the profile."""
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="off"), Parameter("profile_times", value=[0.0, 1.0]),
        Parameter("profile_depths", value=[0.10, 0.16]), Parameter("profile_loop", value=False),
        Parameter("max_speed", value=0.05), Parameter("rate", value=50.0),
        Parameter("diagnostics_period", value=0.1)])
    client = Node("listener", context=ros_context)
    setpoints = Collector()
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)
    stamps: list[float] = []

    def on_setpoint(msg):
        stamps.append(time.monotonic())
        setpoints(msg)

    client.create_subscription(Float64, "/tdct/insertion/setpoint", on_setpoint, 10)
    with Spinner(ros_context, node, client), Feeder(client, [0.0] * 4, depth=0.03):
        # the node knows the measured depth before the profile starts (its /diagnostics say)
        diags.wait_for(lambda m: any(_depth(st) is not None for st in _statuses(m)))
        assert node.set_parameters([Parameter("mode", value="profile")])[0].successful
        msgs = setpoints.wait_for(lambda m: len(m) >= 40)
        values = [m.data for m in msgs]
        assert values[0] == pytest.approx(0.03, abs=0.05 * 0.1)  # from the axis, not 0
        steps = [b - a for a, b in itertools.pairwise(values)]
        assert all(s >= -1e-12 for s in steps)  # towards the rising profile
        assert values[-1] > values[0] + 0.01  # it moves
        # never faster than max_speed: the rise over the run is bounded by the elapsed time
        elapsed = stamps[len(values) - 1] - stamps[0]
        assert values[-1] - values[0] <= 0.05 * (elapsed + 0.1)
        # while the profile itself is far ahead: the slew limit is what held it
        assert values[-1] < 0.10
        res = node.set_parameters([Parameter("mode", value="sideways")])
        assert not res[0].successful and "mode must be one of" in res[0].reason
        res = node.set_parameters([Parameter("d_max", value=0.5)])
        assert not res[0].successful and "d_max" in res[0].reason
    node.destroy_node()
    client.destroy_node()


def test_payload_mode_moves_to_the_optimum_for_the_estimate_and_holds_on_a_bad_one(ros_context):
    mass = 0.04
    expected = optimal_depth(TDCTModel(load_params()), [8.0, 0, 0, 0], mass).depth
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="payload"), Parameter("max_speed", value=1.0),
        Parameter("rate", value=50.0), Parameter("replan_period", value=0.1),
        Parameter("estimate_timeout", value=0.5)])
    client = Node("feeder", context=ros_context)
    setpoints = Collector()
    client.create_subscription(Float64, "/tdct/insertion/setpoint", setpoints, 10)
    with Spinner(ros_context, node, client), Feeder(client, [8.0, 0, 0, 0], depth=0.0) as feed:
        feed.force_y = -9.81 * mass
        setpoints.wait_for(lambda m: m and abs(m[-1].data - expected) < 1e-3)
        # the estimate goes bad (NaN), then stale: the setpoint is held, not moved or dropped
        feed.force_y = float("nan")
        n = len(setpoints.messages)
        setpoints.wait_for(lambda m: len(m) >= n + 40)
        assert all(abs(m.data - expected) < 1e-3 for m in setpoints.messages[n:])
        feed.force_y = None
        n = len(setpoints.messages)
        setpoints.wait_for(lambda m: len(m) >= n + 40)
        assert all(abs(m.data - expected) < 1e-3 for m in setpoints.messages[n:])
        # a heavier payload: a new optimum
        heavier = optimal_depth(TDCTModel(load_params()), [8.0, 0, 0, 0], 0.06).depth
        feed.force_y = -9.81 * 0.06
        setpoints.wait_for(lambda m: abs(m[-1].data - heavier) < 1e-3)
    node.destroy_node()
    client.destroy_node()


def publish_until(pub, msg: JointState, done, timeout: float = 20.0) -> bool:
    """Publish ``msg`` every 50 ms until ``done()`` (discovery, best-effort input)."""
    stop = threading.Event()  # never set: a bounded wait between publications
    for _ in range(int(timeout / 0.05)):
        pub.publish(msg)
        if done() or stop.wait(0.05):
            return True
    return done()


def publish_until_counted(pub, msg: JointState, diags: Collector, said: str,
                          key: str) -> DiagnosticStatus | None:
    """Publish ``msg`` until the scheduler's count ``key`` rises between two of its WARN
    statuses whose message says ``said`` (the reason naming ``msg``'s joints: the node has
    read ``msg``, and the earlier messages of this one publisher, in order): the rise is
    ``msg``'s alone. Returns the later status, or None."""
    def counted() -> DiagnosticStatus | None:
        sts = [st for st in _statuses(diags.messages)
               if st.level == DiagnosticStatus.WARN and said in st.message]
        if len(sts) >= 2 and int(_value(sts[-1], key)) > int(_value(sts[0], key)):
            return sts[-1]
        return None

    return counted() if publish_until(pub, msg, lambda: counted() is not None) else None


def test_insertion_depth_is_read_by_joint_name(ros_context):
    """insertion/joint_states is read by the joint's name (parameter insertion_joint), not
    by index: the depth of 'insertion' among other joints is taken, a message without it is
    not used, counted and is a WARN on /diagnostics, a one-joint message is that joint
    whatever its name. All seen on /diagnostics (``measured_depth``, ``insertion_rejected``)."""
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("diagnostics_period", value=0.1)])  # mode off: only the inputs
    assert node.get_parameter("insertion_joint").value == "insertion"
    client = Node("feeder", context=ros_context)
    pub = client.create_publisher(JointState, "/tdct/insertion/joint_states", 10)
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)

    def depths() -> list[float]:
        return [d for d in map(_depth, _statuses(diags.messages)) if d is not None]

    with Spinner(ros_context, node, client):
        # 'insertion' second: the old position[0] read took the gripper's 0.5
        assert publish_until(pub, JointState(name=["gripper", "insertion"], position=[0.5, 0.04]),
                             lambda: bool(depths()))
        assert depths()[0] == pytest.approx(0.04)
        # no 'insertion' among several joints: ignored, counted, WARN, no crash
        st = publish_until_counted(
            pub, JointState(name=["gripper", "wrist"], position=[0.5, 0.6]), diags,
            "'insertion' (joints ['gripper', 'wrist'])", "insertion_rejected")
        assert st is not None, "no WARN with a rising insertion_rejected"
        assert _depth(st) == pytest.approx(0.04)
        # 'insertion' present but without a position: the same
        st = publish_until_counted(pub, JointState(name=["insertion"]), diags,
                                   "'insertion' (joints ['insertion'])", "insertion_rejected")
        assert st is not None, "no WARN with a rising insertion_rejected"
        assert _depth(st) == pytest.approx(0.04)
        # one joint under another name (a single axis): that joint
        assert publish_until(pub, JointState(name=["axis"], position=[0.07]),
                             lambda: depths()[-1] == pytest.approx(0.07))
    node.destroy_node()
    client.destroy_node()


@pytest.mark.parametrize("config", ["sim.yaml", "rig.yaml"])
def test_config_section_is_the_node_s_parameters(ros_context, config):
    from pathlib import Path  # noqa: PLC0415

    import yaml  # noqa: PLC0415

    path = Path(__file__).resolve().parents[2] / "config" / config
    section = yaml.safe_load(path.read_text())["/tdct/stiffness_scheduler"]["ros__parameters"]
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in section.items()])
    try:
        for key, value in section.items():
            assert node.get_parameter(key).value == value, key
        assert section["mode"] == "off"  # the bringup's scheduler waits to be asked
    finally:
        node.destroy_node()


def test_tensions_are_read_by_joint_name(ros_context):
    """tendons/joint_states is read by the tendons' names (parameter tendon_joints), not by
    position in the message: reordered joints give the right tensions, a message missing a
    tendon (or with its NaN effort) is not used, counted and is a WARN on /diagnostics. All
    seen on /diagnostics (``measured_tensions``, ``tensions_rejected``)."""
    node = StiffnessSchedulerNode(context=ros_context, parameter_overrides=[
        Parameter("diagnostics_period", value=0.1)])  # mode off: only the inputs
    client = Node("feeder", context=ros_context)
    pub = client.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)

    def tensions() -> list[list[float]]:
        return [t for t in map(_tensions, _statuses(diags.messages)) if t is not None]

    names = ["tendon_4", "tendon_3", "tendon_2", "tendon_1"]
    with Spinner(ros_context, node, client):
        assert publish_until(pub, JointState(name=names, effort=[4.0, 3.0, 2.0, 1.0]),
                             lambda: bool(tensions()))
        assert tensions()[0] == [1.0, 2.0, 3.0, 4.0]
        st = publish_until_counted(
            pub, JointState(name=names, effort=[4.0, 3.0, float("nan"), 9.0]), diags,
            "no finite effort for ['tendon_2']", "tensions_rejected")
        assert st is not None, "no WARN with a rising tensions_rejected (NaN effort)"
        assert _tensions(st) == [1.0, 2.0, 3.0, 4.0]
        st = publish_until_counted(pub, JointState(name=names[:3], effort=[4.0, 3.0, 2.0]),
                                   diags, "no finite effort for ['tendon_1']",
                                   "tensions_rejected")
        assert st is not None, "no WARN with a rising tensions_rejected (a tendon missing)"
        assert _tensions(st) == [1.0, 2.0, 3.0, 4.0]
        # readable again: the WARN clears on its own (mode off too: it stayed WARN before)
        n = len(diags.messages)

        def ok_since(msgs) -> bool:
            return any(st.level == DiagnosticStatus.OK for st in _statuses(msgs[n:]))

        assert publish_until(pub, JointState(name=names, effort=[4.0, 3.0, 2.0, 1.0]),
                             lambda: ok_since(diags.messages))
    node.destroy_node()
    client.destroy_node()
