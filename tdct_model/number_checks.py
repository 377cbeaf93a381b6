"""One check for a number given by a user, a file or a caller: a finite float, or a
``ValueError`` that names what was wrong (so every parser and validator says it alike)."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["finite_float"]


def finite_float(value: Any, what: str) -> float:
    """``value`` as a finite float (a number or its text).

    Raises:
        ValueError: ``"<what> must be a number, got <value>"`` (not convertible, or a bool) or
            ``"<what> must be finite, got <value>"`` (nan, inf).
    """
    if isinstance(value, bool):  # float(True) is 1.0: a flag is not a number
        msg = f"{what} must be a number, got {value!r}"
        raise ValueError(msg)
    try:
        out = float(value)
    except (TypeError, ValueError):
        msg = f"{what} must be a number, got {value!r}"
        raise ValueError(msg) from None
    if not math.isfinite(out):
        msg = f"{what} must be finite, got {value!r}"
        raise ValueError(msg)
    return out
