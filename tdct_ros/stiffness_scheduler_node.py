"""Stiffness scheduler node: varies the insertion depth to set the robot's tip stiffness.

Modes (parameter ``mode``):
* ``profile``: follow a time -> depth profile (e.g. the paper's Fig. 12 pick-and-place).
* ``compliance``: hold the shallowest depth whose major tip compliance is <= ``target_compliance``
  for the measured tendon tensions (Fig. 11).
* ``max_lift``: the depth that lifts a ``tip_mass`` highest for the measured tensions (Eq. 44).
The setpoint is clamped to [d_min, d_max] within [0, L] and slew-limited by ``max_speed``.
"""

from __future__ import annotations

import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from tdct_model import DEFAULT_PARAMS_FILE, TDCTModel, load_params
from tdct_model.analyses import optimal_depth
from tdct_model.stiffness import DepthProfile, depth_for_compliance

from .diagnostics import OK, WARN, DiagnosticsUpdater
from .node_support import descriptor, run_node

__all__ = ["MODES", "StiffnessSchedulerNode", "main"]

MODES = ("profile", "compliance", "max_lift")


class StiffnessSchedulerNode(Node):
    """Node ``stiffness_scheduler`` (namespace /tdct) publishing ``insertion/setpoint``."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("stiffness_scheduler", **kwargs)
        self.declare_parameter(
            "robot_params_file",
            "",
            ParameterDescriptor(
                description="Robot parameter YAML ('' = packaged tdct_paper.yaml)", read_only=True
            ),
        )
        self.declare_parameter(
            "mode", "profile", ParameterDescriptor(description=f"One of {', '.join(MODES)}")
        )
        self.declare_parameter(
            "profile_times",
            [0.0, 10.0, 20.0],
            ParameterDescriptor(description="Profile knot times [s], from 0, increasing"),
        )
        self.declare_parameter(
            "profile_depths",
            [0.0, 0.12, 0.0],
            ParameterDescriptor(description="Profile knot depths [m]"),
        )
        self.declare_parameter(
            "profile_loop", True, ParameterDescriptor(description="Repeat the profile")
        )
        self.declare_parameter(
            "target_compliance",
            0.12,
            descriptor("Wanted major tip compliance [m/N] (mode compliance)", fmin=1e-4, fmax=10.0),
        )
        self.declare_parameter(
            "tip_mass",
            0.05,
            descriptor("Tip mass to lift [kg] (mode max_lift)", fmin=0.0, fmax=1.0),
        )
        self.declare_parameter(
            "d_min", 0.0, descriptor("Lowest depth commanded [m]", fmin=0.0, fmax=1.0)
        )
        self.declare_parameter(
            "d_max", 0.16, descriptor("Deepest depth commanded [m]", fmin=0.0, fmax=1.0)
        )
        self.declare_parameter(
            "max_speed", 0.01, descriptor("Setpoint slew limit [m/s]", fmin=1e-5, fmax=1.0)
        )
        self.declare_parameter(
            "rate", 20.0, descriptor("Setpoint publish rate [Hz]", fmin=0.1, fmax=500.0)
        )
        self.declare_parameter(
            "replan_period",
            0.5,
            descriptor(
                "Seconds between model re-plans in compliance/max_lift modes", fmin=0.01, fmax=60.0
            ),
        )
        path = self.get_parameter("robot_params_file").value or str(DEFAULT_PARAMS_FILE)
        self.params = load_params(path)
        self.model = TDCTModel(self.params)
        self._check(self._current())
        self.add_on_set_parameters_callback(self._on_set)
        self._tensions: np.ndarray | None = None
        self._goal: float | None = None
        self._setpoint: float | None = None
        self._measured: float | None = None  # insertion depth reported by the driver
        self._t0 = time.monotonic()
        self._last_plan = -1e9
        self._last_tick = time.monotonic()
        self._pub = self.create_publisher(Float64, "insertion/setpoint", 10)
        self.create_subscription(
            JointState,
            "tendons/joint_states",
            self._on_tendons,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        self._diag = DiagnosticsUpdater(self, "tdct/stiffness_scheduler")
        self._timer = self.create_timer(1.0 / float(self.get_parameter("rate").value), self._tick)

    # -------------------------------------------------------------- parameters
    def _current(self) -> dict:
        return {
            p: self.get_parameter(p).value
            for p in ("mode", "profile_times", "profile_depths", "profile_loop", "d_min", "d_max")
        }

    def _check(self, values: dict) -> None:
        """Raise ValueError naming the bad parameter."""
        if values["mode"] not in MODES:
            msg = f"mode must be one of {MODES}, got {values['mode']!r}"
            raise ValueError(msg)
        if not 0.0 <= values["d_min"] <= values["d_max"] <= self.params.length:
            msg = (
                f"need 0 <= d_min <= d_max <= L = {self.params.length}, got "
                f"d_min={values['d_min']}, d_max={values['d_max']}"
            )
            raise ValueError(msg)
        DepthProfile(
            tuple(values["profile_times"]),
            tuple(values["profile_depths"]),
            bool(values["profile_loop"]),
        )

    def _on_set(self, changes) -> SetParametersResult:
        values = self._current()
        values.update({p.name: p.value for p in changes if p.name in values})
        try:
            self._check(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._last_plan = -1e9
        self._t0 = time.monotonic()
        return SetParametersResult(successful=True)

    # -------------------------------------------------------------- inputs and plan
    def _on_tendons(self, msg: JointState) -> None:
        eff = np.asarray(msg.effort, dtype=float)
        if eff.size == self.model.n_tendons and np.all(np.isfinite(eff)):
            self._tensions = np.maximum(eff, 0.0)

    def _on_insertion(self, msg: JointState) -> None:
        if msg.position and np.isfinite(msg.position[0]):
            self._measured = float(msg.position[0])

    def _plan(self, now: float) -> float | None:
        mode = self.get_parameter("mode").value
        if mode == "profile":
            prof = DepthProfile(
                tuple(self.get_parameter("profile_times").value),
                tuple(self.get_parameter("profile_depths").value),
                bool(self.get_parameter("profile_loop").value),
            )
            return prof.depth_at(now - self._t0)
        if self._tensions is None:
            self._diag.update(WARN, "waiting for tendons/joint_states")
            return None
        if now - self._last_plan < float(self.get_parameter("replan_period").value):
            return self._goal
        self._last_plan = now
        try:
            if mode == "compliance":
                out = depth_for_compliance(
                    self.model,
                    self._tensions,
                    float(self.get_parameter("target_compliance").value),
                    d_min=float(self.get_parameter("d_min").value),
                    d_max=float(self.get_parameter("d_max").value),
                )
                self._diag.update(
                    OK if out.reachable else WARN, out.message, major_compliance=out.major
                )
                return out.depth
            mass = float(self.get_parameter("tip_mass").value)
            out = optimal_depth(self.model, self._tensions, mass)
            self._diag.update(OK, "max_lift", delta_y_max=float(out.delta_y_max))
            return float(out.depth)
        except (ValueError, RuntimeError) as exc:
            self._diag.update(WARN, f"plan failed: {exc}")
            return self._goal

    def _tick(self) -> None:
        now = time.monotonic()
        dt = now - self._last_tick
        self._last_tick = now
        goal = self._plan(now)
        if goal is None:
            return
        lo = float(self.get_parameter("d_min").value)
        hi = float(self.get_parameter("d_max").value)
        self._goal = float(np.clip(goal, lo, hi))
        if self._setpoint is None:  # slew from where the axis is, if known
            self._setpoint = self._goal if self._measured is None else self._measured
        step = float(self.get_parameter("max_speed").value) * dt
        self._setpoint += float(np.clip(self._goal - self._setpoint, -step, step))
        self._pub.publish(Float64(data=self._setpoint))
        if self.get_parameter("mode").value == "profile":
            self._diag.update(OK, "following profile", setpoint=self._setpoint)


def main(args: list[str] | None = None) -> None:
    run_node(StiffnessSchedulerNode, args, threads=1, name="stiffness_scheduler_node")


if __name__ == "__main__":
    main()
