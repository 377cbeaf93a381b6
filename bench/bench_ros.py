"""ROS benchmarks of the model node over real DDS, across processes (not a test).

Measures the machine's own wake-up jitter first (the floor under any p99 here), then starts
``model_node`` as a subprocess on a private domain and measures:
* forward-service round trip (p50/p99), warm process, 4-tendon requests;
* the streaming rate the node sustains when 4-tendon actuation arrives at 500 Hz
  (predictions published per second, and the fraction of inputs answered), and at 1000 Hz
  (its capacity on this machine, with this benchmark's process on the other core).

Run: .venv/bin/python bench/bench_ros.py
"""

from __future__ import annotations

import gc
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from tdct_msgs.msg import Actuation, RobotShape
from tdct_msgs.srv import SolveForward


def stream(pub, count: list, rate: float, seconds: float) -> tuple[int, float, int, int]:
    """Publish smoothly varying actuation at ``rate``; return (sent, elapsed, predictions
    while sending, predictions including the 0.5 s after)."""
    period = 1.0 / rate
    sent = 0
    start_count = count[0]
    t_start = nxt = time.perf_counter()
    t_end = t_start + seconds
    while time.perf_counter() < t_end:
        msg = Actuation(tendon_tensions=[2.0 + 2.0 * np.sin(sent * 0.01), 0.5, 0.0, 0.3],
                        insertion_depth=0.05 + 0.03 * np.sin(sent * 0.003))
        pub.publish(msg)
        sent += 1
        nxt += period
        delay = nxt - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.perf_counter() - t_start
    in_window = count[0] - start_count
    time.sleep(0.5)
    return sent, elapsed, in_window, count[0] - start_count


def machine_jitter(seconds: float = 3.0) -> str:
    """How late an idle thread wakes from a 2 ms sleep here: the floor under any p99."""
    late = []
    t_end = time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        time.sleep(0.002)
        late.append(time.perf_counter() - t0 - 0.002)
    ms = np.array(late) * 1e3
    return (f"machine: a 2 ms sleep wakes late by p50 {np.median(ms):.2f} ms, p99 "
            f"{np.percentile(ms, 99):.2f} ms, p99.9 {np.percentile(ms, 99.9):.2f} ms, max "
            f"{ms.max():.2f} ms (idle, no ROS)")


def estimates_per_frame(node: Node, seconds: float = 10.0, rate: float = 50.0) -> None:
    """The FBGS case: joint states (tendons, insertion) and a measured shape at ``rate``, as
    the rig sends them; the share of frames that get a tip-load estimate (matched by stamp)."""
    from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415

    from tdct_model import TDCTModel, load_params  # noqa: PLC0415
    from tdct_ros import cdr  # noqa: PLC0415

    model = TDCTModel(load_params())
    res = model.solve([5.0, 0, 0, 0], 0.05, tip_force=(0, -9.81 * 0.02, 0))
    s = np.linspace(0.0, model.length, 50)
    clean = np.column_stack([np.interp(s, res.s, res.positions[:, i]) for i in range(3)])
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (s.size, 1))
    stamps: set[tuple[int, int]] = set()
    node.create_subscription(WrenchStamped, "/tdct/model/tip_wrench_estimate",
                             lambda m: stamps.add((m.header.stamp.sec, m.header.stamp.nanosec)),
                             100)
    pub_t = node.create_publisher(JointState, "/tdct/tendons/joint_states", 10)
    pub_i = node.create_publisher(JointState, "/tdct/insertion/joint_states", 10)
    pub_s = node.create_publisher(RobotShape, "/tdct/shape/measured", 10)
    rng = np.random.default_rng(1)
    sent = []
    period = 1.0 / rate
    nxt = time.perf_counter()
    t_end = nxt + seconds
    while time.perf_counter() < t_end:
        stamp = node.get_clock().now().to_msg()
        tj = JointState(name=[f"tendon_{i}" for i in range(1, 5)], position=[0.0] * 4,
                        effort=list(np.maximum(0, [5.0, 0, 0, 0] + rng.normal(0, 0.005, 4))))
        tj.header.stamp = stamp
        pub_t.publish(tj)
        ij = JointState(name=["insertion"], position=[0.05])
        ij.header.stamp = stamp
        pub_i.publish(ij)
        pub_s.publish(cdr.robot_shape_bytes(stamp.sec, stamp.nanosec, "tdct_base", s=s,
                                            positions=clean + rng.normal(0, 2e-4, clean.shape),
                                            quaternions=quats))
        sent.append((stamp.sec, stamp.nanosec))
        nxt += period
        time.sleep(max(0.0, nxt - time.perf_counter()))
    time.sleep(1.0)
    first = len(sent) // 10  # (the first frames: the estimator starts from cold)
    got = sum(1 for st in sent[first:] if st in stamps)
    print(f"tip-load estimates: {100 * got / (len(sent) - first):.1f}% of {len(sent) - first} "
          f"FBGS frames at {rate:g} Hz got one (target >= 98 %)")


def main() -> None:
    print(machine_jitter(), flush=True)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(random.randint(150, 200)))
    os.environ.update(env)
    exe = Path(sys.executable).parent / "model_node"
    proc = subprocess.Popen([str(exe)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    rclpy.init()
    node = Node("bench_client")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    try:
        cli = node.create_client(SolveForward, "/tdct/model/solve_forward")
        assert cli.wait_for_service(timeout_sec=60), "model_node did not come up"
        gc.collect()
        gc.freeze()  # as run_node does in the nodes: no 30-40 ms collections mid-measurement
        times = []
        rng = np.random.default_rng(0)
        for i in range(520):
            req = SolveForward.Request()
            req.tendon_tensions = [float(rng.uniform(0, 10)), 0.0, float(rng.uniform(0, 2)), 0.0]
            req.insertion_depth = float(rng.uniform(0, 0.16))
            done = threading.Event()
            t0 = time.perf_counter()
            fut = cli.call_async(req)
            fut.add_done_callback(lambda _f, ev=done: ev.set())
            done.wait(10)
            if i >= 20:  # warm-up
                times.append(time.perf_counter() - t0)
            assert fut.result().success
        t = np.array(times) * 1e3
        print(f"forward service round trip over DDS: p50 {np.percentile(t, 50):.2f} ms, "
              f"p99 {np.percentile(t, 99):.2f} ms (n={t.size}; target p99 <= 5 ms)")

        count = [0]
        # raw: count without deserialising 51 poses per message in this process
        node.create_subscription(RobotShape, "/tdct/shape/predicted",
                                 lambda _m: count.__setitem__(0, count[0] + 1), 100, raw=True)
        pub = node.create_publisher(Actuation, "/tdct/actuation", 10)
        for rate, what in ((500, "target >= 500 Hz"), (1000, "capacity: inputs beyond it drop")):
            sent, elapsed, in_window, got = stream(pub, count, rate, 5.0)
            print(f"streaming: sent {sent / elapsed:.0f} Hz of 4-tendon actuation; node "
                  f"published {in_window / elapsed:.0f} predictions/s meanwhile, "
                  f"{100 * got / sent:.0f}% of inputs answered ({what})")
        estimates_per_frame(node)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        proc.wait(10)


if __name__ == "__main__":
    main()
