"""Eq. (39) shape error against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from tdct_model.shape_error import shape_error


def test_constant_offset_gives_that_offset_everywhere():
    s = np.linspace(0, 0.16, 17)
    line = np.column_stack([np.zeros_like(s), np.zeros_like(s), s])
    shifted = line + [0.0, 0.002, 0.0]
    err = shape_error(s, shifted, s, line)
    assert err.rmse == pytest.approx(0.002)
    assert err.tip_error == pytest.approx(0.002)
    assert err.max_error == pytest.approx(0.002)
    assert err.point_count == 17


def test_model_is_interpolated_to_measured_arc_lengths():
    s_model = np.array([0.0, 0.1])
    model = np.array([[0, 0, 0.0], [0, 0.01, 0.1]])
    s_meas = np.array([0.0, 0.05, 0.1])
    meas = np.array([[0, 0, 0.0], [0, 0.005, 0.05], [0, 0.013, 0.1]])
    err = shape_error(s_meas, meas, s_model, model)
    assert err.rmse == pytest.approx(np.sqrt(0.003**2 / 3))
    assert err.max_error == pytest.approx(0.003)


def test_rmse_is_the_root_mean_square_of_the_point_distances():
    # Point offsets of hand-picked lengths 5, 0, 3, 1 mm (3-4-5 and 1-2-2 triangles):
    # Eq. (39) gives sqrt((25 + 0 + 9 + 1) / 4) mm; the mean (2.25 mm) or the largest (5 mm)
    # would be other numbers.
    s = np.array([0.0, 0.04, 0.08, 0.12])
    model = np.column_stack([np.zeros(4), np.zeros(4), s])
    offsets = np.array([[0.003, 0.004, 0.0], [0.0, 0.0, 0.0],
                        [0.001, 0.002, 0.002], [0.0, 0.0, 0.001]])
    err = shape_error(s, model + offsets, s, model)
    assert err.rmse == pytest.approx(np.sqrt(8.75) * 1e-3)
    assert err.max_error == pytest.approx(0.005)
    assert err.tip_error == pytest.approx(0.001)
    assert err.point_count == 4


@pytest.mark.parametrize(
    ("s", "p", "match"),
    [
        ([0, 1], [[0, 0, 0]], "N arc lengths"),
        ([0], [[0, 0, 0]], "at least 2"),
        ([0, np.nan], [[0, 0, 0], [0, 0, 1]], "finite"),
        ([1, 0], [[0, 0, 0], [0, 0, 1]], "non-decreasing"),
    ],
)
def test_bad_shapes_raise(s, p, match):
    with pytest.raises(ValueError, match=match):
        shape_error(s, p, [0, 1], [[0, 0, 0], [0, 0, 1]])
