"""The one JointState reader of every node: values by name, gaps and NaN reported."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("rclpy")

from sensor_msgs.msg import JointState  # noqa: E402

from tdct_ros.joint_states import joint_values, single_joint, tendon_joint_names  # noqa: E402


def test_values_by_name_in_any_order_with_the_missing_named():
    msg = JointState(name=["tendon_3", "tendon_1", "tendon_2"], position=[0.3, 0.1, math.nan],
                     effort=[3.0])
    values, missing = joint_values(msg, ["tendon_1", "tendon_2", "tendon_3", "tendon_4"],
                                   "position")
    assert values == [0.1, None, 0.3, None]
    assert missing == ["tendon_2", "tendon_4"]
    effort, missing = joint_values(msg, ["tendon_3", "tendon_1"], "effort")
    assert effort == [3.0, None] and missing == ["tendon_1"]  # effort shorter than name


def test_single_joint_by_name_or_the_only_one():
    assert single_joint(JointState(name=["a", "insertion"], position=[1.0, 0.08]),
                        "insertion", "position") == 0.08
    assert single_joint(JointState(name=["axis_5"], position=[0.02]), "insertion",
                        "position") == 0.02
    assert single_joint(JointState(name=["a", "b"], position=[1.0, 2.0]), "insertion",
                        "position") is None
    assert single_joint(JointState(name=["insertion"], position=[math.inf]), "insertion",
                        "position") is None
    assert single_joint(JointState(name=["insertion"]), "insertion", "position") is None


def test_tendon_joint_names_must_name_every_tendon():
    assert tendon_joint_names(["a", "b", "c", "d"], 4) == ["a", "b", "c", "d"]
    with pytest.raises(ValueError, match="tendon_joints lists 3 names but the robot has 4"):
        tendon_joint_names(["a", "b", "c"], 4)
