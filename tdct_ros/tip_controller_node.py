"""Tip controller node: move the tip to a target pose and hold it, closed on the measured shape.

Node ``tip_controller`` (namespace /tdct), a thin adapter over
:mod:`tdct_model.tip_control` (the control law, no ROS):

* action ``tip_controller/move_tip`` (tdct_msgs/action/MoveTip): a target tip position
  and/or an orientation (theta_tip, or a tip direction in any bending plane); a bad goal
  (NaN, no target, an angle and a direction together, a zero direction, unknown mode, depth
  outside the limits) is accepted and aborted at once, before anything is commanded, with
  the reason (``bad goal: ...``) in the result (a rejection would carry no reason to the
  client); an unreachable target is aborted at once with the inverse's reason and nothing is commanded; otherwise the
  feed-forward is slewed in, then measure-and-correct cycles run until the measured tip is
  within tolerance (success; no more setpoints are sent, the drivers hold the last ones);
* topic ``tip/target`` (geometry_msgs/PoseStamped, ``tdct_base``): streaming targets for
  teleoperation, each replacing the last (and pre-empting a running goal), held with
  feedback until the next target, a goal, or a fault; the position is the target, the
  tangent of the orientation (R e3) gives a target tip angle unless the quaternion is all
  zeros (position only); with ``stream_orientation: direction`` R e3 is the tip direction
  and the position is not a target (pointing a camera); mode ``stream_insertion_mode``;
* commands ``tendons/tension_setpoint`` and ``insertion/setpoint`` at ``rate`` Hz while a
  target is active; reads ``shape/measured``, ``tendons/joint_states``,
  ``insertion/joint_states``, the drivers' ``/diagnostics`` and ``model/tip_wrench`` (the
  known load);
* stops (holds the last setpoints, sends no more) and aborts the goal with a reason when the
  measured shape is older than ``stale_timeout``, a driver reports a fault (a NaN tension or
  position in its joint states, joint states older than ``state_timeout``, or an ERROR on
  /diagnostics), or the target turns out to need inputs beyond the limits. The reaction
  time is the timeout plus one control period (:class:`tdct_model.tip_control.Watchdog`;
  shapes 0.3 s + 20 ms in config/sim.yaml and config/rig.yaml; joint states 0.4 / 0.3 s).
  While a target runs, receipts are timed in the control thread that acts on them, so a
  controller that was itself descheduled takes the shapes queued meanwhile before it judges
  their age; while idle, the thread takes its inputs every ``IDLE_WAKE_INTERVAL`` (0.1 s)
  in one round and times each by the middleware's receipt stamp, so a goal started during a
  stall sees the stall's true age.
* while ``halt`` (std_msgs/Bool, latched) is true: goals and targets end or are refused with
  the reason ``halted`` and nothing is commanded; false re-arms.

All the work runs on the node's control thread (``rate`` Hz while a target runs); callbacks
only store the latest message, so the executor never waits on a solve.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PoseStamped, Vector3, WrenchStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from tdct_msgs.action import MoveTip
from tdct_msgs.msg import RobotShape, TensionSetpoint

from tdct_model import DEFAULT_PARAMS_FILE, TDCTModel, load_params
from tdct_model.inverse import MODES
from tdct_model.kernel_warmup import describe as describe_warm_up
from tdct_model.kernel_warmup import warm_up_kernels as warm_kernels
from tdct_model.tip_control import (
    FEEDBACK_LAWS,
    POSE_ORIENTATIONS,
    ControlLimits,
    Inputs,
    Request,
    TargetRunner,
    TipControlLaw,
    TipGoal,
    Watchdog,
    pose_goal,
)

from . import cdr
from . import conversions as conv
from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .halt import HALTED_MESSAGE, REASON, subscribe_halt
from .joint_states import joint_values, single_joint, tendon_joint_names
from .node_support import LATCHED_QOS, descriptor, run_node
from .thread_served import ThreadServedGroup, received_monotonic

__all__ = ["DRIVER_PREFIXES", "TipControllerNode", "goal_from_pose", "main"]

INPUT_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
DRIVER_PREFIXES = ("tdct/tendon_driver/", "tdct/insertion_driver/")
FEEDBACK_PERIOD = 0.1  # s
# while no target runs, the control thread wakes at most this often and takes what came
# meanwhile in one round (a wake per message of its four 50 Hz inputs was most of an idle
# controller's CPU); a goal, a target or a halt wakes it at once. The inputs' queues
# (INPUT_QOS depth 5 at 50 Hz) hold what comes in that time; only the newest of each
# matters while idle.
IDLE_WAKE_INTERVAL = 0.1  # s
SHAPE, TENDONS, INSERTION = "shape/measured", "tendons/joint_states", "insertion/joint_states"


STREAM_ORIENTATIONS = POSE_ORIENTATIONS


def goal_from_pose(msg: PoseStamped, mode: str, depth: float, defaults: dict[str, float], *,
                   frame: str = "tdct_base", orientation: str = "angle") -> TipGoal:
    """A streaming target -> TipGoal (:func:`tdct_model.tip_control.pose_goal`: R e3 of the
    quaternion as theta_tip, or as the direction alone). Raises: ValueError (wrong frame,
    NaN)."""
    if msg.header.frame_id not in ("", frame):
        errmsg = f"tip/target must be in {frame!r}, got frame {msg.header.frame_id!r}"
        raise ValueError(errmsg)
    p, q = msg.pose.position, msg.pose.orientation
    return pose_goal([p.x, p.y, p.z], [q.x, q.y, q.z, q.w], mode, depth, defaults,
                     orientation=orientation)


def _check_choices(p: dict[str, Any]) -> None:
    """The parameters a descriptor cannot range-check. Raises: ValueError naming the field."""
    for name, allowed in (("feedback", FEEDBACK_LAWS), ("stream_orientation",
                          STREAM_ORIENTATIONS), ("stream_insertion_mode", MODES)):
        if p[name] not in allowed:
            msg = f"{name} must be one of {', '.join(allowed)}, got {p[name]!r}"
            raise ValueError(msg)
    if p["max_frames"] < p["frames"]:
        msg = f"max_frames ({p['max_frames']}) must be >= frames ({p['frames']})"
        raise ValueError(msg)


# what a halted driver's /diagnostics status says
HALTED_MARK = HALTED_MESSAGE.split(":")[0]


class TipControllerNode(Node):
    """Node ``tip_controller``: MoveTip action, tip/target stream, setpoints, diagnostics."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("tip_controller", **kwargs)
        p = self._declare_parameters()
        robot_file = p["robot_params_file"] or str(DEFAULT_PARAMS_FILE)
        params = load_params(Path(robot_file))
        self.n = params.n_tendons
        _check_choices(p)
        self._tendon_joints = tendon_joint_names(p["tendon_joints"], self.n)
        self.limits = ControlLimits(
            max_tension=p["max_tension"], min_depth=p["min_depth"],
            max_depth=min(p["max_depth"], params.depth_limit), tension_rate=p["tension_rate"],
            depth_rate=p["depth_rate"])
        self.law = TipControlLaw(TDCTModel(params), self.limits, feedback=p["feedback"],
                                 gain=p["gain"])  # (warmed up by the control thread: _run)
        self.p = p
        self._lock = threading.Lock()
        # the targets' state machine (pending, running, their ends): tdct_model.tip_control
        self._runner = TargetRunner(self.law, self.limits, on_finish=self._log_end,
                                    servo_options={
                                        "frames": p["frames"], "max_frames": p["max_frames"],
                                        "tension_tolerance": p["tension_tolerance"],
                                        "depth_tolerance": p["depth_tolerance"],
                                        "settle_delay": p["settle_delay"]})
        self._shape: tuple[np.ndarray, np.ndarray, float, float] | None = None  # s, P, stamp, rx
        # shapes not yet fed to the servo (a stalled tick gets the whole burst, not the last)
        self._new_shapes: deque[tuple[np.ndarray, np.ndarray, float, float]] = deque(maxlen=25)
        self._tendons: tuple[np.ndarray, float, float] | None = None  # tau, stamp, received
        self._depth: tuple[float, float, float] | None = None
        self._faults: dict[str, str] = {}
        # receipt times (monotonic, taken in the control thread that acts on them)
        self._watchdog = Watchdog({SHAPE: p["stale_timeout"], TENDONS: p["state_timeout"],
                                   INSERTION: p["state_timeout"]})
        self._tip_force = np.zeros(3)
        self._tip_moment = np.zeros(3)
        self.status = ""
        self.stopping = threading.Event()

        # the inputs are taken by the control thread itself, outside the executor (which
        # keeps only the action and the diagnostics timer): a MultiThreadedExecutor here
        # left the 50 Hz shape stream 1.9 s behind under load
        self._inputs = ThreadServedGroup(self.context)
        g = self._inputs
        g.subscribe(self, RobotShape, "shape/measured", self._on_shape, INPUT_QOS,
                    raw=True)  # (read straight from the CDR: cdr.py)
        g.subscribe(self, JointState, "tendons/joint_states", self._on_tendons, INPUT_QOS)
        g.subscribe(self, JointState, "insertion/joint_states", self._on_insertion, INPUT_QOS)
        g.subscribe(self, DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        g.subscribe(self, WrenchStamped, "model/tip_wrench", self._on_tip_wrench, LATCHED_QOS)
        g.subscribe(self, PoseStamped, "tip/target", self._on_target, 10)
        self._halt = subscribe_halt(self, lambda _halted: self._inputs.wake())
        self._pub_tau = self.create_publisher(TensionSetpoint, "tendons/tension_setpoint", 10)
        self._pub_depth = self.create_publisher(Float64, "insertion/setpoint", 10)
        self._diag = DiagnosticsUpdater(self, "tdct/tip_controller", "tip controller",
                                        p["diagnostics_period"],
                                        callback_group=MutuallyExclusiveCallbackGroup())
        # until the first measured shape the controller cannot close the loop: say so, so a
        # user (or a test) knows when goals can succeed
        self._awaited = self._watchdog.missing()  # inputs never received; [] = ready
        self._diag.update(WARN, "waiting for " + ", ".join(self._awaited))
        self._action = ActionServer(
            self, MoveTip, "tip_controller/move_tip", self._execute,
            goal_callback=self._on_goal, cancel_callback=lambda _g: CancelResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup())
        self._thread = threading.Thread(target=self._run, name="tip-control", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"tip controller: {p['feedback']} feedback at {p['rate']:g} Hz, tensions <= "
            f"{self.limits.max_tension:g} N, depth [{self.limits.min_depth:g}, "
            f"{self.limits.max_depth:g}] m")

    def _declare_parameters(self) -> dict[str, Any]:
        ro = {"read_only": True}
        values: dict[str, Any] = {}

        def declare(name: str, default: Any, desc: Any) -> None:
            values[name] = self.declare_parameter(name, default, desc).value

        declare("robot_params_file", "", descriptor(
            "Robot parameter YAML of the controller's model ('' = packaged)", **ro))
        declare("feedback", "jacobian", descriptor(
            "Feedback law: jacobian (error through the exact tip Jacobian) | resolve "
            "(re-solve the inverse at a corrected target)", **ro))
        declare("gain", 1.0, descriptor(
            "Fraction of the measured error corrected per step", fmin=0.01, fmax=1.0, **ro))
        declare("rate", 50.0, descriptor("Control rate [Hz]", fmin=1.0, fmax=500.0, **ro))
        declare("frames", 12, descriptor(
            "Measured shapes averaged per check (noise / sqrt(frames))", imin=1, imax=500,
            **ro))
        declare("max_frames", 48, descriptor(
            "A check averages up to this many shapes until its standard error is half the "
            "tolerance, before it settles or corrects (>= frames)", imin=1, imax=5000, **ro))
        declare("max_tension", 9.5, descriptor(
            "Tension limit [N] (below the tendon driver's cut-off)", fmin=0.01, fmax=200.0,
            **ro))
        declare("min_depth", 0.0, descriptor("Depth limit, low [m]", fmin=0.0, fmax=1.0, **ro))
        declare("max_depth", 0.16, descriptor("Depth limit, high [m]", fmin=0.0, fmax=1.0,
                                              **ro))
        declare("tension_rate", 20.0, descriptor(
            "Tension slew limit [N/s]", fmin=1e-3, fmax=1e4, **ro))
        declare("depth_rate", 0.005, descriptor(
            "Depth slew limit [m/s] (the insertion axis' speed)", fmin=1e-6, fmax=1.0, **ro))
        declare("tension_tolerance", 0.05, descriptor(
            "Actuators count as arrived within this tension [N]", fmin=1e-4, fmax=10.0, **ro))
        declare("depth_tolerance", 2e-4, descriptor(
            "Actuators count as arrived within this depth [m]", fmin=1e-7, fmax=0.1, **ro))
        declare("settle_delay", 0.04, descriptor(
            "Shapes stamped less than this after the actuators arrived are not used [s]",
            fmin=0.0, fmax=10.0, **ro))
        declare("position_tolerance", 5e-4, descriptor(
            "Default success tolerance, tip position [m]", fmin=1e-6, fmax=0.1, **ro))
        declare("angle_tolerance", math.radians(0.15), descriptor(
            "Default success tolerance, tip angle [rad]", fmin=1e-6, fmax=1.0, **ro))
        declare("goal_timeout", 60.0, descriptor(
            "Default goal timeout [s] (the insertion axis moves 5 mm/s)", fmin=0.1,
            fmax=3600.0, **ro))
        declare("stale_timeout", 0.3, descriptor(
            "A measured shape older than this stops the controller [s]",
            fmin=0.01, fmax=10.0, **ro))
        declare("state_timeout", 0.3, descriptor(
            "Joint states older than this are a driver fault [s]", fmin=0.01, fmax=10.0, **ro))
        declare("insertion_joint", "insertion", descriptor(
            "JointState name of the depth in insertion/joint_states (a one-joint message is "
            "taken whatever its name)", **ro))
        declare("tendon_joints", ["tendon_1", "tendon_2", "tendon_3", "tendon_4"], descriptor(
            "JointState names of the tendons in tendons/joint_states, tendon 1 first", **ro))
        declare("stream_orientation", "angle", descriptor(
            "What the orientation of a tip/target pose asks for: angle (its tangent R e3 as "
            "theta_tip, with the position) | direction (R e3 as the tip direction; the "
            "position is not a target)", **ro))
        declare("stream_insertion_mode", "free", descriptor(
            f"Insertion mode of tip/target targets: {' | '.join(MODES)}", **ro))
        declare("diagnostics_period", 1.0, descriptor(
            "/diagnostics period [s]", fmin=0.01, fmax=60.0, **ro))
        return values

    # ------------------------------------------------------------------ callbacks (store)
    def _received(self, info: Any) -> float:
        """When an input came (monotonic): taken now while a target runs (see the module's
        docstring), by the middleware's stamp while idle inputs are taken in batches."""
        if self._inputs.min_wake_interval:
            return received_monotonic(info)
        return time.monotonic()

    def _on_shape(self, data: bytes, info: Any) -> None:
        try:
            sec, nsec, _, s, pos, _ = cdr.robot_shape_from_bytes(data)
        except ValueError as exc:
            self.get_logger().warn(f"shape/measured not readable: {exc}",
                                   throttle_duration_sec=5.0)
            return
        with self._lock:
            self._shape = (s, pos, sec + nsec * 1e-9, self._received(info))
            self._new_shapes.append(self._shape)
            self._watchdog.feed(SHAPE, self._shape[3])
        self._note_ready()

    def _note_ready(self) -> None:
        """Say 'idle' once every input arrived, and until then which are still awaited (a
        goal fails as stale before), so a user (or a test) knows when goals can succeed."""
        with self._lock:
            if not self._awaited:  # every input arrived before: said already
                return
            missing = self._watchdog.missing()
            changed = missing != self._awaited
            self._awaited = missing
        if not changed:
            return
        if missing:
            self._diag.update(WARN, "waiting for " + ", ".join(missing))
        else:
            self._diag.update(OK, "idle")

    def _on_tendons(self, msg: JointState, info: Any) -> None:
        efforts, bad = joint_values(msg, self._tendon_joints, "effort")
        tau = np.array([math.nan if e is None else e for e in efforts])
        pos_ok = all(math.isfinite(x) for x in msg.position)
        with self._lock:
            self._tendons = (tau, conv.stamp_seconds(msg.header.stamp), self._received(info))
            self._watchdog.feed(TENDONS, self._tendons[2])
            if bad:
                self._faults["tendons"] = f"no tension reading on {', '.join(bad)}"
            elif not pos_ok:
                self._faults["tendons"] = "a tendon axis reports no position"
            else:
                self._faults.pop("tendons", None)
        self._note_ready()

    def _on_insertion(self, msg: JointState, info: Any) -> None:
        d = single_joint(msg, self.p["insertion_joint"], "position")
        d = math.nan if d is None else d
        with self._lock:
            self._depth = (d, conv.stamp_seconds(msg.header.stamp), self._received(info))
            self._watchdog.feed(INSERTION, self._depth[2])
            if math.isfinite(d):
                self._faults.pop("insertion", None)
            else:
                self._faults["insertion"] = (f"the insertion axis reports no position (joint "
                                             f"{self.p['insertion_joint']!r})")
        self._note_ready()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        with self._lock:
            for st in msg.status:
                if not st.name.startswith(DRIVER_PREFIXES):
                    continue
                key = f"diag:{st.name}"
                if HALTED_MARK in st.message:
                    # a driver that is halted refuses setpoints: a goal cannot move, even
                    # if this node's own halt subscription has not heard the halt (yet)
                    self._faults[key] = REASON
                elif st.level == ERROR:
                    self._faults[key] = f"{st.name}: {st.message}"
                else:
                    self._faults.pop(key, None)

    def _on_tip_wrench(self, msg: WrenchStamped) -> None:
        f, m = conv.wrench_to_arrays(msg.wrench)
        if np.all(np.isfinite(f)) and np.all(np.isfinite(m)):
            with self._lock:
                self._tip_force, self._tip_moment = f, m

    def _on_target(self, msg: PoseStamped) -> None:
        p = self.p
        try:
            goal = goal_from_pose(msg, p["stream_insertion_mode"], 0.0, p,
                                  orientation=p["stream_orientation"])
        except ValueError as exc:
            self.get_logger().warning(f"tip/target refused: {exc}", throttle_duration_sec=2.0)
            self._diag.update(WARN, f"tip/target refused: {exc}")
            return
        self._submit(Request(goal, math.inf, "stream"))

    def _submit(self, req: Request) -> None:
        self._runner.submit(req)
        self._inputs.wake()

    # ------------------------------------------------------------------ action
    def _goal_from_request(self, g: Any) -> TipGoal:
        p = self.p
        mode = g.insertion_mode or "free"
        with self._lock:
            force, moment = self._tip_force.copy(), self._tip_moment.copy()
        if mode == "fixed" and not (self.limits.min_depth <= g.insertion_depth
                                    <= self.limits.max_depth):
            msg = (f"insertion_depth {g.insertion_depth!r} m outside the depth limits "
                   f"[{self.limits.min_depth!r}, {self.limits.max_depth!r}] m")
            raise ValueError(msg)
        for name in ("position_tolerance", "angle_tolerance", "timeout"):
            v = getattr(g, name)
            if not (math.isfinite(v) and v >= 0):
                msg = f"{name} must be >= 0 (0 = default), got {v!r}"
                raise ValueError(msg)
        pos, dirn = g.target_position, g.target_direction
        return TipGoal(
            position=np.array([pos.x, pos.y, pos.z]) if g.use_position else None,
            angle=g.target_angle if g.use_angle else None,
            direction=np.array([dirn.x, dirn.y, dirn.z]) if g.use_direction else None,
            mode=mode,
            depth=g.insertion_depth if mode == "fixed" else None,
            position_tolerance=g.position_tolerance or p["position_tolerance"],
            angle_tolerance=g.angle_tolerance or p["angle_tolerance"],
            tip_force=force, tip_moment=moment)

    def _on_goal(self, request: Any) -> GoalResponse:
        """Accept every goal: a bad one is refused in :meth:`_execute` at once (aborted
        before anything is commanded), so its reason reaches the client in the result: a
        REJECT carries no reason (``ros2 action send_goal`` prints only "Goal was
        rejected.")."""
        try:
            self._goal_from_request(request)
        except ValueError as exc:
            self.get_logger().warning(f"move_tip goal refused: {exc}")
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle: Any) -> MoveTip.Result:
        result = MoveTip.Result()
        try:
            goal = self._goal_from_request(goal_handle.request)
        except ValueError as exc:  # refused: nothing is commanded, the reason is the result's
            self._fill_result(result, Request(None, 0.0, reason=f"bad goal: {exc}"))
            goal_handle.abort()
            return result
        timeout = goal_handle.request.timeout or self.p["goal_timeout"]
        req = Request(goal, timeout, "goal")
        self._submit(req)
        feedback = MoveTip.Feedback()
        while not req.done.wait(FEEDBACK_PERIOD):
            if goal_handle.is_cancel_requested:
                req.cancel = True
                self._inputs.wake()
            servo = req.servo
            if servo is not None:
                feedback.phase = servo.phase
                feedback.position_error, feedback.angle_error = servo.last_errors
                goal_handle.publish_feedback(feedback)
        self._fill_result(result, req)
        if req.success:
            goal_handle.succeed()
        elif req.cancel and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    def _fill_result(self, result: Any, req: Request) -> None:
        result.success, result.reason = req.success, req.reason
        result.elapsed = req.elapsed
        servo = req.servo
        if servo is None:
            result.position_error = result.angle_error = result.measured_angle = math.nan
            result.insertion_depth = result.feedforward_depth = math.nan
            result.measured_position = Point(x=math.nan, y=math.nan, z=math.nan)
            result.measured_direction = Vector3(x=math.nan, y=math.nan, z=math.nan)
            return
        result.position_error, result.angle_error = servo.errors
        tip = servo.tip
        if tip is not None:
            result.measured_position = Point(x=float(tip.position[0]), y=float(tip.position[1]),
                                             z=float(tip.position[2]))
            result.measured_angle = tip.angle
            t = tip.direction
            result.measured_direction = Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2]))
        else:
            result.measured_position = Point(x=math.nan, y=math.nan, z=math.nan)
            result.measured_angle = math.nan
            result.measured_direction = Vector3(x=math.nan, y=math.nan, z=math.nan)
        result.tendon_tensions = servo.command.tensions.tolist()
        result.insertion_depth = servo.command.depth
        result.feedforward_tensions = servo.feedforward.tensions.tolist()
        result.feedforward_depth = servo.feedforward.depth
        result.corrections = servo.corrections

    def _log_end(self, req: Request) -> None:
        # (one call site per severity: rclpy refuses a severity change at a call site)
        if req.success:
            self.get_logger().info(f"{req.source} succeeded: {req.reason}")
        else:
            self.get_logger().warning(f"{req.source} ended: {req.reason}")

    # ------------------------------------------------------------------ control thread
    def _fault(self, now: float) -> str:
        """Why the controller must stop now ('' = fine). Caller holds the lock."""
        if self._halt.halted or REASON in self._faults.values():
            return REASON
        for name, age, timeout in self._watchdog.expired(now):
            old = "none received" if math.isinf(age) else f"{age:.2f} s old"
            if name == SHAPE:
                return f"measurement stale: {name} {old} (stale_timeout {timeout:g} s)"
            return f"driver fault: {name} stale, {old} (state_timeout {timeout:g} s)"
        if self._faults:
            return "driver fault: " + "; ".join(sorted(self._faults.values()))
        return ""

    def _run(self) -> None:
        # warm-up here, not while building: the node's topics are matched (discovery runs)
        # and its first status is out meanwhile; inputs and goals queue until it is done
        # (measured in the suite: its joint states reached it 1.1 s after a warm-up done
        # before its subscriptions existed)
        try:  # every kernel first (a fresh install compiles them, one process at a time)
            said = describe_warm_up(warm_kernels(self.law.model, stop=self.stopping.is_set))
            if said:
                self.get_logger().info(said)
        except Exception as exc:  # (the first solves then compile)
            self.get_logger().warning(f"kernel warm-up failed: {exc!r}")
        try:
            self.law.warm_up(stop=self.stopping.is_set)  # (a stop ends it between paths)
        except Exception as exc:  # (the first goal then pays for it)
            self.get_logger().warning(f"warm-up failed: {exc!r}")
        period = 1.0 / self.p["rate"]
        next_tick = time.monotonic()
        runner = self._runner
        while not self.stopping.is_set():
            if not self._take_inputs(next_tick):
                break
            req = runner.take()
            with self._lock:
                tendons, depth = self._tendons, self._depth
                now = time.monotonic()
                fault = self._fault(now) if (runner.running or req is not None) else ""
            if self.stopping.is_set():
                break
            try:
                if req is not None:
                    held = runner.held(None if tendons is None else tendons[0],
                                       None if depth is None else depth[0])
                    runner.start(req, held, fault)
                    continue
                if not runner.running:  # idle: no tick (it would send nothing)
                    self._keep_newest_shape()
                    next_tick = now
                    continue
                if now < next_tick:
                    continue
                next_tick = max(next_tick + period, now)
                with self._lock:
                    shapes = list(self._new_shapes)
                    self._new_shapes.clear()
                actuation = None
                if tendons is not None and depth is not None:
                    actuation = (tendons[0], depth[0], min(tendons[1], depth[1]))
                self._act(runner.tick(period, fault, shapes, actuation=actuation,
                                      on_bad_shape=self._bad_shape))
            except Exception as exc:  # a failing solve must not kill the thread
                self.get_logger().error(f"control step failed: {exc!r}")
                if runner.stop(f"control step failed: {exc}"):
                    self._diag.update(ERROR, f"stopped: control step failed: {exc}")

    def _take_inputs(self, next_tick: float) -> bool:
        """Run the input callbacks (in this thread): until the next tick while a target
        runs, in one round every IDLE_WAKE_INTERVAL while idle. False: stop the thread."""
        idle = not self._runner.running
        self._inputs.min_wake_interval = IDLE_WAKE_INTERVAL if idle else 0.0
        wait = IDLE_WAKE_INTERVAL if idle else max(0.0, next_tick - time.monotonic())
        try:
            self._inputs.spin_once(wait)
        except Exception as exc:
            if self.stopping.is_set() or not self.context.ok():
                return False
            self.get_logger().error(f"input callback failed: {exc!r}")
        return True

    def _keep_newest_shape(self) -> None:
        """Idle: the servo of the next target starts from the newest shape, not a backlog."""
        with self._lock:
            while len(self._new_shapes) > 1:
                self._new_shapes.popleft()

    def _bad_shape(self, exc: ValueError) -> None:
        self.get_logger().warning(f"measured shape skipped: {exc}", throttle_duration_sec=2.0)

    def _act(self, step: Any) -> None:
        """Send what a tick asks for, and say it on /diagnostics."""
        if step.command is not None:
            self._publish(step.command)
            pe, ae = step.errors
            self._diag.update(OK, step.phase, position_error=pe, angle_error=ae,
                              corrections=step.corrections)
        elif step.stopped:
            self._diag.update(ERROR, f"stopped: {step.stopped}")
        elif step.settled:
            self._diag.update(OK, "settled, holding the last setpoints")

    def _publish(self, cmd: Inputs) -> None:
        msg = TensionSetpoint()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.tensions = [float(x) for x in cmd.tensions]
        self._pub_tau.publish(msg)
        self._pub_depth.publish(Float64(data=float(cmd.depth)))

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self) -> None:
        self.stopping.set()
        self._inputs.wake()
        if self._thread.is_alive():
            self._thread.join(5.0)
        self._runner.close("controller shutting down")
        self._action.destroy()
        if not self._thread.is_alive():
            self._inputs.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    # the MoveTip execute callback waits for its goal: it needs threads of its own
    run_node(TipControllerNode, args, threads=3, name="tip_controller_node")


if __name__ == "__main__":
    main()
