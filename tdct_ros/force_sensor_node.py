"""Force sensor node: one Go Direct GDX-FOR per tendon -> geometry_msgs/WrenchStamped.

A lifecycle node (:mod:`tdct_ros.managed_driver`): ``configure`` opens every sensor and reads
its device information (order code, serial, firmware), ``activate`` starts the streams,
``deactivate`` stops them (the tension topics go quiet: the tendon driver's force watchdog
then stops any loop still running), ``cleanup`` closes the sensors; ``autostart`` (default
true) goes to active on its own. A thin adapter over :mod:`hw_drivers` (backend ``hid`` or ``godirect``). Each sensor has a
worker thread that owns its driver: it connects (exponential backoff), streams, publishes
``force/tendon_<i>`` (tension in N on ``wrench.force.z``, positive = pulling, frame
``tendon_<i>``) and keeps that sensor's status on ``/diagnostics`` (ERROR when disconnected,
stale or a streak of garbled packets). The blocking driver reads never run in an executor
callback, so parameters and the ``~/tare`` service always answer; a tare is handed to the
worker that owns the driver and runs between two reads.

``simulate: true`` starts one simulated GDX-FOR per tendon (the wire-level HID simulator of
:mod:`hw_drivers.sim.gdx_sim`: HID cannot cross processes, so the wire simulator stays in this
process) and points the real driver at it. The simulators hold no physics: each encodes the
tension the simulated rig (``sim_rig_node``) measured last, received on ``sim/tendon_forces``
(sensor_msgs/JointState, effort in N, noise included). ``node.simulators[i]`` is the
simulator of tendon ``i + 1`` (fault injection in tests).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from hw_drivers import registry
from hw_drivers.errors import (
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    ProtocolError,
)
from hw_drivers.interfaces import ForceSensor, StreamingForceSensor
from hw_drivers.preflight import force_cause

from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .joint_states import joint_values
from .managed_driver import ManagedDriver, TransitionQueue
from .node_support import Backoff, call_from_thread, descriptor, run_node
from .retry_notice import RetryNotice
from .thread_served import InputThread

__all__ = ["BACKENDS", "ForceSensorNode", "main"]

BACKENDS = ("hid", "godirect")
# Latest-value-wins input (compatible with reliable and best-effort publishers).
INPUT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
STALE_RECONNECT = 3  # consecutive read timeouts before the driver is reopened
INACTIVE_MESSAGE = ("inactive: sensor open, not streaming; activate the node (ros2 lifecycle "
                    "set <node> activate) to publish tensions")
UNCONFIGURED_MESSAGE = ("unconfigured: sensor closed; configure the node (ros2 lifecycle set "
                        "<node> configure)")


class _SensorWorker:
    """One sensor: its driver, the thread that reads it, its publisher and diagnostics."""

    def __init__(self, node: ForceSensorNode, index: int, driver: ForceSensor,
                 serial: str) -> None:
        self.node = node
        self.index = index  # 0-based; tendon index + 1 in names
        self.driver = driver
        self.name = f"tendon_{index + 1}"
        self.pub = node.create_publisher(WrenchStamped, f"force/{self.name}", 10)
        self.diag = DiagnosticsUpdater(
            node, f"tdct/force_sensor/{self.name}", serial or "gdx-for",
            node.diagnostics_period, callback_group=node.diag_group)
        self.backoff = Backoff(*node.reconnect_backoff)
        self.serial = serial
        self.notice = RetryNotice()  # one clear line per missing sensor, then rarely
        self.requests: queue.SimpleQueue[Future] = queue.SimpleQueue()
        self.mode = "unconfigured"  # the node's lifecycle state, as this worker follows it
        self.wake = threading.Event()
        self.transitions = TransitionQueue(self.name, self.wake.set)
        self.live = False  # connected and streaming, as far as this worker knows
        self.samples = 0
        self.connections = 0
        self.bad_streak = 0
        self.timeouts = 0
        self._level: bytes | None = None
        self.thread = threading.Thread(target=self._run, name=f"force-{self.name}", daemon=True)

    # ------------------------------------------------------------------ status
    def _status(self, level: bytes, message: str, **values: object) -> None:
        values.update(samples=self.samples, reconnects=max(0, self.connections - 1),
                      protocol_errors=getattr(self.driver, "protocol_errors", 0),
                      offset=float(getattr(self.driver, "offset", 0.0)))
        self.diag.update(level, message, **values)
        if level != self._level:  # publish transitions at once, not a period later
            self._level = level
            self.node.guarded(self.diag.publish)

    # ------------------------------------------------------------------ thread
    def _run(self) -> None:
        stop = self.node.stopping
        read = (self.driver.read_latest if isinstance(self.driver, StreamingForceSensor)
                else self.driver.read)
        self._status(WARN, UNCONFIGURED_MESSAGE)
        while not stop.is_set():
            self._serve_transitions()
            self._serve_requests()
            if self.mode != "active":  # nothing streams: wait for a transition or a stop
                self.wake.wait()
                self.wake.clear()
                continue
            if not self.live:
                self._connect()
                continue
            try:
                sample = read(timeout=self.node.stale_timeout)
            except DeviceDisconnected as exc:
                self.live = False
                self._status(ERROR, f"disconnected: {exc}")
                continue
            except DriverTimeout:
                self.timeouts += 1
                self._status(ERROR, f"stale: no sample for {self.node.stale_timeout:g} s")
                if self.timeouts >= STALE_RECONNECT:  # a silent device: reopen it
                    self.live = False
                continue
            except ProtocolError as exc:
                self.bad_streak += 1
                if self.bad_streak >= self.node.garbled_streak:
                    self._status(ERROR, f"garbled: {self.bad_streak} bad packets in a row "
                                 f"({exc})")
                else:
                    self._status(WARN, f"garbled packet: {exc}")
                continue
            except DriverError as exc:  # e.g. streaming lost: reopen
                self.live = False
                self._status(ERROR, f"driver error: {exc}")
                continue
            self.bad_streak = self.timeouts = 0
            self.samples += 1
            self.node.guarded(self.pub.publish, self.node.wrench(self.name, sample))
            self._status(OK, "streaming", force=sample.force)
        self._fail_requests("node shutting down")
        self.transitions.refuse_all("node shutting down")
        try:
            self.driver.close()
        except DriverError as exc:
            self.node.get_logger().warn(f"{self.name}: close failed: {exc}")

    def _connect(self) -> None:
        if not self.backoff.ready():  # woken early (tare request): wait out the backoff
            self.wake.wait(0.05)
            self.wake.clear()
            return
        drv = self.driver
        try:
            if isinstance(drv, StreamingForceSensor):
                drv.reconnect(attempts=1)  # drops a dead handle, keeps the tare offset
            else:
                drv.close()
                drv.connect()
            if not getattr(drv, "streaming", False):
                drv.start(self.node.period)
        except DriverError as exc:
            delay = self.backoff.failed()
            cause = str(exc) if self.node.simulators else force_cause(self.serial or None, exc)
            self._status(ERROR, f"disconnected: {cause} (retry in {delay:.2g} s)")
            if line := self.notice.failed(cause, self.backoff.maximum):
                self.node.get_logger().warning(f"{self.name}: {line}")
            self.wake.wait(delay)
            self.wake.clear()
            return
        if line := self.notice.succeeded():
            self.node.get_logger().info(f"{self.name}: {line}")
        self.backoff.succeeded()
        self.connections += 1
        self.live = True
        self.timeouts = self.bad_streak = 0
        self._status(WARN, "connected, waiting for samples")

    # ------------------------------------------------------------------ lifecycle
    def request(self, transition: str) -> Future:
        """A lifecycle transition for this sensor's thread; the future gives (ok, reason)."""
        return self.transitions.request(transition)

    def _serve_transitions(self) -> None:
        self.transitions.serve({"configure": self._configure, "activate": self._activate,
                                "deactivate": self._deactivate, "cleanup": self._cleanup})

    def _configure(self) -> tuple[bool, str]:
        """Open the sensor and read its device information (no streaming yet)."""
        if self.mode != "unconfigured":
            return True, f"{self.name}: already configured"
        drv = self.driver
        try:
            if isinstance(drv, StreamingForceSensor):
                drv.reconnect(attempts=1)
            else:
                drv.close()
                drv.connect()
        except DriverError as exc:
            with contextlib.suppress(DriverError):
                drv.close()
            self.backoff.failed()
            cause = str(exc) if self.node.simulators else force_cause(self.serial or None, exc)
            self._status(ERROR, f"unconfigured: cannot open the sensor: {cause}")
            if line := self.notice.failed(cause, self.backoff.maximum):
                self.node.get_logger().warning(f"{self.name}: {line}")
            return False, f"{self.name}: {cause}"
        if line := self.notice.succeeded():
            self.node.get_logger().info(f"{self.name}: {line}")
        self.backoff.succeeded()
        info = getattr(drv, "device_info", None)
        identity = (f"{info.name} {info.order_code} serial {info.serial_number} firmware "
                    f"{info.firmware}" if info is not None else "")
        self.mode = "inactive"
        self.live = False
        self._status(WARN, INACTIVE_MESSAGE, identity=identity or "(none read)")
        return True, f"{self.name}: {identity or 'connected'}"

    def _activate(self) -> tuple[bool, str]:
        if self.mode == "unconfigured":
            return False, f"{self.name}: not configured"
        try:
            if not getattr(self.driver, "streaming", False):
                self.driver.start(self.node.period)
        except DriverError as exc:
            self._status(ERROR, f"cannot start streaming: {exc}")
            return False, f"{self.name}: cannot start streaming: {exc}"
        self.mode = "active"
        self.connections += 1
        self.live = True
        self.timeouts = self.bad_streak = 0
        self._status(WARN, "streaming started, waiting for samples")
        return True, f"{self.name}: streaming"

    def _deactivate(self) -> tuple[bool, str]:
        if self.mode != "active":
            return True, f"{self.name}: not active"
        self.mode = "inactive"
        self.live = False
        message = f"{self.name}: streaming stopped"
        try:
            self.driver.stop()
        except DriverError as exc:
            message = f"{self.name}: stop failed: {exc}"
            self.node.get_logger().error(message)
        self._status(WARN, INACTIVE_MESSAGE)
        return True, message

    def _cleanup(self) -> tuple[bool, str]:
        if self.mode == "unconfigured":  # (keeps the reason a failed configure left)
            return True, f"{self.name}: not configured"
        self.mode = "unconfigured"
        self.live = False
        with contextlib.suppress(DriverError):
            self.driver.close()
        self._status(WARN, UNCONFIGURED_MESSAGE)
        return True, f"{self.name}: closed"

    # ------------------------------------------------------------------ tare
    def request_tare(self) -> Future:
        fut: Future = Future()
        self.requests.put(fut)
        self.wake.set()
        return fut

    def _serve_requests(self) -> None:
        while True:
            try:
                fut = self.requests.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(float(self.driver.tare(samples=self.node.tare_samples,
                                                      timeout=self.node.stale_timeout)))
            except DriverError as exc:
                fut.set_exception(exc)

    def _fail_requests(self, why: str) -> None:
        while True:
            try:
                fut = self.requests.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                fut.set_exception(DeviceDisconnected(why))


