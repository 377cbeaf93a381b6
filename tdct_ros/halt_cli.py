"""tdct-halt: stop every actuator of the suite now (``--release``: re-arm).

Publishes ``/tdct/halt`` (std_msgs/Bool, latched: reliable + transient local) on this shell's
ROS_DOMAIN_ID, waits (up to ``--wait``) until both drivers that move axes, and each of the suite's
commanders that is running (tip controller, scheduler, runner), are among its subscribers
and the set has settled, until they have acknowledged it, names them, and exits:
0 when both drivers got it, 1 otherwise (saying which was not seen: nothing listening on this
domain, or a driver not running). The nodes latch the state themselves, so it holds after
this program exits; a node started later starts un-halted.

Same as: ``ros2 topic pub --once -w 1 --qos-reliability reliable --qos-durability
transient_local /tdct/halt std_msgs/msg/Bool "{data: true}"``.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time

__all__ = ["main"]

TOPIC = "/tdct/halt"
# the nodes that stop axes: the halt is not done until they have it
DRIVERS = ("/tdct/tendon_driver", "/tdct/insertion_driver")
# the suite's other commanders: when running (on the graph), the halt is not done until they
# have it too (the latch dies with this program: a commander discovered late would miss it)
COMMANDERS = ("/tdct/tip_controller", "/tdct/stiffness_scheduler", "/tdct/experiment_runner")
# [s] the graph unchanged this long counts as discovered. A running participant answers a
# new one (this program) at once, but that answer can arrive before the new one listens; it
# is then heard from only at its next periodic announcement, 3 s later in Fast DDS (captured
# on loopback: config/fastdds_startup.xml). With 1 s, a commander so delayed was not yet on
# the graph when the drivers had settled, and the halt was counted as delivered without it
# (stop 28's fresh-clone CI beside a second suite: acknowledged by the 2 drivers only, the
# tip controller missing). So: longer than one announcement period.
SETTLE = 3.5


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tdct-halt", description=__doc__.split("\n\n")[0])
    p.add_argument("--release", action="store_true",
                   help="publish false: re-arm (setpoints and goals are obeyed again)")
    p.add_argument("--wait", type=float, default=10.0,
                   help="longest wait for the drivers to be discovered and to "
                        "acknowledge [s] (default 10; discovery under load takes seconds)")
    return p


def _subscribers(node) -> list[str]:
    return sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                   for i in node.get_subscriptions_info_by_topic(TOPIC)})


def _required(node) -> set[str]:
    """The drivers, and each commander that is running now."""
    running = {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()}
    return set(DRIVERS) | {c for c in COMMANDERS if c in running}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import rclpy  # noqa: PLC0415 - after the arguments: --help needs no ROS
    from rclpy.duration import Duration  # noqa: PLC0415
    from std_msgs.msg import Bool  # noqa: PLC0415

    from .halt import HALT_QOS  # noqa: PLC0415

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=rclpy.SignalHandlerOptions.NO)
    try:
        # hidden name (leading '_'): tdct-bringup's look for foreign nodes ignores it
        node = rclpy.create_node("_tdct_halt", context=ctx, start_parameter_services=False)
        pub = node.create_publisher(Bool, TOPIC, HALT_QOS)
        pub.publish(Bool(data=not args.release))
        # discovery: until both drivers are seen and the set has been the same for 0.5 s
        deadline = time.monotonic() + max(0.0, args.wait)
        # and the graph (nodes and subscribers) has been the same for SETTLE s: discovery
        # reports participants one by one, a commander can come after both drivers
        graph = (_subscribers(node), _required(node))
        since = time.monotonic()
        pause = threading.Event()
        while time.monotonic() < deadline:
            now = (_subscribers(node), _required(node))
            if now != graph:
                graph, since = now, time.monotonic()
            elif graph[1] <= set(graph[0]) and time.monotonic() - since >= SETTLE:
                break
            pause.wait(0.05)
        seen = graph[0]
        left = max(0.5, deadline - time.monotonic())
        acked = pub.wait_for_all_acked(Duration(seconds=left))
        what = "release (false)" if args.release else "HALT (true)"
        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        if not seen:
            print(f"tdct-halt: {what} sent on {TOPIC}, domain {domain}, but no node "
                  "subscribes to it: nothing was halted (is ROS_DOMAIN_ID the suite's?)",
                  file=sys.stderr)
            return 1
        print(f"tdct-halt: {what} sent on {TOPIC}, domain {domain}; "
              f"{'acknowledged' if acked else 'NOT acknowledged by all'} by "
              f"{len(seen)} node(s): {', '.join(seen)}", flush=True)
        missing = sorted(_required(node) - set(seen))
        if missing:
            print(f"tdct-halt: {', '.join(missing)} not seen within {args.wait:g} s: it did not "
                  "get this (is it running, on this domain?)", file=sys.stderr)
        node.destroy_node()
        return 0 if acked and not missing else 1
    finally:
        rclpy.try_shutdown(context=ctx)


if __name__ == "__main__":
    raise SystemExit(main())
