"""The driver nodes' ROS 2 lifecycle over real DDS: the services ``ros2 lifecycle`` uses,
deactivate/activate of the tendon driver during a pull (the simulated drives are the truth:
their positions and CiA 402 states), autostart off, a configure that cannot open its device.

The lifecycle services are called from a helper node, as ``ros2 lifecycle set`` does."""

from __future__ import annotations

import math
import socket
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from tdct_ros.fbgs_node import FbgsNode  # noqa: E402
from tdct_ros.force_sensor_node import ForceSensorNode  # noqa: E402
from tdct_ros.insertion_driver_node import InsertionDriverNode  # noqa: E402
from tdct_ros.tendon_driver_node import TendonDriverNode  # noqa: E402

from .test_tendon_driver_node import FAST, STIFFNESS, Graph, sim_position  # noqa: E402

pytestmark = pytest.mark.ros
LIFECYCLE_SERVICES = {"get_state": "lifecycle_msgs/srv/GetState",
                      "change_state": "lifecycle_msgs/srv/ChangeState",
                      "get_available_transitions": "lifecycle_msgs/srv/GetAvailableTransitions"}


@pytest.fixture
def graph(ros_context: Any) -> Any:
    g = Graph(ros_context)
    yield g
    g.close()


def lifecycle_call(graph: Graph, node: str, srv_type: Any, name: str, request: Any) -> Any:
    client = graph.helper.create_client(srv_type, f"/tdct/{node}/{name}")
    try:
        assert graph.spin_until(client.service_is_ready), f"/tdct/{node}/{name} not up"
        future = client.call_async(request)
        assert graph.spin_until(future.done, timeout=30.0)
        return future.result()
    finally:
        graph.helper.destroy_client(client)


def state_of(graph: Graph, node: str) -> str:
    return lifecycle_call(graph, node, GetState, "get_state", GetState.Request()).current_state.label


def change(graph: Graph, node: str, transition: int) -> bool:
    request = ChangeState.Request(transition=Transition(id=transition))
    return lifecycle_call(graph, node, ChangeState, "change_state", request).success


def true_tensions(node: TendonDriverNode) -> list[float]:
    """The spring tensions of the simulated drives' own positions (N)."""
    return [STIFFNESS * max(0.0, sim_position(node, i)) for i in range(1, node.count + 1)]


def statuses(graph: Graph, prefix: str) -> dict[str, DiagnosticStatus]:
    return {k: v for k, v in graph.diagnostics.items() if k.startswith(prefix)}


def test_every_driver_offers_the_lifecycle_services(graph: Graph) -> None:
    """What ``ros2 lifecycle nodes`` looks for: ``<node>/get_state`` and its siblings, of the
    lifecycle_msgs types, on each of the four drivers (autostart off: no device opened)."""
    off = [Parameter("autostart", value=False)]
    nodes = [TendonDriverNode(context=graph.context, parameter_overrides=off),
             InsertionDriverNode(context=graph.context, parameter_overrides=off),
             ForceSensorNode(context=graph.context, parameter_overrides=off + [
                 Parameter("serials", value=["A-1", "A-2", "A-3", "A-4"])]),
             FbgsNode(context=graph.context, parameter_overrides=off)]
    for node in nodes:
        graph.nodes.append(node)
        graph.executor.add_node(node)
    wanted = {f"/tdct/{name}/{srv}": typ for name in
              ("tendon_driver", "insertion_driver", "force_sensor", "fbgs")
              for srv, typ in LIFECYCLE_SERVICES.items()}

    def listed() -> bool:
        found = dict(graph.helper.get_service_names_and_types())
        return all(typ in found.get(name, []) for name, typ in wanted.items())

    assert graph.spin_until(listed), sorted(wanted)
    for name in ("tendon_driver", "insertion_driver", "force_sensor", "fbgs"):
        assert state_of(graph, name) == "unconfigured"
        reply = lifecycle_call(graph, name, GetAvailableTransitions, "get_available_transitions",
                               GetAvailableTransitions.Request())
        labels = {t.transition.label for t in reply.available_transitions}
        assert {"configure", "shutdown"} <= labels, labels


