"""The force sensor node over real DDS, against four wire-level simulated GDX-FOR sensors.

The node runs its real HID driver against ``hw_drivers.sim.gdx_sim``, which encodes the
tensions the simulated rig node (``sim_rig_node``) measures: the spring of the tendon axis
positions published on ``tendons/joint_states``, with the force sensors' noise. The probe
publishes the axis positions at 50 Hz throughout, as the tendon driver does. Faults are
injected through ``node.simulators[i]``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time import Time  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from tdct_ros.force_sensor_node import ForceSensorNode  # noqa: E402
from tdct_ros.sim_rig_node import SimRigNode  # noqa: E402

from .ros_helpers import Collector, Spinner, call  # noqa: E402

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[2] / "config"
K = 2000.0  # N/m, the simulated rig's default spring_stiffness
NOISE = 0.005  # N, the simulated rig's default force_noise
N = 4


class Probe:
    """The rest of the rig as seen from the node: forces and diagnostics in, joint states out."""

    def __init__(self, context) -> None:
        self.node = Node("force_probe", context=context)
        self.forces = [Collector() for _ in range(N)]
        for i, col in enumerate(self.forces):
            self.node.create_subscription(WrenchStamped, f"/tdct/force/tendon_{i + 1}", col, 50)
        self.diag = Collector()
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diag, 50)
        self.pub = self.node.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
        self.tare = self.node.create_client(Trigger, "/tdct/force_sensor/tare")
        self.positions = [0.0] * N
        self.node.create_timer(0.02, lambda: self.pub.publish(self.joint_states(self.positions)))

    def joint_states(self, positions) -> JointState:
        msg = JointState(name=[f"tendon_{i + 1}" for i in range(N)],
                         position=[float(x) for x in positions])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return msg

    def status(self, name: str) -> list[DiagnosticStatus]:
        return [s for a in self.diag.messages for s in a.status if s.name == name]

    def wait_status(self, tendon: int, level: bytes, text: str = "", after: int = 0):
        """Wait until tendon's status, among those after index ``after``, has ``level``."""
        name = f"tdct/force_sensor/tendon_{tendon}"

        def seen(_msgs) -> bool:
            return any(s.level == level and text in s.message for s in self.status(name)[after:])

        self.diag.wait_for(seen, timeout=20.0)
        return self.status(name)

    def n_status(self, tendon: int) -> int:
        return len(self.status(f"tdct/force_sensor/tendon_{tendon}"))


@pytest.fixture
def rig(ros_context):
    node = ForceSensorNode(context=ros_context, parameter_overrides=[
        Parameter("simulate", value=True),
        Parameter("diagnostics_period", value=0.1),
        Parameter("stale_timeout", value=0.2),
        Parameter("reconnect_backoff", value=[0.05, 0.4]),
    ])
    sim = SimRigNode(context=ros_context)
    probe = Probe(ros_context)
    with Spinner(ros_context, node, sim, probe.node):
        yield node, probe
        node.destroy_node()
        sim.destroy_node()
    probe.node.destroy_node()


def drive(node: ForceSensorNode, probe: Probe, positions) -> None:
    """Move the tendon axes to ``positions`` (m) and wait until every tendon's newest reading
    is the new spring force (readings taken before may still be in flight)."""
    probe.positions = [float(x) for x in positions]
    for col, x in zip(probe.forces, positions, strict=True):
        want = K * max(0.0, x)
        col.wait_for(lambda m, want=want: bool(m) and abs(m[-1].wrench.force.z - want) < 6 * NOISE)


def fresh(probe: Probe, i: int, count: int) -> list[float]:
    """The next ``count`` force readings of tendon ``i`` (0-based) from now on."""
    return fresh_all(probe, count, [i])[0]


def fresh_all(probe: Probe, count: int, which=range(N)) -> list[list[float]]:
    """The next ``count`` force readings of each tendon in ``which``, collected together."""
    starts = [len(probe.forces[i].messages) for i in which]
    out = []
    for i, start in zip(which, starts, strict=True):
        msgs = probe.forces[i].wait_for(lambda m, start=start: len(m) >= start + count)
        out.append([m.wrench.force.z for m in msgs[start:start + count]])
    return out


