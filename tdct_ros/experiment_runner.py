"""Experiment runner: the shared machinery the experiments (tdct_ros/experiments/) drive the
rig with.

The node announces each case on ``experiment/case`` (``<experiment>/<case id>``, so
``tdct-analyze`` can split a bag by experiment), tells the model the tip load
(``model/tip_wrench``), sets the simulated rig's true payload (``sim/payload``), moves the
insertion axis (action ``insertion_driver/move``), sets the tension setpoints and waits for the
measured tensions to settle, and collects the recorder's ``shape/error`` and the measured
shapes. Which cases run, and what is measured in them, is each experiment module's job
(registry: :mod:`tdct_ros.experiments`). The sequence runs on a worker thread so the executor
keeps serving callbacks.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3, Wrench, WrenchStamped
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from tdct_msgs.action import MoveAxis
from tdct_msgs.msg import ExperimentCase, RobotShape, ShapeError, TensionSetpoint

from tdct_model import DEFAULT_PARAMS_FILE, TDCTModel, load_params
from tdct_model.kernel_warmup import compiling

from . import conversions as conv
from . import experiments
from .action_calls import ActionCaller
from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .halt import REASON, subscribe_halt
from .joint_states import joint_values, single_joint, tendon_joint_names
from .node_support import LATCHED_QOS, descriptor, run_node

# /diagnostics names of the drivers whose ERROR fails the case it happens in
DRIVER_DIAGNOSTICS = ("tdct/tendon_driver/", "tdct/insertion_driver/", "tdct/force_sensor/",
                      "tdct/fbgs")

__all__ = ["STARVED", "ExperimentRunner", "main", "starved_refusal"]

FRAME = "tdct_base"
END_CASE = "_end"  # announced after each experiment: closes its last case's window
# the refusal of a window whose shape frames came too slowly (a starved machine: the data
# may be sound, the rate cannot show it): callers and tests tell it from the other refusals
# the rig's readiness is looked at this often (s) while waiting for it, and a compile of the
# kernels (kernel_warmup.compiling) may add up to COMPILE_GRACE s to ready_timeout
READY_SLICE = 1.0
COMPILE_GRACE = 900.0
WAITING = "waiting for the rig (tension and insertion states, shapes, predictions)"
WAITING_COMPILE = ("waiting for the rig: the model kernels are being compiled (a first start "
                   "after an install; not counted in ready_timeout)")
STARVED = re.compile(r"FBGS frames at [0-9.]+/s during the window \(below min_frame_rate "
                     r"[0-9.]+/s\)")


def starved_refusal(rate: float, min_rate: float) -> str:
    """The refusal's text for frames at ``rate``/s below ``min_rate``/s (matches STARVED)."""
    return (f"FBGS frames at {rate:.1f}/s during the window (below min_frame_rate "
            f"{min_rate:g}/s)")


