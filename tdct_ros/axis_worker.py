"""The per-axis worker thread shared by the tendon and insertion driver nodes.

Each axis gets one thread that alone talks to its driver: it reconnects with backoff, reads
the state, latches drive faults (stopping motion), runs the state watchdog and executes
queued commands, so a slow or unplugged drive never blocks ROS callbacks or the other axes.
The lifecycle transitions of a driver node (configure, activate, deactivate, cleanup) are
requests to this thread too: the node waits on their futures.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from hw_drivers.errors import (
    DeviceDisconnected,
    DeviceFault,
    DriverError,
)
from hw_drivers.halt import REASON, HaltLatch
from hw_drivers.interfaces import AxisState
from hw_drivers.preflight import axis_cause

from .diagnostics import ERROR, OK, WARN, DiagnosticsUpdater
from .halt import HALTED_MESSAGE
from .managed_driver import TransitionQueue
from .node_support import Backoff
from .retry_notice import RetryNotice

__all__ = ["ACTIVE", "INACTIVE", "UNCONFIGURED", "AxisWorker", "axis_identity"]

# what the worker may do with its axis (the node's lifecycle state)
UNCONFIGURED = "unconfigured"  # no device open; the thread only reports
INACTIVE = "inactive"  # device open, state read, power stage off, no control
ACTIVE = "active"  # enabled, control runs
INACTIVE_MESSAGE = ("inactive: axis stopped, power stage off, setpoints refused; "
                    "activate the node (ros2 lifecycle set <node> activate) to run")
UNCONFIGURED_MESSAGE = ("unconfigured: device closed; configure the node (ros2 lifecycle set "
                        "<node> configure)")


def axis_identity(axis: Any) -> str:
    """What the device says it is, read over its own protocol (CiA 301 identity object,
    TMCL firmware version); '' for a driver without such a read (its connect already checked
    that the device answers). Raises: DriverError."""
    if callable(getattr(axis, "identity", None)):
        ident = axis.identity()
        return (f"vendor 0x{ident['vendor_id']:08X} product 0x{ident['product_code']:08X} "
                f"revision 0x{ident['revision']:08X} serial {ident['serial_number']}")
    if callable(getattr(axis, "firmware_version", None)):
        return f"firmware {axis.firmware_version()}"
    return ""


class AxisWorker:
    """One axis driven from a thread of its own; the only code that talks to the driver.

    Every ``period``: when disconnected, ``connect()`` + ``enable()`` paced by ``backoff``;
    otherwise ``read_state()``, latch a drive fault (stop motion), and call
    ``control(axis, state)`` while healthy. A lost link, a latched fault or a state older than
    ``state_timeout`` calls ``on_failure(reason)`` (from this thread) and shows ERROR.
    The node adds its own conditions (``set_condition``) to the axis' diagnostics status; the
    worst level wins and leads the message, lesser problems follow it ("(also: ...)"). While ``halt`` says halted the worker stops the axis at once (woken by
    the latch, not the next period), then only reads it: no ``control``, no connect, no
    enable, and ``on_failure("halted")`` every cycle (a move handed over meanwhile ends too).

    ``initial`` is the lifecycle state the worker starts in: ACTIVE (the default) connects
    and enables on its own; UNCONFIGURED waits for ``configure()`` (one attempt to open the
    device and read its identity), then ``activate()`` (enable), ``deactivate()`` (stop,
    power stage off; the state is still read), ``cleanup()`` (close). A link lost while
    inactive or active is reopened with backoff (and re-enabled only while active).

    ``after_cycle()`` runs in this thread at the end of every cycle (and once before an
    unconfigured worker goes to sleep): the node publishes its state there, at the polling
    rate, instead of waking its executor with a timer of the same rate.
    """

    def __init__(self, *, axis: Any, name: str, diag: DiagnosticsUpdater, logger: Any,
                 period: float, state_timeout: float, backoff: Backoff,
                 control: Callable[[Any, AxisState], None] | None = None,
                 on_failure: Callable[[str], None] | None = None,
                 halt: HaltLatch | None = None, initial: str = ACTIVE,
                 after_cycle: Callable[[], None] | None = None) -> None:
        self.axis = axis
        self.name = name
        self.period = period
        self.state_timeout = state_timeout
        self._diag = diag
        self.log = logger
        self._backoff = backoff
        self._control = control
        self._on_failure = on_failure
        self._after_cycle = after_cycle
        self._lock = threading.Lock()
        self._hw: tuple[bytes, str] = (ERROR, "connecting")
        self._reported: bytes | None = None  # the level last published
        self._conditions: dict[str, tuple[bytes, str]] = {}
        self._values: dict[str, object] = {}
        self._state: AxisState | None = None
        self._last_ok = -math.inf
        self._fault: str | None = None
        self._failed = False
        self._enable_request: Future[tuple[bool, str]] | None = None
        self._requests = TransitionQueue(name, lambda: self._wake.set())
        self.mode = initial
        self.identity = ""
        if initial == UNCONFIGURED:
            self._hw = (WARN, UNCONFIGURED_MESSAGE)
        self._stop = threading.Event()
        self._wake = threading.Event()  # a stop or a halt: do not wait out the period
        self._halt = halt
        self._notice = RetryNotice()  # one clear line per missing device, then rarely
        self._halt_stopped = False  # the axis was told to stop for the current halt
        if halt is not None:
            halt.add_listener(lambda _halted: self._wake.set())
        self._thread = threading.Thread(target=self._run, name=f"axis-{name}", daemon=True)

    # -- node side -------------------------------------------------------------------------
    def start(self) -> None:
        self._publish_status()
        self._thread.start()

    def signal_stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def shutdown(self, timeout: float = 3.0) -> None:
        """Stop the thread; it stops motion and closes the driver on its way out."""
        self.signal_stop()
        if self._thread.is_alive():
            self._thread.join(timeout)
            if self._thread.is_alive():
                self.log.error(f"worker did not stop within {timeout} s")

    def snapshot(self) -> AxisState | None:
        """The last state if younger than ``state_timeout``, else None."""
        state = self._state
        if state is None or time.monotonic() - state.stamp > self.state_timeout:
            return None
        return state

    @property
    def healthy(self) -> bool:
        return (self._fault is None and bool(getattr(self.axis, "connected", True))
                and self.snapshot() is not None)

    def set_condition(self, key: str, level: bytes, message: str) -> None:
        with self._lock:
            new = self._conditions.get(key) != (level, message)
            self._conditions[key] = (level, message)
        self._publish_status(urgent=new and level > OK)

    def clear_condition(self, key: str) -> None:
        with self._lock:
            changed = self._conditions.pop(key, None) is not None
        if changed:
            self._publish_status()

    def set_values(self, **values: object) -> None:
        with self._lock:
            self._values.update(values)

    def request(self, transition: str) -> Future[tuple[bool, str]]:
        """Ask the worker thread for a lifecycle transition: ``configure``, ``activate``,
        ``deactivate`` or ``cleanup``; the future gives (ok, reason)."""
        return self._requests.request(transition)

    def request_enable(self) -> Future[tuple[bool, str]]:
        """Ask the worker to clear a fault and re-enable; the future gives (ok, message)."""
        future: Future[tuple[bool, str]] = Future()
        if self.mode != ACTIVE:
            future.set_result((False, f"{self.name}: the node is {self.mode}; activate it "
                                      "first"))
            return future
        if not getattr(self.axis, "connected", True):
            future.set_result((False, f"{self.name}: not connected (reconnecting)"))
            return future
        with self._lock:
            old, self._enable_request = self._enable_request, future
        if old is not None:
            old.set_result((False, "superseded"))
        return future

    # -- worker thread ---------------------------------------------------------------------
    def _publish_status(self, urgent: bool = False) -> None:
        with self._lock:
            items = [self._hw, *self._conditions.values()]
            values = dict(self._values)
        level = max(lvl for lvl, _ in items)
        message = "; ".join(m for lvl, m in items if lvl == level)
        # a lesser problem is still said (a HALTED axis whose force reading also timed out
        # says both: the worst level leads, the rest follow)
        lesser = [m for lvl, m in items if OK < lvl < level]
        if lesser:
            message += f" (also: {'; '.join(lesser)})"
        state = self._state
        values.update(
            connected=bool(getattr(self.axis, "connected", True)),
            fault=self._fault or "none",
            position=state.position if state is not None else math.nan,
            velocity=state.velocity if state is not None else math.nan,
            reconnect_attempts=self._backoff.attempts,
        )
        self._diag.update(level, message, **values)
        # a worse level, or a new problem the node reports, goes out now, not at the next
        # diagnostics period
        with self._lock:
            urgent = urgent or self._reported is None or level > self._reported
            self._reported = level
        if urgent and level > OK:
            self._diag.publish_soon()

    def _set_hw(self, level: bytes, message: str) -> None:
        with self._lock:
            self._hw = (level, message)

    def _fail(self, reason: str) -> None:
        if self._on_failure is not None:
            self._on_failure(reason)

    def _safe_stop(self) -> None:
        with contextlib.suppress(DriverError):
            self.axis.stop()

    def _run(self) -> None:
        next_time = time.monotonic()
        try:
            while not self._stop.is_set():
                self._serve_requests()
                halted = self._hold()
                if self.mode == UNCONFIGURED:
                    self._publish_status()
                    self._after()
                    self._wake.wait()  # nothing to poll: a request, a halt or a stop wakes
                    self._wake.clear()
                    next_time = time.monotonic()
                    continue
                if getattr(self.axis, "connected", True):
                    self._cycle(control=not halted and self.mode == ACTIVE)
                elif self._backoff.ready() and not halted:
                    self._connect()
                self._publish_status()
                self._after()
                now = time.monotonic()
                next_time = max(next_time + self.period, now)
                self._wake.wait(next_time - now)
                self._wake.clear()
        finally:
            self._fail("driver shutting down")
            with contextlib.suppress(DriverError):
                self.axis.close()  # stops motion first (best effort)
            self._requests.refuse_all("driver shutting down")

    def _after(self) -> None:
        if self._after_cycle is None:
            return
        try:
            self._after_cycle()
        except Exception as exc:  # e.g. the context went away at shutdown: never kill the loop
            self.log.warning(f"after-cycle callback failed: {exc!r}", throttle_duration_sec=5.0)

    # -- lifecycle transitions (worker thread) ----------------------------------------------
    def _serve_requests(self) -> None:
        if self._requests.serve({"configure": self._configure, "activate": self._activate,
                                 "deactivate": self._deactivate, "cleanup": self._cleanup}):
            self._publish_status(urgent=True)

    def _configure(self) -> tuple[bool, str]:
        """One attempt to open the device and read its identity (no enable)."""
        if self.mode != UNCONFIGURED:
            return True, f"{self.name}: already configured"
        try:
            self.axis.connect()
            self.identity = axis_identity(self.axis)
        except DriverError as exc:
            with contextlib.suppress(DriverError):
                self.axis.close()
            self._backoff.failed()
            cause = self._open_failed(exc)
            self._set_hw(ERROR, f"unconfigured: cannot open the device: {cause}")
            return False, f"{self.name}: {cause}"
        self._opened()
        self.mode = INACTIVE
        self.set_values(identity=self.identity or "(none read)")
        self._set_hw(OK, "connected")
        self.set_condition("lifecycle", WARN, INACTIVE_MESSAGE)
        self.log.info(f"configured: {self.identity or 'device answers'}")
        return True, f"{self.name}: {self.identity or 'connected'}"

    def _activate(self) -> tuple[bool, str]:
        if self.mode == UNCONFIGURED:
            return False, f"{self.name}: not configured"
        if self._halt is not None and self._halt.halted:
            return False, f"{self.name}: {REASON}"
        if getattr(self.axis, "connected", True):
            try:
                self.axis.enable()
            except DriverError as exc:
                return False, f"{self.name}: enable failed: {exc}"
            self._fault = None
            self._set_hw(OK, "enabled")
        # (disconnected: the reconnect enables it, now that the mode is active)
        self.mode = ACTIVE
        self.clear_condition("lifecycle")
        return True, f"{self.name}: enabled"

    def _deactivate(self) -> tuple[bool, str]:
        if self.mode != ACTIVE:
            return True, f"{self.name}: not active"
        self.mode = INACTIVE
        self._fail("deactivated")
        message = f"{self.name}: stopped, power stage off"
        if getattr(self.axis, "connected", True):
            try:
                self.axis.stop()
                self._wait_at_rest()
                disable = getattr(self.axis, "disable", None)
                if callable(disable):
                    disable()
            except DriverError as exc:
                message = f"{self.name}: stop/disable failed: {exc}"
                self.log.error(message)
        self.set_condition("lifecycle", WARN, INACTIVE_MESSAGE)
        return True, message

    def _wait_at_rest(self) -> None:
        """Read the state until the axis stands (the stop decelerates), at most the time a
        stop from full speed takes, twice, plus one request timeout."""
        config = getattr(self.axis, "config", None)
        limit = (2.0 * config.max_velocity / config.acceleration + config.timeout
                 if config is not None else 1.0)
        deadline = time.monotonic() + limit
        while time.monotonic() < deadline:
            state = self.axis.read_state()
            self._state = state
            if not state.moving:
                return
            self._stop.wait(min(self.period, 0.02))

    def _cleanup(self) -> tuple[bool, str]:
        if self.mode == UNCONFIGURED:  # (keeps the reason a failed configure left)
            return True, f"{self.name}: not configured"
        if self.mode == ACTIVE:
            self._deactivate()
        self.mode = UNCONFIGURED
        self._fail("cleaned up")
        with contextlib.suppress(DriverError):
            self.axis.close()  # stops motion and switches the power stage off first
        self._state = None
        self.clear_condition("lifecycle")
        self._set_hw(WARN, UNCONFIGURED_MESSAGE)
        return True, f"{self.name}: closed"

    def _hold(self) -> bool:
        """Obey the halt latch: stop the axis once per halt (again if that failed)."""
        halted = self._halt is not None and self._halt.halted
        if not halted:
            if self._halt_stopped:
                self._halt_stopped = False
                self.clear_condition("halt")
            return False
        if not self._halt_stopped:
            if getattr(self.axis, "connected", True):
                try:
                    self.axis.stop()
                except DriverError as exc:
                    self.log.error(f"halt: stop failed: {exc}; retrying",
                                   throttle_duration_sec=2.0)
                    self._fail(REASON)
                    return True
            self._halt_stopped = True
            self.set_condition("halt", WARN, HALTED_MESSAGE)
        self._fail(REASON)
        return True

    def _open_failed(self, exc: DriverError) -> str:
        """The cause and fix of a device that did not open (logged once, then rarely)."""
        config = getattr(self.axis, "config", None)
        cause = axis_cause(config, exc) if config is not None else str(exc)
        if line := self._notice.failed(cause, self._backoff.maximum):
            self.log.warning(line)
        return cause

    def _opened(self) -> None:
        """The device opened: the retry notice, backoff and fault state start afresh."""
        if line := self._notice.succeeded():
            self.log.info(line)
        self._backoff.succeeded()
        self._fault = None
        self._failed = False
        self._last_ok = time.monotonic()

    def _connect(self) -> None:
        try:
            self.axis.connect()
            if self.mode == ACTIVE:
                self.axis.enable()
        except DriverError as exc:
            with contextlib.suppress(DriverError):
                self.axis.close()
            delay = self._backoff.failed()
            cause = self._open_failed(exc)
            self._set_hw(ERROR, f"disconnected: {cause}; retry in {delay:.2g} s")
            return
        self._opened()
        self._set_hw(OK, "connected")
        self.log.info("connected and enabled" if self.mode == ACTIVE else "connected")

    def _latch_fault(self, reason: str) -> None:
        self._fault = reason
        self._safe_stop()
        self._set_hw(ERROR, f"fault: {reason}; motion stopped, call ~/enable to clear")
        self.log.error(f"fault: {reason}; motion stopped")
        self._fail(f"fault: {reason}")

    def _lost(self, exc: DriverError) -> None:
        self._state = None
        self._set_hw(ERROR, f"disconnected: {exc}")
        self.log.error(f"link lost: {exc}; reconnecting")
        with contextlib.suppress(DriverError):
            self.axis.close()
        self._fail(f"disconnected: {exc}")

    def _handle_enable_request(self) -> None:
        with self._lock:
            future, self._enable_request = self._enable_request, None
        if future is None:
            return
        if self._halt is not None and self._halt.halted:
            future.set_result((False, f"{self.name}: {REASON}"))
            return
        try:
            self.axis.enable()
        except DeviceDisconnected as exc:
            future.set_result((False, str(exc)))
            raise
        except DriverError as exc:
            future.set_result((False, f"{self.name}: enable failed: {exc}"))
            return
        self._fault = None
        self._set_hw(OK, "enabled")
        self.log.info("re-enabled")
        future.set_result((True, f"{self.name}: enabled"))

    def _cycle(self, control: bool = True) -> None:
        try:
            self._handle_enable_request()
            state = self.axis.read_state()
        except DeviceDisconnected as exc:
            self._lost(exc)
            return
        except DriverError as exc:  # timeout, garbled reply: the link is still there
            age = time.monotonic() - self._last_ok
            if age > self.state_timeout:
                self._set_hw(ERROR, f"no state for {age:.2f} s: {exc}")
                if not self._failed:
                    self._failed = True
                    self._safe_stop()
                    self._fail(f"not answering: {exc}")
            else:
                self._set_hw(WARN, f"read failed: {exc}")
            return
        self._state = state
        self._last_ok = state.stamp
        self._failed = False
        if state.fault and self._fault is None:
            self._latch_fault("drive reports a fault")
        if self._fault is not None:
            return
        with self._lock:
            if self._hw[0] != OK:
                self._hw = (OK, "running")
        if self._control is None or not control:
            return
        try:
            self._control(self.axis, state)
        except DeviceDisconnected as exc:
            self._lost(exc)
        except DeviceFault as exc:
            self._latch_fault(str(exc))
        except DriverError as exc:
            self._set_hw(WARN, f"command failed: {exc}")
            self.log.warning(f"command failed: {exc}", throttle_duration_sec=2.0)
            self._fail(f"command failed: {exc}")
