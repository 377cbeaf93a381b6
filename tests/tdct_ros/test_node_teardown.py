"""A node destroyed in-process leaves the domain at once, while the program still holds it.

Why: rclpy (Jazzy) defers a node's destruction while any handle on it lives, and neither a
LifecycleNode's state machine nor an ActionClient is destroyed by ``destroy_node``: the
destroyed drivers and the experiment runner stayed in the graph, their DDS participant on
the domain, until the garbage collector finalised them. A test that had such a node left
``/tdct/force_sensor`` on a domain the next test was given, and that test's bringup was
refused ("in use by nodes this run did not start"). Truth: the UDP ports of the domain's
RTPS block on this machine (a participant binds them; they close with it)."""

from __future__ import annotations

import pytest

from .conftest import _held

rclpy = pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402

from tdct_ros.experiment_runner import ExperimentRunner  # noqa: E402
from tdct_ros.fbgs_node import FbgsNode  # noqa: E402
from tdct_ros.force_sensor_node import ForceSensorNode  # noqa: E402
from tdct_ros.insertion_driver_node import InsertionDriverNode  # noqa: E402
from tdct_ros.tendon_driver_node import TendonDriverNode  # noqa: E402

from .ros_helpers import Spinner  # noqa: E402

OFF = [Parameter("autostart", value=False)]
NODES = {
    "tendon_driver": lambda ctx: TendonDriverNode(context=ctx, parameter_overrides=OFF),
    "insertion_driver": lambda ctx: InsertionDriverNode(context=ctx, parameter_overrides=OFF),
    "force_sensor": lambda ctx: ForceSensorNode(context=ctx, parameter_overrides=[
        Parameter("simulate", value=True)]),
    "fbgs": lambda ctx: FbgsNode(context=ctx, parameter_overrides=OFF),
    "experiment_runner": lambda ctx: ExperimentRunner(context=ctx),
}


@pytest.mark.parametrize("spun", [False, True], ids=["idle", "spun"])
@pytest.mark.parametrize("name", sorted(NODES))
def test_a_destroyed_node_leaves_the_domain_while_still_referenced(ros_context,
                                                                    ros_domain_id, name, spun):
    node = NODES[name](ros_context)
    assert _held(ros_domain_id)  # its participant is on the domain
    if spun:  # destroyed while an executor spins it (the tests' fixtures do so)
        with Spinner(ros_context, node):
            node.destroy_node()
    else:
        node.destroy_node()
    assert not _held(ros_domain_id), f"{name} destroyed, still on the domain"
    assert node is not None  # (still referenced: nothing was left to the collector)
