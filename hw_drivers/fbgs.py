"""FBGS "Shape Sensing" TCP client: strict frame parser, fiber -> base mapping, resampling.

The FBGS Shape Sensing software serves its results over TCP (default port 5001). Each frame
is a big-endian int32 byte count followed by that many bytes of tab-separated ASCII::

    date  time  sample_no  n_channels
    per channel:  channel_no  n_gratings  err0 err1 err2 err3  n x wavelength  n x power
    per sensor:   "Curvature [1/cm]"  n x curvature  <label>  n x angle [rad]
                  <label>  N  N x x [cm]   <label>  N  N x y [cm]   <label>  N  N x z [cm]

where ``n`` (curvature points) of sensor k is the grating count of its first channel,
channel ``channels_per_sensor * k`` (4 cores per multicore fiber), and the shape points are
1 mm apart along the fiber starting at its first grating. Layout as read by the public
C++ client of the Continuum Robotics Laboratory (FBGS-sensing, ``shape_sensing_interface``).

:func:`parse_frame` is strict: byte cap, ASCII only, exact field counts, decimal numbers only
(``nan``/``inf``/``1_0`` refused), no trailing fields; it raises :class:`ProtocolError` or
returns a valid :class:`FbgsFrame`. :class:`FiberMapping` holds the rigid transform from the
fiber frame to ``tdct_base`` and the arc-length offset of the robot base along the fiber;
:func:`fiber_to_base` applies it, converts cm -> m and resamples to an arc-length grid by
linear interpolation. :class:`FbgsShapeSensor` is the ``ShapeSensor`` backend ``fbgs_tcp``.
"""

from __future__ import annotations

import contextlib
import math
import re
import socket
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hw_drivers.errors import ConfigError, DeviceDisconnected, DriverTimeout, ProtocolError
from hw_drivers.interfaces import ShapeFrame

__all__ = [
    "CURVATURE_LABEL",
    "DEFAULT_PORT",
    "FbgsChannel",
    "FbgsFrame",
    "FbgsSensor",
    "FbgsShapeSensor",
    "FiberMapping",
    "FrameReader",
    "fiber_to_base",
    "parse_frame",
    "rotation_from_rpy",
]

DEFAULT_PORT = 5001
CURVATURE_LABEL = "Curvature [1/cm]"
MAX_FRAME_BYTES = 1_000_000
POINT_SPACING = 0.001  # m between shape points along the fiber
_LEN = struct.Struct(">i")
_INT_RE = re.compile(r"[+-]?\d{1,10}")
_FLOAT = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,3})?"
_FLOAT_RE = re.compile(_FLOAT)
_FLOATS_RE = re.compile(f"{_FLOAT}(?:\t{_FLOAT})*")
MAX_CHANNELS = 256
MAX_GRATINGS = 10_000
MAX_POINTS = 200_000


# --------------------------------------------------------------------------- parsing


@dataclass(frozen=True, slots=True)
class FbgsChannel:
    number: int
    errors: tuple[int, int, int, int]
    wavelengths: NDArray[np.float64]  # nm
    powers: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FbgsSensor:
    curvature: NDArray[np.float64]  # 1/cm, as sent
    angle: NDArray[np.float64]  # rad
    points_cm: NDArray[np.float64]  # (N, 3) fiber frame, cm


@dataclass(frozen=True, slots=True)
class FbgsFrame:
    date: str
    time: str
    sample: int
    channels: tuple[FbgsChannel, ...]
    sensors: tuple[FbgsSensor, ...]


class _Tokens:
    def __init__(self, tokens: list[str]) -> None:
        self.t = tokens
        self.i = 0

    def remaining(self) -> int:
        return len(self.t) - self.i

    def next(self, what: str) -> str:
        if self.i >= len(self.t):
            msg = f"frame ended before {what} (field {self.i})"
            raise ProtocolError(msg)
        tok = self.t[self.i]
        self.i += 1
        return tok

    def integer(self, what: str, lo: int, hi: int) -> int:
        tok = self.next(what)
        if not _INT_RE.fullmatch(tok):
            msg = f"{what} {tok[:20]!r} (field {self.i - 1}) is not an integer"
            raise ProtocolError(msg)
        val = int(tok)
        if not lo <= val <= hi:
            msg = f"{what} {val} outside {lo}..{hi}"
            raise ProtocolError(msg)
        return val

    def floats(self, what: str, n: int) -> NDArray[np.float64]:
        if n > self.remaining():
            msg = f"{what}: {n} values announced, {self.remaining()} fields left"
            raise ProtocolError(msg)
        toks = self.t[self.i : self.i + n]
        # one regex over the block (the frame's hot path: ~1000 numbers at 50 Hz); only a
        # bad block is searched token by token, for the message
        if n and not _FLOATS_RE.fullmatch("\t".join(toks)):
            for k, tok in enumerate(toks):
                if not _FLOAT_RE.fullmatch(tok):
                    msg = f"{what}[{k}] {tok[:20]!r} is not a decimal number"
                    raise ProtocolError(msg)
        self.i += n
        out = np.array(toks, dtype=np.float64)
        if not np.all(np.isfinite(out)):
            msg = f"{what} holds a value out of float range"
            raise ProtocolError(msg)
        return out

    def label(self, what: str) -> str:
        tok = self.next(what)
        if not tok or _FLOAT_RE.fullmatch(tok) or tok.lower() in ("nan", "inf", "-inf"):
            msg = f"expected the {what} label, got {tok[:20]!r} (field {self.i - 1})"
            raise ProtocolError(msg)
        return tok


