"""FBGS node: the fiber shape sensor's measured backbone shape -> tdct_msgs/RobotShape + Path.

A thin adapter over :class:`hw_drivers.fbgs.FbgsShapeSensor` (backend ``fbgs_tcp``). A worker
thread owns the TCP client: it connects (exponential backoff), reads the newest frame, maps it
to ``tdct_base`` and resamples it every ``grid_step`` m over the robot length 0..L, and
publishes ``shape/measured`` and ``shape/measured_path``. ``/diagnostics`` says ERROR
"disconnected" while the server is away and "stale" when no frame came for
``stale_timeout`` s. The blocking reads never run in an executor callback.

Orientation of each published pose: *estimated from the tangent*. FBGS measures positions
only (no twist), so each pose's z axis is the unit tangent (the chord over +-``tangent_window``
m of the resampled points, shortened at the ends) and the frame is the smallest rotation of
``tdct_base`` that turns +z onto it (no twist about the backbone). Point noise shows in these
orientations: about 0.2 mm * sqrt(2) / 12 mm = 1.4 deg (1 sigma per axis) at the default
window and simulated noise, twice that at the two ends.

``simulate: true`` starts the loopback FBGS server of :mod:`hw_drivers.sim.fbgs_sim` and points
the real client at it. Its true shape is the ``tdct_model`` forward solution with perturbed
parameters (``sim_param_overrides``) at the current actuation (``tendons/joint_states``
effort, ``insertion/joint_states`` position): solved in the subscription callbacks (warm
started), handed to the server thread under a lock; a solve that does not converge keeps the
last shape. ``node.simulator`` is the :class:`FbgsSimulator` (fault injection in tests).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Path as PathMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from tdct_msgs.msg import RobotShape

from hw_drivers import registry
from hw_drivers.errors import (
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    ProtocolError,
)
from tdct_model import DEFAULT_PARAMS_FILE, ForwardResult, RobotParams, TDCTModel, load_params

from . import conversions as conv
from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .node_support import LATCHED_QOS, Backoff, descriptor, run_node

__all__ = ["FbgsNode", "apply_sim_overrides", "main", "tangent_frames", "uniform_grid"]

INPUT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
STALE_RECONNECT = 3  # consecutive read timeouts before the connection is reopened
DEFAULT_SIM_OVERRIDES = ["body_youngs_modulus*=1.05", "tendon_offset+=-0.0003"]


def uniform_grid(length: float, step: float) -> np.ndarray:
    """Arc lengths 0, step, 2 step, ... up to and including ``length`` (m)."""
    g = np.arange(0.0, length + 1e-12, step)
    if length - g[-1] > 1e-9:
        g = np.append(g, length)
    return g


def tangent_frames(positions: np.ndarray, half_window: int = 1) -> np.ndarray:
    """(N, 3) points -> (N, 3, 3) frames whose z is the unit tangent, without twist (the
    smallest rotation taking +z onto the tangent).

    The tangent at point i is the chord from point i - w to i + w (``w = half_window``,
    shortened at the ends): for a circular arc the symmetric chord is parallel to the tangent,
    and a wider chord averages the point noise.
    """
    p = np.asarray(positions, dtype=float)
    n = len(p)
    i = np.arange(n)
    t = p[np.minimum(i + half_window, n - 1)] - p[np.maximum(i - half_window, 0)]
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    t = np.where(norm > 0, t / np.where(norm > 0, norm, 1.0), [0.0, 0.0, 1.0])
    # Rodrigues for e3 -> t: R = I + [v]x + [v]x^2 / (1 + c), v = e3 x t, c = t_z
    v = np.column_stack([-t[:, 1], t[:, 0], np.zeros(n)])
    c = t[:, 2]
    vx = np.zeros((n, 3, 3))
    vx[:, 0, 1], vx[:, 0, 2] = -v[:, 2], v[:, 1]
    vx[:, 1, 0], vx[:, 1, 2] = v[:, 2], -v[:, 0]
    vx[:, 2, 0], vx[:, 2, 1] = -v[:, 1], v[:, 0]
    back = c < -1 + 1e-9  # tangent along -z: half turn about x
    scale = np.where(back, 0.0, 1.0 / np.where(back, 1.0, 1.0 + c))
    rot = np.eye(3) + vx + (vx @ vx) * scale[:, None, None]
    rot[back] = np.diag([1.0, -1.0, -1.0])
    return rot


def apply_sim_overrides(params: RobotParams, items: Sequence[str]) -> RobotParams:
    """Perturb ``params`` by ``key=value`` (absolute), ``key*=factor`` or ``key+=delta``
    strings (keys as in the robot YAML).

    Raises:
        ValueError: malformed item or unknown key / bad value (named).
    """
    absolute: list[str] = []
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            msg = f"sim_param_overrides expects key=value, key*=f or key+=d, got {item!r}"
            raise ValueError(msg)
        if key[-1] in "*+":
            op, key = key[-1], key[:-1].strip()
            try:
                base, arg = float(getattr(params, key)), float(value)
            except (AttributeError, TypeError, ValueError):
                msg = f"sim_param_overrides: {item!r} needs a numeric robot parameter and value"
                raise ValueError(msg) from None
            absolute.append(f"{key}={base * arg if op == '*' else base + arg!r}")
        else:
            absolute.append(f"{key}={value.strip()}")
    return params.with_overrides(absolute) if absolute else params


class FbgsNode(Node):
    """Node ``fbgs`` (namespace /tdct): measured shape, its Path, diagnostics.

    Args:
        driver: optional ready-made ``ShapeSensor`` (with ``connected``, ``reconnect`` and
            ``read_latest``); when given, none is created from the parameters.
        kwargs: passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, *, driver: Any | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("fbgs", **kwargs)
        self._declare_parameters()
        p = self._param
        backend = str(p("backend"))
        simulate = bool(p("simulate"))
        self.stale_timeout = float(p("stale_timeout"))
        self._frame = str(p("frame_id"))
        backoff = [float(x) for x in p("reconnect_backoff")]
        rpy = [float(x) for x in p("rotation_rpy")]
        translation = [float(x) for x in p("translation")]
        for bad, msg in (
            (backend != "fbgs_tcp", f"backend must be fbgs_tcp, got {backend!r}"),
            (len(backoff) != 2 or not 0 < backoff[0] <= backoff[-1],
             f"reconnect_backoff must be [first, max] with 0 < first <= max, got {backoff}"),
            (len(rpy) != 3 or len(translation) != 3,
             "rotation_rpy and translation take 3 numbers each"),
        ):
            if bad:
                raise ValueError(msg)
        robot_file = str(p("robot_params_file")) or str(DEFAULT_PARAMS_FILE)
        self.params = load_params(Path(robot_file))
        self.grid = uniform_grid(self.params.length, float(p("grid_step")))
        self._half_window = max(1, math.floor(float(p("tangent_window")) / float(p("grid_step"))
                                              + 0.5))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.simulator: Any = None
        self._handle: registry.SimulatorHandle | None = None
        self._sim_lock = threading.Lock()
        self._sim_shape: tuple[np.ndarray, np.ndarray] | None = None
        self.sim_solves = 0
        self.sim_failures = 0
        # measured shapes of a simulated robot mean something only once the simulation is
        # coupled to the rig's actuation (set at the first tendons/joint_states)
        self._sim_coupled = threading.Event()
        self._couple_deadline = time.monotonic() + float(p("sim_couple_timeout"))
        if not simulate:
            self._sim_coupled.set()
        if driver is None:
            cfg: dict[str, Any] = {
                "host": str(p("host")), "port": int(p("port")), "rotation_rpy": rpy,
                "translation": translation, "arc_offset": float(p("arc_offset")),
                "grid": self.grid, "timeout": self.stale_timeout,
                "reconnect_backoff": (backoff[0], backoff[1])}
            if simulate:
                cfg = self._start_simulator(cfg, [str(x) for x in p("sim_param_overrides")])
            try:
                driver = registry.create("shape", backend, **cfg)
            except BaseException:
                self._close_simulator()
                raise
        self.driver = driver

        self.stopping = threading.Event()
        self.wake = threading.Event()
        self.backoff = Backoff(backoff[0], backoff[1])
        self.frames = 0
        self.connections = 0
        self._level: bytes | None = None
        self._pub_shape = self.create_publisher(RobotShape, "shape/measured", OUTPUT_QOS)
        self._pub_path = self.create_publisher(PathMsg, "shape/measured_path", 1)
        self._diag = DiagnosticsUpdater(
            self, "tdct/fbgs", f"fbgs {self._endpoint()}", float(p("diagnostics_period")),
            callback_group=MutuallyExclusiveCallbackGroup())
        self._thread = threading.Thread(target=self._run, name="fbgs-reader", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"FBGS shape sensor at {self._endpoint()}{' (simulated)' if simulate else ''}, "
            f"{len(self.grid)} points every {float(p('grid_step')):g} m")

    def _declare_parameters(self) -> None:
        ro = {"read_only": True}
        self.declare_parameter("backend", "fbgs_tcp", descriptor(
            "Driver backend: fbgs_tcp", **ro))
        self.declare_parameter("simulate", False, descriptor(
            "Start the simulated FBGS server (true shape from the perturbed model) and point "
            "the driver at it; host/port are then the simulator's", **ro))
        self.declare_parameter("host", "127.0.0.1", descriptor(
            "FBGS Shape Sensing server", **ro))
        self.declare_parameter("port", 5001, descriptor(
            "FBGS Shape Sensing server TCP port", imin=1, imax=65535, **ro))
        self.declare_parameter("rotation_rpy", [0.0, 0.0, 0.0], descriptor(
            "Fiber frame -> tdct_base rotation, roll pitch yaw [rad] (R = Rz Ry Rx)", **ro))
        self.declare_parameter("translation", [0.0, 0.0, 0.0], descriptor(
            "Fiber frame origin in tdct_base [m]", **ro))
        self.declare_parameter("arc_offset", 0.0, descriptor(
            "Fiber arc length from its first point to the robot base [m]",
            fmin=0.0, fmax=10.0, **ro))
        self.declare_parameter("grid_step", 0.002, descriptor(
            "Resampling step along the robot, 0..L [m]", fmin=1e-4, fmax=0.1, **ro))
        self.declare_parameter("tangent_window", 0.006, descriptor(
            "Half width of the chord that estimates each pose's tangent [m]",
            fmin=0.0, fmax=0.1, **ro))
        self.declare_parameter("robot_params_file", "", descriptor(
            "Robot parameter YAML ('' = the packaged config/tdct_paper.yaml)", **ro))
        self.declare_parameter("frame_id", "tdct_base", descriptor(
            "Frame of the published shape", **ro))
        self.declare_parameter("stale_timeout", 1.0, descriptor(
            "Watchdog: no frame for this long is stale (ERROR) [s]", fmin=0.01, fmax=60.0))
        self.declare_parameter("reconnect_backoff", [0.1, 2.0], descriptor(
            "First and largest delay between reconnect attempts [s]", **ro))
        self.declare_parameter("diagnostics_period", 1.0, descriptor(
            "Period of /diagnostics [s]", fmin=0.01, fmax=60.0, **ro))
        self.declare_parameter("sim_param_overrides", DEFAULT_SIM_OVERRIDES, descriptor(
            "simulate: perturbation of the true robot, 'key=value', 'key*=factor' or "
            "'key+=delta' (robot YAML keys)", **ro))
        self.declare_parameter("sim_noise", 0.0002, descriptor(
            "simulate: standard deviation of the point noise [m]", fmin=0.0, fmax=0.1))
        self.declare_parameter("sim_rate", 50.0, descriptor(
            "simulate: frames per second", fmin=0.1, fmax=1000.0, **ro))
        self.declare_parameter("sim_couple_timeout", 10.0, descriptor(
            "simulate: publish no measured shape until tendons/joint_states arrives, for at "
            "most this long [s] (then stream the uncoupled robot with a warning). Under "
            "start-up load discovery took seconds, and the straight robot was measured "
            "while the tendons pulled", fmin=0.0, fmax=600.0, **ro))
        self.declare_parameter("insertion_joint", "insertion", descriptor(
            "simulate: JointState name of the insertion axis (a single joint is taken "
            "whatever its name)", **ro))


    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _endpoint(self) -> str:
        return f"{getattr(self.driver, 'host', '?')}:{getattr(self.driver, 'port', '?')}"

    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        for c in changes:
            if c.name == "stale_timeout":
                self.stale_timeout = float(c.value)
            elif c.name == "sim_noise" and self.simulator is not None:
                self.simulator.noise_std = float(c.value)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ simulation
    def _start_simulator(self, cfg: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
        self.sim_params = apply_sim_overrides(self.params, overrides)
        self._sim_model = TDCTModel(self.sim_params)
        self._sim_tensions = np.zeros(self.sim_params.n_tendons)
        self._sim_depth = 0.0
        self._sim_force = np.zeros(3)
        self._sim_moment = np.zeros(3)
        self._sim_last: ForwardResult | None = None
        self._sim_insertion = str(self._param("insertion_joint"))
        self._sim_group = MutuallyExclusiveCallbackGroup()
        if not self._sim_solve():
            msg = "the simulated robot's model does not converge straight at depth 0"
            raise ValueError(msg)
        self._handle = registry.start_simulator(
            "shape", "fbgs_tcp", sim_options={
                "shape_fn": self._true_shape, "noise_std": float(self._param("sim_noise")),
                "rate_hz": float(self._param("sim_rate"))}, **cfg)
        self.simulator = self._handle.device
        self.create_subscription(JointState, "tendons/joint_states", self._on_tendons,
                                 INPUT_QOS, callback_group=self._sim_group)
        self.create_subscription(JointState, "insertion/joint_states", self._on_insertion,
                                 INPUT_QOS, callback_group=self._sim_group)
        # the load hung on the tip: the same wrench the model node is told about
        self.create_subscription(WrenchStamped, "model/tip_wrench", self._on_tip_wrench,
                                 LATCHED_QOS, callback_group=self._sim_group)
        return dict(self._handle.config)

    def _on_tip_wrench(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force
        m = msg.wrench.torque
        force = np.array([f.x, f.y, f.z], dtype=float)
        moment = np.array([m.x, m.y, m.z], dtype=float)
        if not (np.all(np.isfinite(force)) and np.all(np.isfinite(moment))):
            return
        if not (np.array_equal(force, self._sim_force) and np.array_equal(moment,
                                                                          self._sim_moment)):
            self._sim_force, self._sim_moment = force, moment
            self._sim_solve()

    def _true_shape(self) -> tuple[np.ndarray, np.ndarray]:
        """shape_fn of the simulator (its server thread): the latest solved shape."""
        with self._sim_lock:
            assert self._sim_shape is not None  # solved before the server starts
            return self._sim_shape

    def _on_tendons(self, msg: JointState) -> None:
        self._sim_coupled.set()
        index = {n: i for i, n in enumerate(msg.name)}
        tau = self._sim_tensions.copy()
        for k in range(len(tau)):
            i = index.get(f"tendon_{k + 1}")
            if i is not None and i < len(msg.effort):
                e = float(msg.effort[i])
                tau[k] = e if math.isfinite(e) and e > 0 else 0.0  # NaN: tension unknown
        if not np.array_equal(tau, self._sim_tensions):
            self._sim_tensions = tau
            self._sim_solve()

    def _on_insertion(self, msg: JointState) -> None:
        names = list(msg.name)
        if self._sim_insertion in names:
            i = names.index(self._sim_insertion)
        elif len(names) == 1:
            i = 0
        else:
            return
        if i >= len(msg.position) or not math.isfinite(msg.position[i]):
            return
        d = min(max(float(msg.position[i]), 0.0), self.sim_params.length)
        if d != self._sim_depth:
            self._sim_depth = d
            self._sim_solve()

    def _sim_solve(self) -> bool:
        try:
            res = self._sim_model.solve(self._sim_tensions, self._sim_depth,
                                        tip_force=self._sim_force, tip_moment=self._sim_moment,
                                        guess=self._sim_last)
        except ValueError as exc:
            res = None
            why = str(exc)
        else:
            why = res.message
        self.sim_solves += 1
        if res is None or not res.converged:
            self.sim_failures += 1
            self.get_logger().warn(f"simulated shape kept: solve failed ({why})",
                                   throttle_duration_sec=2.0)
            return False
        self._sim_last = res
        shape = (np.array(res.s, dtype=float), np.array(res.positions, dtype=float))
        with self._sim_lock:
            self._sim_shape = shape
        return True

    # ------------------------------------------------------------------ reader thread
    def _status(self, level: bytes, message: str, **values: object) -> None:
        values.update(frames=self.frames, reconnects=max(0, self.connections - 1),
                      protocol_errors=getattr(self.driver, "protocol_errors", 0))
        self._diag.update(level, message, **values)
        if level != self._level:  # publish transitions at once
            self._level = level
            self._guarded(self._diag.publish)

    def _run(self) -> None:
        drv = self.driver
        timeouts = 0
        live = False
        self._status(WARN, "connecting")
        while not self.stopping.is_set():
            if not live:
                live = self._connect()
                continue
            try:
                frame = drv.read_latest(timeout=self.stale_timeout)
            except DeviceDisconnected as exc:
                live = False
                self._status(ERROR, f"disconnected: {exc}")
                continue
            except DriverTimeout:
                timeouts += 1
                self._status(ERROR, f"stale: no frame for {self.stale_timeout:g} s")
                if timeouts >= STALE_RECONNECT:  # a silent server: reopen the connection
                    timeouts, live = 0, False
                continue
            except ProtocolError as exc:
                self._status(WARN, f"garbled frame skipped: {exc}")
                continue
            except ConfigError as exc:
                self._status(ERROR, f"fiber does not cover the robot: {exc}")
                continue
            except DriverError as exc:
                live = False
                self._status(ERROR, f"driver error: {exc}")
                continue
            timeouts = 0
            if not self._coupled():
                continue
            self.frames += 1
            self._publish(frame)
            self._status(OK, "measuring", sample=frame.sample,
                         tip_z=float(frame.positions[-1, 2]))
        try:
            drv.close()
        except DriverError as exc:
            self.get_logger().warn(f"close failed: {exc}")

    def _coupled(self) -> bool:
        """Whether measured shapes may be published (always, unless simulating)."""
        if self._sim_coupled.is_set():
            return True
        if time.monotonic() < self._couple_deadline:
            self._status(WARN, "simulated robot: waiting for tendons/joint_states")
            return False
        self.get_logger().warn("simulated robot: no tendons/joint_states within "
                               "sim_couple_timeout; streaming the uncoupled robot")
        self._sim_coupled.set()
        return True

    def _connect(self) -> bool:
        if not self.backoff.ready():
            self.wake.wait(0.05)
            return False
        try:
            self.driver.reconnect(attempts=1)
        except DriverError as exc:
            delay = self.backoff.failed()
            self._status(ERROR, f"disconnected: {exc} (retry in {delay:.2g} s)")
            self.wake.wait(delay)
            return False
        self.backoff.succeeded()
        self.connections += 1
        self._status(WARN, "connected, waiting for frames")
        return True

    def _publish(self, frame: Any) -> None:
        age = max(0.0, time.monotonic() - frame.stamp)
        stamp = self.get_clock().now().nanoseconds - round(age * 1e9)
        header = Header(frame_id=self._frame)
        header.stamp.sec, header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        pos = np.asarray(frame.positions, dtype=float)
        rot = tangent_frames(pos, self._half_window)
        shape = conv.shape_from_arrays(header, frame.arc_length, pos, rot)
        self._guarded(self._pub_shape.publish, shape)
        self._guarded(self._pub_path.publish, conv.path_from_shape(shape))

    def _guarded(self, fn: Callable[..., Any], *args: Any) -> None:
        """Publish from the reader thread; stop quietly if the context went away (Ctrl-C
        shuts the context down before destroy_node stops the thread)."""
        if self.stopping.is_set():
            return
        try:
            fn(*args)
        except Exception:
            if self.context.ok():
                raise
            self.stopping.set()

    # ------------------------------------------------------------------ shutdown
    def _close_simulator(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def destroy_node(self) -> None:
        self.stopping.set()
        self.wake.set()
        if self._thread.is_alive():
            self._thread.join(self.stale_timeout + 3.0)
        self._close_simulator()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(FbgsNode, args, threads=1, name="fbgs_node")


if __name__ == "__main__":
    main()
