"""Mechanics model of the TDCT soft robot (Xiao et al. 2022): pure numpy/scipy/numba, no ROS."""

from .compliance import Compliance, compliance, compliance_fd, ellipsoid
from .forward_model import ForwardResult, TDCTModel
from .params import DEFAULT_PARAMS_FILE, RobotParams, load_params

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
