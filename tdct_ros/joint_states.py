"""One reader of sensor_msgs/JointState for every node: values by joint name, never by index.

A JointState may carry any subset of joints in any order, and ``position``/``effort`` may be
empty or shorter than ``name``. :func:`joint_values` picks the wanted joints' values by name
and says which are missing, so a node rejects (with a reason) or ignores a message rather
than misreading it; :func:`single_joint` reads one joint, falling back to the only joint of
a one-joint message (a single axis published under another name).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from sensor_msgs.msg import JointState

__all__ = ["Field", "joint_values", "single_joint", "tendon_joint_names"]

Field = Literal["position", "velocity", "effort"]


def tendon_joint_names(names: Sequence[object], n_tendons: int) -> list[str]:
    """A ``tendon_joints`` parameter (one JointState name per tendon, tendon 1 first),
    checked against the robot. Raises: ValueError naming the parameter."""
    out = [str(x) for x in names]
    if len(out) != n_tendons:
        msg = f"tendon_joints lists {len(out)} names but the robot has {n_tendons} tendons"
        raise ValueError(msg)
    return out


def joint_values(msg: JointState, names: Sequence[str], field: Field,
                 ) -> tuple[list[float | None], list[str]]:
    """The ``field`` value of each joint of ``names`` (``None`` where absent or not finite)
    and the list of the missing names."""
    values = getattr(msg, field)
    index = {n: i for i, n in enumerate(msg.name)}
    out: list[float | None] = []
    missing: list[str] = []
    for name in names:
        i = index.get(name)
        v = float(values[i]) if i is not None and i < len(values) else math.nan
        if math.isfinite(v):
            out.append(v)
        else:
            out.append(None)
            missing.append(name)
    return out, missing


def single_joint(msg: JointState, name: str, field: Field) -> float | None:
    """The ``field`` value of joint ``name`` (or of the only joint of the message); ``None``
    when absent or not finite."""
    names = list(msg.name)
    if name in names:
        i = names.index(name)
    elif len(names) == 1:
        i = 0
    else:
        return None
    values = getattr(msg, field)
    if i >= len(values) or not math.isfinite(values[i]):
        return None
    return float(values[i])
