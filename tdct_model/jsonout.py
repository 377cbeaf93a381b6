"""Strict JSON output for the CLI: numpy to Python, NaN/inf to null."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["dump_json", "jsonable"]


def jsonable(obj: Any) -> Any:
    """Plain JSON: numpy scalars/arrays to Python, NaN/inf to null (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj


def dump_json(obj: Any, out: Any) -> None:
    """One JSON document and a newline on ``out``."""
    json.dump(jsonable(obj), out, allow_nan=False)
    out.write("\n")