def test_deactivate_during_a_pull_stops_and_refuses_then_activate_resumes(graph: Graph) -> None:
    node = graph.start(max_tension=12.0)
    assert state_of(graph, "tendon_driver") == "active"
    graph.spring = True
    graph.setpoint = [5.0] * 4
    assert graph.spin_until(lambda: all(abs(t - 5.0) < 0.1 for t in true_tensions(node)),
                            timeout=20.0), true_tensions(node)

    assert change(graph, "tendon_driver", Transition.TRANSITION_DEACTIVATE)
    assert state_of(graph, "tendon_driver") == "inactive"
    drives = [sim.device for sim in node.simulators]
    assert graph.spin_until(lambda: all(not d.moving for d in drives))
    # the power stages are off (CiA 402 "shutdown"), as the drives themselves say
    assert {d.state for d in drives} == {"READY TO SWITCH ON"}
    held = true_tensions(node)
    graph.setpoint = [8.0] * 4  # a higher setpoint, refused with the reason
    assert graph.spin_until(lambda: all(
        graph.level(i) == DiagnosticStatus.WARN and "refused tension setpoint" in
        graph.message(i) and "inactive" in graph.message(i) for i in range(1, 5))), \
        [graph.message(i) for i in range(1, 5)]
    seen = len(graph.states)
    assert graph.spin_until(lambda: len(graph.states) > seen + 50)  # 1 s of states at 50 Hz
    assert true_tensions(node) == pytest.approx(held, abs=1e-9)  # not one count moved
    # the pull it was deactivated in (within the loop's ripple on a loaded machine)
    assert all(abs(t - 5.0) < 0.3 for t in held), held

    assert change(graph, "tendon_driver", Transition.TRANSITION_ACTIVATE)
    assert state_of(graph, "tendon_driver") == "active"
    assert graph.spin_until(lambda: all(abs(t - 8.0) < 0.1 for t in true_tensions(node)),
                            timeout=20.0), true_tensions(node)
    assert {d.state for d in drives} == {"OPERATION ENABLED"}
    assert graph.spin_until(lambda: all(graph.level(i) == DiagnosticStatus.OK
                                        for i in range(1, 5)))


