"""Shared pieces of the axis drivers: validated configuration, unit scaling, serial transport.

Every axis driver takes keyword-only configuration in SI units (m, m/s, m/s², s) and converts
to device counts with a lead-screw model:
``counts_per_m = counts_per_rev * gear_ratio / screw_lead`` (sign flipped with ``invert``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from hw_drivers.axes.motion import move_time
from hw_drivers.device_link import DeviceLink
from hw_drivers.errors import (
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    LimitError,
    ProtocolError,
)
from hw_drivers.interfaces import AxisState

__all__ = ["AxisBase", "AxisConfig", "SerialAxisConfig", "SerialLink", "build_config"]


def _io_errors() -> tuple[type[BaseException], ...]:
    """Exceptions a dead serial port raises (pyserial, the OS, termios on POSIX)."""
    import serial  # noqa: PLC0415  (optional dependency, imported when used)

    errors: list[type[BaseException]] = [serial.SerialException, OSError]
    try:
        import termios  # noqa: PLC0415

        errors.append(termios.error)
    except ImportError:  # pragma: no cover - Windows
        pass
    return tuple(errors)

C = TypeVar("C", bound="AxisConfig")


def _positive(cfg: object, *names: str) -> None:
    for name in names:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            msg = f"{name} must be a number, got {value!r}"
            raise ConfigError(msg)
        if not math.isfinite(value) or value <= 0:
            msg = f"{name} must be finite and > 0, got {value!r}"
            raise ConfigError(msg)


def _finite(cfg: object, *names: str) -> None:
    for name in names:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value
        ):
            msg = f"{name} must be a finite number, got {value!r}"
            raise ConfigError(msg)


def _int_range(cfg: object, name: str, lo: int, hi: int) -> None:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        msg = f"{name} must be an integer in [{lo}, {hi}], got {value!r}"
        raise ConfigError(msg)


@dataclass(frozen=True, kw_only=True)
class AxisConfig:
    """Configuration common to every axis backend (SI units).

    Attributes:
        screw_lead: lead-screw travel per screw revolution, m/rev.
        counts_per_rev: device position counts per motor revolution (encoder resolution, or
            full steps x microsteps for a stepper).
        gear_ratio: motor revolutions per screw revolution.
        invert: the device counts run opposite to the axis (positive = pull / insert).
        min_position, max_position: soft limits, m; commands outside are refused.
        max_velocity: profile velocity, m/s. acceleration: profile acceleration, m/s².
        timeout: time allowed for one request/reply, s.
        poll_period: period of status polling while waiting for a move, s.
        name: label used in error messages and diagnostics.
    """

    screw_lead: float
    counts_per_rev: int
    min_position: float
    max_position: float
    gear_ratio: float = 1.0
    invert: bool = False
    max_velocity: float = 0.005
    acceleration: float = 0.05
    timeout: float = 0.5
    poll_period: float = 0.005
    name: str = "axis"

    def __post_init__(self) -> None:
        _positive(self, "screw_lead", "gear_ratio", "max_velocity", "acceleration", "timeout",
                  "poll_period")
        _int_range(self, "counts_per_rev", 1, 2**31 - 1)
        _finite(self, "min_position", "max_position")
        if not self.min_position < self.max_position:
            msg = (f"min_position must be < max_position, got {self.min_position} >= "
                   f"{self.max_position}")
            raise ConfigError(msg)
        if not isinstance(self.invert, bool):
            msg = f"invert must be a bool, got {self.invert!r}"
            raise ConfigError(msg)
        for bound in ("min_position", "max_position"):
            if abs(getattr(self, bound)) * self.counts_per_m >= 2**31:
                msg = f"{bound} does not fit the device's int32 counts"
                raise ConfigError(msg)

    @property
    def counts_per_m(self) -> float:
        """Device counts per metre of axis travel (signed by ``invert``)."""
        scale = self.counts_per_rev * self.gear_ratio / self.screw_lead
        return -scale if self.invert else scale

    def to_counts(self, position: float) -> int:
        return round(position * self.counts_per_m)

    def from_counts(self, counts: float) -> float:
        return counts / self.counts_per_m


@dataclass(frozen=True, kw_only=True)
class SerialAxisConfig(AxisConfig):
    """An axis on a serial port. ``port`` is a device path or pyserial URL."""

    port: str
    baudrate: int = 115200

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.port, str) or not self.port:
            msg = f"port must be a non-empty string, got {self.port!r}"
            raise ConfigError(msg)
        _int_range(self, "baudrate", 300, 4_000_000)


def build_config(cls: type[C], config: Mapping[str, Any]) -> C:
    """Build a config dataclass from a mapping; unknown or missing keys raise ConfigError.

    Raises:
        ConfigError: naming the unknown, missing or invalid field.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(config) - set(fields))
    if unknown:
        msg = f"unknown config key(s) for {cls.__name__}: {', '.join(unknown)}"
        raise ConfigError(msg)
    missing = [
        name for name, f in fields.items()
        if name not in config
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        msg = f"missing config key(s) for {cls.__name__}: {', '.join(missing)}"
        raise ConfigError(msg)
    return cls(**config)


class SerialLink:
    """A pyserial port with deadline-based reads and the driver error tree.

    Any :class:`serial.SerialException` or :class:`OSError` becomes
    :class:`DeviceDisconnected`; a read that runs out of time becomes :class:`DriverTimeout`.
    """

    def __init__(self, url: str, *, baudrate: int, timeout: float, name: str) -> None:
        self.url = url
        self.baudrate = baudrate
        self.timeout = timeout
        self.name = name
        self._port: Any = None

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> None:
        import serial  # noqa: PLC0415  (optional dependency, imported when used)

        try:
            self._port = serial.serial_for_url(
                self.url, baudrate=self.baudrate, bytesize=8, parity="N", stopbits=1,
                timeout=self.timeout, write_timeout=self.timeout,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            msg = f"{self.name}: cannot open {self.url}: {exc}"
            raise DeviceDisconnected(msg) from exc

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):  # closing a dead port may fail; nothing to do
                port.close()

    def _require(self) -> Any:
        if self._port is None:
            msg = f"{self.name}: not connected"
            raise DeviceDisconnected(msg)
        return self._port

    def _lost(self, exc: BaseException) -> DeviceDisconnected:
        self.close()
        msg = f"{self.name}: link to {self.url} lost: {exc}"
        return DeviceDisconnected(msg)

    def discard_input(self) -> None:
        """Drop stale bytes (a late reply after a timeout) before a new request."""
        port = self._require()
        try:
            port.reset_input_buffer()
        except DriverError:
            raise  # DriverTimeout is a TimeoutError, hence an OSError
        except _io_errors() as exc:
            raise self._lost(exc) from exc

    def write(self, data: bytes) -> None:
        import serial  # noqa: PLC0415

        port = self._require()
        try:
            port.write(data)
            port.flush()
        except serial.SerialTimeoutException as exc:
            msg = f"{self.name}: write to {self.url} timed out"
            raise DriverTimeout(msg) from exc
        except DriverError:
            raise  # DriverTimeout is a TimeoutError, hence an OSError
        except _io_errors() as exc:
            raise self._lost(exc) from exc

    def read_exact(self, n: int, deadline: float) -> bytes:
        """Read exactly ``n`` bytes before ``deadline`` (monotonic s)."""
        port = self._require()
        buf = bytearray()
        try:
            while len(buf) < n:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    msg = f"{self.name}: no reply within {self.timeout} s ({len(buf)}/{n} bytes)"
                    raise DriverTimeout(msg)
                port.timeout = remaining
                buf += port.read(n - len(buf))
        except DriverError:
            raise  # DriverTimeout is a TimeoutError, hence an OSError
        except _io_errors() as exc:
            raise self._lost(exc) from exc
        return bytes(buf)

    def read_line(self, deadline: float, *, max_len: int = 256) -> bytes:
        """Read one ``\\n``-terminated line (terminator included) before ``deadline``."""
        port = self._require()
        buf = bytearray()
        try:
            while not buf.endswith(b"\n"):
                if len(buf) > max_len:
                    msg = f"{self.name}: reply line longer than {max_len} bytes"
                    raise ProtocolError(msg)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    msg = f"{self.name}: no reply within {self.timeout} s"
                    raise DriverTimeout(msg)
                port.timeout = remaining
                buf += port.read_until(b"\n", max_len + 1 - len(buf))
        except DriverError:
            raise  # DriverTimeout is a TimeoutError, hence an OSError
        except _io_errors() as exc:
            raise self._lost(exc) from exc
        return bytes(buf)


class AxisBase(DeviceLink):
    """Common behaviour of the axis drivers: limits, context manager, the wait loop.

    Subclasses implement ``_open``, ``_close``, ``_enable``, ``_send_target(counts)``,
    ``_stop``, ``_read_counts() -> (position_counts, velocity_counts, moving, fault)`` and
    ``_target_reached() -> bool``.
    """

    config: AxisConfig

    def __init__(self, config: AxisConfig) -> None:
        self.config = config
        self._lock = threading.RLock()  # one request/reply at a time
        self._connected = False
        self._closing = threading.Event()

    # -- link ------------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._connected

    # -- public API (LinearAxis) ----------------------------------------------------------
    def connect(self) -> None:
        """Open the transport and check the device answers. No-op when already connected.

        Raises:
            DeviceDisconnected: the port/bus cannot be opened or the device is absent.
            DriverTimeout: the device did not answer in time.
        """
        with self._lock:
            if self._connected:
                return
            self._closing.clear()
            try:
                self._open()
            except BaseException:
                self._close()
                raise
            self._connected = True

    def close(self) -> None:
        """Stop motion (best effort) and release the transport. Safe to call twice."""
        self._closing.set()
        with self._lock:
            if self._connected:
                with contextlib.suppress(DriverError):
                    self._stop()
            self._connected = False
            self._close()

    def enable(self) -> None:
        """Bring the drive to a state that accepts motion commands (clears a fault)."""
        with self._lock:
            self._guard(self._enable)

    def move_to(self, position: float, *, wait: bool = False, timeout: float | None = None) -> None:
        """Command an absolute move to ``position`` (m).

        Raises:
            LimitError: ``position`` is outside [min_position, max_position] (nothing is sent).
            DeviceFault: the drive is faulted, or faulted during the move (motion is stopped).
            DriverTimeout: no reply, or ``wait`` and the move did not finish within ``timeout``
                (default: the profile time of the move x 2 + 1 s); motion is stopped.
            DeviceDisconnected: the link went away.
        """
        cfg = self.config
        if not (isinstance(position, (int, float)) and math.isfinite(position)):
            msg = f"{cfg.name}: target {position!r} is not a finite number"
            raise LimitError(msg)
        if not cfg.min_position <= position <= cfg.max_position:
            msg = (f"{cfg.name}: target {position:.6g} m outside soft limits "
                   f"[{cfg.min_position:.6g}, {cfg.max_position:.6g}] m")
            raise LimitError(msg)
        with self._lock:
            if timeout is None and wait:
                start = self._guard(self._read_counts)[0]
                distance = position - cfg.from_counts(start)
                timeout = 2.0 * move_time(distance, cfg.max_velocity, cfg.acceleration) + 1.0
            self._guard(lambda: self._send_target(cfg.to_counts(position)))
        if wait:
            self.wait_until_reached(timeout=timeout if timeout is not None else cfg.timeout)

    def wait_until_reached(self, *, timeout: float) -> None:
        """Block until the drive reports the target reached.

        Raises:
            DeviceFault, DriverTimeout (motion stopped), DeviceDisconnected.
        """
        from hw_drivers.errors import DeviceFault  # noqa: PLC0415

        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                _, _, _, fault = self._guard(self._read_counts)
                if fault:
                    self._safe_stop()
                    msg = f"{self.config.name}: drive fault during move"
                    raise DeviceFault(msg)
                if self._guard(self._target_reached):
                    return
            if time.monotonic() > deadline:
                self._safe_stop()
                msg = f"{self.config.name}: move not finished within {timeout:.3g} s"
                raise DriverTimeout(msg)
            if self._closing.wait(self.config.poll_period):
                msg = f"{self.config.name}: closed while waiting for a move"
                raise DeviceDisconnected(msg)

    def stop(self) -> None:
        """Decelerate to rest (profile deceleration)."""
        with self._lock:
            self._guard(self._stop)

    def disable(self) -> None:
        """Switch the power stage off (the link stays open; motion needs ``enable()``).

        Drives without a separate power state only stop. Stop first and wait for rest: a
        stage switched off mid-move lets the motor coast."""
        with self._lock:
            self._guard(self._disable)

    def read_state(self) -> AxisState:
        """Read position (m), velocity (m/s), moving and fault flags."""
        with self._lock:
            pos, vel, moving, fault = self._guard(self._read_counts)
        cfg = self.config
        return AxisState(position=cfg.from_counts(pos), velocity=cfg.from_counts(vel),
                         moving=moving, fault=fault, stamp=time.monotonic())

    # -- helpers --------------------------------------------------------------------------
    def _guard(self, fn: Any) -> Any:
        """Run one device exchange; on a lost link mark the driver disconnected."""
        if not self._connected:
            msg = f"{self.config.name}: not connected"
            raise DeviceDisconnected(msg)
        try:
            return fn()
        except DeviceDisconnected:
            self._connected = False
            self._close()
            raise

    def _safe_stop(self) -> None:
        try:
            with self._lock:
                if self._connected:
                    self._stop()
        except DriverError:
            pass

    # -- to implement ---------------------------------------------------------------------
    def _open(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def _enable(self) -> None:
        raise NotImplementedError

    def _send_target(self, counts: int) -> None:
        raise NotImplementedError

    def _stop(self) -> None:
        raise NotImplementedError

    def _disable(self) -> None:
        self._stop()

    def _read_counts(self) -> tuple[float, float, bool, bool]:
        raise NotImplementedError

    def _target_reached(self) -> bool:
        raise NotImplementedError
