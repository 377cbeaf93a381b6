"""The QoS a recorder subscribes with: what every publisher of the topic offers, as rosbag2.

Why: a best-effort subscription matches every publisher but makes each connection best
effort (a message lost on the way is not sent again); a reliable one is refused by a
best-effort publisher (nothing recorded). ``ros2 bag record`` (rosbag2_transport's
``adapt_request_to_offers``) asks for reliable if every publisher seen offers it, and for
transient local if every one offers it (so a latched value published before the recorder
started is recorded too); this does the same.
"""

from __future__ import annotations

from collections.abc import Sequence

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["RECORD_DEPTH", "adapted_qos"]

RECORD_DEPTH = 100  # messages the recorder's reader holds while its writer thread is busy


def adapted_qos(offers: Sequence[QoSProfile], depth: int = RECORD_DEPTH) -> QoSProfile:
    """The subscription QoS compatible with every offer that is as strong as they all are.

    Raises:
        ValueError: no offer (nothing to adapt to yet).
    """
    if not offers:
        msg = "no publisher offers to adapt to"
        raise ValueError(msg)
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))
