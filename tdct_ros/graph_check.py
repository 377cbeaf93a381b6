"""Refuse to run on a ROS domain that other nodes already use.

Why: a second ``/tdct/model`` (another run, a developer's shell) on the same ROS_DOMAIN_ID
answers the first run's requests and streams into its topics, and the results are wrong
without any error. Before bringup starts its nodes it makes sure the domain is empty:

* at once, where discovery is limited to this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE`` of
  LOCALHOST, no static peers, no discovery server): every DDS participant on a domain binds
  its discovery port in that domain's block of the RTPS port mapping, so a block with no
  bound UDP port on this machine is a domain nobody uses;
* otherwise (or if a port of the block is bound: maybe a participant, maybe a sending socket
  of another domain's in the ephemeral range) by looking at the graph for a discovery window,
  naming every node it finds. A participant already on the domain is seen by a new one only
  at its next announcement, up to its 3 s announcement period later (measured here with a
  fresh participant looking for a running node: 0.13 s or 1.1-2.9 s, about half each),
  hence the window of 5 s.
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


# RTPS default port mapping (DDSI-RTPS 2.x, "Default Port Numbers"): port base PB, domain
# gain DG; a participant's discovery (d1 + PG * id) and user (d3 + PG * id) unicast ports,
# and the multicast ones (d0, d2), all lie in PB + DG * domain + [0, DG)
RTPS_PORT_BASE = 7400
RTPS_DOMAIN_GAIN = 250


def _udp_sockets() -> list[tuple[int, str]] | None:
    """(local port, socket inode) of every UDP socket on this machine (IPv4 and IPv6), from
    /proc/net; None where the IPv4 table cannot be read (no /proc: nothing can be concluded)."""
    sockets: list[tuple[int, str]] = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as f:
                next(f, None)
                for line in f:
                    fields = line.split()
                    if len(fields) > 9:
                        sockets.append((int(fields[1].rsplit(":", 1)[1], 16), fields[9]))
        except OSError:
            if table == "/proc/net/udp":
                return None
    return sockets


def _bound_udp_ports() -> set[int] | None:
    """Local UDP ports bound on this machine; None where they cannot be read."""
    sockets = _udp_sockets()
    return None if sockets is None else {port for port, _ in sockets}


def domain_block(domain_id: int) -> range:
    """The UDP ports of ``domain_id``'s RTPS block (every port its participants bind)."""
    lo = RTPS_PORT_BASE + RTPS_DOMAIN_GAIN * domain_id
    return range(lo, lo + RTPS_DOMAIN_GAIN)


def block_bound(domain_id: int, bound: set[int]) -> bool:
    """Whether a port of ``domain_id``'s RTPS block is among the ``bound`` ports."""
    block = domain_block(domain_id)
    return any(p in block for p in bound)


def discovery_is_local() -> bool:
    """Whether this process's DDS discovery reaches only this machine."""
    return (os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST"
            and not os.environ.get("ROS_STATIC_PEERS", "").strip()
            and not os.environ.get("ROS_DISCOVERY_SERVER", "").strip())


def domain_unused_here(domain_id: int, bound: set[int] | None = None) -> bool:
    """True when no UDP port of ``domain_id``'s RTPS block is bound on this machine (with
    local discovery: no participant can be on the domain); False when one is, or the ports
    cannot be read: the graph has to be looked at. ``bound``: the ports, read once by a
    caller that checks many domains."""
    if not discovery_is_local():
        return False
    if bound is None and (bound := _bound_udp_ports()) is None:
        return False
    return not block_bound(domain_id, bound)


def choose_domain(requested: int | None, *, window: float = 5.0) -> int | None:
    """The requested domain, or a random one of BRINGUP_DOMAINS, if no other node is on it;
    None (after printing which nodes are) if every domain tried is in use. A domain whose
    ports nobody holds is taken at once (:func:`domain_unused_here`); any other is looked at
    for ``window`` seconds."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if requested is not None:
        tries = [requested]
    else:  # (a random order: two bringups started together rarely pick the same)
        tries = random.sample(BRINGUP_DOMAINS, len(BRINGUP_DOMAINS))
    bound = _bound_udp_ports()  # (once for every domain tried)
    for domain in tries:
        if bound is not None and domain_unused_here(domain, bound):
            return domain
    for domain in tries[:3]:
        found = foreign_nodes(domain, window)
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