class ExperimentRunner(Node):
    """Node ``experiment_runner`` (namespace /tdct): runs the experiments named by the
    ``experiment`` parameter one after the other on its worker thread."""

    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("experiment_runner", **kwargs)
        self.declare_parameter("experiment", "table3", descriptor(
            f"Experiment(s) to run: one of {', '.join(experiments.names())}, a comma-separated "
            f"list, or '{experiments.ALL}'", read_only=True))
        self.declare_parameter("tendon", 1, descriptor("Tendon pulled in the experiments",
                                                       imin=1, imax=16, read_only=True))
        self.declare_parameter("max_cases", 0, descriptor(
            "Run only the first N cases of each experiment (0 = all)", imin=0, imax=100000,
            read_only=True))
        self.declare_parameter("settle_tolerance", 0.05, descriptor(
            "Tension settled when within this of the setpoint [N]", fmin=1e-4, fmax=5.0))
        self.declare_parameter("settle_time", 0.3, descriptor(
            "...for this long [s]", fmin=0.0, fmax=60.0))
        self.declare_parameter("min_frame_rate", 20.0, descriptor(
            "A case's shape errors count only if their frames came at least this fast [1/s] "
            "(a starved FBGS stream or recorder: the case is retried, then failed)",
            fmin=0.0, fmax=10000.0))
        self.declare_parameter("steady_tolerance", 5e-4, descriptor(
            "... and if their RMSE moved by at most this over the window [m] (the robot still "
            "moving: 0.2 mm sensor noise moves it by ~0.02 mm)", fmin=0.0, fmax=1.0))
        self.declare_parameter("samples", 5, descriptor(
            "shape/error messages averaged per case", imin=1, imax=1000))
        self.declare_parameter("case_timeout", 30.0, descriptor(
            "Give up a case after this long [s]", fmin=1.0, fmax=3600.0))
        self.declare_parameter("case_retries", 2, descriptor(
            "Re-run a failed case this many times (a drive that dropped out and reconnected, "
            "a stalled machine); the last attempt counts", imin=0, imax=10, read_only=True))
        self.declare_parameter("retry_wait", 3.0, descriptor(
            "Wait this long before re-running a failed case [s] (the drivers reconnect)",
            fmin=0.0, fmax=60.0))
        self.declare_parameter("ready_timeout", 300.0, descriptor(
            "Wait this long for the rig to report states before the first case [s] (time "
            "spent compiling the model kernels, a first start after an install, not counted)",
            fmin=0.1, fmax=3600.0))
        self.declare_parameter("wait_for_recorder", True, descriptor(
            "Start only when something subscribes to experiment/case (the recorder)",
            read_only=True))
        self.declare_parameter("output", "", descriptor(
            "CSV file for the per-case summary ('' = none); experiments other than table3 "
            "write <stem>_<name>.csv beside it", read_only=True))
        self.declare_parameter("n_tendons", 4, descriptor("Tendons on the robot", imin=1,
                                                          imax=16, read_only=True))
        self.declare_parameter("simulated_payload", False, descriptor(
            "The rig is simulated: hang each case's tip load on it (sim/payload); the model's "
            "load (model/tip_wrench) is only what the model is told", read_only=True))
        self.simulated = bool(self.get_parameter("simulated_payload").value)
        self.declare_parameter("robot_params_file", "", descriptor(
            "Robot parameter YAML of the model the experiments compare with ('' = packaged)",
            read_only=True))
        self._model: TDCTModel | None = None
        self.names = experiments.expand(str(self.get_parameter("experiment").value))
        self.modules = {n: experiments.load(n) for n in self.names}
        self.n_tendons = int(self.get_parameter("n_tendons").value)
        self.declare_parameter("tendon_joints", [f"tendon_{i + 1}" for i in range(self.n_tendons)],
                               descriptor("JointState names of the tendons, in tendon order",
                                          read_only=True))
        self.declare_parameter("insertion_joint", "insertion", descriptor(
            "JointState name of the insertion axis", read_only=True))
        self._tendon_joints = tendon_joint_names(self.get_parameter("tendon_joints").value,
                                                 self.n_tendons)
        self._insertion_joint = str(self.get_parameter("insertion_joint").value)
        self.tendon = int(self.get_parameter("tendon").value)
        if self.tendon > self.n_tendons:
            msg = f"tendon {self.tendon} does not exist on a robot with {self.n_tendons} tendons"
            raise ValueError(msg)
        for mod in self.modules.values():
            if hasattr(mod, "declare"):
                mod.declare(self)
        self.planned = {n: int(m.planned(self)) for n, m in self.modules.items()}
        self.results: dict[str, list] = {n: [] for n in self.names}
        self._hold: tuple[np.ndarray, list[str]] | None = None  # (wait_errors' window)
        self._stop_reason = ""  # why the run was stopped (a node died): the case's reason
        self._started_files: set[Path] = set()  # CSVs this run has begun
        self.current = ""
        self.finished = threading.Event()
        self._cond = threading.Condition()
        self._tensions: np.ndarray | None = None
        self._depth = math.nan
        self._wait_recorder = bool(self.get_parameter("wait_for_recorder").value)
        self._errors: list[ShapeError] = []
        self._stop = threading.Event()
        group = ReentrantCallbackGroup()
        self._pub_case = self.create_publisher(ExperimentCase, "experiment/case", 10)
        self._pub_setpoint = self.create_publisher(TensionSetpoint, "tendons/tension_setpoint", 10)
        self._pub_wrench = self.create_publisher(WrenchStamped, "model/tip_wrench", LATCHED_QOS)
        self._pub_payload = (self.create_publisher(WrenchStamped, "sim/payload", LATCHED_QOS)
                             if self.simulated else None)
        self.create_subscription(JointState, "tendons/joint_states", self._on_tendons, 10,
                                 callback_group=group)
        # (5 s of 50 Hz frames queued: a runner starved for a moment must not lose the
        # frames it judges a window's rate by, and refuse a sound case for it)
        self.create_subscription(ShapeError, "shape/error", self._on_error, 250,
                                 callback_group=group)
        self._predicted_ns = 0
        self.create_subscription(PoseStamped, "shape/predicted_tip", self._on_predicted_tip, 10,
                                 callback_group=group)
        # (best effort, as the FBGS node publishes; 5 s deep like shape/error: a runner starved
        # for a moment must not drop the frames a window's rate is judged by)
        sensor = QoSProfile(depth=250, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._shapes: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=2000)
        self.create_subscription(RobotShape, "shape/measured", self._on_shape, sensor,
                                 callback_group=group)
        self._estimates: deque[tuple[int, np.ndarray]] = deque(maxlen=2000)
        self.create_subscription(WrenchStamped, "model/tip_wrench_estimate", self._on_estimate,
                                 20, callback_group=group)
        self._setpoints: deque[tuple[float, float]] = deque(maxlen=2000)
        self.create_subscription(Float64, "insertion/setpoint", self._on_setpoint, 20,
                                 callback_group=group)
        self._param_clients: dict[str, object] = {}
        self._group = group
        self.create_subscription(JointState, "insertion/joint_states", self._on_insertion, 10,
                                 callback_group=group)
        self._driver_errors: list[str] = []
        self._halt = subscribe_halt(self, callback_group=group)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50,
                                 callback_group=group)
        # in a mutually exclusive group of its own (ActionCaller's default), with the guard
        # condition its requests are sent from: no response is taken during a send
        self._move = ActionCaller(self, MoveAxis, "insertion_driver/move")
        self._diag = DiagnosticsUpdater(self, "tdct/experiment_runner")
        self._diag.set_values(driver_errors=0)  # driver ERROR statuses seen (the run's)
        self._worker = threading.Thread(target=self._run, name="experiment", daemon=True)
        self._worker.start()

    # -------------------------------------------------------------- inputs
    def _on_tendons(self, msg: JointState) -> None:
        """The measured tensions by joint name (``tendon_joints``), NaN where one is missing."""
        efforts, _ = joint_values(msg, self._tendon_joints, "effort")
        with self._cond:
            self._tensions = np.array([math.nan if v is None else v for v in efforts])
            hold = self._hold  # a measurement window: the tensions must stay where they are
            if hold is not None and not hold[1]:
                target, left = hold
                tau = self._tensions
                tol = float(self.get_parameter("settle_tolerance").value)
                dev = (np.abs(np.nan_to_num(tau, nan=np.inf) - target) if tau.size ==
                       target.size else np.array([np.inf]))
                if np.any(dev > tol):
                    left.append(f"measured {np.round(tau, 3).tolist()} N, setpoint "
                                f"{np.round(target, 3).tolist()} N")
            self._cond.notify_all()

    def _on_predicted_tip(self, msg: PoseStamped) -> None:
        with self._cond:
            self._predicted_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self._cond.notify_all()

    @staticmethod
    def _ns(stamp) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def _on_shape(self, msg: RobotShape) -> None:
        s, p = conv.shape_arrays(msg)
        with self._cond:
            self._shapes.append((self._ns(msg.header.stamp), s, p))
            self._cond.notify_all()

    def _on_estimate(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force
        with self._cond:
            self._estimates.append((self._ns(msg.header.stamp), np.array([f.x, f.y, f.z])))
            self._cond.notify_all()

    def _on_setpoint(self, msg: Float64) -> None:
        with self._cond:
            self._setpoints.append((time.monotonic(), float(msg.data)))
            self._cond.notify_all()

    def _on_error(self, msg: ShapeError) -> None:
        with self._cond:
            self._errors.append(msg)
            self._cond.notify_all()

    def _on_insertion(self, msg: JointState) -> None:
        depth = single_joint(msg, self._insertion_joint, "position")
        with self._cond:
            self._depth = math.nan if depth is None else depth
            self._cond.notify_all()

    def wait(self, predicate, timeout: float) -> bool:
        """Wait (bounded) until ``predicate()`` holds under the runner's lock; False on
        timeout or a stop (a stopped wait never reads as a met condition: the case then
        fails with the stop's reason instead of measuring nothing)."""
        with self._cond:
            met = self._cond.wait_for(lambda: self._stop.is_set() or predicate(), timeout)
            return bool(met) and not self._stop.is_set()

    @property
    def condition(self) -> threading.Condition:
        """The lock + condition every input callback notifies (for experiments' own inputs)."""
        return self._cond

    # -------------------------------------------------------------- shared machinery
    @property
    def stopping(self) -> bool:
        return self._stop.is_set() or not rclpy.ok(context=self.context)

    @property
    def stop_event(self) -> threading.Event:
        """Set when the sequence is asked to end (for the experiments' own waits)."""
        return self._stop

    @property
    def case_timeout(self) -> float:
        return float(self.get_parameter("case_timeout").value)

    @property
    def measured_depth(self) -> float:
        with self._cond:
            return self._depth

    @property
    def measured_tensions(self) -> np.ndarray | None:
        with self._cond:
            return None if self._tensions is None else self._tensions.copy()

    def status(self, message: str) -> None:
        self._diag.update(OK, f"{self.current}: {message}")

    @staticmethod
    def _wrench(force: Sequence[float]) -> WrenchStamped:
        ws = WrenchStamped(wrench=Wrench(force=Vector3(x=float(force[0]), y=float(force[1]),
                                                       z=float(force[2]))))
        ws.header.frame_id = FRAME
        return ws

    def announce(self, case_id: str, tensions: Sequence[float], depth: float,
                 tip_force: Sequence[float]) -> None:
        """Open a case on ``experiment/case`` as ``<experiment>/<case_id>``."""
        msg = ExperimentCase(case_id=f"{self.current}/{case_id}",
                             tendon_tensions=[float(t) for t in tensions],
                             insertion_depth=float(depth),
                             tip_wrench=self._wrench(tip_force).wrench)
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = FRAME
        self._pub_case.publish(msg)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Driver ERRORs (a tripped tension cut-off, a fault, a failed move) taint the case
        they happen in: its numbers were not measured on a rig doing what it was told."""
        bad = [f"{st.name}: {st.message}" for st in msg.status
               if st.level == ERROR and st.name.startswith(DRIVER_DIAGNOSTICS)]
        if bad:
            with self._cond:
                self._driver_errors.extend(bad)
                count = len(self._driver_errors)
            self._diag.set_values(driver_errors=count)  # (a user sees them counted, too)

    def checked(self, run_case, *args):
        """``run_case(*args)``, failed if a driver reported ERROR on /diagnostics meanwhile."""
        with self._cond:
            mark, halts = len(self._driver_errors), self._halt.halts
        res = run_case(*args)
        if res.ok and (self._halt.halted or self._halt.halts != halts):
            return dataclasses.replace(res, ok=False, message=f"{REASON} during the case")
        with self._cond:
            errors = list(dict.fromkeys(self._driver_errors[mark:]))
        if self.stopping and self._stop_reason:
            # a node died or the run was stopped mid-case: the case fails with that reason,
            # not with whatever its interrupted wait reported ("tension did not settle")
            return dataclasses.replace(res, ok=False, message=self._stop_reason)
        if errors and res.ok:
            return dataclasses.replace(res, ok=False,
                                       message="driver ERROR during the case: " + errors[0])
        return res

    def with_retries(self, run_case, *args):
        """``run_case(*args)``, re-run up to ``case_retries`` times while its result is not
        ok (each attempt re-announces the case; tdct-analyze keeps the last window of a case
        announced twice in a row)."""
        res = self.checked(run_case, *args)
        for attempt in range(int(self.get_parameter("case_retries").value)):
            if res.ok or self.stopping or self._halt.halted:
                break
            self.get_logger().warning(f"{self.current}/{res.case_id} failed ({res.message}); "
                                      f"retry {attempt + 1}")
            self._stop.wait(float(self.get_parameter("retry_wait").value))  # bounded; stop ends it
            if self.stopping:
                break
            res = self.checked(run_case, *args)
        if not res.ok and self.stopping and self._stop_reason \
                and self._stop_reason not in res.message:
            # a node died while the failed case waited for its retry: that death is what a
            # user must read first (the failure it saw, e.g. an axis refusing, came of it)
            res = dataclasses.replace(res, message=f"{self._stop_reason}; the case had "
                                                   f"failed: {res.message}")
        self._record(res)
        return res

    def _record(self, res) -> None:
        """Keep a finished case at once: in ``results`` (so a crash or a stop later keeps
        it) and as a row appended to the experiment's CSV, flushed and fsynced."""
        name = self.current
        self.results.setdefault(name, []).append(res)
        path = self.output_file(name)
        if path is None:
            return
        row = asdict(res)
        path.parent.mkdir(parents=True, exist_ok=True)
        new = path not in self._started_files
        with path.open("w" if new else "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)
            f.flush()
            os.fsync(f.fileno())
        self._started_files.add(path)

    def close_window(self) -> None:
        """Close the experiment's last case window (once): what follows (loads taken off,
        the axis moved on) is not that case's settled state. Call it before cleaning up."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        depth = self.measured_depth
        self.announce(END_CASE, [0.0] * self.n_tendons, depth if math.isfinite(depth) else 0.0,
                      (0.0, 0.0, 0.0))

    def tell_model_load(self, force: Sequence[float]) -> None:
        """What the model is told the tip carries (``model/tip_wrench``, latched)."""
        ws = self._wrench(force)
        ws.header.stamp = self.get_clock().now().to_msg()
        self._pub_wrench.publish(ws)

    def set_payload(self, force: Sequence[float]) -> None:
        """The simulated rig's true tip load (``sim/payload``, latched; unseen by the model).
        A no-op on a real rig (``simulated_payload`` false): there the load is hung by hand."""
        if self._pub_payload is None:
            return
        ws = self._wrench(force)
        ws.header.stamp = self.get_clock().now().to_msg()
        self._pub_payload.publish(ws)

    def move_insertion(self, depth: float, timeout: float) -> tuple[bool, str]:
        """Move-and-wait through the insertion action (``timeout`` for the server to be
        there and for the move). No retry here: the goal and its result request are sent
        on the executor's thread (tdct_ros/action_calls.py), where rclpy can no longer lose
        their answers (ros2/rclpy#1123: "Ignoring unexpected goal response"); a move that
        fails for real (a drive that dropped out) is the case's to re-run
        (:meth:`with_retries`)."""
        out = self._move.call(MoveAxis.Goal(position=float(depth), max_velocity=0.0),
                              accept_timeout=min(timeout, 10.0), result_timeout=timeout,
                              stop=self._stop, server_timeout=timeout)
        if out.result is None:
            return False, "insertion goal rejected" if out.reason == "rejected" else out.reason
        return bool(out.result.success), out.result.message

    def settle(self, tensions: Sequence[float], timeout: float) -> bool:
        """Command ``tensions`` and wait until every measured tension stays within
        ``settle_tolerance`` for ``settle_time``."""
        target = np.asarray(tensions, dtype=float)
        tol = float(self.get_parameter("settle_tolerance").value)
        hold = float(self.get_parameter("settle_time").value)
        t_end = time.monotonic() + timeout
        since = None
        while time.monotonic() < t_end and not self._stop.is_set():
            self._pub_setpoint.publish(TensionSetpoint(tensions=[float(x) for x in target]))
            with self._cond:
                self._cond.wait(0.05)
                tau = self._tensions
            ok = tau is not None and tau.size == target.size and bool(
                np.all(np.abs(np.nan_to_num(tau, nan=np.inf) - target) <= tol))
            if ok:
                since = since or time.monotonic()
                if time.monotonic() - since >= hold:
                    return True
            else:
                since = None
        return False

    def wait_errors(self, n: int, timeout: float, *, hold: Sequence[float] | None = None
                    ) -> tuple[list[ShapeError] | None, str]:
        """The first ``n`` ``shape/error`` messages measured from now on, and compared with a
        prediction made from inputs after now; (None, why) after ``timeout`` or when the
        window's data are not sound: frames slower than ``min_frame_rate``, a shape error
        that moved by more than ``steady_tolerance`` over the window (the robot was still
        moving), or (``hold``: the commanded tensions) a measured tension that left
        ``settle_tolerance`` of them meanwhile.

        Call it once the rig has settled: under load, frames measured before may still be on
        their way (shape/error carries the measured shape's stamp; the recorder pairs each
        frame with the prediction for the inputs in force when it was measured)."""
        settled_ns = self.get_clock().now().nanoseconds
        if not self.wait(lambda: self._predicted_ns > settled_ns, timeout):
            return None, "no prediction after the tensions settled (is the model running?)"
        settled_ns = self.get_clock().now().nanoseconds
        with self._cond:
            start = len(self._errors)
            left_tolerance = []
            self._hold = (np.asarray(hold, dtype=float), left_tolerance) if hold else None

        def after() -> list[ShapeError]:
            return [e for e in self._errors[start:]
                    if e.header.stamp.sec * 1_000_000_000 + e.header.stamp.nanosec > settled_ns]

        try:
            if not self.wait(lambda: len(after()) >= n, timeout):
                return None, "no shape/error (is the recorder running and FBGS streaming?)"
        finally:
            with self._cond:
                self._hold = None
        with self._cond:
            errs = after()[:n]
        return self._sound(errs, left_tolerance)

    def _sound(self, errs: list[ShapeError], left_tolerance: list[str]
               ) -> tuple[list[ShapeError] | None, str]:
        """(errs, '') if the window's data are sound, else (None, why)."""
        stamps = [e.header.stamp.sec + e.header.stamp.nanosec * 1e-9 for e in errs]
        why = self._window_problem(stamps, left_tolerance)
        if why:
            return None, why
        rmse = [e.rmse for e in errs]
        spread = max(rmse) - min(rmse) if rmse else 0.0
        tol = float(self.get_parameter("steady_tolerance").value)
        if spread > tol:
            return None, (f"shape not steady: its error moved {spread * 1e3:.2f} mm over the "
                          f"window (steady_tolerance {tol * 1e3:g} mm)")
        return errs, ""

    def _window_problem(self, stamps: Sequence[float], left_tolerance: list[str]) -> str:
        """Why a measurement window is not sound ('' = sound): a tension that left the
        setpoint, or frames slower than ``min_frame_rate``."""
        if left_tolerance:
            return f"tension left the setpoint during the window ({left_tolerance[0]})"
        stamps = sorted(stamps)
        if len(stamps) >= 2:
            rate = (len(stamps) - 1) / max(stamps[-1] - stamps[0], 1e-9)
            min_rate = float(self.get_parameter("min_frame_rate").value)
            if rate < min_rate:
                return starved_refusal(rate, min_rate)
        return ""

    def wait_sound_shapes(self, n: int, timeout: float, since_ns: int | None = None, *,
                          hold: Sequence[float] | None = None
                          ) -> tuple[list[tuple[int, np.ndarray, np.ndarray]] | None, str]:
        """The first ``n`` measured shapes stamped after ``since_ns`` (default: now), if the
        window is sound (as :meth:`wait_errors`: frames at ``min_frame_rate``, the tensions
        within ``settle_tolerance`` of ``hold`` throughout, and the robot still: the mean tip
        of the window's second half within ``steady_tolerance`` of its first half's);
        else (None, why)."""
        since = self.now_ns() if since_ns is None else since_ns
        with self._cond:
            left_tolerance: list[str] = []
            self._hold = ((np.asarray(hold, dtype=float), left_tolerance)
                          if hold is not None else None)
        try:
            shapes = self.wait_shapes(n, timeout, since)
        finally:
            with self._cond:
                self._hold = None
        if shapes is None:
            return None, "no shape/measured in the window (is FBGS streaming?)"
        why = self._window_problem([t * 1e-9 for t, _, _ in shapes], left_tolerance)
        if why:
            return None, why
        tips = np.array([p[-1] for _, _, p in shapes])
        half = len(tips) // 2
        if half:
            drift = float(np.linalg.norm(tips[half:].mean(axis=0) - tips[:half].mean(axis=0)))
            tol = float(self.get_parameter("steady_tolerance").value)
            if drift > tol:
                return None, (f"shape not steady: the tip moved {drift * 1e3:.2f} mm over the "
                              f"window (steady_tolerance {tol * 1e3:g} mm)")
        return shapes, ""

    @property
    def model(self) -> TDCTModel:
        """The nominal model the experiments compare the measurements with."""
        if self._model is None:
            path = self.get_parameter("robot_params_file").value or str(DEFAULT_PARAMS_FILE)
            self._model = TDCTModel(load_params(path))
        return self._model

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _after(self, items, since_ns: int) -> list:
        return [x for x in items if x[0] > since_ns]

    def wait_shapes(self, n: int, timeout: float, since_ns: int | None = None
                    ) -> list[tuple[int, np.ndarray, np.ndarray]] | None:
        """The first ``n`` measured shapes stamped after ``since_ns`` (default: now)."""
        since = self.now_ns() if since_ns is None else since_ns
        if not self.wait(lambda: len(self._after(self._shapes, since)) >= n, timeout):
            return None
        with self._cond:
            return self._after(self._shapes, since)[:n]

    def wait_estimates(self, n: int, timeout: float, since_ns: int | None = None
                       ) -> list[tuple[int, np.ndarray]] | None:
        """The first ``n`` ``model/tip_wrench_estimate`` stamped after ``since_ns`` (now)."""
        since = self.now_ns() if since_ns is None else since_ns
        if not self.wait(lambda: len(self._after(self._estimates, since)) >= n, timeout):
            return None
        with self._cond:
            return self._after(self._estimates, since)[:n]

    def wait_setpoint_steady(self, hold: float, tolerance: float, timeout: float,
                             not_before: float = 0.0) -> float | None:
        """Wait until ``insertion/setpoint`` has stayed within ``tolerance`` for ``hold``
        seconds, all of them after ``not_before`` (time.monotonic), and the measured depth is
        there too; the setpoint, or None after timeout."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end and not self.stopping:
            with self._cond:
                self._cond.wait(0.1)
                now = time.monotonic()
                recent = [v for t, v in self._setpoints if t >= now - hold]
                old_enough = (bool(self._setpoints) and self._setpoints[0][0] <= now - hold
                              and now - hold >= not_before)
                depth = self._depth
            if (old_enough and recent and max(recent) - min(recent) <= tolerance
                    and math.isfinite(depth) and abs(depth - recent[-1]) <= tolerance):
                return recent[-1]
        return None

    def set_remote_parameter(self, node: str, name: str, value, timeout: float = 10.0
                             ) -> tuple[bool, str]:
        """Set parameter ``name`` of node ``node`` (e.g. ``/tdct/stiffness_scheduler``)."""
        cli = self._param_clients.get(node)
        if cli is None:
            cli = self.create_client(SetParameters, f"{node}/set_parameters",
                                     callback_group=self._group)
            self._param_clients[node] = cli
        if not cli.wait_for_service(timeout_sec=timeout):
            return False, f"{node}/set_parameters not available"
        done = threading.Event()
        fut = cli.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]))
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            return False, f"{node}/set_parameters did not answer"
        res = fut.result().results[0]
        return bool(res.successful), res.reason

    def _wait_ready(self, timeout: float) -> bool:
        """The rig is ready when every tendon reports a tension and the insertion axis a
        position (drivers connected, sensors streaming) and, with a recorder (a suite), the
        shape sensor streams and the model predicts: a model or a simulated rig still
        compiling its kernels (a fresh install: a minute and more under load) is no rig to
        run a case on, and a force sensor before its simulated rig reads 0 N.

        The time a process holds the kernel lock (:func:`kernel_warmup.compiling`: the first
        start after an install, compiling for every solving node) does not count against
        ``timeout``, up to ``COMPILE_GRACE`` s more: a loaded machine's compile outlasted
        a fixed 300 s and the run was refused with the rig only late."""
        def ready() -> bool:
            return not self._not_ready()
        budget, grace = timeout, COMPILE_GRACE
        said = False  # (whether the status says a compile is going on)
        while True:
            busy = grace > 0.0 and compiling()
            step = READY_SLICE if busy else min(READY_SLICE, budget)
            if step <= 0.0:
                return False
            if busy != said:
                said = busy
                self._diag.update(WARN, WAITING_COMPILE if busy else WAITING)
            t0 = time.monotonic()
            if self.wait(ready, step):
                return True
            if self.stopping:
                return False
            spent = time.monotonic() - t0
            if busy:
                grace -= spent
            else:
                budget -= spent

    def _not_ready(self) -> list[str]:
        """What the rig has not shown yet (empty: ready; see :meth:`_wait_ready`)."""
        missing = []
        if self._wait_recorder:
            if self._pub_case.get_subscription_count() == 0:
                missing.append("no recorder on experiment/case")
            if not self._shapes:
                missing.append("no FBGS shape")
            if self._predicted_ns == 0:
                missing.append("no model prediction")
        if (self._tensions is None or self._tensions.size == 0
                or not bool(np.all(np.isfinite(self._tensions)))):
            missing.append("no finite tendon tensions")
        if not math.isfinite(self._depth):
            missing.append("no insertion position")
        return missing

    # -------------------------------------------------------------- sequence
    def _run(self) -> None:
        try:
            self._diag.update(WARN, WAITING)
            if not self._wait_ready(float(self.get_parameter("ready_timeout").value)):
                if self.stopping:
                    return
                with self._cond:
                    why = "; ".join(self._not_ready())
                self._diag.update(ERROR, f"rig not ready: {why}")
                self.get_logger().error(f"rig not ready within ready_timeout: {why}")
                return
            for name, mod in self.modules.items():
                if self.stopping:
                    break
                self.current = name
                self.get_logger().info(f"experiment {name}: {self.planned[name]} cases")
                self._closed = False
                self.results[name] = []  # filled case by case (_record)
                try:
                    out = mod.run(self)
                finally:
                    self.close_window()
                if out is not None and len(out) >= len(self.results[name]):
                    self.results[name] = list(out)  # (the module's final list)
                self._write_output(name)
            bad = sum(not r.ok for rs in self.results.values() for r in rs)
            total = sum(len(rs) for rs in self.results.values())
            self._diag.update(ERROR if bad else OK, f"done: {total - bad}/{total} cases ok")
        except Exception as exc:  # the worker must always signal completion
            self._diag.update(ERROR, f"runner crashed: {exc!r}")
            self.get_logger().error(f"runner crashed: {exc!r}")
            raise
        finally:
            self.finished.set()

    def complete(self) -> bool:
        """Every experiment ran all its planned cases and every case is ok."""
        return all(len(self.results[n]) == self.planned[n]
                   and all(r.ok for r in self.results[n]) for n in self.names)

    def output_file(self, name: str) -> Path | None:
        out = self.get_parameter("output").value
        return experiments.output_path(out, name) if out else None

    def _write_output(self, name: str) -> None:
        path = self.output_file(name)
        results = self.results[name]
        if path is None or not results:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")  # the rows so far stay until replaced whole
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(asdict(results[0])))
            w.writeheader()
            for r in results:
                w.writerow(asdict(r))
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
        self._started_files.add(path)

    def stop(self, reason: str = "") -> None:
        """Ask the sequence to end (it finishes the wait it is in, then returns); a
        ``reason`` (e.g. "fbgs_node died (exit code -9)") becomes the running case's."""
        if reason and not self._stop_reason:
            self._stop_reason = reason
        self._stop.set()
        with self._cond:
            self._cond.notify_all()

    def destroy_node(self) -> None:
        self.stop()
        self._worker.join(timeout=5.0)
        self._move.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(ExperimentRunner, args, threads=1, name="experiment_runner")


if __name__ == "__main__":
    main()