def test_autostart_off_waits_unconfigured_then_follows_the_transitions(graph: Graph) -> None:
    overrides = [Parameter(k, value=v) for k, v in {**FAST, "autostart": False}.items()]
    node = TendonDriverNode(context=graph.context, parameter_overrides=overrides)
    graph.nodes.append(node)
    graph.executor.add_node(node)
    assert graph.spin_until(lambda: len(statuses(graph, "tdct/tendon_driver/")) == 4
                            and bool(graph.states))
    assert state_of(graph, "tendon_driver") == "unconfigured"
    assert all("unconfigured" in graph.message(i) for i in range(1, 5))
    assert not any(axis.connected for axis in node.axes)  # nothing opened
    assert all(math.isnan(x) for x in graph.states[-1].position)

    assert change(graph, "tendon_driver", Transition.TRANSITION_CONFIGURE)
    assert state_of(graph, "tendon_driver") == "inactive"
    assert all(axis.connected for axis in node.axes)
    assert graph.spin_until(lambda: all("inactive" in graph.message(i) for i in range(1, 5)))
    # the identity the drives answered (CiA 301 object 0x1018 of the simulator)
    ident = {kv.key: kv.value for kv in graph.diagnostics["tdct/tendon_driver/tendon_1"].values}
    assert "vendor 0x" in ident["identity"], ident
    assert {sim.device.state for sim in node.simulators} != {"OPERATION ENABLED"}
    assert graph.spin_until(lambda: all(math.isfinite(x) for x in graph.states[-1].position))

    assert change(graph, "tendon_driver", Transition.TRANSITION_ACTIVATE)
    assert graph.spin_until(lambda: all(graph.level(i) == DiagnosticStatus.OK
                                        for i in range(1, 5)))
    assert {sim.device.state for sim in node.simulators} == {"OPERATION ENABLED"}
    assert change(graph, "tendon_driver", Transition.TRANSITION_DEACTIVATE)
    assert change(graph, "tendon_driver", Transition.TRANSITION_CLEANUP)
    assert state_of(graph, "tendon_driver") == "unconfigured"
    assert not any(axis.connected for axis in node.axes)
    assert change(graph, "tendon_driver", Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert state_of(graph, "tendon_driver") == "finalized"


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(("name", "make", "prefix", "cause"), [
    ("tendon_driver",
     lambda ctx, p: TendonDriverNode(context=ctx, parameter_overrides=p + [
         Parameter("backend", value="tmcl"),
         Parameter("ports", value=[f"/dev/tdct-absent-{i}" for i in range(4)])]),
     "tdct/tendon_driver/", "/dev/tdct-absent-"),
    ("insertion_driver",
     lambda ctx, p: InsertionDriverNode(context=ctx, parameter_overrides=p + [
         Parameter("backend", value="zaber"), Parameter("port", value="/dev/tdct-absent-z")]),
     "tdct/insertion_driver/", "/dev/tdct-absent-z"),
    ("fbgs",
     lambda ctx, p: FbgsNode(context=ctx, parameter_overrides=p + [
         Parameter("host", value="127.0.0.1"), Parameter("port", value=closed_port())]),
     "tdct/fbgs", "refused"),
    ("force_sensor",
     lambda ctx, p: ForceSensorNode(context=ctx, parameter_overrides=p + [
         Parameter("tendon_count", value=1), Parameter("serials", value=["ABSENT-1"])]),
     "tdct/force_sensor/", "ABSENT-1"),
])
def test_configure_without_its_device_stays_unconfigured_with_the_reason(
        graph: Graph, name: str, make: Any, prefix: str, cause: str) -> None:
    node = make(graph.context, [Parameter("autostart", value=False)])
    graph.nodes.append(node)
    graph.executor.add_node(node)
    assert state_of(graph, name) == "unconfigured"
    assert not change(graph, name, Transition.TRANSITION_CONFIGURE)  # the transition failed
    assert state_of(graph, name) == "unconfigured"
    assert cause in node.last_transition_error, node.last_transition_error

    def told() -> bool:
        found = statuses(graph, prefix)
        return bool(found) and all(st.level == DiagnosticStatus.ERROR and cause in st.message
                                   for st in found.values())

    assert graph.spin_until(told), {k: v.message for k, v in statuses(graph, prefix).items()}
    assert state_of(graph, name) == "unconfigured"  # autostart off: no retry behind its back


def test_insertion_deactivate_ends_the_move_stops_and_disables(ros_context: Any) -> None:
    from .test_insertion_driver_node import DIAG  # noqa: PLC0415
    from .test_insertion_driver_node import Graph as InsertionGraph  # noqa: PLC0415
    from .test_insertion_driver_node import send_goal, wait_result  # noqa: PLC0415
    from .test_insertion_driver_node import sim_position as depth  # noqa: PLC0415

    g = InsertionGraph(ros_context)
    try:
        node = g.start(max_velocity=0.005)
        drive = node.simulator.device
        handle = send_goal(g, 0.04)  # 8 s at 5 mm/s
        assert g.spin_until(lambda: depth(node) > 0.002)
        assert change(g, "insertion_driver", Transition.TRANSITION_DEACTIVATE)
        result = wait_result(g, handle).result
        assert not result.success and "deactivated" in result.message, result.message
        assert g.spin_until(lambda: not drive.moving)
        assert drive.state == "READY TO SWITCH ON"  # the power stage is off
        held = depth(node)
        assert held < 0.01
        g.setpoint = 0.03
        assert g.spin_until(lambda: g.level() == DiagnosticStatus.WARN
                            and "refused setpoint: the node is inactive"
                            in g.diagnostics[DIAG].message), \
            g.diagnostics[DIAG].message
        refused = wait_result(g, send_goal(g, 0.02)).result  # aborted while inactive
        assert not refused.success and "inactive" in refused.message, refused.message
        seen = len(g.states)
        assert g.spin_until(lambda: len(g.states) > seen + 50)
        assert depth(node) == held  # not one count moved
        g.setpoint = None  # (the setpoints in flight land while still inactive: refused)
        seen = len(g.states)
        assert g.spin_until(lambda: len(g.states) > seen + 10)

        assert change(g, "insertion_driver", Transition.TRANSITION_ACTIVATE)
        assert drive.state == "OPERATION ENABLED"
        handle = send_goal(g, 0.012)
        assert wait_result(g, handle, timeout=20.0).result.success
        assert depth(node) == pytest.approx(0.012, abs=1e-4)
    finally:
        g.close()
