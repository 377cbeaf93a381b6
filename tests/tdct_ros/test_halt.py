"""One halt for the whole simulated suite, over real DDS (every node its own process, as
tdct-bringup starts them with the installed sim.yaml).

Tendon 1 pulls 5 N and the insertion axis is on a slow MoveAxis goal; ``tdct-halt`` (the
console script) stops the axes at once: the goal aborts with ``halted``, the insertion axis
is at rest, every driver shows HALTED on /diagnostics, an 8 N setpoint is refused with
``halted`` and the tension (measured by the simulated rig's force sensors) does not rise, a
MoveAxis and a MoveTip goal are refused with ``halted``. ``tdct-halt --release`` re-arms:
a 3 N setpoint is obeyed.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tdct_msgs.action import MoveAxis, MoveTip
from tdct_msgs.msg import TensionSetpoint

from hw_drivers.halt import REASON
from tdct_ros.action_calls import ActionCaller
from tdct_ros.bringup import DEFAULT_PARAMS, Suite

from .ros_helpers import Spinner, stopped_cleanly

pytestmark = [pytest.mark.ros, pytest.mark.timeout(420)]

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
TENDONS = [f"tdct/tendon_driver/tendon_{i}" for i in range(1, 5)]
INSERTION = "tdct/insertion_driver/insertion"
HALT_EXE = Path(sys.executable).parent / "tdct-halt"


class Probe(Node):
    """The test's view: tendon and insertion states, driver diagnostics; setpoints, goals."""

    def __init__(self, **kw) -> None:
        super().__init__("halt_probe", namespace="/tdct", **kw)
        self.cond = threading.Condition()
        self.tendons: list[np.ndarray] = []
        self.insertion: list[tuple[float, float]] = []  # position, velocity
        self.diag: dict[str, tuple[bytes, str]] = {}
        self.create_subscription(JointState, "tendons/joint_states", self._on_tendons, QOS)
        self.create_subscription(JointState, "insertion/joint_states", self._on_insertion, QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.pub_sp = self.create_publisher(TensionSetpoint, "tendons/tension_setpoint", 10)
        self.move_axis = ActionCaller(self, MoveAxis, "insertion_driver/move")
        self.move_tip = ActionCaller(self, MoveTip, "tip_controller/move_tip")

    def destroy_node(self) -> None:
        self.move_axis.destroy()  # (Node.destroy_node leaves them, and they hold the node)
        self.move_tip.destroy()
        super().destroy_node()

    def _on_tendons(self, msg) -> None:
        with self.cond:
            self.tendons.append(np.asarray(msg.effort, float))
            self.cond.notify_all()

    def _on_insertion(self, msg) -> None:
        with self.cond:
            self.insertion.append((msg.position[0], msg.velocity[0]))
            self.cond.notify_all()

    def _on_diag(self, msg) -> None:
        with self.cond:
            for st in msg.status:
                self.diag[st.name] = (st.level, st.message)
            self.cond.notify_all()

    def wait(self, predicate, timeout: float, what: str) -> None:
        with self.cond:
            ok = self.cond.wait_for(predicate, timeout)
        assert ok, f"not within {timeout} s: {what}"

    def tension(self) -> float:
        return float(self.tendons[-1][0]) if self.tendons else math.nan

    def setpoint(self, tau1: float) -> None:
        self.pub_sp.publish(TensionSetpoint(tensions=[tau1, 0.0, 0.0, 0.0]))

    def hold_tension(self, tau1: float, timeout: float = 60.0) -> None:
        """Stream the setpoint until tendon 1 has read within 0.15 N of it 10 times running."""
        deadline = time.monotonic() + timeout
        while True:
            self.setpoint(tau1)
            with self.cond:
                n = len(self.tendons)
                self.cond.wait_for(lambda n=n: len(self.tendons) >= n + 5, 2.0)
                last = [t[0] for t in self.tendons[-10:]]
            if len(last) == 10 and all(abs(t - tau1) < 0.15 for t in last):
                return
            assert time.monotonic() < deadline, f"tendon 1 not at {tau1} N: {last}"

    def messages(self, key: str) -> str:
        with self.cond:
            return self.diag.get(key, (b"", ""))[1]


def halt_cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(HALT_EXE), *args, "--wait", "60"], env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


