"""How fast the tip controller stops on a fault, on the simulated rig (not a test).

Brings the simulated suite up (tdct-bringup's nodes, config/sim.yaml) on a free domain and
repeats two faults while a MoveTip goal runs:

* stale FBGS: the simulated interrogator stalls (``sim_rig`` parameter ``fbgs_stalled``; its
  TCP client stays connected, as when an interrogator hangs). Two figures per stall: the
  shape's age when the controller decided (from its reason, its own clock), and the time
  from the last shape this client received to the aborted result it received.
* driver fault: the force sensor process is stopped (SIGSTOP), so the tendon driver reports
  NaN tensions; the time from the first NaN tension received to the aborted result.

Run: .venv/bin/python bench/bench_tip_faults.py [--trials 10]
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tdct_msgs.action import MoveTip
from tdct_msgs.msg import RobotShape

from tdct_ros.action_calls import ActionCaller, ExecutorCalls
from tdct_ros.bringup import DEFAULT_PARAMS, Suite
from tdct_ros.graph_check import choose_domain
from tdct_ros.tip_controller_node import DRIVER_PREFIXES

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


class Probe(Node):
    """Receipt times of shapes and NaN tensions; goals sent from the executor's own thread
    (rclpy's ActionClient race, see tdct_ros/action_calls.py)."""

    def __init__(self, context) -> None:
        super().__init__("fault_bench", namespace="/tdct", context=context)
        self.cond = threading.Condition()
        self.shapes: list[float] = []
        self.nan_tension: list[float] = []
        self.ready = False
        self.drivers: dict[str, tuple[bytes, float]] = {}  # status name -> level, receipt
        self.create_subscription(RobotShape, "shape/measured", self._on_shape, QOS)
        self.create_subscription(JointState, "tendons/joint_states", self._on_tendons, QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.client = ActionCaller(self, MoveTip, "tip_controller/move_tip")
        self.params = self.create_client(SetParameters, "sim_rig/set_parameters")
        self._calls = ExecutorCalls(self)

    def _on_shape(self, _msg) -> None:
        with self.cond:
            self.shapes.append(time.monotonic())
            self.cond.notify_all()

    def _on_tendons(self, msg) -> None:
        if not all(math.isfinite(e) for e in msg.effort):
            with self.cond:
                self.nan_tension.append(time.monotonic())

    def _on_diag(self, msg) -> None:
        now = time.monotonic()
        for st in msg.status:
            if st.name.startswith(DRIVER_PREFIXES):
                with self.cond:
                    self.drivers[st.name] = (st.level, now)
                    self.cond.notify_all()
            if st.name == "tdct/tip_controller" and "waiting for" not in st.message:
                with self.cond:
                    self.ready = True
                    self.cond.notify_all()

    def future(self, make) -> tuple[threading.Event, list]:
        """Start ``make()`` (returning a future) on the executor thread; (done, [future])."""
        done = threading.Event()
        f = self._calls.run(make, 10.0)
        f.add_done_callback(lambda _f: done.set())
        return done, [f]

    def goal(self, timeout: float = 20.0):
        """Send a goal that runs for a while (40 deg at 90 mm); (done event, [result future])."""
        goal = MoveTip.Goal(use_angle=True, target_angle=math.radians(40.0),
                            insertion_mode="fixed", insertion_depth=0.09)
        done = threading.Event()
        fut = self.client.send_goal_async(goal)
        fut.add_done_callback(lambda _f: done.set())
        assert done.wait(timeout), "no goal response"
        handle = fut.result()
        assert handle.accepted, "goal rejected"
        rdone = threading.Event()
        rfut = self.client.get_result_async(handle)
        rfut.add_done_callback(lambda _f: rdone.set())
        return rdone, [rfut]

    def set_stalled(self, on: bool) -> None:
        req = SetParameters.Request(parameters=[Parameter("fbgs_stalled", value=on)
                                                .to_parameter_msg()])
        done, _ = self.future(lambda: self.params.call_async(req))
        assert done.wait(20.0), "sim_rig did not answer"

    def shapes_after(self, t: float, n: int, timeout: float = 30.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: sum(1 for x in self.shapes if x > t) >= n,
                                      timeout)


def stale_trial(probe: Probe) -> tuple[float, float]:
    done, box = probe.goal()
    assert probe.shapes_after(time.monotonic(), 5)
    probe.set_stalled(True)
    assert done.wait(20.0), "the goal did not end"
    t_result = time.monotonic()
    probe.set_stalled(False)
    res = box[0].result().result
    with probe.cond:
        last = max(t for t in probe.shapes if t <= t_result)
    m = re.search(r"shape/measured ([0-9.]+) s old", res.reason)
    assert m, res.reason
    assert probe.shapes_after(time.monotonic(), 25)  # the stream is back
    return float(m.group(1)), t_result - last


def fault_trial(probe: Probe, suite: Suite) -> tuple[float, float]:
    """(SIGSTOP -> aborted result, first NaN tension received -> aborted result; NaN if the
    driver's ERROR on /diagnostics ended the goal before a NaN tension reached this client)."""
    done, box = probe.goal()
    assert probe.shapes_after(time.monotonic(), 5)
    t_stop = time.monotonic()
    proc = suite.procs["force_sensor_node"]
    proc.send_signal(signal.SIGSTOP)
    try:
        assert done.wait(20.0), "the goal did not end"
        t_result = time.monotonic()
    finally:
        proc.send_signal(signal.SIGCONT)
    res = box[0].result().result
    assert "driver fault" in res.reason, res.reason
    with probe.cond:
        first = min((t for t in probe.nan_tension if t > t_stop), default=math.nan)
    # the next trial starts once no driver reports an ERROR since this one (the tendon
    # driver's watchdog leaves a WARN: the next setpoint re-arms its loop)
    with probe.cond:
        assert probe.cond.wait_for(lambda: probe.drivers and all(
            level != b"\x02" and t > t_result for level, t in probe.drivers.values()),
            30.0), f"the drivers did not recover: {probe.drivers}"
    return t_result - t_stop, t_result - first


def figures(name: str, xs: list[float]) -> str:
    """Median and range in ms."""
    a = np.array(xs) * 1e3
    return (f"{name}: median {np.median(a):.0f} ms, range {a.min():.0f}-{a.max():.0f} ms "
            f"({len(a)} trials)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    did = choose_domain(None)
    if did is None:
        raise SystemExit(2)
    env = dict(os.environ, ROS_DOMAIN_ID=str(did), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    out = Path(tempfile.mkdtemp(prefix="tip_faults_"))
    suite = Suite(Path(DEFAULT_PARAMS), out, True, env)
    suite.start(bag_name="bag")
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=did)
    probe = Probe(ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(probe)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    try:
        assert probe.client.wait_for_server(60)
        with probe.cond:
            assert probe.cond.wait_for(lambda: probe.ready, 60), "controller not ready"
        decided, seen, faults = [], [], []
        for _ in range(args.trials):
            a, b = stale_trial(probe)
            decided.append(a)
            seen.append(b)
        for _ in range(args.trials):
            faults.append(fault_trial(probe, suite))
        stops = [a for a, _ in faults]
        nans = [b for _, b in faults if math.isfinite(b)]
        print(f"domain {did}, load average {os.getloadavg()[0]:.1f}; config/sim.yaml "
              "(stale_timeout 0.3 s, rate 50 Hz)")
        print(figures("stale FBGS, shape age when the controller decided", decided))
        print(figures("stale FBGS, last shape -> aborted result (client)", seen))
        print(figures("driver fault, force sensor stopped -> aborted result (client; the "
                      "tendon driver's force_timeout 0.5 s is in it)", stops))
        if nans:
            print(figures("driver fault, first NaN tension -> aborted result (client)", nans))
    finally:
        ex.shutdown(timeout_sec=5.0)
        probe.destroy_node()
        rclpy.try_shutdown(context=ctx)
        suite.stop()


if __name__ == "__main__":
    main()
