"""The FBGS node over real DDS, against the simulated rig's FBGS Shape Sensing server.

The node runs its real TCP client against the server of the simulated rig node
(``sim_rig_node``: ``hw_drivers.sim.rig.SimRig`` encoded by ``hw_drivers.sim.fbgs_sim``), whose
true shape is the perturbed robot at the tendon axis positions and depth published on the
joint-state topics; the node learns the endpoint from ``sim/fbgs_endpoint``. Faults are
injected through the rig node's ``simulator``. One test runs both console scripts.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tdct_msgs.msg import RobotShape  # noqa: E402

from hw_drivers.fbgs_geometry import uniform_grid  # noqa: E402
from hw_drivers.sim.rig import apply_overrides  # noqa: E402
from tdct_model import TDCTModel, load_params  # noqa: E402
from tdct_ros.conversions import shape_arrays  # noqa: E402
from tdct_ros.fbgs_node import FbgsNode  # noqa: E402
from tdct_ros.sim_rig_node import SimRigNode  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402

pytestmark = pytest.mark.ros

VENV_BIN = Path(sys.executable).parent
CONFIG = Path(__file__).resolve().parents[2] / "config"
PARAMS = load_params()
GRID = uniform_grid(PARAMS.length, 0.002)
K = 2000.0  # N/m, the simulated tendons' spring (sim_rig_node's default)
TENSIONS = [2.0, 0.0, 0.0, 0.0]
DEPTH = 0.08
NAME = "tdct/fbgs"
# a perturbation large enough to stand out of the noise at the tip in one test
SIM_OVERRIDES = ["body_youngs_modulus*=1.05", "tendon_offset+=-0.0003"]


class Probe:
    def __init__(self, context) -> None:
        self.node = Node("fbgs_probe", context=context)
        self.shapes = Collector()
        self.paths = Collector()
        self.diag = Collector()
        self.node.create_subscription(RobotShape, "/tdct/shape/measured", self.shapes, 50)
        self.node.create_subscription(PathMsg, "/tdct/shape/measured_path", self.paths, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diag, 50)
        self.tendons = self.node.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
        self.insertion = self.node.create_publisher(JointState,
                                                    "/tdct/insertion/joint_states", 10)

    def status(self) -> list[DiagnosticStatus]:
        return [s for a in self.diag.messages for s in a.status if s.name == NAME]

    def wait_status(self, level: bytes, text: str = "", after: int = 0) -> None:
        self.diag.wait_for(lambda _m: any(
            s.level == level and text in s.message for s in self.status()[after:]))

    def next_shapes(self, count: int) -> list[RobotShape]:
        start = len(self.shapes.messages)
        return self.shapes.wait_for(lambda m: len(m) >= start + count)[start:start + count]

    def shapes_after(self, stamp_ns: int, count: int) -> list[RobotShape]:
        """The first ``count`` shapes stamped after ``stamp_ns`` (node clock)."""
        def later(msgs: list) -> list:
            return [m for m in msgs
                    if m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec > stamp_ns]
        return later(self.shapes.wait_for(lambda m: len(later(m)) >= count))[:count]

    def actuate(self, sim: SimRigNode, tensions, depth: float) -> None:
        """Publish the tendon axis positions giving ``tensions`` and the depth (as the axis
        drivers would, repeatedly) until the simulated rig has taken them."""
        want = np.asarray(tensions, float)
        positions = [float(t) / K for t in tensions]
        positions[1] = math.nan  # a position not known: the rig keeps its last one
        tmsg = JointState(name=[f"tendon_{i + 1}" for i in range(4)], position=positions)
        imsg = JointState(name=["insertion"], position=[float(depth)])

        def taken() -> bool:
            return np.allclose(sim.rig.tensions(), want) and sim.rig.depth == depth

        def tick() -> None:
            if not taken():
                self.tendons.publish(tmsg)
                self.insertion.publish(imsg)

        timer = self.node.create_timer(0.02, tick)
        try:
            self.shapes.wait_for(lambda _m: taken())
        finally:
            self.node.destroy_timer(timer)


def make_nodes(context, *, couple_timeout: float = 0.0, **params) -> tuple[FbgsNode, SimRigNode]:
    overrides = {"simulate": True, "diagnostics_period": 0.1, "stale_timeout": 0.3,
                 "reconnect_backoff": [0.05, 0.4], **params}
    mount = {f"fbgs_{k}": v for k, v in params.items()
             if k in ("arc_offset", "rotation_rpy", "translation")}
    sim = SimRigNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in {"couple_timeout": couple_timeout,
                                           "sim_param_overrides": SIM_OVERRIDES,
                                           "fbgs_arc_offset": 0.0, **mount}.items()])
    node = FbgsNode(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])
    return node, sim


@pytest.fixture
def rig(ros_context, request):
    node, sim = make_nodes(ros_context, **getattr(request, "param", {}))
    probe = Probe(ros_context)
    with Spinner(ros_context, node, sim, probe.node):
        yield node, sim, probe
        node.destroy_node()
        sim.destroy_node()
    probe.node.destroy_node()


def interp(s_model, pos_model, s):
    return np.column_stack([np.interp(s, s_model, pos_model[:, k]) for k in range(3)])


# A mounting that is not the identity, so the fiber -> base mapping is exercised end to end.
MOUNT = {"arc_offset": 0.05, "rotation_rpy": [0.1, -0.2, 1.0], "translation": [0.01, 0.0, -0.02]}


@pytest.mark.parametrize("rig", [MOUNT], indirect=True)
def test_measured_shape_is_the_perturbed_model_within_noise_and_mm_from_the_nominal(rig):
    node, sim, probe = rig
    probe.actuate(sim, TENSIONS, DEPTH)
    # frames measured once the simulator has the actuation (its solve takes ~1 ms; 50 ms
    # margin), whatever is still in flight in the probe's queue under load
    taken = node.get_clock().now().nanoseconds + 50_000_000
    shapes = probe.shapes_after(taken, 10)
    for msg in shapes:
        assert msg.header.frame_id == "tdct_base"
        assert np.allclose(msg.arc_length, GRID)
    measured = np.mean([shape_arrays(m)[1] for m in shapes], axis=0)  # averages the noise

    tau = np.asarray(TENSIONS)
    nominal = TDCTModel(PARAMS).solve(tau, DEPTH)
    true = TDCTModel(apply_overrides(PARAMS, sim.get_parameter(
        "sim_param_overrides").value)).solve(tau, DEPTH)
    assert nominal.converged and true.converged
    err_nominal = np.linalg.norm(measured - interp(nominal.s, nominal.positions, GRID), axis=1)
    err_true = np.linalg.norm(measured - interp(true.s, true.positions, GRID), axis=1)
    # the noise (0.2 mm per coordinate, averaged over 10 frames) is all that separates the
    # measurement from the perturbed robot; the perturbation shows as a sub-mm error that
    # grows along the robot
    assert err_true.max() < 0.35e-3, err_true.max()
    assert err_nominal.max() < 1.2e-3, err_nominal.max()
    assert err_nominal[-1] > 0.3e-3, err_nominal[-1]
    assert err_nominal[-1] > 3 * err_true[-1]
    # single frames carry the noise
    one = shape_arrays(shapes[-1])[1]
    assert 0.05e-3 < np.std(one - measured) < 0.5e-3

    # orientations: z axis along the model tangent (estimated from the points, no twist)
    quats = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                      for p in shapes[-1].poses])
    z_meas = Rotation.from_quat(quats).apply([0.0, 0.0, 1.0])
    z_true = true.rotations[:, :, 2]
    s_true = true.s
    z_true = interp(s_true, z_true, GRID)
    z_true /= np.linalg.norm(z_true, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(z_meas * z_true, axis=1), -1, 1)))
    assert np.median(angle) < 3.0, angle
    path = probe.paths.wait_for(bool)[-1]
    assert len(path.poses) == len(GRID) and path.header.frame_id == "tdct_base"


@pytest.mark.parametrize("rig", [{"couple_timeout": 60.0}], indirect=True)
def test_simulated_robot_is_measured_only_once_coupled_to_the_actuation(rig):
    """Until tendons/joint_states arrives the simulated robot is not the rig's robot: the rig
    announces no endpoint, the FBGS node says it waits for it and measures nothing; the first
    actuation starts the stream."""
    node, sim, probe = rig
    probe.wait_status(DiagnosticStatus.WARN, "waiting for the simulated rig's FBGS endpoint")
    assert probe.shapes.messages == []
    assert not sim.coupled.is_set()
    probe.actuate(sim, TENSIONS, DEPTH)
    assert len(probe.next_shapes(3)) == 3
    probe.wait_status(DiagnosticStatus.OK, "measuring")


def test_dropped_connection_and_stall_show_as_error_then_recover(rig):
    node, rig_node, probe = rig
    sim = rig_node.simulator
    probe.wait_status(DiagnosticStatus.OK)

    after = len(probe.status())
    sim.drop_connections()
    probe.wait_status(DiagnosticStatus.ERROR, "disconnected", after=after)
    after = len(probe.status())
    probe.wait_status(DiagnosticStatus.OK, after=after)
    assert sim.wait_connections(2)
    probe.next_shapes(3)

    after = len(probe.status())
    sim.stall(True)
    probe.wait_status(DiagnosticStatus.ERROR, "stale", after=after)
    after = len(probe.status())
    sim.stall(False)
    probe.wait_status(DiagnosticStatus.OK, after=after)
    probe.next_shapes(3)  # the reader thread lives on (it alone publishes the shapes)


def test_a_throttled_stream_is_a_warn_until_its_rate_is_back(rig):
    node, rig_node, probe = rig
    sim = rig_node.simulator
    probe.wait_status(DiagnosticStatus.OK, "measuring")
    assert not any("frames at" in s.message for s in probe.status())  # 50/s: healthy

    after = len(probe.status())
    sim.set_rate(8.0)  # below the node's min_frame_rate (20/s), above 1 / stale_timeout
    probe.wait_status(DiagnosticStatus.WARN, "shape/measured frames at", after=after)
    slow = [s for s in probe.status()[after:] if "frames at" in s.message]
    assert "below 20 Hz" in slow[0].message, slow[0].message

    after = len(probe.status())
    sim.set_rate(50.0)
    probe.wait_status(DiagnosticStatus.OK, "measuring", after=after)
    ok = [s for s in probe.status()[after:] if s.level == DiagnosticStatus.OK]
    assert "frames at" not in ok[-1].message


def test_shapes_late_on_the_link_keep_their_measurement_stamps(rig):
    """The simulated interrogator sends each frame 0.4 s after it measured it: the published
    shapes are stamped when they were measured, 0.4 s before the node read them, not when it
    did, and /diagnostics say how late they came."""
    node, rig_node, probe = rig
    sim = rig_node.simulator
    probe.next_shapes(20)  # on time: the device clock's offset
    sim.delay(0.4)
    assert sim.wait_frames(sim.frames_sent + 40)  # 0.8 s: the late frames are coming
    probe.next_shapes(10)
    got = node.get_clock().now().nanoseconds  # after the newest shape's receipt
    last = probe.shapes.messages[-1].header.stamp
    age = (got - (last.sec * 1_000_000_000 + last.nanosec)) / 1e9
    sim.delay(0.0)
    assert age > 0.3, age
    probe.wait_status(DiagnosticStatus.OK, "measuring")
    late = [float(v.value) for st in probe.status() for v in st.values if v.key == "latency_ms"]
    assert max(late) > 300.0, max(late)


@pytest.mark.parametrize("rig", [{"device_time_format": "%Y-%m-%dT%H:%M:%S"}], indirect=True)
def test_a_device_time_the_format_cannot_read_is_a_warn_and_stamped_at_receipt(rig):
    node, _rig_node, probe = rig
    probe.wait_status(DiagnosticStatus.WARN, "stamped at receipt")
    probe.next_shapes(3)  # still published
    assert node.driver.device_time_errors >= 1


def test_garbled_frames_never_crash_the_node_nor_reach_the_topic(rig):
    node, rig_node, probe = rig
    sim = rig_node.simulator
    probe.wait_status(DiagnosticStatus.OK)
    start = len(probe.shapes.messages)
    for kind in ("length", "huge", "fields", "nan", "binary", "count", "truncate"):
        sim.garble(2, kind)
        probe.next_shapes(3)
    after = len(probe.status())
    probe.wait_status(DiagnosticStatus.OK, after=after)
    probe.next_shapes(3)  # the reader thread lives on (it alone publishes the shapes)
    straight = TDCTModel(PARAMS).solve([0.0] * 4, 0.0)
    for msg in probe.shapes.messages[start:]:
        s, pos = shape_arrays(msg)
        assert np.allclose(s, GRID)
        err = np.linalg.norm(pos - interp(straight.s, straight.positions, GRID), axis=1)
        assert err.max() < 4e-3  # 1.8 mm of perturbation plus noise; never a garbled shape
    assert node.driver.protocol_errors > 0


def test_config_sections_are_valid_parameters_and_the_sim_section_runs(ros_context):
    sections = {f: yaml.safe_load((CONFIG / f).read_text())["/tdct/fbgs"]["ros__parameters"]
                for f in ("sim.yaml", "rig.yaml")}
    node = FbgsNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in sections["sim.yaml"].items()])
    sim = SimRigNode(context=ros_context, parameter_overrides=[Parameter("couple_timeout",
                                                                         value=0.0)])
    probe = Probe(ros_context)
    try:
        for f, section in sections.items():
            for key, value in section.items():
                assert node.has_parameter(key), (f, key)
                assert Parameter(key, value=value).type_ == node.get_parameter(key).type_, (
                    f, key)
        assert sections["rig.yaml"]["simulate"] is False
        with Spinner(ros_context, node, sim, probe.node):
            assert len(probe.shapes.wait_for(bool)[-1].poses) == len(GRID)
            node.destroy_node()
            sim.destroy_node()
    finally:
        probe.node.destroy_node()


def test_console_script_publishes_and_exits_cleanly_on_sigint(ros_context, ros_env):
    probe = Probe(ros_context)
    procs = [subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
             for cmd in ([str(VENV_BIN / "fbgs_node"), "--ros-args", "-p", "simulate:=true"],
                         [str(VENV_BIN / "sim_rig_node")])]
    tendons = JointState(name=[f"tendon_{i + 1}" for i in range(4)], position=[0.0] * 4)
    probe.node.create_timer(0.05, lambda: probe.tendons.publish(tendons))  # couples the sim
    try:
        with Spinner(ros_context, probe.node):
            msgs = probe.shapes.wait_for(lambda m: len(m) >= 3, timeout=30.0)
            assert len(msgs[-1].poses) == len(GRID)
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            code = proc.wait(timeout=5.0)
            out = proc.stdout.read() if proc.stdout else ""
            assert code == 0, out
            assert "Traceback" not in out, out
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        probe.node.destroy_node()
