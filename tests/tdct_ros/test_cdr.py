"""The stream's hand-written CDR against rclpy's own serialisation (independent truth)."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from scipy.spatial.transform import Rotation
from std_msgs.msg import Header
from tdct_msgs.msg import RobotShape

from tdct_ros import cdr
from tdct_ros import conversions as conv

FRAMES = ["", "a", "ab", "abc", "abcd", "tdct_base", "x" * 13, "base_ü"]


def same_but_padding(mine: bytes, ref: bytes) -> bool:
    """Equal length and equal bytes, except where ours is a zero (Fast-CDR leaves its padding
    bytes uninitialised); the exact round trip below pins the values themselves."""
    return len(mine) == len(ref) and all(a in (b, 0) for a, b in zip(mine, ref, strict=True))


def arrays(n: int, seed: int):
    rng = np.random.default_rng(seed)
    rot = Rotation.random(n, random_state=seed).as_matrix().reshape(n, 3, 3)
    return rng.random(n), rng.normal(size=(n, 3)), rot


@pytest.mark.parametrize("n", [0, 1, 2, 51])
@pytest.mark.parametrize("frame", FRAMES)
def test_robot_shape_bytes_are_rclpy_bytes(n, frame):
    s, pos, rot = arrays(n, n)
    header = Header(stamp=Time(sec=1_797_000_000, nanosec=123_456_789), frame_id=frame)
    ref_msg = conv.shape_from_arrays(header, s, pos, rot) if n else RobotShape(header=header)
    quats = conv.quaternions(rot) if n else np.zeros((0, 4))
    mine = cdr.robot_shape_bytes(1_797_000_000, 123_456_789, frame, s=s, positions=pos,
                                 quaternions=quats)
    assert same_but_padding(mine, serialize_message(ref_msg))
    back = deserialize_message(mine, RobotShape)
    assert back == ref_msg


@pytest.mark.parametrize("frame", FRAMES)
def test_pose_stamped_bytes_are_rclpy_bytes(frame):
    _, pos, rot = arrays(1, 7)
    header = Header(stamp=Time(sec=5, nanosec=999_999_999), frame_id=frame)
    ref_msg = PoseStamped(header=header, pose=conv.pose_from_matrix(pos[0], rot[0]))
    mine = cdr.pose_stamped_bytes(5, 999_999_999, frame, position=pos[0],
                                  quaternion=conv.quaternions(rot)[0])
    assert same_but_padding(mine, serialize_message(ref_msg))
    assert deserialize_message(mine, PoseStamped) == ref_msg


@pytest.mark.parametrize("n", [0, 1, 2, 51])
@pytest.mark.parametrize("frame", FRAMES)
def test_robot_shape_read_from_rclpy_bytes(n, frame):
    """rclpy's own serialisation of a RobotShape (arc lengths and pose counts that differ,
    too) is read back exactly."""
    s, pos, rot = arrays(n, n + 3)
    header = Header(stamp=Time(sec=-3, nanosec=42), frame_id=frame)
    msg = conv.shape_from_arrays(header, s, pos, rot) if n else RobotShape(header=header)
    msg.arc_length = list(s[: max(n - 1, 0)])  # a sender may send fewer arc lengths
    sec, nsec, frame_id, s2, p2, q2 = cdr.robot_shape_from_bytes(serialize_message(msg))
    assert (sec, nsec, frame_id) == (-3, 42, frame)
    np.testing.assert_array_equal(s2, s[: max(n - 1, 0)])
    np.testing.assert_array_equal(p2, pos.reshape(-1, 3))
    np.testing.assert_array_equal(q2, conv.quaternions(rot) if n else np.zeros((0, 4)))


def test_a_truncated_robot_shape_is_refused_with_a_reason():
    s, pos, rot = arrays(5, 1)
    data = serialize_message(conv.shape_from_arrays(Header(frame_id="tdct_base"), s, pos, rot))
    for cut in (0, 3, 20, len(data) - 9):
        with pytest.raises(ValueError, match="CDR|truncated|malformed"):
            cdr.robot_shape_from_bytes(data[:cut])
