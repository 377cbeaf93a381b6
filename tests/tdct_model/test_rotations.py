"""Matrix -> quaternion conversion against scipy (independent), every Shepperd branch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tdct_model.rotations import quaternions_xyzw


def scipy_xyzw(mats: np.ndarray) -> np.ndarray:
    q = Rotation.from_matrix(mats).as_quat()
    q[q[:, 3] < 0] *= -1
    return q


@pytest.mark.parametrize("rotvec", [
    [0.0, 0.0, 0.0],                 # trace pivot
    [np.pi, 0.0, 0.0],               # x pivot (180 deg about x)
    [0.0, np.pi - 1e-9, 0.0],        # y pivot
    [0.0, 0.0, -np.pi + 1e-6],       # z pivot
    [2.0, -1.0, 0.5],
])
def test_each_branch(rotvec):
    mats = Rotation.from_rotvec([rotvec]).as_matrix()
    q = quaternions_xyzw(mats)
    ref = scipy_xyzw(mats)
    if abs(ref[0, 3]) < 1e-8:  # w ~ 0: q and -q are the same rotation
        ref *= np.sign(ref @ q.T)
    np.testing.assert_allclose(q, ref, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), mats, atol=1e-12)


def test_random_batch_and_shapes():
    mats = Rotation.random(1000, random_state=11).as_matrix()
    q = quaternions_xyzw(mats)
    np.testing.assert_allclose(q, scipy_xyzw(mats), atol=1e-12)
    assert np.all(q[:, 3] >= 0)
    assert quaternions_xyzw(np.zeros((0, 3, 3))).shape == (0, 4)
    assert quaternions_xyzw(np.eye(3)).tolist() == [[0.0, 0.0, 0.0, 1.0]]
