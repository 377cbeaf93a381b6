"""Device-class interfaces that every backend implements.

Nodes and controllers depend only on these protocols, never on a backend, so the same
code runs against a simulator or the rig by changing the ``backend`` string.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "AxisState",
    "ForceSample",
    "ForceSensor",
    "LinearAxis",
    "ShapeFrame",
    "ShapeSensor",
    "StreamingForceSensor",
    "StreamingShapeSensor",
]


@dataclass(frozen=True, slots=True)
class AxisState:
    """Snapshot of a linear axis. SI units: position m, velocity m/s."""

    position: float
    velocity: float
    moving: bool
    fault: bool
    stamp: float  # time.monotonic() when read


@dataclass(frozen=True, slots=True)
class ForceSample:
    """One force reading in N (tension positive), with the monotonic time it arrived and,
    for a reading relayed from elsewhere (a force topic), ``latency``: how long before that
    it was measured (s; the tension loop's delay, see ``tension_control``)."""

    force: float
    stamp: float
    latency: float = 0.0


@dataclass(frozen=True, slots=True)
class ShapeFrame:
    """Measured backbone shape in the robot base frame.

    ``arc_length`` (m, from the robot base) and ``positions`` (N x 3, m, frame tdct_base).
    """

    sample: int
    arc_length: NDArray[np.float64]
    positions: NDArray[np.float64]
    stamp: float


@runtime_checkable
class LinearAxis(Protocol):
    """A position-controlled linear axis (tendon lead screw or insertion actuator)."""

    def connect(self) -> None: ...
    def close(self) -> None: ...
    def enable(self) -> None: ...
    def move_to(self, position: float, *, wait: bool = False, timeout: float | None = None) -> None: ...
    def stop(self) -> None: ...
    def read_state(self) -> AxisState: ...


@runtime_checkable
class ForceSensor(Protocol):
    """A force sensor streaming tension readings."""

    def connect(self) -> None: ...
    def close(self) -> None: ...
    def start(self, period: float) -> None: ...
    def stop(self) -> None: ...
    def tare(self) -> None: ...
    def read(self, timeout: float | None = None) -> ForceSample: ...


@runtime_checkable
class ShapeSensor(Protocol):
    """A fiber shape sensor delivering whole-shape frames."""

    def connect(self) -> None: ...
    def close(self) -> None: ...
    def read(self, timeout: float | None = None) -> ShapeFrame: ...


@runtime_checkable
class StreamingForceSensor(ForceSensor, Protocol):
    """A force sensor a node streams from: it says whether it is connected, reopens itself
    (with the period it streamed at) and hands out the newest sample, dropping older ones."""

    @property
    def connected(self) -> bool: ...
    def reconnect(self, *, attempts: int = 5) -> None: ...
    def read_latest(self, timeout: float | None = None) -> ForceSample: ...


@runtime_checkable
class StreamingShapeSensor(ShapeSensor, Protocol):
    """A shape sensor a node streams from (as :class:`StreamingForceSensor`)."""

    @property
    def connected(self) -> bool: ...
    def reconnect(self, *, attempts: int = 5) -> None: ...
    def read_latest(self, timeout: float | None = None) -> ShapeFrame: ...
