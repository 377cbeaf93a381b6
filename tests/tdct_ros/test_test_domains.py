"""The tests' own domain reservation (conftest._reserve_domain): a domain a participant on
this machine is still on is not handed to a test while another is free.

Why: a fresh-clone CI run had a test's bringup refused ("ROS_DOMAIN_ID 45 is in use by nodes
this run did not start: /tdct/force_sensor"): domain_coordinator handed out a domain that an
earlier participant had not left. Truth: a real rclpy participant and sockets this test binds,
on a domain of 1..100 this test does not hold."""

from __future__ import annotations

import os
import socket
import warnings

import pytest

from tdct_ros.graph_check import _bound_udp_ports, block_bound, domain_block

from .conftest import _left_on, _reserve_domain


def _unheld_free_domain(mine: int) -> int:
    """A domain of 1..100 that is not this test's, whose block no socket holds and that no
    test session has reserved (its domain_coordinator port can be bound)."""
    bound = _bound_udp_ports()
    if bound is None:
        pytest.skip("no /proc/net/udp here")
    for domain in range(100, 0, -1):
        if domain == mine or block_bound(domain, bound):
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("", 32768 + domain))  # (domain_coordinator's lock of the domain)
            except OSError:
                continue
        return domain
    pytest.skip("no free domain in 1..100")


def test_a_domain_a_participant_is_on_is_passed_over(ros_domain_id):
    """A participant (rclpy context, no reservation) on domain D: a reservation that would
    start at D gets another domain."""
    rclpy = pytest.importorskip("rclpy")
    domain = _unheld_free_domain(ros_domain_id)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("tdct_domain_holder", context=ctx)
        try:
            with _reserve_domain(start=domain - 1) as did:
                assert did != domain
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def test_a_domain_with_a_bound_port_is_passed_over_and_taken_once_it_is_free(ros_domain_id):
    """A socket bound in D's block, then closed: D passed over, then taken."""
    domain = _unheld_free_domain(ros_domain_id)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", domain_block(domain)[10]))
        with _reserve_domain(start=domain - 1) as did:
            assert did != domain
    with _reserve_domain(start=domain - 1) as did:
        assert did == domain


def test_a_domain_still_used_after_its_test_is_named_in_a_warning(ros_domain_id):
    """The release waits for the domain to empty; what is still on it is named (this
    process, holding a port of its block), not handed back in silence."""
    domain = _unheld_free_domain(ros_domain_id)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", domain_block(domain)[10]))
        with pytest.warns(UserWarning, match=rf"ROS_DOMAIN_ID {domain} is still used after "
                          rf"its test: \['{os.getpid()} "):
            _left_on(domain, grace=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _left_on(domain, grace=0.3)  # nothing on it: no warning
