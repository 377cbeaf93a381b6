"""FBGS "Shape Sensing" TCP frames: the strict parser and the length-prefix splitter (pure).

No I/O here: :mod:`hw_drivers.fbgs` is the client that reads these frames from the socket,
:mod:`hw_drivers.fbgs_geometry` maps their points to the robot base, and
:mod:`hw_drivers.sim.fbgs_sim` the simulator that writes them.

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
returns a valid :class:`FbgsFrame`.
"""

from __future__ import annotations

import contextlib
import re
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hw_drivers.errors import ProtocolError

__all__ = [
    "CURVATURE_LABEL",
    "MAX_FRAME_BYTES",
    "FbgsChannel",
    "FbgsFrame",
    "FbgsSensor",
    "FrameReader",
    "parse_frame",
]

CURVATURE_LABEL = "Curvature [1/cm]"
MAX_FRAME_BYTES = 1_000_000
_LEN = struct.Struct(">i")
_INT_RE = re.compile(r"[+-]?\d{1,10}")
_FLOAT = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,3})?"
_FLOAT_RE = re.compile(_FLOAT)
# the characters a decimal number may hold: a block of only these that float() reads is one
# of decimal numbers (no nan/inf, no 1_0, no hex, no spaces); the full pattern above, run over
# a ~1000-number block, cost most of a frame's parse (~380 of ~500 us on a slow host)
_DECIMAL_CHARS = re.compile(r"[0-9eE+\-.\t]*")
MAX_CHANNELS = 256
MAX_GRATINGS = 10_000
MAX_POINTS = 200_000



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
        # the frame's hot path (~1000 numbers at 50 Hz): one character-class check over the
        # block and one conversion; only a bad block is searched token by token, for the
        # message (float() refuses what the characters allow but is no number: "1e", "-")
        out = None
        if _DECIMAL_CHARS.fullmatch("\t".join(toks)):
            with contextlib.suppress(ValueError):
                out = np.array([float(t) for t in toks], dtype=np.float64)
        if out is None:
            for k, tok in enumerate(toks):
                if not _FLOAT_RE.fullmatch(tok):
                    msg = f"{what}[{k}] {tok[:20]!r} is not a decimal number"
                    raise ProtocolError(msg)
            out = np.array(toks, dtype=np.float64)
        self.i += n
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
