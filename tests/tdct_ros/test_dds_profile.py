"""The Fast DDS profile file tdct-bringup names is the one its nodes' DDS actually loads.

Bringup once named it only in FASTDDS_DEFAULT_PROFILES_FILE, the variable of Fast DDS 3.x;
Jazzy's Fast DDS (2.14) reads FASTRTPS_DEFAULT_PROFILES_FILE, so every node ran on the
defaults (announcing itself at the default periods) and nothing said so. Truth here is the
process itself: bringup's variables name a probe profile that fixes the participant id, and
the process must then listen on that id's discovery port (RTPS: 7400 + 250 domain + 10 + 2 id),
read back from its own sockets.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from tdct_ros import bringup, installed  # noqa: E402
from tdct_ros.bringup import PROFILE_FILE_ENVS, quick_discovery_env  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]

PROBE_ID = 77
PROBE_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="probe" is_default_profile="true">
    <rtps><participantID>{PROBE_ID}</participantID></rtps>
  </participant>
</profiles>
"""
PORTS_PROBE = """\
import json, os, socket
import rclpy
rclpy.init()
node = rclpy.create_node("_profile_probe")
ports = []
for fd in map(int, os.listdir("/proc/self/fd")):
    try:
        s = socket.socket(fileno=os.dup(fd))
    except OSError:
        continue  # not a socket
    try:
        if s.type == socket.SOCK_DGRAM:
            ports.append(s.getsockname()[1])
    finally:
        s.close()
node.destroy_node()
rclpy.shutdown()
print(json.dumps(ports))
"""


def _udp_ports(env: dict[str, str]) -> list[int]:
    res = subprocess.run([sys.executable, "-c", PORTS_PROBE], env=env, capture_output=True,
                         text=True, timeout=90)
    assert res.returncode == 0, res.stdout + res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_the_profile_bringup_names_is_loaded_by_the_nodes_dds(ros_env, tmp_path,
                                                              monkeypatch):
    probe = tmp_path / "fastdds_startup.xml"
    probe.write_text(PROBE_PROFILE)
    monkeypatch.setattr(installed, "config_file", lambda name: tmp_path / name)
    env = {k: v for k, v in ros_env.items() if k not in PROFILE_FILE_ENVS}
    quick_discovery_env(env)
    assert all(env.get(name) == str(probe) for name in PROFILE_FILE_ENVS), env
    port = 7400 + 250 * int(env["ROS_DOMAIN_ID"]) + 10 + 2 * PROBE_ID
    ports = _udp_ports(env)
    assert port in ports, f"no socket on participant {PROBE_ID}'s port {port}: {ports}"


def test_the_packaged_profile_is_found():
    env: dict[str, str] = {}
    quick_discovery_env(env)
    assert env and all(os.path.isfile(env[name]) for name in PROFILE_FILE_ENVS), env
    assert bringup.PROFILE_FILE_ENVS == PROFILE_FILE_ENVS


def test_a_lab_s_own_profile_file_wins(tmp_path):
    for name in PROFILE_FILE_ENVS:
        env = {name: str(tmp_path / "lab.xml")}
        quick_discovery_env(env)
        assert env == {name: str(tmp_path / "lab.xml")}, env
