"""tdct-rig check as a lab runs it (the console script, and `ros2 run`'s rig_check):
the installed rig.yaml against the simulators exits 0 with every row OK; a parameter file
whose devices are all absent local resources exits 1 with a cause and a fix in every row."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import yaml

try:
    import hid  # noqa: F401 - present: the force rows list the Go Direct serials on USB
except ImportError:
    HIDAPI = False
else:
    HIDAPI = True

BIN = Path(sys.executable).parent
LIB = Path(sys.prefix) / "lib" / "tdct_ros"


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    return subprocess.run([*args], capture_output=True, text=True, timeout=120, env=env,
                          check=False)


def test_simulated_installed_rig_yaml_is_all_ok():
    proc = _run(str(BIN / "tdct-rig"), "check", "--simulate", "--json")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    assert report["params"].endswith("share/tdct_ros/config/rig.yaml")
    assert report["ok"] and len(report["rows"]) == 10
    assert all(r["verdict"] == "OK" and r["identity"] for r in report["rows"])
    text = _run(str(LIB / "rig_check"), "--simulate")  # where `ros2 run tdct_ros` looks
    assert text.returncode == 0, text.stdout + text.stderr
    assert text.stdout.rstrip().endswith("10/10 devices OK"), text.stdout


def test_nothing_attached_exits_nonzero_with_cause_and_fix(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    params = tmp_path / "absent.yaml"
    params.write_text(yaml.safe_dump({
        "/tdct/tendon_driver": {"ros__parameters": {"can_channel": "tdctnone0"}},
        "/tdct/insertion_driver": {"ros__parameters": {
            "backend": "zaber", "port": str(tmp_path / "ttyUSB0")}},
        "/tdct/force_sensor": {"ros__parameters": {"serials": ["A-1", "A-2", "A-3", "A-4"]}},
        "/tdct/fbgs": {"ros__parameters": {"host": "127.0.0.1", "port": port}}}))
    proc = _run(str(BIN / "tdct-rig"), "check", "--params", str(params), "--json")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    rows = json.loads(proc.stdout)["rows"]
    assert len(rows) == 10 and all(r["verdict"] == "FAIL" for r in rows)
    fixes = {"tendon_1": "ip link set tdctnone0 up", "insertion": "plug the USB cable in",
             "fbgs": "refused: start FBGS Shape Sensing"}
    if HIDAPI:
        fixes["force_1"] = "set serials in /tdct/force_sensor"
    for r in rows:
        assert r["cause"], r
        if r["role"] in fixes:
            assert fixes[r["role"]] in r["cause"], r
    text = _run(str(BIN / "tdct-rig"), "check", "--params", str(params))
    assert text.returncode == 1 and "0/10 devices OK" in text.stdout, text.stdout
