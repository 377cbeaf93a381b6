"""A bound on the middleware's part of a node's shutdown: rclpy's own teardown of the node
(its DDS entities and participant) and of the context.

Why: Jazzy's Fast DDS 2.14 can livelock deleting a participant. ``rmw_destroy_node`` ends in
``DomainParticipant::set_listener(nullptr)``, which waits, with an infinite timeout that this
build's condition variable does not block on, for a discovery callback in flight; it spins
holding the participant's mutex, and the callback needs that mutex to finish
(eProsima/Fast-DDS#6513, open). Captured here with gdb in a suite stopped by two Ctrl-C 20 ms
apart (1 run in 36, beside a second suite and two busy loops): the main thread spinning in
``set_listener`` for over 120 s at ~50 % of a core, a receive thread blocked in
``onWriterDiscovery`` on that mutex (the other nodes were deleting their endpoints at the
same moment). The spinning
thread holds the GIL, so no Python thread can end it.

So the node's own shutdown (its device stopped, its bag closed) runs first, unguarded, and
only rclpy's part after it runs under faulthandler's watchdog, a C thread that needs no GIL:
past ``LIMIT`` it writes every thread's stack to stderr (the node's log) and ends the process
with exit code 1, instead of hanging until launch or tdct-bringup kill it with SIGKILL.
:func:`cut_in` recognises that ending in a log, so tdct-bringup reports it apart from a
failure.
"""

from __future__ import annotations

import contextlib
import faulthandler
import re
import sys
from collections.abc import Iterator

__all__ = ["LIMIT", "armed", "cut_in", "guard_node_teardown"]

# s rclpy's teardown of one node and its context may take before the process is ended: it
# took 0.03-0.04 s here for a node with 30 entities on a machine loaded by a second suite and
# two busy loops; launch escalates to SIGTERM 5 s after its SIGINT, tdct-bringup kills 10 s
# after it
LIMIT = 5.0

# faulthandler's watchdog header, then every thread's stack (innermost frame first); the
# main thread's runs through one of the two places that arm it
_HEADER = re.compile(r"^Timeout \(\d+:\d\d:\d\d(\.\d+)?\)!$", re.M)
_ARMED_FRAME = re.compile(r"^  File \"[^\"]*tdct_ros/(teardown_watchdog\.py\", line \d+ in "
                          r"destroy_node|node_support\.py\", line \d+ in (run_node|_build))$",
                          re.M)


@contextlib.contextmanager
def armed(limit: float | None = None) -> Iterator[None]:
    """Run the block under the watchdog: past ``limit`` s (default ``LIMIT``) the stacks go
    to stderr and the process exits 1."""
    faulthandler.dump_traceback_later(LIMIT if limit is None else limit, exit=True,
                                      file=sys.stderr)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def guard_node_teardown() -> None:
    """Run rclpy's ``Node.destroy_node`` (what a node's own ``destroy_node`` calls last, via
    ``super()``; LifecycleNode's too) under :func:`armed`, for the rest of this process.
    Installed once by ``run_node``; a node process builds one node."""
    from rclpy.node import Node  # noqa: PLC0415 - (tdct-bringup reads logs with cut_in only)

    if getattr(Node.destroy_node, "_tdct_guarded", False):
        return
    rclpy_teardown = Node.destroy_node

    def destroy_node(self) -> None:
        with armed():
            rclpy_teardown(self)

    destroy_node._tdct_guarded = True  # type: ignore[attr-defined]
    destroy_node.__doc__ = rclpy_teardown.__doc__
    Node.destroy_node = destroy_node  # type: ignore[method-assign]


def cut_in(log: str) -> bool:
    """Whether a node's log ends with this watchdog ending its process: faulthandler's
    header, then a stack through one of the places that arm it."""
    headers = [m.end() for m in _HEADER.finditer(log)]
    return bool(headers) and bool(_ARMED_FRAME.search(log, headers[-1]))
