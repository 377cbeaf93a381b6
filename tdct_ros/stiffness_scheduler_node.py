"""Stiffness scheduler node: varies the insertion depth to set the robot's tip stiffness.

Modes (parameter ``mode``):
* ``off``: command nothing (the default: the bringup starts it, an experiment or user turns it on).
* ``profile``: follow a time -> depth profile (e.g. the paper's Fig. 12 pick-and-place).
* ``compliance``: hold the shallowest depth whose major tip compliance is <= ``target_compliance``
  for the measured tendon tensions (Fig. 11).
* ``max_lift``: the depth that lifts a given ``tip_mass`` highest for the measured tensions.
* ``payload``: the same for the *estimated* tip load (``model/tip_wrench_estimate``, averaged
  over ``estimate_window``): the depth that lifts it highest (Eq. 44), or, with
  ``payload_target: compliance``, the shallowest depth meeting ``target_compliance`` under it.
  A stale or invalid estimate holds the last goal.

Planning (model solves) runs on the node's own planner thread, never in an executor
callback; the executor only stores inputs and, at ``rate``, publishes the setpoint slewed
towards the goal (``max_speed``), clamped to [d_min, d_max] within [0, L]. Re-planning is gated
by hysteresis bands (mass, tension, depth) so estimate noise does not make the axis chatter.
Policy: :mod:`tdct_model.scheduling`. ``/diagnostics`` says what it plans and why, and what
it reads: ``measured_depth`` and ``measured_tensions`` (the last readable inputs, as used) and
``insertion_rejected`` / ``tensions_rejected`` (messages ignored for a missing joint).
"""

from __future__ import annotations

import threading
import time

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from tdct_model import DEFAULT_PARAMS_FILE, TDCTModel, load_params
from tdct_model.loads import mass_from_force
from tdct_model.scheduling import Hysteresis, payload_depth, slew
from tdct_model.stiffness import DepthProfile, depth_for_compliance

from .diagnostics import OK, WARN, DiagnosticsUpdater
from .halt import subscribe_halt
from .joint_states import joint_values, single_joint, tendon_joint_names
from .node_support import descriptor, run_node, warm_up_kernels
from .thread_served import InputThread

__all__ = ["MODES", "StiffnessSchedulerNode", "main"]

MODES = ("off", "profile", "compliance", "max_lift", "payload")
PLANNED = ("compliance", "max_lift", "payload")
SENSOR_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)


