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
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        proc.wait(10)


if __name__ == "__main__":
    main()
