"""The rclpy internals tdct_ros relies on, pinned to the rclpy they were checked against.

``tdct_ros/thread_served.py`` serves subscriptions and services from a node's own thread:
rclpy (Jazzy, 7.1) has no public wait-set class, so it uses what rclpy's own executors and
``rclpy.wait_for_message`` use: the implementation module's ``WaitSet`` and
``GuardCondition``, ``Subscription.handle.take_message``, ``Subscription._callback_type``
(message only or with MessageInfo: no public accessor) and
``Service.handle.service_take_request``. The public alternative, an executor per thread,
costs ~1 ms of CPU per message (280 instead of 500 predictions/s at 500 Hz,
docs/architecture.md). Checked against ros-rclpy 7.1.6 (requirements/ros-jazzy.lock): when
the lock moves to another rclpy, this test fails first, so the internals get checked again
(and thread_served's own tests run) before anything else breaks in a subtler way.
(``node_support`` needs no internal: it catches ``RuntimeError``, RCLError's public base.)
"""

from __future__ import annotations

import importlib.metadata

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.impl.implementation_singleton import rclpy_implementation  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.subscription import Subscription  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

CHECKED_AGAINST = "7.1.6"


def test_rclpy_is_the_version_the_internals_were_checked_against():
    assert importlib.metadata.version("ros-rclpy") == CHECKED_AGAINST, (
        "rclpy changed: re-check tdct_ros/thread_served.py's internals (this file's "
        "docstring), then update CHECKED_AGAINST")


def test_the_internals_thread_served_uses_are_there(ros_context):
    assert hasattr(rclpy_implementation, "WaitSet")
    assert hasattr(rclpy_implementation, "GuardCondition")
    assert issubclass(rclpy_implementation.RCLError, RuntimeError)
    node = Node("internals_probe", context=ros_context)
    try:
        sub = node.create_subscription(String, "internals_probe", lambda _m: None, 1)
        assert sub._callback_type is Subscription.CallbackType.MessageOnly
        assert callable(sub.handle.take_message)
        srv = node.create_service(Trigger, "internals_probe", lambda _r, s: s)
        assert callable(srv.handle.service_take_request)
    finally:
        node.destroy_node()
