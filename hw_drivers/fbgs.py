"""FBGS "Shape Sensing" TCP client: the ``ShapeSensor`` backend ``fbgs_tcp``.

:class:`FbgsShapeSensor` reads length-prefixed frames from the Shape Sensing server (default
port 5001), parses them (:mod:`hw_drivers.fbgs_codec`) and maps the chosen sensor's points
to ``tdct_base`` on an arc-length grid (:mod:`hw_drivers.fbgs_geometry`). The codec's and
geometry's public names are re-exported here, so ``hw_drivers.fbgs`` stays the one import of
the FBGS driver.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import socket
import threading
import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from hw_drivers.backoff import check_backoff, retry_with_backoff
from hw_drivers.device_clock import DeviceClock
from hw_drivers.device_link import DeviceLink
from hw_drivers.errors import ConfigError, DeviceDisconnected, DriverTimeout, ProtocolError
from hw_drivers.fbgs_codec import (
    CURVATURE_LABEL,
    MAX_FRAME_BYTES,
    FbgsChannel,
    FbgsFrame,
    FbgsSensor,
    FrameReader,
    parse_frame,
)
from hw_drivers.fbgs_geometry import (
    POINT_SPACING,
    FiberMapping,
    check_grid,
    fiber_to_base,
    rotation_from_rpy,
    tangent_frames,
    uniform_grid,
)
from hw_drivers.interfaces import ShapeFrame

__all__ = [
    "CURVATURE_LABEL",
    "DEFAULT_PORT",
    "MAX_FRAME_BYTES",
    "POINT_SPACING",
    "FbgsChannel",
    "FbgsFrame",
    "FbgsSensor",
    "FbgsShapeSensor",
    "FiberMapping",
    "FrameReader",
    "fiber_to_base",
    "parse_frame",
    "rotation_from_rpy",
    "tangent_frames",
    "uniform_grid",
]

DEFAULT_PORT = 5001
DEVICE_TIME_FORMAT = "%d/%m/%Y %H:%M:%S.%f"  # a frame's "date time" fields, as the simulator writes
STAMP_SOURCES = ("device", "receipt")
_EPOCH = _dt.datetime(1970, 1, 1)


def _device_clock(stamp_source: str, device_time_format: str, window: float) -> DeviceClock:
    """The checked stamp settings' clock. Raises: ConfigError naming the bad setting."""
    if stamp_source not in STAMP_SOURCES:
        msg = f"stamp_source must be one of {STAMP_SOURCES}, got {stamp_source!r}"
        raise ConfigError(msg)
    if not isinstance(device_time_format, str) or "%" not in device_time_format:
        msg = f"device_time_format must be a strptime format, got {device_time_format!r}"
        raise ConfigError(msg)
    try:
        return DeviceClock(window)
    except ValueError as exc:
        msg = f"clock_window: {exc}"
        raise ConfigError(msg) from None


