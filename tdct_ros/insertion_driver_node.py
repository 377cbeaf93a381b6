"""Insertion driver node: the linear axis that slides the Nitinol backbone (depth d).

Node ``insertion_driver`` (namespace /tdct), a lifecycle node (:mod:`tdct_ros.managed_driver`):
``configure`` opens the drive and reads its identity, ``activate`` enables it, ``deactivate``
ends the running move, stops the axis and switches its power stage off (setpoints and goals
refused while inactive), ``cleanup`` closes it; ``autostart`` (default true) goes to active on
its own. The axis runs in an :class:`~tdct_ros.axis_worker.AxisWorker` thread (transitions,
state polling, fault latch, state watchdog, reconnect); ROS callbacks only hand it moves.

* publishes ``insertion/joint_states`` (sensor_msgs/JointState, name ``insertion``, position =
  depth d [m], velocity [m/s]; NaN while there is no fresh state) and one /diagnostics status
  (``tdct/insertion_driver/insertion``);
* subscribes ``insertion/setpoint`` (std_msgs/Float64, m, streaming): move there at the axis'
  profile velocity; a new setpoint replaces the running move;
* action ``~/move`` (tdct_msgs/action/MoveAxis): move and wait with feedback; ``max_velocity``
  0 means the configured ``max_velocity``, a lower value is followed by streaming a ramp of
  targets; cancel stops the axis; the result says why a move failed;
* subscribes ``halt`` (std_msgs/Bool, latched; :mod:`tdct_ros.halt`): true stops the axis at
  once, ends the running move (a goal aborts with ``halted``) and refuses setpoints and goals
  with ``halted``; false re-arms;
* service ``~/enable`` (std_srvs/Trigger): clear a latched drive fault and re-enable.

Soft limits are [min_position, max_position] clamped to [0, L] of the robot
(``robot_params_file``; '' = the packaged tdct_model parameters). A target outside them is
refused (setpoint: log + WARN; action: success false with the reason); nothing is sent.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterException
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from tdct_msgs.action import MoveAxis

from hw_drivers.axes.motion import move_time
from hw_drivers.errors import LimitError
from hw_drivers.interfaces import AxisState
from hw_drivers.registry import SimulatorHandle, create, start_simulator
from tdct_model import load_params

from .axis_driver import check_axis_parameters, close_axes, declare_axis_parameters
from .axis_worker import UNCONFIGURED, AxisWorker
from .diagnostics import ERROR, WARN, DiagnosticsUpdater
from .halt import REASON, subscribe_halt
from .managed_driver import ManagedDriver
from .node_support import Backoff, descriptor, run_node
from .thread_served import InputThread

__all__ = ["BACKENDS", "InsertionDriverNode", "main"]

BACKENDS = ("canopen402", "zaber")
FEEDBACK_PERIOD = 0.05  # s


@dataclass(eq=False)
class _Move:
    """One move handed to the worker; ``done`` is set with the outcome."""

    target: float
    speed: float
    source: str
    done: threading.Event = field(default_factory=threading.Event)
    cancel: bool = False
    success: bool = False
    canceled: bool = False
    message: str = ""
    final_position: float = math.nan
    # worker side
    commanded: float | None = None
    last_command: float = 0.0
    deadline: float = math.inf
    seen_moving: bool = False  # the axis moved since the final target was sent


class InsertionDriverNode(ManagedDriver):
    """Node ``insertion_driver``: insertion axis, joint state, setpoints, move action."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("insertion_driver", **kwargs)
        try:
            p = self._declare_parameters()
            self._declare_autostart()
        except ParameterException as exc:
            raise ValueError(str(exc)) from exc
        check_axis_parameters(p, BACKENDS)
        self.backend: str = p["backend"]
        self.min_position, self.max_position = self._limits(p)
        self.max_velocity = float(p["max_velocity"])
        self.acceleration = float(p["acceleration"])
        config = self._axis_config(p)

        self.simulator: SimulatorHandle | None = None
        self.worker: AxisWorker | None = None
        self._action: ActionServer | None = None
        self._lock = threading.Lock()
        self._move: _Move | None = None
        self._closed = False
        try:
            if p["simulate"]:
                self.simulator = start_simulator("axis", self.backend, **config)
                config = self.simulator.config  # the real driver, pointed at the simulator
            self.axis = create("axis", self.backend, **config)
            self._setup(p)
        except BaseException:  # e.g. SIGINT during start-up: stop what was started
            self.close()
            raise
        self.get_logger().info(
            f"insertion axis, backend {self.backend}"
            + (" (simulated)" if p["simulate"] else "")
            + f", limits [{self.min_position:.4g}, {self.max_position:.4g}] m"
            + ("" if self.autostart else "; autostart off: waiting for configure"))
        self._start_lifecycle(Backoff(p["reconnect_delay"], p["reconnect_max_delay"]))

    def _setup(self, p: dict[str, Any]) -> None:
        """Worker, ROS entities; starts the worker."""
        self.tolerance = max(float(p["position_tolerance"]),
                             1.0 / abs(self.axis.config.counts_per_m))
        period = 1.0 / p["rate"]
        # a commanded axis that shows no motion this long after the command never started
        self._start_grace = max(0.25, 3.0 * period + float(p["timeout"]))
        diag = DiagnosticsUpdater(self, "tdct/insertion_driver/insertion",
                                  hardware_id=self._hardware_id(p),
                                  period=p["diagnostics_period"])
        self._state_rate = diag.watch_rate("insertion/joint_states", p["min_state_rate"])
        self.halt = subscribe_halt(self)
        self.worker = worker = AxisWorker(
            axis=self.axis, name="insertion", diag=diag,
            logger=self.get_logger().get_child("insertion"), period=period,
            state_timeout=p["state_timeout"],
            backoff=Backoff(p["reconnect_delay"], p["reconnect_max_delay"]),
            control=self._control, on_failure=self._on_axis_failure, halt=self.halt,
            initial=UNCONFIGURED, after_cycle=self._publish_state)  # (no executor timer)
        worker.set_values(min_position=self.min_position, max_position=self.max_position)

        self._pub = self.create_publisher(JointState, "insertion/joint_states", 10)
        # setpoints on a thread of their own: in the MultiThreadedExecutor the action needs, a
        # 50 Hz setpoint stream kept rclpy's spin loop busy (one core, measured: 0.06 -> 0.99
        # cores), starving the axis worker (joint states at 2 Hz); the executor keeps only
        # the action, the services and the timers
        self._inputs = InputThread(self, "insertion-inputs")
        self._inputs.subscribe(Float64, "insertion/setpoint", self._on_setpoint, 10)
        self._inputs.start()
        group = ReentrantCallbackGroup()
        self._action = ActionServer(self, MoveAxis, "~/move", self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=lambda _goal: CancelResponse.ACCEPT,
                                    callback_group=group)
        self.create_service(Trigger, "~/enable", self._on_enable, callback_group=group)
        worker.start()

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> dict[str, Any]:
        ro = {"read_only": True}
        values: dict[str, Any] = {}

        def declare(name: str, default: Any, desc: Any) -> None:
            values[name] = self.declare_parameter(name, default, desc).value

        declare("robot_params_file", "", descriptor(
            "Robot parameter YAML for the deepest insertion (max_depth, else L; '' = "
            "packaged tdct_model parameters)", **ro))
        path = values["robot_params_file"]
        try:
            self.depth_limit = float((load_params(path) if path else load_params()).depth_limit)
        except (OSError, KeyError, TypeError) as exc:
            msg = f"robot_params_file {path!r}: {exc}"
            raise ValueError(msg) from exc
        declare("backend", "canopen402", descriptor(
            f"Axis backend: {' | '.join(BACKENDS)}", **ro))
        declare("simulate", False, descriptor(
            "Start the backend's simulator and point the real driver at it", **ro))
        declare("invert", False, descriptor(
            "Device counts run opposite to the insertion direction", **ro))
        declare("min_position", 0.0, descriptor(
            "Soft limit [m], clamped to >= 0", fmin=-1.0, fmax=1.0, **ro))
        declare("max_position", self.depth_limit, descriptor(
            "Soft limit [m], clamped to <= L (default L)", fmin=-1.0, fmax=10.0, **ro))
        declare("max_velocity", 0.005, descriptor(
            "Axis profile velocity [m/s]", fmin=1e-6, fmax=1.0, **ro))
        declare("acceleration", 0.05, descriptor(
            "Axis profile acceleration [m/s^2]", fmin=1e-6, fmax=100.0, **ro))
        declare("node_id", 5, descriptor("CANopen node ID (canopen402)", imin=1, imax=127, **ro))
        declare("port", "/dev/ttyUSB0", descriptor(
            "Serial port (zaber; prefer /dev/serial/by-id/...)", **ro))
        declare("baudrate", 115200, descriptor(
            "Serial baud rate (zaber)", imin=300, imax=4_000_000, **ro))
        declare("device_number", 1, descriptor("Zaber device number", imin=1, imax=99, **ro))
        declare("axis_number", 1, descriptor("Zaber axis number", imin=1, imax=9, **ro))
        declare("home_on_enable", True, descriptor(
            "Zaber: home at enable when the stage has no reference (check clearance!)", **ro))
        declare("position_tolerance", 1e-5, descriptor(
            "A move has reached its target within this [m]", fmin=0.0, fmax=0.01, **ro))
        declare("rate", 50.0, descriptor(
            "State publish and polling rate [Hz]", fmin=1.0, fmax=500.0, **ro))
        declare("min_state_rate", 10.0, descriptor(
            "insertion/joint_states slower than this is a WARN; at most rate; 0 = not judged "
            "[Hz]", fmin=0.0, fmax=500.0, **ro))
        declare_axis_parameters(declare)
        return values

    def _limits(self, p: dict[str, Any]) -> tuple[float, float]:
        lo = max(0.0, float(p["min_position"]))
        hi = min(self.depth_limit, float(p["max_position"]))
        if (lo, hi) != (p["min_position"], p["max_position"]):
            self.get_logger().warning(
                f"soft limits [{p['min_position']}, {p['max_position']}] m clamped to "
                f"[{lo}, {hi}] m (0 <= d <= max depth = {self.depth_limit} m)")
        if not lo < hi:
            msg = f"soft limits empty after clamping to [0, max depth = {self.depth_limit}]: [{lo}, {hi}]"
            raise ValueError(msg)
        return lo, hi

    def _axis_config(self, p: dict[str, Any]) -> dict[str, Any]:
        config = {k: p[k] for k in ("screw_lead", "counts_per_rev", "gear_ratio", "invert",
                                     "max_velocity", "acceleration", "timeout")}
        config.update(name="insertion", min_position=self.min_position,
                      max_position=self.max_position)
        if self.backend == "canopen402":
            config.update(interface=p["can_interface"], channel=p["can_channel"],
                          node_id=p["node_id"], heartbeat_period=p["heartbeat_period"],
                          tpdo_period=p["tpdo_period"])
        else:
            config.update(port=p["port"], baudrate=p["baudrate"], device=p["device_number"],
                          axis=p["axis_number"], home_on_enable=p["home_on_enable"])
        return config

    def _hardware_id(self, p: dict[str, Any]) -> str:
        if self.backend == "canopen402":
            return f"canopen402 {p['can_interface']}:{p['can_channel']} node {p['node_id']}"
        return f"zaber {self.axis.config.port} device {p['device_number']}"

    # -- moves -----------------------------------------------------------------------------
    def _check_target(self, position: float) -> None:
        """Raises: LimitError (the reason) for a target the axis must not get."""
        if not math.isfinite(position):
            msg = f"target {position!r} is not a finite number"
            raise LimitError(msg)
        if not self.min_position <= position <= self.max_position:
            msg = (f"target {position:.6g} m outside soft limits [{self.min_position:.6g}, "
                   f"{self.max_position:.6g}] m (0 <= d <= max depth = {self.depth_limit:.6g} m)")
            raise LimitError(msg)

    def _submit(self, target: float, speed: float, source: str) -> _Move:
        """Hand a move to the worker, replacing the running one.

        Raises: LimitError outside the limits; RuntimeError while halted or the axis is not
        ready.
        """
        if self.halt.halted:
            raise RuntimeError(REASON)
        if not self.active:
            msg = (f"the node is {self.lifecycle_state} (lifecycle); moves are taken only "
                   "while active")
            raise RuntimeError(msg)
        self._check_target(target)
        if not self.worker.healthy:
            msg = "axis not ready (disconnected, faulted or no state); see /diagnostics"
            raise RuntimeError(msg)
        move = _Move(target=float(target), speed=float(speed), source=source)
        with self._lock:
            old = self._move
            if (old is not None and old.source == source == "setpoint"
                    and old.target == move.target):
                return old  # the same streaming setpoint again
            self._move = move
        if old is not None:
            self._finish(old, success=False, message=f"preempted by a new {source}")
        return move

    def _finish(self, move: _Move, *, success: bool, message: str,
                position: float = math.nan, canceled: bool = False) -> None:
        with self._lock:
            if self._move is move:
                self._move = None
        if move.done.is_set():
            return
        state = self.worker.snapshot()
        if not math.isfinite(position) and state is not None:
            position = state.position
        move.success, move.message, move.canceled = success, message, canceled
        move.final_position = position
        move.done.set()
        self._report(move)

    def _report(self, move: _Move) -> None:
        """Say how a move ended where it happens: a failure is an ERROR on /diagnostics (sent
        now) and a log line, whoever asked for the move (a setpoint has nobody waiting for
        it); the next move that reaches its target clears it. Preempted and canceled moves
        are not failures."""
        if move.success:
            self.worker.clear_condition("move")
            return
        if move.canceled or move.message.startswith(("preempted", "driver shutting down",
                                                      "deactivated", "cleaned up", REASON)):
            return
        text = (f"{move.source} move to {move.target:.6g} m failed: {move.message} "
                f"(at {move.final_position:.6g} m)")
        self.get_logger().error(text)
        self.worker.set_condition("move", ERROR, text)

    def _control(self, axis: Any, state: AxisState) -> None:
        """One cycle of the running move (worker thread)."""
        with self._lock:
            move = self._move
        if move is None:
            return
        now = time.monotonic()
        if move.cancel:
            axis.stop()
            self._finish(move, success=False, message="canceled; axis stopped",
                         position=state.position, canceled=True)
            return
        if move.commanded is None:
            at_target = not state.moving and abs(state.position - move.target) <= self.tolerance
            move.commanded = move.target if at_target else state.position  # nothing to send
            move.last_command = now - self.worker.period
            distance = move.target - state.position
            move.deadline = now + 2.0 * move_time(distance, move.speed, self.acceleration) + 1.0
        if move.commanded != move.target:
            step = math.inf
            if move.speed < self.max_velocity:  # ramp the target at the requested speed
                # a late cycle must not turn into one big step
                step = move.speed * min(now - move.last_command, 2.0 * self.worker.period)
            error = move.target - move.commanded
            nxt = move.target if abs(error) <= step else move.commanded + math.copysign(step,
                                                                                        error)
            axis.move_to(nxt)
            move.commanded, move.last_command = nxt, now
            if nxt == move.target:  # ramp done (late cycles make it slower): time from here
                move.deadline = now + 2.0 * move_time(move.target - state.position, move.speed,
                                                      self.acceleration) + 1.0
            return
        at_target = abs(state.position - move.target) <= self.tolerance
        move.seen_moving = move.seen_moving or state.moving
        if not state.moving and at_target:
            self._finish(move, success=True, message="target reached", position=state.position)
        elif not state.moving and (move.seen_moving
                                   or now - move.last_command > self._start_grace):
            # it moved and stopped, or never started: the device ended the move short
            self._finish(move, success=False, position=state.position,
                         message=f"axis stopped short at {state.position:.6g} m (device-side "
                                 "stop or stall)")
        elif now > move.deadline:
            axis.stop()
            self._finish(move, success=False, position=state.position,
                         message=f"target not reached in time (at {state.position:.6g} m); "
                                 "axis stopped")

    def _on_axis_failure(self, reason: str) -> None:
        with self._lock:
            move = self._move
        if move is not None:
            self._finish(move, success=False, message=reason)

    # -- ROS callbacks ---------------------------------------------------------------------
    def _on_setpoint(self, msg: Float64) -> None:
        try:
            self._submit(msg.data, self.max_velocity, "setpoint")
        except (LimitError, RuntimeError) as exc:
            self.get_logger().warning(f"refused setpoint: {exc}", throttle_duration_sec=2.0)
            self.worker.set_condition("setpoint", WARN, f"refused setpoint: {exc}")
            return
        self.worker.clear_condition("setpoint")
        self.worker.set_values(setpoint=float(msg.data))

    def _goal_error(self, goal: MoveAxis.Goal) -> str:
        """Why a goal is invalid ('' = valid): checked at goal time (the goal is then
        accepted and aborted at once with the reason, before anything moves: a rejection
        carries no reason to the client) and again when it runs."""
        if not self.active:
            return f"the node is {self.lifecycle_state} (lifecycle); activate it first"
        speed = goal.max_velocity
        if not (math.isfinite(speed) and speed >= 0.0):
            return f"max_velocity must be >= 0 (0 = configured), got {speed!r}"
        try:
            self._check_target(goal.position)
        except LimitError as exc:
            return str(exc)
        return ""

    def _on_goal(self, goal: MoveAxis.Goal) -> GoalResponse:
        """Every goal is accepted; a bad one is aborted at once by :meth:`_execute` with
        ``bad goal: <reason>`` in its result (as MoveTip's), so ``ros2 action send_goal``
        and a script see why, not only "Goal was rejected"."""
        if why := self._goal_error(goal):
            self.get_logger().warning(f"bad move goal: {why}")
            self.worker.set_condition("goal", WARN, f"bad move goal: {why}")
        return GoalResponse.ACCEPT

    def _execute(self, goal_handle: Any) -> MoveAxis.Result:
        goal = goal_handle.request
        result = MoveAxis.Result()
        speed = goal.max_velocity
        if why := self._goal_error(goal):  # accepted only to carry the reason to the client
            state = self.worker.snapshot()
            result.success, result.message = False, f"bad goal: {why}"
            result.final_position = state.position if state is not None else math.nan
            goal_handle.abort()
            return result
        try:
            self.worker.clear_condition("goal")
            speed = self.max_velocity if speed == 0.0 else min(speed, self.max_velocity)
            move = self._submit(goal.position, speed, "goal")
        except (LimitError, RuntimeError) as exc:
            state = self.worker.snapshot()
            result.success, result.message = False, f"refused: {exc}"
            result.final_position = state.position if state is not None else math.nan
            self.get_logger().warning(f"move goal {result.message}")
            goal_handle.abort()
            return result
        feedback = MoveAxis.Feedback()
        while not move.done.wait(FEEDBACK_PERIOD):
            if goal_handle.is_cancel_requested:
                move.cancel = True
            state = self.worker.snapshot()
            if state is not None:
                feedback.position = state.position
                goal_handle.publish_feedback(feedback)
        result.success, result.message = move.success, move.message
        result.final_position = move.final_position
        if move.success:
            goal_handle.succeed()
        elif move.canceled and goal_handle.is_cancel_requested:
            goal_handle.canceled()
        else:
            goal_handle.abort()
        return result

    def _device_workers(self) -> list[AxisWorker]:
        return [self.worker]

    def _on_enable(self, _request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        try:
            response.success, response.message = self.worker.request_enable().result(5.0)
        except TimeoutError:
            response.success, response.message = False, "no answer from the axis worker"
        return response

    def _publish_state(self) -> None:
        """(Worker thread, after each cycle.)"""
        if self._closed:
            return
        self._state_rate.expect(self.worker.mode != UNCONFIGURED)
        self._state_rate.tick()
        state = self.worker.snapshot()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = ["insertion"]
        msg.position = [state.position if state is not None else math.nan]
        msg.velocity = [state.velocity if state is not None else math.nan]
        self._pub.publish(msg)

    # -- shutdown --------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the axis, close the driver and the simulator. Safe twice."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        # the worker's shutdown fails a running move ("driver shutting down")
        close_axes([self.worker] if self.worker is not None else [],
                   [self.simulator] if self.simulator is not None else [],
                   getattr(self, "_inputs", None))

    def destroy_node(self) -> None:
        self.close()
        action, self._action = self._action, None
        if action is not None:
            action.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    # the MoveAxis execute callback blocks until the move ends: it needs its own threads
    run_node(InsertionDriverNode, args, threads=4, name="insertion_driver_node")


if __name__ == "__main__":
    main()