def parse_frame(
    payload: bytes,
    *,
    channels_per_sensor: int = 4,
    max_bytes: int = MAX_FRAME_BYTES,
) -> FbgsFrame:
    """Parse one frame body (the bytes after the length prefix).

    Raises:
        ProtocolError: any deviation from the layout (the message names the field).
    """
    if len(payload) == 0 or len(payload) > max_bytes:
        msg = f"frame of {len(payload)} bytes outside 1..{max_bytes}"
        raise ProtocolError(msg)
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError as exc:
        msg = f"frame is not ASCII (byte {exc.start})"
        raise ProtocolError(msg) from None
    tk = _Tokens(text.rstrip("\r\n\t ").split("\t"))
    date = tk.next("date").strip()
    clock = tk.next("time").strip()
    if not date or not clock:
        msg = "empty date or time field"
        raise ProtocolError(msg)
    sample = tk.integer("sample number", 0, 2**63 - 1)
    n_ch = tk.integer("channel count", 0, MAX_CHANNELS)
    channels = []
    for c in range(n_ch):
        num = tk.integer(f"channel {c} number", 0, 10_000)
        n = tk.integer(f"channel {c} grating count", 0, MAX_GRATINGS)
        errs = tuple(tk.integer(f"channel {c} error {e}", -(2**31), 2**31 - 1) for e in range(4))
        wl = tk.floats(f"channel {c} wavelengths", n)
        pw = tk.floats(f"channel {c} powers", n)
        channels.append(FbgsChannel(num, errs, wl, pw))  # type: ignore[arg-type]
    sensors: list[FbgsSensor] = []
    while tk.remaining():
        k = len(sensors)
        lab = tk.next(f"sensor {k} curvature label")
        if lab != CURVATURE_LABEL:
            msg = (
                f"expected {CURVATURE_LABEL!r} or end of frame, got {lab[:30]!r} (field {tk.i - 1})"
            )
            raise ProtocolError(msg)
        first = channels_per_sensor * k
        if first >= len(channels):
            msg = f"sensor {k} needs channel {first}, frame has {len(channels)} channels"
            raise ProtocolError(msg)
        n = len(channels[first].wavelengths)
        curv = tk.floats(f"sensor {k} curvature", n)
        tk.label(f"sensor {k} angle")
        angle = tk.floats(f"sensor {k} angle", n)
        axes = []
        n_points = None
        for ax in "xyz":
            tk.label(f"sensor {k} {ax}")
            npt = tk.integer(f"sensor {k} {ax} point count", 1, MAX_POINTS)
            if n_points is not None and npt != n_points:
                msg = f"sensor {k}: {npt} {ax} points but {n_points} x points"
                raise ProtocolError(msg)
            n_points = npt
            axes.append(tk.floats(f"sensor {k} {ax}", npt))
        sensors.append(FbgsSensor(curv, angle, np.column_stack(axes)))
    return FbgsFrame(date, clock, sample, tuple(channels), tuple(sensors))


class FrameReader:
    """Splits a byte stream into length-prefixed frames (no I/O; fed by the socket loop)."""

    def __init__(self, max_bytes: int = MAX_FRAME_BYTES) -> None:
        self.max_bytes = max_bytes
        self._buf = bytearray()

    def feed(self, data: bytes) -> None:
        self._buf += data

    def clear(self) -> None:
        self._buf.clear()

    def next_payload(self) -> bytes | None:
        """The next complete frame body, or None if more bytes are needed.

        Raises:
            ProtocolError: the length prefix is <= 0 or above the cap (framing is lost; the
                buffer is cleared and the connection should be dropped).
        """
        if len(self._buf) < 4:
            return None
        (n,) = _LEN.unpack_from(self._buf)
        if n <= 0 or n > self.max_bytes:
            self._buf.clear()
            msg = f"frame length prefix {n} outside 1..{self.max_bytes}"
            raise ProtocolError(msg)
        if len(self._buf) < 4 + n:
            return None
        payload = bytes(self._buf[4 : 4 + n])
        del self._buf[: 4 + n]
        return payload