@pytest.fixture
def rig(tmp_path, ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    suite = Suite(Path(DEFAULT_PARAMS), tmp_path, True, env)
    suite.start(bag_name="bag")
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    probe = Probe(context=ctx)
    spinner = Spinner(ctx, probe)
    try:
        probe.wait(lambda: probe.tendons and np.isfinite(probe.tendons[-1]).all()
                   and probe.insertion and math.isfinite(probe.insertion[-1][0]), 120,
                   "finite tendon tensions and insertion depth")
        assert probe.move_axis.wait_for_server(60), suite.tail("insertion_driver_node")
        assert probe.move_tip.wait_for_server(60), suite.tail("tip_controller_node")
        yield suite, probe, env
    finally:
        spinner.close()
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = suite.stop(timeout=30.0)  # generous: the machine is shared
        for name in ("tendon_driver_node", "insertion_driver_node", "tip_controller_node",
                     "stiffness_scheduler_node"):
            assert stopped_cleanly(codes.get(name), suite.log(name)), suite.tail(name, 40)
            assert "Traceback" not in (tmp_path / "logs" / f"{name}.log").read_text()


def test_halt_stops_refuses_and_release_rearms(rig):
    suite, probe, env = rig
    probe.hold_tension(5.0)
    # a slow insertion move that is still running when the halt comes (1 mm/s over 100 mm)
    start = probe.insertion[-1][0]
    handle_fut = probe.move_axis.send_goal_async(MoveAxis.Goal(position=min(start + 0.1, 0.15),
                                                               max_velocity=0.001))
    done = threading.Event()
    handle_fut.add_done_callback(lambda _f: done.set())
    assert done.wait(30) and handle_fut.result().accepted
    result_fut = probe.move_axis.get_result_async(handle_fut.result())
    probe.wait(lambda: abs(probe.insertion[-1][1]) > 1e-4, 30, "the insertion axis moving")

    out = halt_cli(env)
    assert "HALT (true)" in out.stdout and "/tdct/tendon_driver" in out.stdout, out.stdout
    assert "/tdct/insertion_driver" in out.stdout, out.stdout
    # the running commanders got it too (a late-discovered one would miss the latch)
    assert "/tdct/tip_controller" in out.stdout, out.stdout

    rdone = threading.Event()
    result_fut.add_done_callback(lambda _f: rdone.set())
    assert rdone.wait(30), "the running MoveAxis goal did not end on the halt"
    result = result_fut.result().result
    assert not result.success and REASON in result.message, result.message
    for name in [*TENDONS, INSERTION]:
        probe.wait(lambda name=name: "HALTED" in probe.messages(name), 30,
                   f"{name} showing HALTED on /diagnostics")
    # the insertion axis is at rest: 10 states in a row without motion
    n = len(probe.insertion)
    probe.wait(lambda: len(probe.insertion) >= n + 10, 30, "insertion states")
    probe.wait(lambda: all(abs(v) < 1e-9 for _p, v in probe.insertion[-10:])
               and np.ptp([p for p, _v in probe.insertion[-10:]]) < 1e-6, 30,
               "the insertion axis at rest after the halt")

    # 8 N refused with the reason, and tendon 1 does not pull harder
    probe.setpoint(8.0)
    probe.wait(lambda: "refused tension setpoint: halted" in probe.messages(TENDONS[0]), 30,
               "the 8 N setpoint refused with 'halted'")
    n = len(probe.tendons)
    for _ in range(5):  # more of the same while the tensions are watched
        probe.setpoint(8.0)
        probe.wait(lambda n=n: len(probe.tendons) >= n + 10, 30, "tendon states")
        n = len(probe.tendons)
    with probe.cond:
        watched = [t[0] for t in probe.tendons[-50:]]
    assert max(watched) < 5.5, watched

    moved = probe.move_axis.call(MoveAxis.Goal(position=0.02), accept_timeout=30,
                                 result_timeout=30)
    assert moved.accepted and moved.result is not None, moved.reason
    assert not moved.result.success and REASON in moved.result.message, moved.result.message
    tip = probe.move_tip.call(MoveTip.Goal(use_angle=True, target_angle=0.1,
                                           insertion_mode="free"),
                              accept_timeout=30, result_timeout=30)
    assert tip.accepted and tip.result is not None, tip.reason
    assert not tip.result.success and tip.result.reason == REASON, tip.result.reason

    out = halt_cli(env, "--release")
    assert "release (false)" in out.stdout, out.stdout
    probe.wait(lambda: "HALTED" not in probe.messages(TENDONS[0]), 30, "tendon 1 re-armed")
    probe.hold_tension(3.0)
