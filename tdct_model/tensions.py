"""Measured tendon tensions as the model takes them: a slack tendon's sensor noise is 0.

A force sensor on a slack tendon reads a little around 0 N, sometimes below. Down to minus
the noise floor (``TENSION_NOISE_FLOOR`` N by default, the nodes' ``tension_noise_floor``)
such a reading counts as 0; a more negative one, or a NaN, is left as it is, so the solver
rejects it with its reason instead of a clamp hiding a broken sensor.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["TENSION_NOISE_FLOOR", "clamp_slack_noise"]

TENSION_NOISE_FLOOR = 0.2  # N


def clamp_slack_noise(tensions: ArrayLike, floor: float = TENSION_NOISE_FLOOR
                      ) -> NDArray[np.float64]:
    """``tensions`` (N) with every reading in ``[-floor, 0)`` set to 0 when all of them are
    at least ``-floor`` (NaN is not); otherwise unchanged."""
    t = np.asarray(tensions, dtype=float)
    if t.size and np.all(t >= -floor):  # NaN fails this and is left to be rejected
        return np.maximum(t, 0.0)
    return t