# --------------------------------------------------------------------------- geometry


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (fixed-axis x-y-z, as ROS/URDF rpy)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class FiberMapping:
    """Fiber frame -> ``tdct_base``: ``p_base = R @ p_fiber + t``, base at ``arc_offset`` m
    of fiber arc length (the fiber's lead-in before the robot base is dropped)."""

    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    translation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    arc_offset: float = 0.0

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64).reshape(-1)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            msg = f"rotation must be a finite 3x3 matrix, got shape {r.shape}"
            raise ConfigError(msg)
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            msg = "rotation must be orthonormal with det +1"
            raise ConfigError(msg)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            msg = f"translation must be 3 finite numbers (m), got {self.translation!r}"
            raise ConfigError(msg)
        if not (math.isfinite(self.arc_offset) and self.arc_offset >= 0):
            msg = f"arc_offset must be >= 0 m, got {self.arc_offset!r}"
            raise ConfigError(msg)
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "arc_offset", float(self.arc_offset))

    def to_base(self, points: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=np.float64)
        return p @ self.rotation.T + self.translation

    def to_fiber(self, points: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=np.float64)
        return (p - self.translation) @ self.rotation


def _check_grid(grid: ArrayLike | None) -> NDArray[np.float64] | None:
    if grid is None:
        return None
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    if g.size == 0 or not np.all(np.isfinite(g)) or g[0] < 0 or np.any(np.diff(g) < 0):
        msg = "grid must be a non-empty, finite, non-decreasing array of arc lengths >= 0 m"
        raise ConfigError(msg)
    return g


def fiber_to_base(
    points_cm: ArrayLike,
    mapping: FiberMapping,
    grid: ArrayLike | None = None,
    *,
    spacing: float = POINT_SPACING,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fiber points (cm, ``spacing`` m apart) -> (arc length from the base, base-frame points, m).

    Without ``grid`` the result starts at the base (s = 0, interpolated) followed by every
    fiber point beyond it; with ``grid`` it is interpolated linearly along arc length at the
    grid's arc lengths.

    Raises:
        ConfigError: the fiber does not reach the base or the end of the grid.
    """
    p = np.asarray(points_cm, dtype=np.float64) * 0.01
    s_f = np.arange(p.shape[0]) * spacing
    off = mapping.arc_offset
    length = s_f[-1] - off if p.shape[0] else -1.0
    g = _check_grid(grid)
    if g is None:
        if length < 0:
            msg = (
                f"fiber of {s_f[-1] if p.shape[0] else 0:.4f} m does not reach the base at {off} m"
            )
            raise ConfigError(msg)
        beyond = s_f > off + 1e-12
        s = np.concatenate([[0.0], s_f[beyond] - off])
    else:
        if g[-1] > length + 0.5 * spacing:  # within half a point: clamp to the last point
            msg = (
                f"grid reaches {g[-1]:.4f} m but the fiber covers {max(length, 0):.4f} m "
                "past the base"
            )
            raise ConfigError(msg)
        s = g
    q = s + off
    pos = np.column_stack([np.interp(q, s_f, p[:, i]) for i in range(3)])
    return s, mapping.to_base(pos)


# --------------------------------------------------------------------------- client


class FbgsShapeSensor:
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
        self.grid = _check_grid(grid)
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
        if not 0 < max_frame_bytes <= 2**31 - 1:
            msg = f"max_frame_bytes must be 1..2^31-1, got {max_frame_bytes}"
            raise ConfigError(msg)
        if not (0 < reconnect_backoff[0] <= reconnect_backoff[1]):
            msg = f"reconnect_backoff must be (first, max), 0 < first <= max: {reconnect_backoff}"
            raise ConfigError(msg)
        self.host, self.port = host, port
        self.sensor_index = sensor_index
        self.channels_per_sensor = channels_per_sensor
        self.point_spacing = float(point_spacing)
        self.timeout = float(timeout)
        self.connect_timeout = float(connect_timeout)
        self.max_frame_bytes = max_frame_bytes
        self._backoff = reconnect_backoff
        self._sock: socket.socket | None = None
        self._reader = FrameReader(max_frame_bytes)
        self._lock = threading.RLock()
        self._closing = threading.Event()
        self.last_frame: FbgsFrame | None = None
        self.protocol_errors = 0

    def __enter__(self) -> FbgsShapeSensor:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
        delay, max_delay = self._backoff
        last: Exception | None = None
        for i in range(max(1, attempts)):
            try:
                self.connect()
                return
            except (DeviceDisconnected, DriverTimeout) as exc:
                last = exc
            if i + 1 < attempts and self._closing.wait(delay):
                break
            delay = min(2 * delay, max_delay)
        assert last is not None
        raise last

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
        frame = self.read_raw(timeout)
        return self._to_shape(frame, time.monotonic())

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
            return self._to_shape(frame, time.monotonic())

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

    def _to_shape(self, frame: FbgsFrame, stamp: float) -> ShapeFrame:
        sensor = frame.sensors[self.sensor_index]
        s, pos = fiber_to_base(
            sensor.points_cm, self.mapping, self.grid, spacing=self.point_spacing
        )
        return ShapeFrame(sample=frame.sample, arc_length=s, positions=pos, stamp=stamp)
