"""Model node: streams the predicted shape for the measured actuation and serves solves.

A thin adapter over :mod:`tdct_model`: parameters in, messages out. Two threads of the node
serve their own entities outside the executor (:mod:`tdct_ros.thread_served`):

* the stream thread takes the actuation inputs, solves (warm-started) and publishes, with
  no hand-off between threads; every input gets its prediction, in order, unless more than
  ``input_queue_depth`` arrive during one stall;
* the service thread answers solve_forward / solve_inverse / compute_compliance, one at a
  time, so a long inverse solve never delays the stream, and the stream never delays a
  service (the numba kernels release the GIL).

The executor keeps parameters and /diagnostics (the inputs' QoS events, tip wrench included,
are the stream thread's).
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Path as PathMsg
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from tdct_msgs.msg import Actuation, RobotShape
from tdct_msgs.srv import ComputeCompliance, SolveForward, SolveInverse
from visualization_msgs.msg import MarkerArray

from tdct_model import DEFAULT_PARAMS_FILE, ForwardResult, TDCTModel, ellipsoid, load_params
from tdct_model.inverse import InverseSolver
from tdct_model.tensions import TENSION_NOISE_FLOOR, clamp_slack_noise

from . import cdr
from . import conversions as conv
from .client import SERVICE_QOS
from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .joint_states import joint_values, single_joint, tendon_joint_names
from .node_support import LATCHED_QOS, descriptor, run_node, warm_up_kernels
from .rate_watch import RateWatch
from .service_stats import ServiceStats
from .thread_served import ThreadServedGroup
from .tip_load_estimator import TipLoadEstimator

__all__ = ["ModelNode", "main"]

def input_qos(depth: int) -> QoSProfile:
    """Actuation input: best effort (sensor data; matches reliable and best-effort
    publishers) with a short queue: every input is answered in order, and only inputs more
    than ``depth`` behind (a stall of the stream thread) are dropped, oldest first."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT)


# m: an insertion state closer than this to the last depth triggers no prediction of its own
DEPTH_TRIGGER = 1e-7

