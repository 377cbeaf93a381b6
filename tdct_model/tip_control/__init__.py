"""Tip pose control: feed-forward from the inverse model, feedback on the measured tip.

Pure (no ROS): the ``tip_controller`` node only feeds this package measured shapes and
actuator states and sends the commands it returns. One module per job:

* :mod:`.goal`: what a goal asks for (:class:`TipGoal`: a position and/or an orientation,
  as theta_tip or as a tip direction; :func:`pose_goal` from a pose) and what may be commanded (:class:`ControlLimits`).
* :mod:`.estimate`: :func:`measure_tip`, the tip pose of a measured (noisy) backbone.
* :mod:`.orientation`: the feed-forward of a goal without a position (point the tip).
* :mod:`.law`: :class:`TipControlLaw`, the feed-forward and one feedback correction.
* :mod:`.servo`: :class:`TipServo`, one goal's state machine, and :func:`slew`.
* :mod:`.targets`: :class:`TargetRunner`, the targets above it (pending, running,
  pre-emption, cancel, faults, timeout, settling).
* :mod:`.watchdog`: when the inputs are too old to act on (the controller must stop).

Units SI, frame ``tdct_base``; theta_tip as Fig. 8(a) (``ForwardResult.tip_angle``).
"""

from .estimate import MeasuredTip, average, measure_tip
from .goal import (
    POSE_ORIENTATIONS,
    ControlLimits,
    Inputs,
    TipGoal,
    Unreachable,
    angle_between,
    pose_goal,
    wrap,
)
from .law import FEEDBACK_LAWS, FeedbackLaw, TipControlLaw
from .orientation import BendingPlane, plane_of, solve_orientation
from .servo import Phase, TipServo, slew
from .targets import Request, Step, TargetRunner
from .watchdog import Watchdog

__all__ = [
    "FEEDBACK_LAWS",
    "POSE_ORIENTATIONS",
    "BendingPlane",
    "ControlLimits",
    "FeedbackLaw",
    "Inputs",
    "MeasuredTip",
    "Phase",
    "Request",
    "Step",
    "TargetRunner",
    "TipControlLaw",
    "TipGoal",
    "TipServo",
    "Unreachable",
    "Watchdog",
    "angle_between",
    "average",
    "measure_tip",
    "plane_of",
    "pose_goal",
    "slew",
    "solve_orientation",
    "wrap",
]
