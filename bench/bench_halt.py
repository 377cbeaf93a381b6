"""How fast /tdct/halt stops the axes, on the simulated drives (not a test).

The tendon driver (4 CiA 402 axes) and the insertion driver (1) run in this process, each
node on its own executor as in production, their simulated drives on virtual CAN buses; a
third node publishes ``halt`` over DDS (loopback, this process' own domain). The figure is
the time from just before ``publish(true)`` to the moment each simulated drive receives the
controlword with the halt bit (CiA 402 bit 8: the axis' stop command), per axis and for the
last of the five; then ``false`` re-arms and the next trial starts once every axis has
cleared HALTED.

Run: .venv/bin/python bench/bench_halt.py [--trials 30] [--domain-id N]
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import numpy as np
import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import Bool

from hw_drivers.axes.canopen402 import CW_HALT
from tdct_ros.graph_check import choose_domain
from tdct_ros.halt import HALT_QOS, HALT_TOPIC
from tdct_ros.insertion_driver_node import InsertionDriverNode
from tdct_ros.tendon_driver_node import TendonDriverNode

AXES = 5


def _watch(sim, name: str, events: list, lock: threading.Lock) -> None:
    """Record every halt controlword the simulated drive ``sim`` gets (in its thread)."""
    original = sim._on_controlword  # noqa: SLF001 - the bench's probe on the simulator

    def on_controlword(cw: int) -> None:
        if cw & CW_HALT:
            t = time.monotonic()
            with lock:
                events.append((name, t))
        original(cw)

    sim._on_controlword = on_controlword  # noqa: SLF001


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--domain-id", type=int, default=None)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = choose_domain(args.domain_id)
    if domain is None:
        raise SystemExit(2)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    fast = [Parameter("simulate", value=True), Parameter("diagnostics_period", value=0.2)]
    tendons = TendonDriverNode(context=ctx, parameter_overrides=fast)
    insertion = InsertionDriverNode(context=ctx, parameter_overrides=fast)
    user = rclpy.create_node("halt_bench", namespace="/tdct", context=ctx)
    pub = user.create_publisher(Bool, HALT_TOPIC, HALT_QOS)
    cond = threading.Condition()
    lock = threading.Lock()
    events: list[tuple[str, float]] = []
    up: dict[str, bool] = {}
    armed: dict[str, float] = {}  # receipt time of the last status without HALTED

    def on_diag(msg: DiagnosticArray) -> None:
        now = time.monotonic()
        with cond:
            for st in msg.status:
                if st.name.startswith(("tdct/tendon_driver/", "tdct/insertion_driver/")):
                    up[st.name] = st.message in ("running", "connected", "enabled")
                    if "HALTED" not in st.message:
                        armed[st.name] = now
            cond.notify_all()

    user.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    for i, sim in enumerate(tendons.simulators):
        _watch(sim.device, f"tendon_{i + 1}", events, lock)
    _watch(insertion.simulator.device, "insertion", events, lock)
    executors = [SingleThreadedExecutor(context=ctx), MultiThreadedExecutor(4, context=ctx),
                 SingleThreadedExecutor(context=ctx)]
    for ex, node in zip(executors, (tendons, insertion, user), strict=True):
        ex.add_node(node)
    threads = [threading.Thread(target=ex.spin, daemon=True) for ex in executors]
    for t in threads:
        t.start()

    def wait(pred, timeout: float, what: str) -> None:
        with cond:
            if not cond.wait_for(pred, timeout):
                raise SystemExit(f"bench_halt: not within {timeout} s: {what}")

    per_axis, last = [], []
    try:
        wait(lambda: sum(up.values()) == AXES, 60, "every axis connected")
        wait(lambda: pub.get_subscription_count() >= 2, 30, "both drivers subscribed")
        for _ in range(args.trials):
            t0 = time.monotonic()
            pub.publish(Bool(data=True))
            first: dict[str, float] = {}
            while len(first) < AXES:  # (a bench may poll: 1 ms, far below the figures)
                with lock:
                    for name, t in events:
                        if t >= t0:
                            first.setdefault(name, t)
                if time.monotonic() - t0 > 10.0:
                    raise SystemExit(f"bench_halt: only {sorted(first)} stopped within 10 s; "
                                     f"halt commands at "
                                     f"{[(n, round(t - t0, 3)) for n, t in events]}")
                time.sleep(0.001)
            lat = [first[k] - t0 for k in sorted(first)]
            with lock:
                events.clear()
            per_axis += lat
            last.append(max(lat))
            t_release = time.monotonic()
            pub.publish(Bool(data=False))
            # re-armed: each worker has seen the release (else a quick true-false-true is
            # one halt to it, and the axis, still stopped, gets no second stop command)
            wait(lambda: len(armed) == AXES and min(armed.values()) > t_release, 10,
                 "HALTED cleared")
    finally:
        for ex in executors:
            ex.shutdown(timeout_sec=5.0)
        tendons.destroy_node()
        insertion.destroy_node()
        user.destroy_node()
        rclpy.try_shutdown(context=ctx)
    a, b = np.array(per_axis) * 1e3, np.array(last) * 1e3
    print(f"halt -> stop command at the simulated drive, {args.trials} trials "
          f"(domain {domain}, {os.cpu_count()} cores):")
    print(f"  per axis ({len(a)}):      p50 {np.percentile(a, 50):.1f} ms, "
          f"p99 {np.percentile(a, 99):.1f} ms, max {a.max():.1f} ms")
    print(f"  all {AXES} axes stopped:  p50 {np.percentile(b, 50):.1f} ms, "
          f"p99 {np.percentile(b, 99):.1f} ms, max {b.max():.1f} ms")


if __name__ == "__main__":
    main()