class StiffnessSchedulerNode(Node):
    """Node ``stiffness_scheduler`` (namespace /tdct) publishing ``insertion/setpoint``."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("stiffness_scheduler", **kwargs)
        self.declare_parameter("robot_params_file", "", ParameterDescriptor(
            description="Robot parameter YAML ('' = packaged tdct_paper.yaml)", read_only=True))
        self.declare_parameter("mode", "off", ParameterDescriptor(
            description=f"One of {', '.join(MODES)}"))
        self.declare_parameter("profile_times", [0.0, 10.0, 20.0], ParameterDescriptor(
            description="Profile knot times [s], from 0, increasing"))
        self.declare_parameter("profile_depths", [0.0, 0.12, 0.0], ParameterDescriptor(
            description="Profile knot depths [m]"))
        self.declare_parameter("profile_loop", True, ParameterDescriptor(
            description="Repeat the profile"))
        self.declare_parameter("target_compliance", 0.12, descriptor(
            "Wanted major tip compliance [m/N] (mode compliance; mode payload with "
            "payload_target 'compliance')", fmin=1e-4, fmax=10.0))
        self.declare_parameter("payload_target", "lift", ParameterDescriptor(
            description="Mode payload: 'lift' (depth lifting the estimated load highest, "
                        "Eq. 44) or 'compliance' (shallowest depth meeting target_compliance "
                        "under the estimated load)"))
        self.declare_parameter("tip_mass", 0.05, descriptor(
            "Tip mass to lift [kg] (mode max_lift)", fmin=0.0, fmax=1.0))
        self.declare_parameter("d_min", 0.0, descriptor(
            "Lowest depth commanded [m]", fmin=0.0, fmax=1.0))
        self.declare_parameter("d_max", 0.16, descriptor(
            "Deepest depth commanded [m]", fmin=0.0, fmax=1.0))
        self.declare_parameter("max_speed", 0.01, descriptor(
            "Setpoint slew limit [m/s]", fmin=1e-5, fmax=1.0))
        self.declare_parameter("rate", 20.0, descriptor(
            "Setpoint publish rate [Hz]", fmin=0.1, fmax=500.0, read_only=True))
        self.declare_parameter("replan_period", 0.5, descriptor(
            "Seconds between re-plan checks in compliance/max_lift/payload modes",
            fmin=0.01, fmax=60.0))
        self.declare_parameter("estimate_window", 0.5, descriptor(
            "Mode payload: average the estimates of the last this many seconds [s]",
            fmin=0.0, fmax=60.0))
        self.declare_parameter("estimate_timeout", 1.0, descriptor(
            "Mode payload: an estimate older than this is stale; the goal is held [s]",
            fmin=0.05, fmax=600.0))
        self.declare_parameter("mass_hysteresis", 0.002, descriptor(
            "Re-plan when the estimated mass moved by more than this [kg]", fmin=0.0, fmax=1.0))
        self.declare_parameter("tension_hysteresis", 0.2, descriptor(
            "...or a tension by more than this [N]", fmin=0.0, fmax=100.0))
        self.declare_parameter("depth_hysteresis", 0.001, descriptor(
            "Take a new goal only when it differs by more than this [m]", fmin=0.0, fmax=0.1))
        self.declare_parameter("diagnostics_period", 1.0, descriptor(
            "Period of /diagnostics [s]", fmin=0.05, fmax=60.0, read_only=True))
        path = self.get_parameter("robot_params_file").value or str(DEFAULT_PARAMS_FILE)
        self.params = load_params(path)
        self.model = TDCTModel(self.params)
        warm_up_kernels(self, self.model)  # (its plans solve on demand)
        self._insertion_joint, self._tendon_joints = self._declare_joints(self.model.n_tendons)
        self._insertion_rejected = 0  # insertion/joint_states messages without the joint
        self._tensions_rejected = 0  # tendons/joint_states messages without every tendon
        self._check(self._current())
        self.add_on_set_parameters_callback(self._on_set)
        self._cond = threading.Condition()
        self._tensions: np.ndarray | None = None
        self._measured: float | None = None  # insertion depth reported by the driver
        self._estimates: list[tuple[float, float]] = []  # (monotonic time, mass kg)
        self._estimate_error = ""
        self._goal: float | None = None
        self._setpoint: float | None = None
        self._plan_info: dict = {}
        self._hyst = Hysteresis()
        self._replan = threading.Event()
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._last_tick = time.monotonic()
        self._pub = self.create_publisher(Float64, "insertion/setpoint", 10)
        self._halt = subscribe_halt(self)
        self._diag = DiagnosticsUpdater(self, "tdct/stiffness_scheduler",
                                        period=float(self._p("diagnostics_period")))
        self._diag.update(OK, f"mode {self.get_parameter('mode').value}",
                          insertion_rejected=0, tensions_rejected=0)
        # the inputs on a thread of their own (thread_served.InputThread): ~150 messages/s
        # through the executor cost 0.1 core; the callbacks only store under self._cond
        # (woken at most at the inputs' 50 Hz: three streams' messages in one round)
        self._inputs = InputThread(self, "scheduler-in", min_wake_interval=0.02)
        self._inputs.subscribe(JointState, "tendons/joint_states", self._on_tendons, SENSOR_QOS)
        self._inputs.subscribe(JointState, "insertion/joint_states", self._on_insertion,
                               SENSOR_QOS)
        self._inputs.subscribe(WrenchStamped, "model/tip_wrench_estimate", self._on_estimate,
                               10)
        self._inputs.start()
        self._planner = threading.Thread(target=self._plan_loop, name="scheduler-plan",
                                         daemon=True)
        self._planner.start()
        self._timer = self.create_timer(1.0 / float(self.get_parameter("rate").value), self._tick)

    # -------------------------------------------------------------- parameters
    def _declare_joints(self, nt: int) -> tuple[str, list[str]]:
        """Parameters insertion_joint and tendon_joints (one name per tendon).
        Raises: ValueError (the count)."""
        self.declare_parameter("insertion_joint", "insertion", descriptor(
            "JointState name of the insertion axis in insertion/joint_states (a single joint "
            "is taken whatever its name)", read_only=True))
        self.declare_parameter("tendon_joints", [f"tendon_{k + 1}" for k in range(nt)],
                               descriptor("JointState names of the tendons in "
                                          "tendons/joint_states, tendon 1 first",
                                          read_only=True))
        names = tendon_joint_names(self.get_parameter("tendon_joints").value, nt)
        return str(self.get_parameter("insertion_joint").value), names

    def _current(self) -> dict:
        return {p: self.get_parameter(p).value
                for p in ("mode", "profile_times", "profile_depths", "profile_loop", "d_min",
                          "d_max", "payload_target")}

    def _check(self, values: dict) -> None:
        """Raise ValueError naming the bad parameter."""
        if values["mode"] not in MODES:
            msg = f"mode must be one of {MODES}, got {values['mode']!r}"
            raise ValueError(msg)
        if values["payload_target"] not in ("lift", "compliance"):
            msg = f"payload_target must be 'lift' or 'compliance', got {values['payload_target']!r}"
            raise ValueError(msg)
        if not 0.0 <= values["d_min"] <= values["d_max"] <= self.params.depth_limit:
            msg = (f"need 0 <= d_min <= d_max <= max depth = {self.params.depth_limit}, got "
                   f"d_min={values['d_min']}, d_max={values['d_max']}")
            raise ValueError(msg)
        DepthProfile(tuple(values["profile_times"]), tuple(values["profile_depths"]),
                     bool(values["profile_loop"]))

    def _on_set(self, changes) -> SetParametersResult:
        values = self._current()
        values.update({p.name: p.value for p in changes if p.name in values})
        try:
            self._check(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._cond:
            if any(p.name == "mode" for p in changes):  # a new mode starts from the axis
                self._goal = None
                self._setpoint = None
                self._t0 = time.monotonic()
            self._hyst.reset()
            self._cond.notify_all()
        self._replan.set()
        return SetParametersResult(successful=True)

    def _p(self, name: str):
        return self.get_parameter(name).value

    # -------------------------------------------------------------- inputs (executor)
    def _on_tendons(self, msg: JointState) -> None:
        """The measured tensions, by joint name; a message missing one is not used (a
        driver's NaN while its force sensor is silent, too), and said so on /diagnostics."""
        efforts, missing = joint_values(msg, self._tendon_joints, "effort")
        if missing:
            self._tensions_rejected += 1
            why = f"tendons/joint_states has no finite effort for {missing}: ignored"
            self._diag.set_values(tensions_rejected=self._tensions_rejected)
            self._diag.set_condition("tendons", WARN, why)  # until a readable message
            self.get_logger().warning(f"{why} ({self._tensions_rejected} ignored so far)",
                                      throttle_duration_sec=5.0)
            return
        tensions = np.maximum(np.array(efforts, dtype=float), 0.0)
        with self._cond:
            self._tensions = tensions
            self._cond.notify_all()
        self._diag.set_values(measured_tensions=tensions.tolist())
        self._diag.clear_condition("tendons")

    def _on_insertion(self, msg: JointState) -> None:
        """The measured depth, by joint name (tdct_ros/joint_states.py); a message without
        a finite position of the joint is not used, and said so on /diagnostics."""
        depth = single_joint(msg, self._insertion_joint, "position")
        if depth is None:
            self._insertion_rejected += 1
            why = (f"insertion/joint_states lacks a finite position of "
                   f"{self._insertion_joint!r} (joints {list(msg.name)}): ignored")
            self._diag.set_values(insertion_rejected=self._insertion_rejected)
            self._diag.set_condition("insertion", WARN, why)  # until a readable message
            self.get_logger().warning(f"{why} ({self._insertion_rejected} ignored so far)",
                                      throttle_duration_sec=5.0)
            return
        with self._cond:
            self._measured = depth
            self._cond.notify_all()
        self._diag.set_values(measured_depth=depth)
        self._diag.clear_condition("insertion")

    def _on_estimate(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force
        force = np.array([f.x, f.y, f.z], dtype=float)
        g = np.asarray(self.params.gravity, dtype=float)
        with self._cond:
            if not np.all(np.isfinite(force)) or not float(g @ g) > 0:
                self._estimate_error = f"invalid estimate {force.tolist()} (held)"
                return
            mass = mass_from_force(force, g)
            if mass < -0.005:  # noise around 0 is fine; a load pushing up is not a payload
                self._estimate_error = f"estimate is not a payload (mass {mass * 1e3:.1f} g)"
                return
            self._estimate_error = ""
            now = time.monotonic()
            self._estimates.append((now, max(mass, 0.0)))
            horizon = now - max(float(self._p("estimate_window")),
                                float(self._p("estimate_timeout")))
            self._estimates = [e for e in self._estimates if e[0] >= horizon]
            self._cond.notify_all()

    def _estimated_mass(self, now: float) -> tuple[float | None, str]:
        """Mean of the recent estimates, or (None, why)."""
        if self._estimate_error:
            return None, self._estimate_error
        if not self._estimates or now - self._estimates[-1][0] > float(self._p("estimate_timeout")):
            return None, "no fresh model/tip_wrench_estimate (held)"
        window = float(self._p("estimate_window"))
        recent = [m for t, m in self._estimates if t >= self._estimates[-1][0] - window]
        return float(np.mean(recent)), ""

    # -------------------------------------------------------------- planner thread
    def _plan_loop(self) -> None:
        while not self._stop.is_set():
            self._replan.wait(float(self._p("replan_period")))
            self._replan.clear()
            if self._stop.is_set():
                return
            try:
                self._plan_once()
            except Exception as exc:  # keep planning; say what happened
                self._diag.update(WARN, f"plan failed: {exc!r} (holding)")
                self.get_logger().error(f"plan failed: {exc!r}", throttle_duration_sec=2.0)

    def _plan_once(self) -> None:
        mode = self._p("mode")
        if mode not in PLANNED:
            return
        now = time.monotonic()
        with self._cond:
            tensions = None if self._tensions is None else self._tensions.copy()
            mass, why = (self._estimated_mass(now) if mode == "payload"
                         else (float(self._p("tip_mass")), ""))
        if tensions is None:
            self._diag.update(WARN, "waiting for tendons/joint_states")
            return
        if mass is None:
            self._diag.update(WARN, f"holding goal {self._goal}: {why}")
            return
        if not self._hyst.needs_plan(tensions, mass if mode != "compliance" else 0.0):
            return
        lo, hi = float(self._p("d_min")), float(self._p("d_max"))
        if mode == "compliance":
            out = depth_for_compliance(self.model, tensions, float(self._p("target_compliance")),
                                       d_min=lo, d_max=hi)
            goal, ok, reason = out.depth, True, out.message
            info = {"major_compliance": out.major}
        else:
            target = (float(self._p("target_compliance"))
                      if mode == "payload" and self._p("payload_target") == "compliance" else None)
            plan = payload_depth(self.model, tensions, mass, d_min=lo, d_max=hi,
                                 target_compliance=target)
            goal, ok, reason = plan.depth, plan.ok, plan.reason
            info = {"tip_mass": round(mass, 5), "y_tip": plan.y_tip,
                    "major_compliance": plan.major_compliance}
        if not ok:
            self._diag.update(WARN, f"holding goal {self._goal}: {reason}")
            return
        self._hyst.planned(tensions, mass if mode != "compliance" else 0.0)
        with self._cond:
            if self._p("mode") != mode:  # changed while planning
                return
            if self._hyst.accept(self._goal, goal):
                self._goal = float(np.clip(goal, lo, hi))
            self._plan_info = {"mode": mode, "goal": self._goal, "planned": goal,
                               "tensions": tensions.round(3).tolist(), **info}
        self._diag.update(OK, f"{mode}: goal {self._goal:.4f} m ({reason})", **self._plan_info)

    # -------------------------------------------------------------- publishing (executor)
    def _tick(self) -> None:
        now = time.monotonic()
        dt = now - self._last_tick
        self._last_tick = now
        mode = self._p("mode")
        lo, hi = float(self._p("d_min")), float(self._p("d_max"))
        with self._cond:
            if mode == "off":
                self._setpoint = None
                return
            if self._halt.halted:  # hold; once released, slew from where the axis is
                self._setpoint = None
                self._diag.update(WARN, f"{mode}: halted, no insertion setpoints")
                return
            if mode == "profile":
                prof = DepthProfile(tuple(self._p("profile_times")),
                                    tuple(self._p("profile_depths")), bool(self._p("profile_loop")))
                self._goal = float(np.clip(prof.depth_at(now - self._t0), lo, hi))
            if self._goal is None:
                return
            goal = float(np.clip(self._goal, lo, hi))
            if self._setpoint is None:  # slew from where the axis is, if known
                self._setpoint = goal if self._measured is None else self._measured
            self._setpoint = slew(self._setpoint, goal, float(self._p("max_speed")), dt)
            setpoint = self._setpoint
        self._pub.publish(Float64(data=setpoint))
        if mode == "profile":
            self._diag.update(OK, "following profile", setpoint=setpoint)

    def destroy_node(self) -> None:
        self._stop.set()
        self._replan.set()
        self._planner.join(timeout=5.0)
        self._inputs.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(StiffnessSchedulerNode, args, threads=1, name="stiffness_scheduler_node")


if __name__ == "__main__":
    main()
