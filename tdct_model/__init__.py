"""Mechanics model of the TDCT soft robot (Xiao et al. 2022): pure numpy/scipy/numba, no ROS.

The names below load on first use (PEP 562): ``from tdct_model import load_params`` reads
parameters without importing numba and scipy (~0.3 s of a node's start-up, and its memory),
which only the solver and compliance need.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .tip_compliance import Compliance, compliance, compliance_fd, ellipsoid
    from .forward_model import ForwardResult, TDCTModel
    from .params import DEFAULT_PARAMS_FILE, RobotParams, load_params

# name -> submodule it lives in
_WHERE = {
    "Compliance": "tip_compliance", "compliance": "tip_compliance", "compliance_fd": "tip_compliance",
    "ellipsoid": "tip_compliance",
    "DEFAULT_PARAMS_FILE": "params", "RobotParams": "params", "load_params": "params",
    "ForwardResult": "forward_model", "TDCTModel": "forward_model",
}

__all__ = [
    "DEFAULT_PARAMS_FILE",
    "Compliance",
    "ForwardResult",
    "RobotParams",
    "TDCTModel",
    "compliance",
    "compliance_fd",
    "ellipsoid",
    "load_params",
]


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # the next lookup is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
