"""Bringup's quick domain check: a domain whose RTPS port block nobody holds on this machine is
free at once; a bound port of the block, or discovery beyond this machine, sends it to the
graph window. Truth: sockets this test binds, and a real rclpy participant."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from tdct_ros import graph_check
from tdct_ros.graph_check import RTPS_DOMAIN_GAIN, RTPS_PORT_BASE, domain_unused_here


def _block(domain: int) -> range:
    lo = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * domain
    return range(lo, lo + RTPS_DOMAIN_GAIN)


def _free_domain() -> int:
    """A domain of the manual runs' range whose block no socket holds now."""
    bound = graph_check._bound_udp_ports()
    if bound is None:
        pytest.skip("no /proc/net/udp here")
    for domain in range(231, 150, -1):
        if not bound & set(_block(domain)):
            return domain
    pytest.skip("every domain block 151..231 has a bound port")


@pytest.fixture
def local_discovery(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    monkeypatch.delenv("ROS_DISCOVERY_SERVER", raising=False)


def test_a_domain_with_no_bound_port_is_free_and_one_bound_port_is_not(local_discovery):
    domain = _free_domain()
    assert domain_unused_here(domain)
    for offset in (10, 249):  # the first participant's discovery port; the block's last port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", _block(domain)[offset]))
            except OSError:
                pytest.skip("port taken meanwhile")
            assert not domain_unused_here(domain)
        assert domain_unused_here(domain)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # the next domain's block
        s.bind(("127.0.0.1", _block(domain)[-1] + 1))
        assert domain_unused_here(domain)


@pytest.mark.parametrize(("var", "value"), [("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET"),
                                            ("ROS_STATIC_PEERS", "127.0.0.1"),
                                            ("ROS_DISCOVERY_SERVER", "127.0.0.1:11811")])
def test_discovery_beyond_this_machine_always_looks_at_the_graph(local_discovery,
                                                                 monkeypatch, var, value):
    domain = _free_domain()
    monkeypatch.setenv(var, value)
    assert not domain_unused_here(domain)


def test_a_running_participant_holds_its_domain(local_discovery):
    """A real rclpy node (another process) on the domain: its block is held while it runs."""
    domain = _free_domain()
    env = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    import os  # noqa: PLC0415

    proc = subprocess.Popen(
        [sys.executable, "-c", "import rclpy, sys\n"
         "rclpy.init(); n = rclpy.create_node('holder'); print('up', flush=True)\n"
         "sys.stdin.read()"],
        env={**os.environ, **env}, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up"
        assert not domain_unused_here(domain)
    finally:
        proc.stdin.close()
        proc.wait(timeout=30)
    assert domain_unused_here(domain)  # the process is gone: its sockets closed with it