# Predictions are recorded: reliable, a short queue.
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class ModelNode(Node):
    """Node ``model`` (namespace /tdct): prediction stream + forward/inverse/compliance."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("model", **kwargs)
        self.declare_parameter("robot_params_file", "", descriptor(
            "Robot parameter YAML ('' = the packaged config/tdct_paper.yaml)", read_only=True))
        self.declare_parameter("steps", 0, descriptor(
            "RK4 steps over the length (0 = as in the robot file)", imin=0, imax=10000,
            read_only=True))
        self.declare_parameter("frame_id", "tdct_base", descriptor(
            "Frame of every published pose"))
        self.declare_parameter("viz_rate", 30.0, descriptor(
            "Rate of nav_msgs/Path and MarkerArray output [Hz] (the shape and tip pose follow "
            "the actuation rate)", fmin=0.1, fmax=1000.0))
        self.declare_parameter("ellipsoid_scale", 0.1, descriptor(
            "Force [N] whose tip displacement the compliance ellipsoid marker shows",
            fmin=0.001, fmax=100.0))
        self.declare_parameter("tendon_joints", ["tendon_1", "tendon_2", "tendon_3", "tendon_4"],
                               descriptor("JointState names of the tendons, in tendon order"))
        self.declare_parameter("insertion_joint", "insertion", descriptor(
            "JointState name of the insertion axis"))
        self.declare_parameter("tension_noise_floor", TENSION_NOISE_FLOOR, descriptor(
            "Measured tensions down to minus this [N] are sensor noise around a slack tendon "
            "and count as 0; more negative ones are rejected", fmin=0.0, fmax=5.0))
        self.declare_parameter("stream_tolerance", 1e-9, descriptor(
            "Tip-balance residual [N, moments / L] at which the stream's solves stop (the "
            "services use the library default, 1e-10). 1e-9 N moves the shape by < 1e-10 m "
            "and saves the second Newton step of most warm solves", fmin=1e-13, fmax=1e-3))
        self.declare_parameter("input_queue_depth", 50, descriptor(
            "Actuation messages kept per input topic while a solve runs: every input gets "
            "its prediction unless more than this many arrive in one stall (the oldest drop; "
            "50 = 100 ms at 500 Hz). 1 = always solve only the newest", imin=1, imax=1000,
            read_only=True))
        self.declare_parameter("diagnostics_period", 1.0, descriptor(
            "Period of /diagnostics [s]", fmin=0.05, fmax=60.0, read_only=True))
        self.declare_parameter("min_prediction_rate", 20.0, descriptor(
            "Predictions below this rate [Hz] while tendon states (or actuation) arrive at "
            "least this fast are a WARN on /diagnostics (0 = not watched)", fmin=0.0,
            fmax=10000.0, read_only=True))
        self.declare_parameter("service_p99_limit", 0.5, descriptor(
            "A 99th-percentile service time (receipt to answer, over 5 s) above this [s] is "
            "a WARN on /diagnostics (0 = not watched)", fmin=0.0, fmax=60.0, read_only=True))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        path = self.get_parameter("robot_params_file").value or str(DEFAULT_PARAMS_FILE)
        params = load_params(Path(path))  # ValueError names the bad field; main() reports it
        steps = int(self.get_parameter("steps").value)
        if steps:
            params = params.replace(steps=steps)
        self.params = params
        self.model = TDCTModel(params)
        self._inverse = InverseSolver(self.model)
        self._inverse_lock = threading.Lock()
        self._frame = str(self.get_parameter("frame_id").value)
        self._tendon_joints = tendon_joint_names(self.get_parameter("tendon_joints").value,
                                                 self.model.n_tendons)
        self._insertion_joint = str(self.get_parameter("insertion_joint").value)
        self._viz_period = 1.0 / float(self.get_parameter("viz_rate").value)
        self._ellipsoid_scale = float(self.get_parameter("ellipsoid_scale").value)

        nt = params.n_tendons
        self._tensions: np.ndarray | None = None
        self._depth: float | None = None
        self._tip_force = np.zeros(3)
        self._tip_moment = np.zeros(3)
        self._last: ForwardResult | None = None
        self._last_viz = 0.0
        # stream figures for /diagnostics: rate and worst input-to-output latency per window
        self._window_start = time.monotonic()
        self._window_count = 0
        self._window_latency = -math.inf
        self._stream_rate = 0.0
        self._max_latency = math.nan
        self._stats_lock = threading.Lock()
        self._solves = 0
        self._failures = 0
        self._rejected = 0
        self._dropped = 0  # inputs lost before the stream took them (publication seq gaps)
        self._last_seq: dict[str, int] = {}
        self._last_prediction = math.nan  # monotonic time of the last prediction
        self._stopped_reported = False

        self._noise_floor = float(self.get_parameter("tension_noise_floor").value)
        self._stream_tol = float(self.get_parameter("stream_tolerance").value)
        self._response_poses: list = []  # reused by _srv_forward (service thread only)
        self._pending: Header | None = None
        self._stopping = False
        # one message per input topic per wake: each input is predicted before the next
        self._stream_group = ThreadServedGroup(self.context, max_batch=1)
        self._service_group = ThreadServedGroup(self.context)
        self._pub_shape = self.create_publisher(RobotShape, "shape/predicted", OUTPUT_QOS)
        self._pub_path = self.create_publisher(PathMsg, "shape/predicted_path", 1)
        self._pub_tip = self.create_publisher(PoseStamped, "shape/predicted_tip", OUTPUT_QOS)
        self._pub_markers = self.create_publisher(MarkerArray, "shape/markers", 1)
        g = self._stream_group
        qos = input_qos(int(self.get_parameter("input_queue_depth").value))
        g.subscribe(self, JointState, "tendons/joint_states",
                    self._counted("tendons", self._on_tendons), qos)
        g.subscribe(self, JointState, "insertion/joint_states",
                    self._counted("insertion", self._on_insertion), qos)
        g.subscribe(self, Actuation, "actuation", self._counted("actuation", self._on_actuation),
                    qos)
        g.subscribe(self, WrenchStamped, "model/tip_wrench", self._on_tip_wrench, LATCHED_QOS)
        s = self._service_group
        # keep all, reliable: a burst from many clients queues, nothing is dropped
        s.serve(self, SolveForward, "~/solve_forward", self._srv_forward, SERVICE_QOS)
        s.serve(self, SolveInverse, "~/solve_inverse", self._srv_inverse, SERVICE_QOS)
        s.serve(self, ComputeCompliance, "~/compute_compliance", self._srv_compliance,
                SERVICE_QOS)
        self._diag = DiagnosticsUpdater(
            self, "tdct/model", "tdct_model",
            float(self.get_parameter("diagnostics_period").value),
            callback_group=MutuallyExclusiveCallbackGroup())
        self._diag.update(WARN, "waiting for actuation (tendons/joint_states + "
                          "insertion/joint_states, or actuation)", tendons=nt,
                          steps=params.steps)
        # degradation seen: predictions slower than their triggers arrive (judged only while
        # the triggers come at least that fast), and slow services (receipt to answer)
        min_rate = float(self.get_parameter("min_prediction_rate").value)
        self._triggers = RateWatch("prediction triggers", 0.0, 1.0)
        self._predictions = self._diag.watch_rate("predictions", min_rate, 1.0)
        self._service_stats = ServiceStats(float(self.get_parameter("service_p99_limit").value))
        s.on_answered = self._service_stats.record
        self._next_check = 0.0
        self._warm_up()
        self._solver = threading.Thread(target=self._solver_loop, name="model-stream",
                                        daemon=True)
        self._solver.start()
        self._server = threading.Thread(target=self._service_loop, name="model-services",
                                        daemon=True)
        self._server.start()
        # tip load from shape/measured, on its own thread (tdct_ros/tip_load_estimator.py)
        self._estimator = TipLoadEstimator(self, self.model,
                                           lambda: (self._tensions, self._depth),
                                           lambda: self._frame)
        self.get_logger().info(f"model ready: {path} (steps {params.steps})")

    def _warm_up(self) -> None:
        """Run the stream's whole path once now: the first input then costs what every
        input costs (numba loads its kernels and imports its typing machinery on first
        call), and run_node's gc.freeze() after start-up covers those objects too (left
        for later, a full collection over them took 15-50 ms mid-stream). Every kernel the
        node's solves use (the warm solves' Broyden loop, the load estimate's tangents) is
        compiled or loaded first: on a fresh install they compiled mid-stream."""
        warm_up_kernels(self, self.model)
        res = self.model.solve(np.zeros(self.params.n_tendons), 0.5 * self.params.depth_limit)
        header = Header(frame_id=self._frame)
        self._stream_messages(header, res)
        self._viz_messages(header, res)

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, changes) -> SetParametersResult:
        for p in changes:
            if p.name == "frame_id" and (p.type_ != ParameterType.PARAMETER_STRING or not p.value):
                return SetParametersResult(successful=False, reason="frame_id must be non-empty")
            if p.name == "tendon_joints":
                try:
                    tendon_joint_names(p.value or [], self.model.n_tendons)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        for p in changes:
            if p.name == "frame_id":
                self._frame = p.value
            elif p.name == "viz_rate":
                self._viz_period = 1.0 / p.value
            elif p.name == "ellipsoid_scale":
                self._ellipsoid_scale = p.value
            elif p.name == "tension_noise_floor":
                self._noise_floor = p.value
            elif p.name == "stream_tolerance":
                self._stream_tol = p.value
            elif p.name == "tendon_joints":
                self._tendon_joints = tendon_joint_names(p.value, self.model.n_tendons)
            elif p.name == "insertion_joint":
                self._insertion_joint = p.value
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ stream
    def _on_tendons(self, msg: JointState) -> None:
        joints = self._tendon_joints  # one read: a parameter change may replace the list
        efforts, missing = joint_values(msg, joints, "effort")
        if missing:
            self._reject(f"tendons/joint_states has no finite effort for {missing}")
            return
        self._tensions = np.array(efforts, dtype=float)
        self._request(msg.header)

    def _on_insertion(self, msg: JointState) -> None:
        depth = single_joint(msg, self._insertion_joint, "position")
        if depth is None:
            self._reject(f"insertion/joint_states lacks a finite position of "
                         f"{self._insertion_joint!r}")
            return
        moved = self._depth is None or abs(depth - self._depth) > DEPTH_TRIGGER
        self._depth = depth
        # The tendon states (one message per tension sample) trigger the predictions; the
        # insertion state triggers one only when the depth moved: two unsynchronised 50 Hz
        # streams would otherwise double the predictions of a robot at rest
        if moved or self._tensions is None:
            self._request(msg.header)

    def _on_actuation(self, msg: Actuation) -> None:
        self._tensions = np.asarray(msg.tendon_tensions, dtype=float)
        self._depth = float(msg.insertion_depth)
        self._request(msg.header)

    def _on_tip_wrench(self, msg: WrenchStamped) -> None:
        self._tip_force, self._tip_moment = conv.wrench_to_arrays(msg.wrench)

    def _request(self, header: Header) -> None:
        """Mark a prediction due (runs in the stream thread; the loop solves once for the
        inputs taken together, at most one message per input topic)."""
        self._pending = header
        self._triggers.tick()

    def _counted(self, key: str, callback):
        """The input callback, counting inputs lost on the way (a full queue, a best-effort
        drop) from gaps in the publisher's sequence numbers; /diagnostics report them."""
        def on_input(msg, info) -> None:
            seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
            if isinstance(seq, int) and 0 < seq < 2**63:
                last = self._last_seq.get(key)
                if last is not None and seq > last + 1:
                    with self._stats_lock:
                        self._dropped += seq - last - 1
                    if key != "insertion":  # the sent triggers, not only those taken
                        self._triggers.tick(seq - last - 1)
                self._last_seq[key] = seq  # (a lower one: another publisher; start again)
            callback(msg)
        return on_input

    def _check_stream(self) -> None:
        """A stream that stopped says so: rate 0 and a WARN once no prediction came for 2 s
        (the rate is otherwise only updated by predictions). The prediction watch is judged
        while its triggers arrive at its minimum rate; the services' figures go out too."""
        now = time.monotonic()
        if now >= self._next_check:  # (4 Hz: the watches judge over 1 s and 5 s)
            self._next_check = now + 0.25
            self._check_health()
        idle = now - self._last_prediction
        if idle > 2.0 and not self._stopped_reported:
            self._stopped_reported = True
            self._stream_rate = 0.0
            self._diag.update(WARN, f"stream stopped: no prediction for {idle:.1f} s "
                              "(no input?)", predictions_per_s=0.0, dropped=self._dropped,
                              solves=self._solves)

    def _check_health(self) -> None:
        self._predictions.expect(self._triggers.rate() >= self._predictions.min_rate)
        stats = self._service_stats
        self._diag.set_values(**{f"service_{k}": v for k, v in stats.figures().items()})
        if why := stats.problem():
            self._diag.set_condition("services", WARN, why)
        else:
            self._diag.clear_condition("services")

    def _solver_loop(self) -> None:
        """The stream: take the queued inputs (at most one per topic), solve, publish; all in
        this one thread, so a solve never holds an executor thread."""
        while not self._stopping:
            try:
                self._stream_group.spin_once(0.2)
                header, self._pending = self._pending, None
                if header is not None and not self._stopping:
                    self._predict(header)
                self._check_stream()
            except Exception as exc:  # keep the stream alive; say what happened
                if self._stopping or not self.context.ok():
                    return
                self._diag.update(ERROR, f"prediction failed: {exc!r}")
                self.get_logger().error(f"prediction failed: {exc!r}",
                                        throttle_duration_sec=2.0)

    def _service_loop(self) -> None:
        """The services' own thread: a solve answered here holds neither the stream nor the
        executor (parameters, diagnostics); requests are answered one at a time."""
        while not self._stopping:
            try:
                self._service_group.spin_once(0.2)
            except Exception as exc:  # a bug in a callback must not end the service thread
                if self._stopping or not self.context.ok():
                    return
                self.get_logger().error(f"service call failed: {exc!r}",
                                        throttle_duration_sec=2.0)

    def destroy_node(self) -> None:
        self._stopping = True
        self._estimator.stop()
        for group, thread in ((self._stream_group, self._solver),
                              (self._service_group, self._server)):
            group.wake()
            thread.join(timeout=5.0)
            if not thread.is_alive():
                group.destroy()
        super().destroy_node()

    def _reject(self, why: str) -> None:
        with self._stats_lock:
            self._rejected += 1
        self.get_logger().warn(why, throttle_duration_sec=2.0)
        self._diag.update(WARN, f"input rejected: {why}", rejected=self._rejected)

    def _predict(self, header: Header) -> None:
        if self._tensions is None or self._depth is None or not self.context.ok():
            return  # (no publishing into a context that is shutting down)
        tensions = clamp_slack_noise(self._tensions, self._noise_floor)
        try:
            res = self.model.solve(tensions, self._depth, tip_force=self._tip_force,
                                   tip_moment=self._tip_moment, guess=self._last,
                                   tol=self._stream_tol)
        except ValueError as exc:
            self._reject(str(exc))
            return
        with self._stats_lock:
            self._solves += 1
        if not res.converged:
            with self._stats_lock:
                self._failures += 1
            self._diag.update(ERROR, f"solve failed: {res.message}", failures=self._failures,
                              residual=res.residual)
            self.get_logger().error(f"solve failed: {res.message}", throttle_duration_sec=2.0)
            return  # never publish a wrong shape
        if res.stable is False:  # an equilibrium the robot would buckle away from
            with self._stats_lock:
                self._failures += 1
            self._diag.update(WARN, f"unstable prediction not published: {res.message}",
                              failures=self._failures)
            self.get_logger().warn(f"unstable prediction not published: {res.message}",
                                   throttle_duration_sec=2.0)
            return  # (the next warm start stays on the last stable shape)
        self._last = res
        out_header = Header(stamp=header.stamp, frame_id=self._frame)
        clock_now = self.get_clock().now()
        if out_header.stamp.sec == 0 and out_header.stamp.nanosec == 0:
            out_header.stamp = clock_now.to_msg()
        else:  # input stamp -> prediction out: what a consumer of the stream waits
            latency = (clock_now.nanoseconds - out_header.stamp.sec * 1_000_000_000
                       - out_header.stamp.nanosec) * 1e-9
            self._window_latency = max(self._window_latency, latency)
        shape, tip = self._stream_messages(out_header, res)
        self._pub_shape.publish(shape)
        self._pub_tip.publish(tip)
        now = time.monotonic()
        self._predictions.tick()
        self._last_prediction, self._stopped_reported = now, False
        self._window_count += 1
        if now - self._window_start >= 1.0:  # stream figures over ~1 s windows
            self._stream_rate = self._window_count / (now - self._window_start)
            # (nan: the inputs carried no stamps)
            self._max_latency = (self._window_latency if self._window_latency > -math.inf
                                 else math.nan)
            self._window_start, self._window_count, self._window_latency = now, 0, -math.inf
        if now - self._last_viz >= self._viz_period:  # display and status at viz_rate
            self._last_viz = now
            path, markers = self._viz_messages(out_header, res)
            self._pub_path.publish(path)
            self._pub_markers.publish(markers)
            self._diag.update(OK, "predicting", solves=self._solves, failures=self._failures,
                              rejected=self._rejected, solve_time=res.solve_time,
                              residual=res.residual, iterations=res.iterations,
                              depth=res.depth, tensions=res.tensions.round(4).tolist(),
                              predictions_per_s=round(self._stream_rate, 1),
                              dropped=self._dropped,
                              max_latency=self._max_latency)

    @staticmethod
    def _stream_messages(header: Header, res: ForwardResult) -> tuple[bytes, bytes]:
        """shape/predicted and shape/predicted_tip as CDR written from the arrays (cdr.py)."""
        quats = conv.quaternions(res.rotations)
        sec, nsec, frame = header.stamp.sec, header.stamp.nanosec, header.frame_id
        return (cdr.robot_shape_bytes(sec, nsec, frame, s=res.s, positions=res.positions,
                                      quaternions=quats),
                cdr.pose_stamped_bytes(sec, nsec, frame, position=res.positions[-1],
                                       quaternion=quats[-1]))

    def _viz_messages(self, header: Header, res: ForwardResult) -> tuple[PathMsg, MarkerArray]:
        """The display messages: nav_msgs/Path and the tube + compliance ellipsoid markers."""
        shape = conv.shape_from_arrays(header, res.s, res.positions, res.rotations)
        markers = [conv.tube_marker(header, res.positions, self.params.body_diameter)]
        try:
            semi, axes = ellipsoid(self.model.compliance_matrix(res))
            markers.append(conv.ellipsoid_marker(header, res.tip_position, semi, axes,
                                                 scale=self._ellipsoid_scale))
        except (ValueError, np.linalg.LinAlgError):
            pass
        return conv.path_from_shape(shape), conv.marker_array(markers)

    # ------------------------------------------------------------------ services
    def _header(self) -> Header:
        return Header(stamp=self.get_clock().now().to_msg(), frame_id=self._frame)

    def _srv_forward(self, req: SolveForward.Request, resp: SolveForward.Response):
        force, moment = conv.wrench_to_arrays(req.tip_wrench)
        try:
            res = self.model.solve(list(req.tendon_tensions), req.insertion_depth,
                                   tip_force=force, tip_moment=moment)
        except ValueError as exc:
            resp.success = False
            resp.message = f"bad request: {exc}"
            return resp
        resp.residual = float(res.residual)
        resp.iterations = int(res.iterations)
        resp.solve_time = float(res.solve_time)
        resp.success = bool(res.converged)
        resp.message = res.message
        resp.stable = bool(res.stable)
        if res.converged:  # (Poses reused: the service thread sends before the next call)
            conv.fill_shape(resp.shape, self._header(), res.s, res.positions, res.rotations,
                            pool=self._response_poses)
            resp.tip_pose = resp.shape.poses[-1]
        return resp

    def _srv_compliance(self, req: ComputeCompliance.Request, resp: ComputeCompliance.Response):
        force, moment = conv.wrench_to_arrays(req.tip_wrench)
        try:
            res = self.model.solve(list(req.tendon_tensions), req.insertion_depth,
                                   tip_force=force, tip_moment=moment)
        except ValueError as exc:
            resp.success = False
            resp.message = f"bad request: {exc}"
            return resp
        if not res.converged:
            resp.success = False
            resp.message = f"forward solve failed: {res.message}"
            return resp
        cm = self.model.compliance_matrix(res)
        semi, axes = ellipsoid(cm)
        resp.success = True
        resp.stable = bool(res.stable)
        resp.message = "ok" if res.stable is not False else res.message
        resp.matrix = [float(x) for x in cm.ravel()]
        resp.eigenvalues = [float(x) for x in semi]
        resp.axes = [conv.vector3(a) for a in axes]
        return resp

    def _srv_inverse(self, req: SolveInverse.Request, resp: SolveInverse.Response):
        force, moment = conv.wrench_to_arrays(req.tip_wrench)
        t = req.target_position
        d = req.target_direction
        mode = req.insertion_mode or "fixed"
        try:
            with self._inverse_lock:  # one warm-started solver: one solve at a time
                res = self._inverse.solve(
                    [t.x, t.y, t.z], direction=[d.x, d.y, d.z] if req.use_direction else None,
                    mode=mode, depth=req.insertion_depth, tip_force=force, tip_moment=moment)
        except ValueError as exc:
            resp.success = False
            resp.message = f"bad request: {exc}"
            return resp
        resp.success = bool(res.converged)
        resp.message = res.message
        resp.stable = bool(res.forward is not None and res.forward.stable)
        resp.tendon_tensions = [float(x) for x in res.tensions]
        resp.insertion_depth = float(res.depth)
        if res.forward is not None:
            resp.tip_pose = conv.pose_from_matrix(res.forward.tip_position,
                                                  res.forward.tip_rotation)
        resp.position_error = float(res.position_error)
        resp.direction_error = float(res.direction_error or 0.0)
        resp.iterations = int(res.iterations)
        resp.solve_time = float(res.solve_time)
        return resp


def main(args: list[str] | None = None) -> None:
    # single-threaded executor: services, parameters, diagnostics; the stream has its thread
    run_node(ModelNode, args, threads=1, name="model_node")


if __name__ == "__main__":
    main()
