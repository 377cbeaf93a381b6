"""FBGS node: the fiber shape sensor's measured backbone shape -> tdct_msgs/RobotShape + Path.

A lifecycle node (:mod:`tdct_ros.managed_driver`): ``configure`` connects to the interrogator's
server (simulated: once the rig announced it; host unset: fails with the reason),
``activate`` starts reading and publishing frames, ``deactivate`` stops publishing (the
connection stays), ``cleanup`` closes it; ``autostart`` (default true) goes to active on its
own. A thin adapter over :class:`hw_drivers.fbgs.FbgsShapeSensor` (backend ``fbgs_tcp``). A worker
thread owns the TCP client: it connects (exponential backoff), reads the newest frame, maps it
to ``tdct_base`` and resamples it every ``grid_step`` m over the robot length 0..L, and
publishes ``shape/measured`` and ``shape/measured_path``. ``/diagnostics`` says ERROR
"disconnected" while the server is away and "stale" when no frame came for
``stale_timeout`` s, WARN while frames come slower than ``min_frame_rate`` (and OK again once
they do not). The blocking reads never run in an executor callback.

Stamps (``stamp_source``): by default a shape's header stamp is when the interrogator
*measured* it: the frame's date and time fields (``device_time_format``) mapped onto this
host's clock by the least latency seen over 10 s (:mod:`hw_drivers.device_clock`), so a frame
read late (a starved node, a congested link) keeps its measurement time and a closed loop does
not count a shape measured before the actuators arrived. ``/diagnostics`` carries the last
frame's ``latency_ms`` beyond that least one, the ``clock_resets`` (device clock set back) and
WARNs when the fields are unreadable (those frames stamped at receipt). ``receipt`` stamps each
frame when this node read it.

Orientation of each published pose: *estimated from the tangent*. FBGS measures positions
only (no twist), so each pose's z axis is the unit tangent (the chord over +-``tangent_window``
m of the resampled points, shortened at the ends) and the frame is the smallest rotation of
``tdct_base`` that turns +z onto it (no twist about the backbone). Point noise shows in these
orientations: about 0.2 mm * sqrt(2) / 12 mm = 1.4 deg (1 sigma per axis) at the default
window and simulated noise, twice that at the two ends.

``simulate: true`` means only "connect the real driver to the simulator's endpoint": the
simulated rig (``sim_rig_node``, :mod:`hw_drivers.sim.rig`) serves the true shape over loopback
TCP and announces ``host:port`` on ``sim/fbgs_endpoint`` (latched) once its robot is coupled to
the actuation; this node connects its driver there. It holds no model and no simulator.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
from nav_msgs.msg import Path as PathMsg
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header, String
from tdct_msgs.msg import RobotShape

from hw_drivers import registry
from hw_drivers.errors import (
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    ProtocolError,
)
from hw_drivers.fbgs import DEVICE_TIME_FORMAT, STAMP_SOURCES
from hw_drivers.fbgs_geometry import tangent_frames, uniform_grid
from hw_drivers.interfaces import StreamingShapeSensor
from hw_drivers.preflight import fbgs_cause
from tdct_model import DEFAULT_PARAMS_FILE, load_params

from . import cdr
from . import conversions as conv
from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .managed_driver import ManagedDriver, TransitionQueue
from .node_support import LATCHED_QOS, Backoff, call_from_thread, descriptor, run_node
from .retry_notice import RetryNotice

__all__ = ["FbgsNode", "main"]

OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
STALE_RECONNECT = 3  # consecutive read timeouts before the connection is reopened
INACTIVE_MESSAGE = ("inactive: connected, frames not published; activate the node (ros2 "
                    "lifecycle set <node> activate)")
UNCONFIGURED_MESSAGE = ("unconfigured: not connected; configure the node (ros2 lifecycle set "
                        "<node> configure)")
NOT_CONFIGURED = ("not configured: parameter host is unset; set it to the interrogator PC's "
                  "address (FBGS Shape Sensing, port 5001) in the parameter file")


class FbgsNode(ManagedDriver):
    """Node ``fbgs`` (namespace /tdct): measured shape, its Path, diagnostics.

    Args:
        driver: optional ready-made ``ShapeSensor`` (with ``connected``, ``reconnect`` and
            ``read_latest``); when given, none is created from the parameters.
        kwargs: passed to :class:`rclpy.node.Node`.
    """

    def __init__(self, *, driver: StreamingShapeSensor | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("fbgs", **kwargs)
        self._declare_parameters()
        self._declare_autostart()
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
            (str(p("stamp_source")) not in STAMP_SOURCES,
             f"stamp_source must be one of {STAMP_SOURCES}, got {p('stamp_source')!r}"),
        ):
            if bad:
                raise ValueError(msg)
        robot_file = str(p("robot_params_file")) or str(DEFAULT_PARAMS_FILE)
        self.params = load_params(Path(robot_file))
        self.grid = uniform_grid(self.params.length, float(p("grid_step")))
        self._half_window = max(1, math.floor(float(p("tangent_window")) / float(p("grid_step"))
                                              + 0.5))
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.simulate = simulate
        self._cfg: dict[str, Any] = {
            "host": str(p("host")), "port": int(p("port")), "rotation_rpy": rpy,
            "translation": translation, "arc_offset": float(p("arc_offset")),
            "grid": self.grid, "timeout": self.stale_timeout,
            "reconnect_backoff": (backoff[0], backoff[1]),
            "stamp_source": str(p("stamp_source")),
            "device_time_format": str(p("device_time_format"))}
        # simulated: the driver is made when the simulated rig announces its endpoint
        self._endpoint_known = threading.Event()
        # no host, no guess: the node waits and says so (a lab sets the interrogator's address)
        self._unset = driver is None and not simulate and not self._cfg["host"]
        if driver is None and not simulate and not self._unset:
            driver = registry.create("shape", backend, **self._cfg)
        self.driver: StreamingShapeSensor | None = driver
        if driver is not None:
            self._endpoint_known.set()
        elif simulate:
            self.create_subscription(String, "sim/fbgs_endpoint", self._on_endpoint,
                                     LATCHED_QOS)
        self._backend = backend

        self.stopping = threading.Event()
        self.wake = threading.Event()
        self.mode = "unconfigured"  # the lifecycle state the reader thread follows
        self._transitions = TransitionQueue("fbgs", self.wake.set)
        self._live = False
        self.backoff = Backoff(backoff[0], backoff[1])
        self._notice = RetryNotice()  # one clear line when the server is missing, then rarely
        self.frames = 0
        self.connections = 0
        self._level: bytes | None = None
        self._pub_shape = self.create_publisher(RobotShape, "shape/measured", OUTPUT_QOS)
        self._pub_path = self.create_publisher(PathMsg, "shape/measured_path", 1)
        self._path_period = 1.0 / float(self.get_parameter("path_rate").value)
        self._last_path = -math.inf
        self._diag = DiagnosticsUpdater(
            self, "tdct/fbgs", f"fbgs {self._endpoint()}", float(p("diagnostics_period")),
            callback_group=MutuallyExclusiveCallbackGroup())
        # judged only while frames should come (active, connected); a slow stream is a WARN
        self._frame_rate = self._diag.watch_rate("shape/measured frames",
                                                 float(p("min_frame_rate")))
        self._frame_rate.expect(False)
        self._slow = False
        self._thread = threading.Thread(target=self._run, name="fbgs-reader", daemon=True)
        self._thread.start()
        if self._unset:
            self.get_logger().error(NOT_CONFIGURED)
        where = "the simulated rig" if simulate else "nowhere (host unset)"
        self.get_logger().info(
            f"FBGS shape sensor at {self._endpoint() if driver else where}, "
            f"{len(self.grid)} points every {float(p('grid_step')):g} m"
            + ("" if self.autostart else "; autostart off: waiting for configure"))
        self._start_lifecycle(Backoff(backoff[0], backoff[1]))

    def _declare_parameters(self) -> None:
        ro = {"read_only": True}
        self.declare_parameter("backend", "fbgs_tcp", descriptor(
            "Driver backend: fbgs_tcp", **ro))
        self.declare_parameter("simulate", False, descriptor(
            "Connect the driver to the simulated rig's FBGS server (its host:port comes on "
            "sim/fbgs_endpoint; host/port are then ignored)", **ro))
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
        self.declare_parameter("min_frame_rate", 20.0, descriptor(
            "Frames per second below which the stream is degraded (WARN while active and "
            "connected; 0 = not judged) [Hz]", fmin=0.0, fmax=10000.0, **ro))
        self.declare_parameter("reconnect_backoff", [0.1, 2.0], descriptor(
            "First and largest delay between reconnect attempts [s]", **ro))
        self.declare_parameter("path_rate", 10.0, descriptor(
            "Rate of the nav_msgs/Path display copy shape/measured_path [Hz] (shape/measured "
            "itself carries every frame)", fmin=0.1, fmax=1000.0, read_only=True))
        self.declare_parameter("diagnostics_period", 1.0, descriptor(
            "Period of /diagnostics [s]", fmin=0.01, fmax=60.0, **ro))
        self.declare_parameter("stamp_source", "device", descriptor(
            "What a shape's header stamp is: device = when the interrogator measured it (its "
            "date/time fields on this host's clock), receipt = when this node read it", **ro))
        self.declare_parameter("device_time_format", DEVICE_TIME_FORMAT, descriptor(
            "strptime format of a frame's '<date> <time>' fields (stamp_source device)", **ro))


    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _endpoint(self) -> str:
        return f"{getattr(self.driver, 'host', '?')}:{getattr(self.driver, 'port', '?')}"

    def _apply_parameters(self, changes: list[Any]) -> None:
        """Post-set (the declared ranges validated the change)."""
        for c in changes:
            if c.name == "stale_timeout":
                self.stale_timeout = float(c.value)

    # ------------------------------------------------------------------ simulation
    def _on_endpoint(self, msg: String) -> None:
        host, _, port = msg.data.rpartition(":")
        if self._endpoint_known.is_set():
            return
        try:
            cfg = {**self._cfg, "host": host, "port": int(port)}
            self.driver = registry.create("shape", self._backend, **cfg)
        except (ValueError, DriverError) as exc:
            self.get_logger().error(f"sim/fbgs_endpoint {msg.data!r} unusable: {exc}")
            return
        self.get_logger().info(f"simulated rig's FBGS server at {host}:{port}")
        self._endpoint_known.set()
        self.wake.set()
        self._autostart_now()

    # ------------------------------------------------------------------ reader thread
    def _status(self, level: bytes, message: str, **values: object) -> None:
        values.update(frames=self.frames, reconnects=max(0, self.connections - 1),
                      protocol_errors=getattr(self.driver, "protocol_errors", 0))
        self._diag.update(level, message, **values)
        if level != self._level:  # publish transitions at once
            self._level = level
            self._guarded(self._diag.publish)

    def _run(self) -> None:
        self._status(WARN, UNCONFIGURED_MESSAGE if self._endpoint_known.is_set() or self._unset
                     else "unconfigured: waiting for the simulated rig's FBGS endpoint "
                          "(sim/fbgs_endpoint)")
        timeouts = 0
        while not self.stopping.is_set():
            self._serve_transitions()
            self._frame_rate.expect(self.mode == "active" and self._live)
            if self.mode != "active":  # nothing to read: wait for a transition or a stop
                self.wake.wait()
                self.wake.clear()
                continue
            drv = self.driver
            if not self._live:
                self._live = self._connect()
                continue
            try:
                frame = drv.read_latest(timeout=self.stale_timeout)
            except DeviceDisconnected as exc:
                self._live = False
                self._status(ERROR, f"disconnected: {exc}")
                continue
            except DriverTimeout:
                timeouts += 1
                self._status(ERROR, f"stale: no frame for {self.stale_timeout:g} s")
                if timeouts >= STALE_RECONNECT:  # a silent server: reopen the connection
                    timeouts, self._live = 0, False
                continue
            except ProtocolError as exc:
                self._status(WARN, f"garbled frame skipped: {exc}")
                continue
            except ConfigError as exc:
                self._status(ERROR, f"fiber does not cover the robot: {exc}")
                continue
            except DriverError as exc:
                self._live = False
                self._status(ERROR, f"driver error: {exc}")
                continue
            timeouts = 0
            self.frames += 1
            self._frame_rate.tick()
            self._publish(frame)
            self._measuring(drv, frame)
            self._publish_if_rate_changed()
        self._transitions.refuse_all("node shutting down")
        if self.driver is not None:
            try:
                self.driver.close()
            except DriverError as exc:
                self.get_logger().warn(f"close failed: {exc}")

    def _measuring(self, drv: Any, frame: Any) -> None:
        """OK with the frame's sample and stamp figures; WARN if it was stamped at receipt
        for an unreadable device time."""
        clock = getattr(drv, "clock", None)
        device = getattr(drv, "stamp_source", "") == "device"
        stamps = {} if clock is None or not device else {
            "latency_ms": round(clock.latency * 1e3, 1), "clock_resets": clock.resets,
            "device_time_errors": drv.device_time_errors}
        problem = getattr(drv, "stamp_problem", None)
        self._status(WARN if problem else OK, f"measuring; {problem}" if problem else
                     "measuring", sample=frame.sample, tip_z=float(frame.positions[-1, 2]),
                     **stamps)

    def _publish_if_rate_changed(self) -> None:
        """A stream that turns slow (or healthy again) is published at once, not at the next
        diagnostics period."""
        slow = bool(self._frame_rate.problem())
        if slow != self._slow:
            self._slow = slow
            self._guarded(self._diag.publish)

    # ------------------------------------------------------------------ lifecycle
    def request(self, transition: str) -> Future:
        """A lifecycle transition for the reader thread; the future gives (ok, reason)."""
        return self._transitions.request(transition)

    def _device_workers(self) -> list[FbgsNode]:
        return [self]

    def _autostart_may_configure(self) -> bool:
        return self._endpoint_known.is_set() or self._unset

    def _serve_transitions(self) -> None:
        self._transitions.serve({"configure": self._configure, "activate": self._activate,
                                 "deactivate": self._deactivate, "cleanup": self._cleanup})

    def _configure(self) -> tuple[bool, str]:
        if self.mode != "unconfigured":
            return True, "fbgs: already configured"
        if self._unset:
            self._status(ERROR, NOT_CONFIGURED)
            return False, NOT_CONFIGURED
        if not self._endpoint_known.is_set():
            why = "waiting for the simulated rig's FBGS endpoint (sim/fbgs_endpoint)"
            self._status(WARN, why)
            return False, why
        drv = self.driver
        try:
            drv.reconnect(attempts=1)
        except DriverError as exc:
            self.backoff.failed()
            cause = (str(exc) if self.simulate else
                     fbgs_cause(getattr(drv, "host", "?"), getattr(drv, "port", 0), exc))
            self._status(ERROR, f"unconfigured: cannot connect: {cause}")
            if line := self._notice.failed(cause, self.backoff.maximum):
                self.get_logger().warning(line)
            return False, f"fbgs: {cause}"
        if line := self._notice.succeeded():
            self.get_logger().info(line)
        self.backoff.succeeded()
        self.connections += 1
        self.mode = "inactive"
        self._live = True
        self._status(WARN, INACTIVE_MESSAGE, endpoint=self._endpoint())
        return True, f"fbgs: connected to {self._endpoint()}"

    def _activate(self) -> tuple[bool, str]:
        if self.mode == "unconfigured":
            return False, "fbgs: not configured"
        self.mode = "active"
        self._status(WARN, "active, waiting for frames")
        return True, "fbgs: reading frames"

    def _deactivate(self) -> tuple[bool, str]:
        if self.mode == "active":
            self.mode = "inactive"
            self._status(WARN, INACTIVE_MESSAGE)
        return True, "fbgs: frames not published"

    def _cleanup(self) -> tuple[bool, str]:
        if self.mode == "unconfigured":  # (keeps the reason a failed configure left)
            return True, "fbgs: not configured"
        self.mode = "unconfigured"
        self._live = False
        if self.driver is not None:
            try:
                self.driver.close()
            except DriverError as exc:
                self.get_logger().warn(f"close failed: {exc}")
        self._status(WARN, UNCONFIGURED_MESSAGE)
        return True, "fbgs: closed"

    def _connect(self) -> bool:
        if not self.backoff.ready():
            self.wake.wait(0.05)
            return False
        try:
            self.driver.reconnect(attempts=1)
        except DriverError as exc:
            delay = self.backoff.failed()
            drv = self.driver
            cause = (str(exc) if self.simulate else
                     fbgs_cause(getattr(drv, "host", "?"), getattr(drv, "port", 0), exc))
            self._status(ERROR, f"disconnected: {cause} (retry in {delay:.2g} s)")
            if line := self._notice.failed(cause, self.backoff.maximum):
                self.get_logger().warning(line)
            self.wake.wait(delay)
            return False
        if line := self._notice.succeeded():
            self.get_logger().info(line)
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
        # the CDR bytes straight from the arrays (cdr.py: no per-pose message objects)
        self._guarded(self._pub_shape.publish, cdr.robot_shape_bytes(
            header.stamp.sec, header.stamp.nanosec, self._frame, s=frame.arc_length,
            positions=pos, quaternions=conv.quaternions(rot)))
        now = time.monotonic()
        if now - self._last_path >= self._path_period:  # the display copy, at path_rate
            self._last_path = now
            shape = conv.shape_from_arrays(header, frame.arc_length, pos, rot)
            self._guarded(self._pub_path.publish, conv.path_from_shape(shape))

    def _guarded(self, fn: Callable[..., Any], *args: Any) -> None:
        """Publish from the reader thread (see ``node_support.call_from_thread``)."""
        call_from_thread(self, self.stopping, fn, *args)

    # ------------------------------------------------------------------ shutdown
    def destroy_node(self) -> None:
        self.stopping.set()
        self.wake.set()
        if self._thread.is_alive():
            self._thread.join(self.stale_timeout + 3.0)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(FbgsNode, args, threads=1, name="fbgs_node")


if __name__ == "__main__":
    main()
