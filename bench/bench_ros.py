"""ROS benchmarks of the model node over real DDS, across processes (not a test).

Starts ``model_node`` as a subprocess on a private domain, then measures:
* forward-service round trip (p50/p99), warm process, 4-tendon requests;
* the streaming rate the node sustains when 4-tendon actuation arrives at 500 Hz
  (predictions published per second, and the fraction of inputs answered).

Run: .venv/bin/python bench/bench_ros.py
"""

from __future__ import annotations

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


def main() -> None:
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
        period = 1.0 / 500
        sent = 0
        t_end = time.perf_counter() + 5.0
        nxt = time.perf_counter()
        start_count = count[0]
        t_start = time.perf_counter()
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
        in_window = count[0] - start_count  # predictions while the inputs were arriving
        time.sleep(0.5)
        got = count[0] - start_count
        print(f"streaming: sent {sent / elapsed:.0f} Hz of 4-tendon actuation; node published "
              f"{in_window / elapsed:.0f} predictions/s meanwhile, {100 * got / sent:.0f}% of "
              f"inputs answered (target >= 500 Hz)")
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        proc.wait(10)


if __name__ == "__main__":
    main()
