"""One halt state for every actuating node, with no ROS in it.

The ROS side (``tdct_ros/halt.py``) feeds a :class:`HaltLatch` from the latched ``/tdct/halt``
topic; a node asks it before it commands anything and is told when it changes, so a stop does
not wait for the next poll. The refusal reason is always :data:`REASON`, so callers and tests
branch on one word.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

__all__ = ["REASON", "HaltLatch"]

REASON = "halted"


class HaltLatch:
    """Halted or not; ``halts`` counts the changes to halted (a halt that came and went
    between two looks still shows). Thread-safe; listeners run in the caller of :meth:`set`,
    outside the lock, on every change only."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._halted = False
        self._halts = 0
        self._listeners: list[Callable[[bool], None]] = []

    @property
    def halted(self) -> bool:
        return self._halted

    @property
    def halts(self) -> int:
        return self._halts

    def add_listener(self, listener: Callable[[bool], None]) -> None:
        """``listener(halted)`` on every change from now on."""
        with self._lock:
            self._listeners.append(listener)

    def set(self, halted: bool) -> bool:
        """Halt (True) or re-arm (False); True when this changed the state."""
        halted = bool(halted)
        with self._lock:
            if halted == self._halted:
                return False
            self._halted = halted
            self._halts += halted
            listeners = list(self._listeners)
        for listener in listeners:
            listener(halted)
        return True