class FbgsShapeSensor(DeviceLink):
    """Client of the FBGS Shape Sensing TCP stream (implements ``ShapeSensor``).

    Args:
        host, port: the Shape Sensing server.
        rotation: 3x3 fiber -> base rotation, or use ``rotation_rpy`` (rad); identity default.
        translation: fiber origin in the base frame, m.
        arc_offset: fiber arc length from its first point to the robot base, m.
        grid: arc lengths (m from the base) to resample to, e.g. the model's ``s``; None
            returns the raw 1 mm points from the base on.
        sensor_index: which sensor of the frame (multi-fiber setups).
        channels_per_sensor: FBGS channels per sensor (4 cores of a multicore fiber).
        timeout: default read timeout, s; connect_timeout: TCP connect timeout, s.
        max_frame_bytes: cap on the length prefix.
        reconnect_backoff: (first delay, max delay), s.
        stamp_source: ``"device"`` (default): a frame is stamped when the interrogator
            measured it, its date and time fields mapped onto ``time.monotonic()`` by
            :class:`~hw_drivers.device_clock.DeviceClock` (a frame read late keeps its
            measurement time); ``"receipt"``: when this driver parsed it. A frame whose time
            fields ``device_time_format`` cannot read is stamped at receipt and counted
            (``device_time_errors``, ``stamp_problem`` says why).
        device_time_format: ``strptime`` format of ``"<date> <time>"``.
        clock_window: s over which the device clock's offset is estimated.
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        rotation: ArrayLike | None = None,
        rotation_rpy: Sequence[float] | None = None,
        translation: ArrayLike = (0.0, 0.0, 0.0),
        arc_offset: float = 0.0,
        grid: ArrayLike | None = None,
        sensor_index: int = 0,
        channels_per_sensor: int = 4,
        point_spacing: float = POINT_SPACING,
        timeout: float = 1.0,
        connect_timeout: float = 2.0,
        max_frame_bytes: int = MAX_FRAME_BYTES,
        reconnect_backoff: tuple[float, float] = (0.1, 2.0),
        stamp_source: str = "device",
        device_time_format: str = DEVICE_TIME_FORMAT,
        clock_window: float = 10.0,
    ) -> None:
        if not isinstance(port, int) or not 0 < port < 65536:
            msg = f"port must be 1..65535, got {port!r}"
            raise ConfigError(msg)
        if rotation is not None and rotation_rpy is not None:
            msg = "give rotation or rotation_rpy, not both"
            raise ConfigError(msg)
        if rotation_rpy is not None:
            if len(rotation_rpy) != 3:
                msg = f"rotation_rpy must be (roll, pitch, yaw) in rad, got {rotation_rpy!r}"
                raise ConfigError(msg)
            rotation = rotation_from_rpy(*(float(a) for a in rotation_rpy))
        self.mapping = FiberMapping(
            rotation=np.eye(3) if rotation is None else np.asarray(rotation, dtype=float),
            translation=np.asarray(translation, dtype=float),
            arc_offset=float(arc_offset),
        )
        self.grid = check_grid(grid)
        for name, val in (
            ("timeout", timeout),
            ("connect_timeout", connect_timeout),
            ("point_spacing", point_spacing),
        ):
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                msg = f"{name} must be a positive number, got {val!r}"
                raise ConfigError(msg)
        if not isinstance(sensor_index, int) or sensor_index < 0:
            msg = f"sensor_index must be an int >= 0, got {sensor_index!r}"
            raise ConfigError(msg)
        if not isinstance(channels_per_sensor, int) or channels_per_sensor < 1:
            msg = f"channels_per_sensor must be an int >= 1, got {channels_per_sensor!r}"
            raise ConfigError(msg)
        self.clock = _device_clock(stamp_source, device_time_format, clock_window)
        if not 0 < max_frame_bytes <= 2**31 - 1:
            msg = f"max_frame_bytes must be 1..2^31-1, got {max_frame_bytes}"
            raise ConfigError(msg)
        self.host, self.port = host, port
        self.sensor_index = sensor_index
        self.channels_per_sensor = channels_per_sensor
        self.point_spacing = float(point_spacing)
        self.timeout = float(timeout)
        self.connect_timeout = float(connect_timeout)
        self.max_frame_bytes = max_frame_bytes
        self._backoff = check_backoff(reconnect_backoff)
        self._sock: socket.socket | None = None
        self._reader = FrameReader(max_frame_bytes)
        self._lock = threading.RLock()
        self._closing = threading.Event()
        self.last_frame: FbgsFrame | None = None
        self.protocol_errors = 0
        self.stamp_source = stamp_source
        self.device_time_format = device_time_format
        self.device_time_errors = 0  # frames stamped at receipt: their time was unreadable
        self.stamp_problem: str | None = None  # why the last frame was, None if it was not

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> None:
        """Open the TCP connection.

        Raises:
            DriverTimeout: the connect timed out. DeviceDisconnected: refused / unreachable.
        """
        with self._lock:
            if self._sock is not None:
                return
            self._closing.clear()
            try:
                sock = socket.create_connection(
                    (self.host, self.port), timeout=self.connect_timeout
                )
            except TimeoutError as exc:
                msg = (
                    f"FBGS server {self.host}:{self.port} did not accept within "
                    f"{self.connect_timeout} s"
                )
                raise DriverTimeout(msg) from exc
            except OSError as exc:
                msg = f"cannot connect to FBGS server {self.host}:{self.port}: {exc}"
                raise DeviceDisconnected(msg) from exc
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sock = sock
            self._reader.clear()

    def close(self) -> None:
        """Close the connection. Safe to call twice."""
        self._closing.set()
        with self._lock:
            self._drop()

    def _drop(self) -> None:
        sock, self._sock = self._sock, None
        self._reader.clear()
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()

    def reconnect(self, *, attempts: int = 5) -> None:
        """Drop the connection and connect again with exponential backoff.

        Raises:
            DeviceDisconnected / DriverTimeout: the last attempt's error.
        """
        with self._lock:
            self._drop()
        self._closing.clear()
        retry_with_backoff(self.connect, self._backoff, attempts=attempts,
                           closing=self._closing)

    # ------------------------------------------------------------------ reading
    def read_raw(self, timeout: float | None = None) -> FbgsFrame:
        """Next parsed frame, unmapped.

        Raises:
            DriverTimeout: no complete frame within ``timeout``.
            DeviceDisconnected: the server closed or reset the connection.
            ProtocolError: a malformed frame (skipped; a bad length prefix also drops the
                connection, since framing is lost: reconnect).
        """
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        with self._lock:
            while True:
                payload = self._next_payload()
                if payload is not None:
                    return self._parse(payload)
                self._recv(deadline, wait)

    def read(self, timeout: float | None = None) -> ShapeFrame:
        """Next frame mapped to ``tdct_base`` (m) and resampled to :attr:`grid`.

        Raises:
            Same as :meth:`read_raw`; ConfigError if the fiber does not cover the grid.
        """
        with self._lock:
            frame = self.read_raw(timeout)
            return self._to_shape(frame, self._stamp(frame, time.monotonic()))

    def read_latest(self, timeout: float | None = None) -> ShapeFrame:
        """Newest frame: wait for one, then take every frame already received, keep the last."""
        with self._lock:
            frame = self.read_raw(timeout)
            sock = self._sock
            if sock is not None:
                sock.setblocking(False)
                try:
                    while True:
                        data = sock.recv(1 << 16)
                        if not data:
                            break
                        self._reader.feed(data)
                except (BlockingIOError, InterruptedError):
                    pass
                except OSError:
                    pass  # a reset shows on the next read
                finally:
                    if self._sock is sock:
                        sock.setblocking(True)
            while True:
                try:
                    payload = self._next_payload()
                except ProtocolError:
                    break
                if payload is None:
                    break
                try:
                    frame = self._parse(payload)
                except ProtocolError:
                    continue
            return self._to_shape(frame, self._stamp(frame, time.monotonic()))

    def _next_payload(self) -> bytes | None:
        try:
            return self._reader.next_payload()
        except ProtocolError:
            self.protocol_errors += 1
            self._drop()
            raise

    def _parse(self, payload: bytes) -> FbgsFrame:
        try:
            frame = parse_frame(
                payload,
                channels_per_sensor=self.channels_per_sensor,
                max_bytes=self.max_frame_bytes,
            )
        except ProtocolError:
            self.protocol_errors += 1
            raise
        if self.sensor_index >= len(frame.sensors):
            self.protocol_errors += 1
            n = len(frame.sensors)
            msg = f"frame {frame.sample} has {n} sensors, need index {self.sensor_index}"
            raise ProtocolError(msg)
        self.last_frame = frame
        return frame

    def _recv(self, deadline: float, wait: float) -> None:
        sock = self._sock
        if sock is None:
            msg = f"not connected to FBGS server {self.host}:{self.port}"
            raise DeviceDisconnected(msg)
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            msg = f"no complete FBGS frame within {wait} s"
            raise DriverTimeout(msg)
        sock.settimeout(remaining)
        try:
            data = sock.recv(1 << 16)
        except TimeoutError:
            msg = f"no complete FBGS frame within {wait} s"
            raise DriverTimeout(msg) from None
        except OSError as exc:
            self._drop()
            msg = f"FBGS connection lost: {exc}"
            raise DeviceDisconnected(msg) from exc
        if not data:
            self._drop()
            msg = "FBGS server closed the connection"
            raise DeviceDisconnected(msg)
        self._reader.feed(data)

    def device_time(self, frame: FbgsFrame) -> float:
        """The frame's date and time fields as s since 1970 of the device's own clock (its
        zone unknown: only differences are used).

        Raises:
            ValueError: fields that ``device_time_format`` does not read.
        """
        when = _dt.datetime.strptime(f"{frame.date} {frame.time}", self.device_time_format)
        return (when.replace(tzinfo=None) - _EPOCH).total_seconds()

    def _stamp(self, frame: FbgsFrame, received: float) -> float:
        """``time.monotonic()`` s of the measurement (``stamp_source``), at most ``received``."""
        if self.stamp_source == "receipt":
            return received
        try:
            stamp = self.clock.to_host(self.device_time(frame), received)
        except ValueError as exc:
            self.device_time_errors += 1
            self.stamp_problem = (f"device time {frame.date!r} {frame.time!r} unreadable as "
                                  f"{self.device_time_format!r} ({exc}): stamped at receipt")
            return received
        self.stamp_problem = None
        return stamp

    def _to_shape(self, frame: FbgsFrame, stamp: float) -> ShapeFrame:
        sensor = frame.sensors[self.sensor_index]
        s, pos = fiber_to_base(
            sensor.points_cm, self.mapping, self.grid, spacing=self.point_spacing
        )
        return ShapeFrame(sample=frame.sample, arc_length=s, positions=pos, stamp=stamp)