class ForceSensorNode(ManagedDriver):
    """Node ``force_sensor`` (namespace /tdct): tendon tensions, tare service, diagnostics.

    Args:
        drivers: optional ready-made driver objects (``ForceSensor`` interface plus
            ``connected``/``streaming``/``reconnect``), one per tendon; when given, no driver
            or simulator is created from the parameters.
        kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``...).
    """

    def __init__(self, *, drivers: Sequence[ForceSensor] | None = None,
                 **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("force_sensor", **kwargs)
        self._declare_parameters()
        self._declare_autostart()
        p = self._param
        backend = str(p("backend"))
        simulate = bool(p("simulate"))
        n = int(p("tendon_count"))
        serials = [str(s) for s in p("serials")]
        sign = float(p("sign"))
        self.period = float(p("period"))
        self.stale_timeout = float(p("stale_timeout"))
        self.garbled_streak = int(p("garbled_streak"))
        self.tare_samples = int(p("tare_samples"))
        self.diagnostics_period = float(p("diagnostics_period"))
        backoff = [float(x) for x in p("reconnect_backoff")]
        several_real = drivers is None and not simulate and n > 1
        for bad, msg in (
            (backend not in BACKENDS,
             f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}"),
            (len(serials) != n, f"serials lists {len(serials)} sensors but tendon_count is {n}"),
            (sign not in (1.0, -1.0), f"sign must be +1 or -1, got {sign!r}"),
            (len(backoff) != 2 or not 0 < backoff[0] <= backoff[-1],
             f"reconnect_backoff must be [first, max] with 0 < first <= max, got {backoff}"),
            (self.stale_timeout <= self.period,
             f"stale_timeout {self.stale_timeout} s must exceed period {self.period} s"),
            (several_real and ("" in serials or len(set(serials)) != n),
             "serials must name every sensor, each once, when several are connected"),
            (drivers is not None and len(drivers) != n,
             f"{len(drivers or [])} drivers given but tendon_count is {n}"),
        ):
            if bad:
                raise ValueError(msg)
        self.reconnect_backoff = (backoff[0], backoff[1])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        # The simulated rig's latest tensions (simulation input), by tendon index.
        self._sim_forces = [0.0] * n
        self._handles: list[registry.SimulatorHandle] = []
        self.simulators: list[Any] = []
        if drivers is None:
            drivers = self._make_drivers(backend, simulate, serials, sign)
        self.stopping = threading.Event()
        self.diag_group = MutuallyExclusiveCallbackGroup()
        self.workers = [_SensorWorker(self, i, d, serials[i]) for i, d in enumerate(drivers)]
        self._inputs: InputThread | None = None
        if self.simulators:
            # the simulation's input on a thread of its own (thread_served.InputThread): in
            # the executor, its 50 messages/s cost this node's main thread 0.045 cores
            # (py-spy --gil: rclpy's wait-set rebuild and Task per message)
            self._inputs = InputThread(self, "force-sim-in", error_label="sim/tendon_forces",
                                       min_wake_interval=0.01)
            self._inputs.subscribe(JointState, "sim/tendon_forces", self._on_sim_forces,
                                   INPUT_QOS)
            self._inputs.start()
        self.create_service(Trigger, "~/tare", self._srv_tare,
                            callback_group=MutuallyExclusiveCallbackGroup())
        for w in self.workers:
            w.thread.start()
        self.get_logger().info(
            f"force sensors: {n} x {backend}{' (simulated)' if simulate else ''}, "
            f"period {self.period:g} s"
            + ("" if self.autostart else "; autostart off: waiting for configure"))
        self._start_lifecycle(Backoff(*self.reconnect_backoff))

    def _device_workers(self) -> list[_SensorWorker]:
        return self.workers

    def _declare_parameters(self) -> None:
        ro = {"read_only": True}
        self.declare_parameter("backend", "hid", descriptor(
            f"Driver backend: {' | '.join(BACKENDS)}", **ro))
        self.declare_parameter("simulate", False, descriptor(
            "Start one simulated GDX-FOR per tendon and point the driver at it", **ro))
        self.declare_parameter("tendon_count", 4, descriptor(
            "Number of tendons (one sensor each)", imin=1, imax=16, **ro))
        self.declare_parameter("serials", ["", "", "", ""], descriptor(
            "USB serial number of each tendon's sensor, in tendon order ('' = any device; "
            "only allowed for a single real sensor)", **ro))
        self.declare_parameter("period", 0.01, descriptor(
            "Sampling period [s]", fmin=0.001, fmax=1.0, **ro))
        self.declare_parameter("sign", 1.0, descriptor(
            "+1 or -1 so that tendon tension reads positive for the way the sensors are "
            "mounted", fmin=-1.0, fmax=1.0, **ro))
        self.declare_parameter("stale_timeout", 0.5, descriptor(
            "Watchdog: a sensor without a sample for this long is stale (ERROR) [s]",
            fmin=0.01, fmax=60.0))
        self.declare_parameter("garbled_streak", 5, descriptor(
            "Consecutive garbled packets reported as ERROR (fewer: WARN)", imin=1, imax=10000))
        self.declare_parameter("tare_samples", 20, descriptor(
            "Samples averaged by ~/tare", imin=1, imax=10000))
        self.declare_parameter("reconnect_backoff", [0.1, 2.0], descriptor(
            "First and largest delay between reconnect attempts [s]", **ro))
        self.declare_parameter("diagnostics_period", 1.0, descriptor(
            "Period of /diagnostics [s]", fmin=0.01, fmax=60.0, **ro))

    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _make_drivers(self, backend: str, simulate: bool, serials: list[str],
                      sign: float) -> list[ForceSensor]:
        drivers: list[ForceSensor] = []
        try:
            for i, serial in enumerate(serials):
                cfg: dict[str, Any] = {"sign": sign, "period": self.period,
                                       "timeout": self.stale_timeout,
                                       "serial": serial or None}
                if simulate:
                    handle = registry.start_simulator(
                        "force", backend, sim_options={
                            "force_source": self._sim_force(i), "noise_std": 0.0,
                            "seed": i + 1}, **cfg)
                    self._handles.append(handle)
                    self.simulators.append(handle.device)
                    cfg = handle.config
                elif backend == "hid":
                    cfg["reconnect_backoff"] = self.reconnect_backoff
                drivers.append(registry.create("force", backend, **cfg))
        except BaseException:
            self._close_simulators()
            raise
        return drivers

    # ------------------------------------------------------------------ simulation
    def _sim_force(self, i: int) -> Callable[[float], float]:
        def force(_t: float) -> float:
            return self._sim_forces[i]
        return force

    def _on_sim_forces(self, msg: JointState) -> None:
        names = [f"tendon_{i + 1}" for i in range(len(self._sim_forces))]
        values, _missing = joint_values(msg, names, "effort")
        for i, f in enumerate(values):
            if f is not None:
                self._sim_forces[i] = f

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, changes: list[Any]) -> SetParametersResult:
        """Validate only (ranges are in the descriptors); applied in the post-set callback."""
        for c in changes:
            if c.name == "stale_timeout" and c.value <= self.period:
                return SetParametersResult(
                    successful=False, reason=f"stale_timeout must exceed period {self.period}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changes: list[Any]) -> None:
        for c in changes:
            if c.name == "stale_timeout":
                self.stale_timeout = float(c.value)
            elif c.name == "garbled_streak":
                self.garbled_streak = int(c.value)
            elif c.name == "tare_samples":
                self.tare_samples = int(c.value)

    # ------------------------------------------------------------------ output
    def wrench(self, frame: str, sample: Any) -> WrenchStamped:
        msg = WrenchStamped()
        age = max(0.0, time.monotonic() - sample.stamp)
        msg.header.stamp = (self.get_clock().now() - Duration(seconds=age)).to_msg()
        msg.header.frame_id = frame
        msg.wrench.force.z = float(sample.force)
        return msg

    def guarded(self, fn: Callable[..., Any], *args: Any) -> None:
        """Call a publisher from a worker thread (see ``node_support.call_from_thread``)."""
        call_from_thread(self, self.stopping, fn, *args)

    # ------------------------------------------------------------------ tare
    def _srv_tare(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if not self.active:
            resp.success = False
            resp.message = f"the node is {self.lifecycle_state}; activate it first (a tare " \
                           "averages streamed samples)"
            return resp
        futures = [w.request_tare() for w in self.workers]
        wait = self.tare_samples * self.period + 2 * self.stale_timeout + 1.0
        offsets, failures = [], []
        for w, fut in zip(self.workers, futures, strict=True):
            try:
                offsets.append(f"{w.name} {fut.result(timeout=wait):+.4f} N")
            except TimeoutError:
                fut.cancel()
                failures.append(f"{w.name}: tare timed out")
            except DriverError as exc:
                failures.append(f"{w.name}: {exc}")
        resp.success = not failures
        resp.message = ("; ".join(failures) if failures
                        else "tared, offsets: " + ", ".join(offsets))
        if failures:  # rclpy wants one severity per call site
            self.get_logger().warn(resp.message)
        else:
            self.get_logger().info(resp.message)
        return resp

    # ------------------------------------------------------------------ shutdown
    def _close_simulators(self) -> None:
        for h in self._handles:
            h.close()
        self._handles.clear()

    def destroy_node(self) -> None:
        self.stopping.set()
        for w in self.workers:
            w.wake.set()
        for w in self.workers:
            if w.thread.is_alive():
                w.thread.join(self.stale_timeout + 3.0)
        inputs, self._inputs = getattr(self, "_inputs", None), None
        if inputs is not None:
            inputs.stop()
        self._close_simulators()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    # single-threaded: readings are published from the sensor threads; a tare request waits
    # on them (~0.2 s) and only holds up the executor, never the readings
    run_node(ForceSensorNode, args, threads=1, name="force_sensor_node")


if __name__ == "__main__":
    main()
