"""The driver nodes on a rig with nothing attached (every device an absent local resource:
a CAN interface that does not exist, serials not on USB, a closed 127.0.0.1 port, an unset
FBGS host): each device gets one clear log line with its cause and fix at start, the force
sensors and the FBGS client too, not the same line again on every retry."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray

from .ros_helpers import Spinner

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
LIB = Path(sys.prefix) / "lib" / "tdct_ros"
FAST_AXIS = {"reconnect_delay": 0.05, "reconnect_max_delay": 0.1, "diagnostics_period": 0.2}
FAST = {"reconnect_backoff": [0.05, 0.1], "diagnostics_period": 0.2}


def test_one_clear_line_per_missing_device(tmp_path, ros_env, ros_domain_id):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    serials = ["ABSENT-1", "ABSENT-2", "ABSENT-3", "ABSENT-4"]
    params = tmp_path / "absent.yaml"
    params.write_text(json.dumps({  # (JSON is YAML, without anchors rcl refuses)
        "/tdct/tendon_driver": {"ros__parameters": {"can_channel": "tdctnone0", **FAST_AXIS}},
        "/tdct/insertion_driver": {"ros__parameters": {"can_channel": "tdctnone0",
                                                       **FAST_AXIS}},
        "/tdct/force_sensor": {"ros__parameters": {"serials": serials, **FAST}},
        "/tdct/fbgs": {"ros__parameters": {"host": "127.0.0.1", "port": port, **FAST}}}))
    unset = tmp_path / "unset.yaml"
    unset.write_text(json.dumps({"/tdct/fbgs_unset": {"ros__parameters": {
        "host": "", "diagnostics_period": 0.2}}}))

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    node = rclpy.create_node("no_hw_probe", context=ctx)
    cond = threading.Condition()
    status: dict[str, dict[str, str]] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        with cond:
            for st in msg.status:  # (both FBGS nodes say tdct/fbgs: told apart by endpoint)
                name = st.name + ("?" if st.hardware_id.endswith("?:?") else "")
                status[name] = {"message": st.message,
                                   **{kv.key: kv.value for kv in st.values}}
            cond.notify_all()

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    spinner = Spinner(ctx, node)
    runs = [("tendon_driver_node", params), ("insertion_driver_node", params),
            ("force_sensor_node", params), ("fbgs_node", params)]
    procs = {}
    try:
        for exe, path in runs:
            procs[exe] = subprocess.Popen(
                [str(LIB / exe), "--ros-args", "--params-file", str(path)], env=ros_env,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs["fbgs_unset"] = subprocess.Popen(
            [str(LIB / "fbgs_node"), "--ros-args", "-r", "__node:=fbgs_unset",
             "--params-file", str(unset)],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        axes = [f"tdct/tendon_driver/tendon_{i}" for i in range(1, 5)]
        axes.append("tdct/insertion_driver/insertion")
        forces = [f"tdct/force_sensor/tendon_{i}" for i in range(1, 5)]

        def retried_enough() -> bool:  # many attempts each: a repeating line would show
            return (all(int(status.get(a, {}).get("reconnect_attempts", 0)) >= 10
                        for a in axes)
                    and all("not found" in status.get(f, {}).get("message", "")
                            for f in forces)
                    and "refused" in status.get("tdct/fbgs", {}).get("message", "")
                    and "not configured" in status.get("tdct/fbgs?", {}).get("message", ""))

        with cond:
            assert cond.wait_for(retried_enough, 120), status
    finally:
        spinner.close()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        out = {}
        for name, proc in procs.items():
            proc.send_signal(signal.SIGINT)
        for name, proc in procs.items():
            out[name] = proc.communicate(timeout=60)[0]
            assert proc.returncode == 0, out[name]
    tendon, insertion = out["tendon_driver_node"], out["insertion_driver_node"]
    for i in range(1, 5):  # one line each, with the fix, however many retries
        lines = [ln for ln in tendon.splitlines() if f"tendon_{i}]" in ln
                 and "ip link set tdctnone0 up" in ln]
        assert len(lines) == 1, tendon
    assert sum("ip link set tdctnone0 up" in ln for ln in insertion.splitlines()) == 1, insertion
    force = out["force_sensor_node"].splitlines()
    for i, serial in enumerate(serials, 1):
        lines = [ln for ln in force if f"tendon_{i}: GDX-FOR serial {serial}" in ln]
        assert len(lines) == 1, out["force_sensor_node"]
    fbgs = [ln for ln in out["fbgs_node"].splitlines() if f"127.0.0.1:{port}: refused" in ln]
    assert len(fbgs) == 1, out["fbgs_node"]
    assert sum("not configured: parameter host is unset" in ln
               for ln in out["fbgs_unset"].splitlines()) == 1, out["fbgs_unset"]
    assert "Traceback" not in "".join(out.values())
