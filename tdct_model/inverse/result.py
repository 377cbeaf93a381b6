"""What an inverse solve returns: a result with a status code and a module-level MESSAGES
table (as ``scipy.integrate.solve_ivp``), so callers branch on the code, not on the words."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..forward_model import ForwardResult

__all__ = [
    "FORWARD_FAILED",
    "MESSAGES",
    "OUTSIDE_WORKSPACE",
    "SUCCESS",
    "TENSION_LIMIT",
    "InverseResult",
]

Array = NDArray[np.float64]

SUCCESS, TENSION_LIMIT, OUTSIDE_WORKSPACE, FORWARD_FAILED = 0, 1, 2, 3
MESSAGES = {
    SUCCESS: "the target is met within tolerance with every bound respected",
    TENSION_LIMIT: "the target needs more tension than tau_max",
    OUTSIDE_WORKSPACE: "the target is outside the workspace (the closest pose is returned)",
    FORWARD_FAILED: "the forward model did not converge anywhere near the target",
}


@dataclass(frozen=True)
class InverseResult:
    """An inverse solve: inputs found, tip pose achieved, errors. SI units.

    ``status`` is a key of :data:`MESSAGES` (0 = success; ``converged`` is ``status == 0``).
    ``converged`` means the target is met within tolerance with every bound respected.
    Otherwise the inputs give the closest pose found and ``message`` says why in detail
    (``needs tension 14.2 N on tendon 1 > tau_max 10 N``, ``target outside the workspace
    (closest 3.1 mm away)``).
    """

    converged: bool
    status: int
    message: str
    mode: str
    tensions: Array
    depth: float
    preload: float
    bending: Array
    tip_position: Array
    tip_direction: Array
    tip_angle: float
    target: Array
    position_error: float
    direction_error: float | None
    angle_error: float | None
    iterations: int
    forward_solves: int
    solve_time: float
    compliance_major: float | None = None
    forward: ForwardResult | None = field(default=None, repr=False)
    x: Array = field(default=None, repr=False)  # type: ignore[assignment]
    state: Any = field(default=None, repr=False, compare=False)  # last evaluation (warm start)

    def to_dict(self) -> dict[str, Any]:
        return {
            "converged": self.converged,
            "status": self.status,
            "message": self.message,
            "mode": self.mode,
            "tensions": self.tensions.tolist(),
            "depth": self.depth,
            "preload": self.preload,
            "bending": self.bending.tolist(),
            "tip_position": self.tip_position.tolist(),
            "tip_direction": self.tip_direction.tolist(),
            "tip_angle": self.tip_angle,
            "target": self.target.tolist(),
            "position_error": self.position_error,
            "direction_error": self.direction_error,
            "angle_error": self.angle_error,
            "compliance_major": self.compliance_major,
            "iterations": self.iterations,
            "forward_solves": self.forward_solves,
            "solve_time": self.solve_time,
        }
