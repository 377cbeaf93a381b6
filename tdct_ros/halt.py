"""The halt topic's ROS side: name, QoS, and the subscription every actuating node makes.

``halt`` (std_msgs/Bool, /tdct/halt from the nodes' namespace) is latched (reliable,
transient local), so a node that subscribes after the message was sent still gets it while
its publisher lives. ``subscribe_halt`` feeds a :class:`hw_drivers.halt.HaltLatch`; the node
keeps its own halt logic to a few lines around that latch.
"""

from __future__ import annotations

from collections.abc import Callable

from rclpy.node import Node
from std_msgs.msg import Bool

from hw_drivers.halt import REASON, HaltLatch

from .node_support import LATCHED_QOS

__all__ = ["HALTED_MESSAGE", "HALT_QOS", "HALT_TOPIC", "REASON", "HaltLatch",
           "subscribe_halt"]

HALT_TOPIC = "halt"
HALT_QOS = LATCHED_QOS
HALTED_MESSAGE = ("HALTED (/tdct/halt true): axes stopped, setpoints and goals refused; "
                  "tdct-halt --release re-arms")


def subscribe_halt(node: Node, on_change: Callable[[bool], None] | None = None, *,
                   callback_group=None) -> HaltLatch:
    """Subscribe ``node`` to the halt topic; the latch it returns follows it.

    ``on_change(halted)`` runs in the executor on every change (after the latch changed).
    """
    latch = HaltLatch()
    if on_change is not None:
        latch.add_listener(on_change)

    def on_message(msg: Bool) -> None:
        if latch.set(msg.data):
            log = node.get_logger()
            if msg.data:
                log.warning(f"{HALTED_MESSAGE}")
            else:
                log.info("halt released (/tdct/halt false): re-armed")

    node.create_subscription(Bool, HALT_TOPIC, on_message, HALT_QOS,
                             callback_group=callback_group)
    return latch