def test_forces_follow_the_spring_of_the_published_axis_positions(rig):
    node, probe = rig
    positions = [0.001, 0.0025, 0.0, -0.002]  # the last two are slack
    drive(node, probe, positions)
    fresh_all(probe, 5)  # readings in flight before the change are at most a few
    for x, got in zip(positions, fresh_all(probe, 30), strict=True):
        values = np.array(got)
        expected = K * max(0.0, x)
        assert np.all(np.abs(values - expected) < 6 * NOISE), (x, values)
        assert abs(values.mean() - expected) < 4 * NOISE / math.sqrt(len(values))
        assert np.std(values) > 0.2 * NOISE  # the noise is real: not a replayed constant
    msg = probe.forces[2].messages[-1]
    assert msg.header.frame_id == "tendon_3"
    assert (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.torque.z) == (0.0, 0.0, 0.0)
    assert msg.header.stamp.sec > 0
    names = {f"tdct/force_sensor/tendon_{i + 1}" for i in range(N)}
    probe.diag.wait_for(lambda _m: all(
        any(s.level == DiagnosticStatus.OK for s in probe.status(n)) for n in names))
    ok = probe.status("tdct/force_sensor/tendon_2")[-1]
    assert ok.message == "streaming"
    assert {kv.key for kv in ok.values} >= {"force", "samples", "offset", "reconnects"}


def test_tare_zeroes_a_constant_force_and_fails_with_a_reason_on_an_unplugged_sensor(rig):
    node, probe = rig
    drive(node, probe, [0.0015] * N)  # 3 N on every tendon
    for values in fresh_all(probe, 20):
        assert abs(np.mean(values[-10:]) - 3.0) < 6 * NOISE
    resp = call(probe.tare, Trigger.Request())
    assert resp.success, resp.message
    offsets = dict(re.findall(r"(tendon_\d) ([-+][\d.]+) N", resp.message))
    assert sorted(offsets) == [f"tendon_{i + 1}" for i in range(N)]
    assert all(abs(float(v) - 3.0) < 6 * NOISE for v in offsets.values()), offsets
    # a sample published just before the tare may still arrive after the service response
    for col in probe.forces:
        col.wait_for(lambda m: bool(m) and abs(m[-1].wrench.force.z) < 6 * NOISE)
    for values in fresh_all(probe, 30):
        assert np.all(np.abs(values) < 6 * NOISE), values
    # the offset survives a reconnect of the driver
    node.simulators[0].unplug()
    probe.wait_status(1, DiagnosticStatus.ERROR, "disconnected")
    resp = call(probe.tare, Trigger.Request())
    assert not resp.success
    assert "tendon_1" in resp.message and "tendon_2" not in resp.message
    after = probe.n_status(1)
    node.simulators[0].replug()
    probe.wait_status(1, DiagnosticStatus.OK, after=after)
    assert np.all(np.abs(fresh(probe, 0, 20)) < 6 * NOISE)


def test_unplug_and_stall_show_as_error_then_recover(rig):
    node, probe = rig
    drive(node, probe, [0.001] * N)
    probe.wait_status(1, DiagnosticStatus.OK)
    probe.wait_status(2, DiagnosticStatus.OK)
    sim = node.simulators[1]

    sim.unplug()
    statuses = probe.wait_status(2, DiagnosticStatus.ERROR, "disconnected")
    assert statuses[-1].hardware_id  # names the device
    assert probe.status("tdct/force_sensor/tendon_1")[-1].level == DiagnosticStatus.OK
    after = probe.n_status(2)
    sim.replug()
    probe.wait_status(2, DiagnosticStatus.OK, after=after)
    assert abs(np.mean(fresh(probe, 1, 10)) - 2.0) < 6 * NOISE
    assert node.workers[1].connections >= 2

    after = probe.n_status(3)
    node.simulators[2].stall(True)
    probe.wait_status(3, DiagnosticStatus.ERROR, "stale", after=after)
    after = probe.n_status(3)
    node.simulators[2].stall(False)
    probe.wait_status(3, DiagnosticStatus.OK, after=after)
    assert abs(np.mean(fresh(probe, 2, 10)) - 2.0) < 6 * NOISE


