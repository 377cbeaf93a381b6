"""Degradation is reported on /diagnostics, and clears on its own (issue 18, item 5-6).

The model node over real DDS: a backlog of inverse solves from three clients is an overload
(p99 receipt-to-answer above the limit: WARN naming it, OK again once the calls stop); a
model node stopped (SIGSTOP) for 3 s says so when it runs again (WARN "stalled"), then OK.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402
from tdct_msgs.msg import Actuation, RobotShape  # noqa: E402
from tdct_msgs.srv import SolveInverse  # noqa: E402

from tdct_model import TDCTModel, load_params  # noqa: E402
from tdct_ros import conversions as conv  # noqa: E402
from tdct_ros.client import SERVICE_QOS  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

VENV_BIN = Path(sys.executable).parent


def model_statuses(msgs, since: int = 0) -> list:
    return [st for m in msgs[since:] for st in m.status if st.name == "tdct/model"]


def model_statuses_stamped_after(msgs, t: float) -> list:
    """The model's statuses published after ``t`` (system clock, s), by their arrays' header
    stamps: not by arrival, as a status sent before a stall may arrive after it (its
    reliable resend once the writer runs again, or a starved subscriber)."""
    return [st for m in msgs if conv.stamp_seconds(m.header.stamp) > t
            for st in m.status if st.name == "tdct/model"]


def stop_node(proc: subprocess.Popen, timeout: float = 30.0) -> str:
    """Resume a stopped node, Ctrl-C it and return its output (killed if it hangs)."""
    proc.send_signal(signal.SIGCONT)
    proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0]


def inverse_request() -> SolveInverse.Request:
    """A reachable target: the packaged robot's tip at 4 N on tendon 1, depth 5 cm."""
    tip = TDCTModel(load_params()).solve([4.0, 0.0, 0.0, 0.0], 0.05).tip_position
    req = SolveInverse.Request()
    req.target_position.x, req.target_position.y, req.target_position.z = map(float, tip)
    req.insertion_mode = "fixed"
    req.insertion_depth = 0.05
    return req


def test_an_overloaded_service_is_a_warn_and_recovers(ros_env, ros_context):
    # A backlog made on purpose: 45 requests sent while the model node is stopped (SIGSTOP)
    # are all waiting when it runs again, so the last are answered ~44 solves after their
    # receipt, however fast the sender and the solves are. (Sent to a running node, the
    # burst had queued 43 deep on a quiet machine and only 3 deep in a CI process whose
    # sender was slow: p99 10 ms, under the limit, no WARN.)
    proc = subprocess.Popen([str(VENV_BIN / "model_node"), "--ros-args",
                             "-p", "service_p99_limit:=0.02", "-p", "diagnostics_period:=0.2"],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    client = Node("loader", context=ros_context)
    diags = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 100)
    # (keep-all clients: rclpy's default keep-last-10 drops responses of a burst)
    clients = [client.create_client(SolveInverse, "/tdct/model/solve_inverse",
                                    qos_profile=SERVICE_QOS) for _ in range(3)]
    slow = None
    try:
        with Spinner(ros_context, client):
            for c in clients:
                assert c.wait_for_service(timeout_sec=90)
            diags.wait_for(lambda m: bool(model_statuses(m)), timeout=30)
            proc.send_signal(signal.SIGSTOP)
            answered = threading.Semaphore(0)
            futures = [c.call_async(inverse_request()) for _ in range(15) for c in clients]
            for f in futures:
                f.add_done_callback(lambda _f: answered.release())
            threading.Event().wait(1.0)  # the backlog waits this long in the middleware
            n = len(diags.messages)
            proc.send_signal(signal.SIGCONT)
            for _ in futures:  # every call answered (queued, not dropped)
                assert answered.acquire(timeout=120)
            assert all(f.result().success for f in futures), futures[0].result().message
            try:
                diags.wait_for(lambda m: any(st.level == DiagnosticStatus.WARN
                                             and "services slow: p99" in st.message
                                             for st in model_statuses(m, n)), timeout=10)
            except AssertionError:  # what the node said instead (a failure to diagnose)
                seen = model_statuses(diags.messages, n)
                raise AssertionError([(st.level, st.message, {kv.key: kv.value for kv in
                                      st.values if kv.key.startswith("service")})
                                      for st in seen[-3:]]) from None
            slow = next(st for st in model_statuses(diags.messages, n)
                        if "services slow" in st.message)
            values = {kv.key: kv.value for kv in slow.values}
            assert float(values["service_p99_latency"]) > 0.02
            assert int(values["service_queue_depth"]) >= 1
            k = len(diags.messages)
            # no more calls: the 5 s window empties and the WARN goes on its own
            diags.wait_for(lambda m: any("services slow" not in st.message
                                         for st in model_statuses(m, k)), timeout=20)
    finally:
        client.destroy_node()
        out = stop_node(proc)
    assert proc.returncode == 0, out
    print(f"\noverload: {slow.message}")


def test_a_stopped_model_node_says_it_stalled_then_recovers(ros_env, ros_context):
    proc = subprocess.Popen([str(VENV_BIN / "model_node")], env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = Node("feeder", context=ros_context)
    diags = Collector()
    shapes = Collector()
    client.create_subscription(DiagnosticArray, "/diagnostics", diags, 100)
    client.create_subscription(RobotShape, "/tdct/shape/predicted", shapes, 10)
    pub = client.create_publisher(Actuation, "/tdct/actuation", 10)
    stop = threading.Event()

    def feed() -> None:  # 50 Hz of inputs for the whole test
        while not stop.wait(0.02):
            pub.publish(Actuation(tendon_tensions=[2.0, 0.0, 0.0, 0.0], insertion_depth=0.03))

    feeder = threading.Thread(target=feed, daemon=True)
    try:
        with Spinner(ros_context, client):
            feeder.start()
            diags.wait_for(lambda m: any(st.level == DiagnosticStatus.OK
                                         for st in model_statuses(m)), timeout=90)
            t_stop = time.time()  # (the clock the node stamps its statuses with)
            proc.send_signal(signal.SIGSTOP)
            stopped = threading.Event()
            stopped.wait(3.0)  # the stall itself: what is under test lasts this long
            proc.send_signal(signal.SIGCONT)
            diags.wait_for(lambda m: any(st.level == DiagnosticStatus.WARN
                                         and "stalled: " in st.message
                                         for st in model_statuses_stamped_after(m, t_stop)),
                           timeout=10)
            after = [m for m in diags.messages if conv.stamp_seconds(m.header.stamp) > t_stop
                     and model_statuses([m])]
            first_msg = min(after, key=lambda m: conv.stamp_seconds(m.header.stamp))
            first = model_statuses([first_msg])[0]
            t_first = conv.stamp_seconds(first_msg.header.stamp)
            diags.wait_for(lambda m: any(st.level == DiagnosticStatus.OK
                                         for st in model_statuses_stamped_after(m, t_first)),
                           timeout=20)
    finally:
        stop.set()
        if feeder.is_alive():  # (its last publish done before the publisher goes)
            feeder.join(timeout=5)
        client.destroy_node()
        out = stop_node(proc)
    assert "stalled: " in first.message, first.message  # the first status after it ran again
    assert proc.returncode == 0, out
    print(f"\nafter SIGCONT: {first.message}")
