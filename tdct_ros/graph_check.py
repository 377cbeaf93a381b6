"""Refuse to run on a ROS domain that other nodes already use.

Why: a second ``/tdct/model`` (another run, a developer's shell) on the same ROS_DOMAIN_ID
answers the first run's requests and streams into its topics, and the results are wrong
without any error. Before bringup starts its nodes it looks at the domain for a discovery
window and names every node it finds.
"""

from __future__ import annotations

import contextlib
import os
import random
import sys
import threading
from collections.abc import Iterator

__all__ = ["choose_domain", "foreign_nodes", "twin_nodes"]

BRINGUP_DOMAINS = range(101, 150)  # the tests use 1..100, manual runs 150..230


@contextlib.contextmanager
def _graph_node(domain_id: int, name: str) -> Iterator:
    """A node of its own context on ``domain_id``, only to look at the graph; both are gone
    after the block."""
    import rclpy  # noqa: PLC0415 - only bringup needs ROS for this

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id,
               signal_handler_options=rclpy.SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(name, context=ctx, start_parameter_services=False)
        try:
            yield node
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


def foreign_nodes(domain_id: int, window: float = 5.0) -> list[str]:
    """Full names of the nodes seen on ``domain_id`` within ``window`` seconds (returns as
    soon as one is seen; hidden nodes, whose names start with '_', do not count)."""
    with _graph_node(domain_id, "tdct_bringup_graph_check") as node:
        me = node.get_fully_qualified_name()
        done = threading.Event()
        found: list[str] = []
        for _ in range(max(1, int(window / 0.1))):  # bounded: the discovery window
            found = sorted(  # hidden nodes (``_...``: the ros2cli daemon) publish nothing
                (ns.rstrip("/") + "/" + name) for name, ns in
                node.get_node_names_and_namespaces()
                if (ns.rstrip("/") + "/" + name) != me and not name.startswith("_"))
            if found or done.wait(0.1):
                break
    return found


def choose_domain(requested: int | None) -> int | None:
    """The requested domain, or a random one of BRINGUP_DOMAINS, if no other node is on it;
    None (after printing which nodes are) if every domain tried is in use."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tries = [requested] if requested is not None else random.sample(BRINGUP_DOMAINS, 3)
    for domain in tries:
        found = foreign_nodes(domain)
        if not found:
            return domain
        print(f"tdct-bringup: ROS_DOMAIN_ID {domain} is in use by nodes this run did not "
              f"start: {', '.join(found)}", file=sys.stderr)
    print("tdct-bringup: refusing to run on a shared domain (results would mix); pick a free "
          "one with --domain-id", file=sys.stderr)
    return None


def twin_nodes(domain_id: int, names: list[str], window: float, stop: threading.Event
               ) -> list[str]:
    """Full names among ``names`` that two nodes on ``domain_id`` carry at once, looked for
    until ``window`` seconds pass or ``stop`` is set (returns as soon as one is seen).

    Why: two bringups started within the same discovery window each find the domain empty
    and start; once both suites are up, every name of theirs is there twice. A bringup
    that sees that refuses (both do), instead of mixing two suites' results."""
    with _graph_node(domain_id, "tdct_bringup_twin_check") as node:
        wanted = set(names)
        twins: list[str] = []
        for _ in range(max(1, int(window / 0.25))):
            seen: dict[str, int] = {}
            for name, ns in node.get_node_names_and_namespaces():
                full = ns.rstrip("/") + "/" + name
                seen[full] = seen.get(full, 0) + 1
            twins = sorted(n for n, c in seen.items() if c > 1 and n in wanted)
            if twins or stop.wait(0.25):
                break
    return twins