def test_garbled_packets_never_crash_the_node_nor_reach_the_topic(rig):
    node, probe = rig
    drive(node, probe, [0.001] * N)
    probe.wait_status(4, DiagnosticStatus.OK)
    sim = node.simulators[3]
    start = len(probe.forces[3].messages)
    after = probe.n_status(4)
    sim.garble(40, "nan")  # a streak: ERROR
    probe.wait_status(4, DiagnosticStatus.ERROR, "garbled", after=after)
    for kind in ("checksum", "length", "type", "chunk", "truncate", "random"):
        sim.garble(15, kind)
        fresh(probe, 3, 20)
    after = probe.n_status(4)
    probe.wait_status(4, DiagnosticStatus.OK, after=after)
    values = np.array([m.wrench.force.z for m in probe.forces[3].messages[start:]])
    assert np.all(np.abs(values - 2.0) < 6 * NOISE)  # no garbled value was published
    assert node.workers[3].thread.is_alive()
    assert sim.samples_emitted > len(values)  # garbled samples were dropped, not published


def test_config_sections_are_valid_parameters_and_the_sim_section_runs(ros_context):
    sections = {f: yaml.safe_load((CONFIG / f).read_text())["/tdct/force_sensor"]
                ["ros__parameters"] for f in ("sim.yaml", "rig.yaml")}
    node = ForceSensorNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in sections["sim.yaml"].items()])
    sim = SimRigNode(context=ros_context)
    probe = Probe(ros_context)
    try:
        for f, section in sections.items():
            for key, value in section.items():
                assert node.has_parameter(key), (f, key)
                assert Parameter(key, value=value).type_ == node.get_parameter(key).type_, (
                    f, key)
        assert sections["rig.yaml"]["simulate"] is False
        with Spinner(ros_context, node, sim, probe.node):
            for col in probe.forces:
                col.wait_for(bool)
            node.destroy_node()
            sim.destroy_node()
    finally:
        probe.node.destroy_node()


def test_deactivate_stops_the_streams_and_activate_restarts_them(rig):
    """Lifecycle over DDS: deactivate stops every sensor's stream (the simulated devices say
    so and no reading is published), a tare is refused with the reason; activate streams
    again."""
    from lifecycle_msgs.msg import Transition  # noqa: PLC0415
    from lifecycle_msgs.srv import ChangeState  # noqa: PLC0415

    node, probe = rig
    drive(node, probe, [0.001] * N)
    client = probe.node.create_client(ChangeState, "/tdct/force_sensor/change_state")

    def change(transition: int) -> bool:
        return call(client, ChangeState.Request(transition=Transition(id=transition))).success

    assert change(Transition.TRANSITION_DEACTIVATE)
    stopped = probe.node.get_clock().now().nanoseconds
    assert not any(sim.streaming for sim in node.simulators)
    probe.wait_status(1, DiagnosticStatus.WARN, "inactive", after=probe.n_status(1))
    after = probe.n_status(1)
    probe.diag.wait_for(lambda _m: probe.n_status(1) >= after + 10)  # 1 s of statuses
    # (readings queued before the deactivate may still be delivered: none was sampled after)
    last = [max(Time.from_msg(m.header.stamp).nanoseconds for m in c.messages)
            for c in probe.forces]
    assert max(last) < stopped
    reply = call(probe.tare, Trigger.Request())
    assert not reply.success and "inactive" in reply.message, reply.message

    assert change(Transition.TRANSITION_ACTIVATE)
    for values in fresh_all(probe, 5):
        assert np.mean(values) == pytest.approx(K * 0.001, abs=6 * NOISE)
    probe.wait_status(1, DiagnosticStatus.OK, "streaming", after=probe.n_status(1))
