"""Vernier Go Direct force sensor (GDX-FOR) over USB HID, protocol implemented here.

The project is Apache-2.0 and Vernier's ``godirect`` package is GPL-3.0, so this module
speaks the wire protocol itself over ``hidapi`` (cython-hidapi, ``hid.device``); the vendor
package is only an optional backend (:mod:`hw_drivers.godirect_vendor`).

Wire format, as used by Vernier's public clients (godirect-py, godirect-js):

* Command packet ``[0x58, length, counter, checksum, cmd, payload...]``. ``counter`` is
  reset to 0xFF by INIT and decremented (mod 256) *before* each packet, so INIT goes out
  with 0xFE. ``checksum`` is the byte sum of the whole packet with byte 3 left out, & 0xFF.
* Reply packet ``[type, length, x, x, cmd, counter, payload...]``: the device echoes the
  command byte and the rolling counter; for START/STOP/SET_PERIOD/INIT the first payload
  byte is a status (0 = OK). The public clients read neither byte 0 (other than "not
  0x20") nor bytes 2-3 of replies; this driver does the same unless ``verify_checksum``.
* Measurement packet ``[0x20, length, x, x, mtype, ...]``; ``mtype`` 0x06 (normal real32):
  u16 LE sensor mask at 5, i8 value count at 7, values from 9: for each of ``count`` samples,
  one float32 LE per sensor bit in the mask, lowest bit first.
* USB HID framing: an output report is ``[0x00 (report id), chunk_len, chunk...]`` padded to
  65 bytes; every input report starts with its chunk length. A packet longer than one report
  (63 data bytes) continues in the following reports. Packets start on a report boundary.

Sensor 1 of a GDX-FOR is force in N. The protocol has no tare command (Vernier's software
zeroes in software), so :meth:`GdxForceSensor.tare` captures an offset from averaged samples.

cython-hidapi facts relied on: ``read(max_length, timeout_ms)`` returns ``[]`` on timeout and
raises ``OSError`` on a read error (unplugged); ``timeout_ms=0`` means *block forever* in
blocking mode, so the driver never passes 0; ``write`` returns -1 on failure instead of
raising; calls on a closed handle raise ``ValueError('not open')``.
"""

from __future__ import annotations

import contextlib
import math
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hw_drivers.errors import (
    CommandRejected,
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    ProtocolError,
)
from hw_drivers.interfaces import ForceSample

__all__ = [
    "CMD_DEVICE_INFO",
    "CMD_DISCONNECT",
    "CMD_INIT",
    "CMD_SENSOR_INFO",
    "CMD_SET_PERIOD",
    "CMD_START",
    "CMD_STATUS",
    "CMD_STOP",
    "GDX_PID",
    "GDX_VID",
    "DeviceInfo",
    "GdxForceSensor",
    "Measurement",
    "PacketAssembler",
    "Reply",
    "SensorInfo",
    "build_command",
    "checksum",
    "command_payload",
    "packet_to_reports",
    "parse_packet",
]

GDX_VID = 0x08F7
GDX_PID = 0x0010

HEADER_COMMAND = 0x58
RESPONSE_MEASUREMENT = 0x20

CMD_STATUS = 0x10
CMD_START = 0x18
CMD_STOP = 0x19
CMD_INIT = 0x1A
CMD_SET_PERIOD = 0x1B
CMD_SENSOR_INFO = 0x50
CMD_AVAILABLE_MASK = 0x51
CMD_DISCONNECT = 0x54
CMD_DEVICE_INFO = 0x55
CMD_DEFAULT_MASK = 0x56

MTYPE_NORMAL_REAL32 = 0x06
MTYPE_WIDE_REAL32 = 0x07
MTYPE_SINGLE_REAL32 = 0x08
MTYPE_SINGLE_INT32 = 0x09
MTYPE_APERIODIC_REAL32 = 0x0A
MTYPE_APERIODIC_INT32 = 0x0B
MTYPE_START_TIME = 0x0C
MTYPE_DROPPED = 0x0D
MTYPE_PERIOD = 0x0E
_MTYPES_NO_VALUES = (MTYPE_START_TIME, MTYPE_DROPPED, MTYPE_PERIOD)

REPORT_SIZE = 64  # bytes of data per HID report (without the report id)
CHUNK_MAX = REPORT_SIZE - 1  # first byte of each report is the chunk length
PACKET_MAX = 255  # the length field is one byte

# Fixed payloads (after the command byte) as sent by Vernier's clients.
_INIT_PAYLOAD = bytes(
    [0xA5, 0x4A, 0x06, 0x49, 0x07, 0x48, 0x08, 0x47, 0x09, 0x46, 0x0A, 0x45,
     0x0B, 0x44, 0x0C, 0x43, 0x0D, 0x42, 0x0E, 0x41]
)  # fmt: skip

# Reply layouts (after the 6-byte header), little endian, from the public clients.
STATUS_STRUCT = struct.Struct("<BBBBHBBHBB")
DEVICE_INFO_STRUCT = struct.Struct("<16s16s32sHHBBBBHBBHBBBBBBI64s")
SENSOR_INFO_STRUCT = struct.Struct("<bBIBB60s32sdddIQIII")

_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")


# --------------------------------------------------------------------------- packets


def checksum(packet: Sequence[int]) -> int:
    """Go Direct checksum: byte sum of the first ``packet[1]`` bytes without byte 3, & 0xFF.

    Raises:
        ProtocolError: the packet is shorter than 4 bytes or than its length field.
    """
    if len(packet) < 4:
        msg = f"packet of {len(packet)} bytes has no checksum byte"
        raise ProtocolError(msg)
    length = packet[1]
    if length < 4 or length > len(packet):
        msg = f"packet length field {length} does not fit {len(packet)} bytes"
        raise ProtocolError(msg)
    return (sum(packet[:length]) - packet[3]) & 0xFF


def build_command(cmd: int, payload: bytes, counter: int) -> bytes:
    """Assemble ``[0x58, len, counter, checksum, cmd, payload...]``.

    Raises:
        ConfigError: a field does not fit its byte or the packet exceeds 255 bytes.
    """
    if not 0 <= cmd <= 0xFF or not 0 <= counter <= 0xFF:
        msg = f"cmd {cmd} / counter {counter} must be bytes"
        raise ConfigError(msg)
    length = 5 + len(payload)
    if length > PACKET_MAX:
        msg = f"command packet of {length} bytes exceeds {PACKET_MAX}"
        raise ConfigError(msg)
    pkt = bytearray([HEADER_COMMAND, length, counter, 0, cmd]) + payload
    pkt[3] = checksum(pkt)
    return bytes(pkt)


def command_payload(cmd: int, arg: int = 0) -> bytes:
    """Payload bytes (after the command byte) of the commands this driver sends.

    ``arg`` is the period in µs for SET_PERIOD, the sensor mask for START and the sensor
    number for SENSOR_INFO.

    Raises:
        ConfigError: ``arg`` does not fit the field.
    """
    if not 0 <= arg <= 0xFFFFFFFF:
        msg = f"argument {arg} of command 0x{cmd:02X} does not fit 32 bits"
        raise ConfigError(msg)
    if cmd == CMD_INIT:
        return _INIT_PAYLOAD
    if cmd == CMD_SET_PERIOD:
        return bytes([0xFF, 0x00]) + struct.pack("<I", arg) + bytes(4)
    if cmd == CMD_START:
        return bytes([0xFF, 0x01]) + struct.pack("<I", arg) + bytes(8)
    if cmd == CMD_STOP:
        return bytes([0xFF, 0x00, 0xFF, 0xFF, 0xFF, 0xFF])
    if cmd == CMD_SENSOR_INFO:
        if arg > 31:
            msg = f"sensor number {arg} out of 0..31"
            raise ConfigError(msg)
        return bytes([arg])
    return b""


def packet_to_reports(packet: bytes) -> list[bytes]:
    """Split a packet into 65-byte HID output reports ``[0x00, chunk_len, chunk..., 0...]``."""
    reports = []
    for i in range(0, max(len(packet), 1), CHUNK_MAX):
        chunk = packet[i : i + CHUNK_MAX]
        report = bytes([0x00, len(chunk)]) + chunk
        reports.append(report.ljust(REPORT_SIZE + 1, b"\x00"))
    return reports


class PacketAssembler:
    """Reassembles packets from HID input reports (first byte of each = chunk length)."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def reset(self) -> None:
        self._buf.clear()

    @property
    def pending(self) -> int:
        """Bytes of an unfinished packet held."""
        return len(self._buf)

    def feed(self, report: Sequence[int]) -> bytes | None:
        """Add one input report; return a complete packet or ``None`` if more is needed.

        Raises:
            ProtocolError: bad chunk length or packet length; the partial packet is dropped.
        """
        if len(report) == 0:
            return None
        n = report[0]
        if n == 0 or n > len(report) - 1 or n > CHUNK_MAX:
            self._buf.clear()
            msg = f"HID report chunk length {n} invalid for a {len(report)}-byte report"
            raise ProtocolError(msg)
        self._buf += bytes(report[1 : 1 + n])
        if len(self._buf) < 2:
            return None
        length = self._buf[1]
        if length < 5:
            self._buf.clear()
            msg = f"packet length field {length} below the 5-byte header"
            raise ProtocolError(msg)
        if len(self._buf) < length:
            return None
        if len(self._buf) > length and len(self._buf) - length >= CHUNK_MAX:
            # More bytes than a whole report beyond the packet: framing is lost.
            self._buf.clear()
            msg = "packet overran its length field by a whole report"
            raise ProtocolError(msg)
        packet = bytes(self._buf[:length])
        self._buf.clear()  # trailing bytes of the last report are padding
        return packet


@dataclass(frozen=True, slots=True)
class Measurement:
    """A measurement packet: ``samples[k][j]`` is sample k of the j-th sensor in ``sensors``."""

    mtype: int
    sensors: tuple[int, ...]
    samples: tuple[tuple[float, ...], ...]


@dataclass(frozen=True, slots=True)
class Reply:
    """A command reply: the echoed command and rolling counter, and the payload after them."""

    cmd: int
    counter: int
    payload: bytes


def _mask_bits(mask: int) -> tuple[int, ...]:
    return tuple(i for i in range(32) if mask >> i & 1)


def parse_packet(  # noqa: PLR0912  (one branch per measurement type, kept flat)
    packet: bytes, *, verify_checksum: bool = False
) -> Measurement | Reply:
    """Decode one reassembled packet.

    Raises:
        ProtocolError: wrong length, bad checksum (if verified), unknown measurement type,
            or value count not fitting the packet.
    """
    if len(packet) < 5:
        msg = f"packet of {len(packet)} bytes is shorter than the header"
        raise ProtocolError(msg)
    length = packet[1]
    if length != len(packet):
        msg = f"packet length field {length} != {len(packet)} bytes received"
        raise ProtocolError(msg)
    if verify_checksum and checksum(packet) != packet[3]:
        msg = f"checksum 0x{packet[3]:02X} != computed 0x{checksum(packet):02X}"
        raise ProtocolError(msg)
    if packet[0] != RESPONSE_MEASUREMENT:
        if len(packet) < 6:
            msg = "reply packet too short to echo the rolling counter"
            raise ProtocolError(msg)
        return Reply(cmd=packet[4], counter=packet[5], payload=bytes(packet[6:]))
    mtype = packet[4]
    if mtype in _MTYPES_NO_VALUES:
        return Measurement(mtype=mtype, sensors=(), samples=())
    fmt = _F32
    if mtype == MTYPE_NORMAL_REAL32:
        header, sensors = (
            9,
            _mask_bits(struct.unpack_from("<H", packet, 5)[0]) if length >= 7 else (),
        )
        count_at = 7
    elif mtype == MTYPE_WIDE_REAL32:
        header, sensors = (
            11,
            _mask_bits(struct.unpack_from("<I", packet, 5)[0]) if length >= 9 else (),
        )
        count_at = 9
    elif mtype in (
        MTYPE_SINGLE_REAL32,
        MTYPE_APERIODIC_REAL32,
        MTYPE_SINGLE_INT32,
        MTYPE_APERIODIC_INT32,
    ):
        header, sensors = 8, (packet[6],) if length >= 7 else ()
        count_at = 7
        if mtype in (MTYPE_SINGLE_INT32, MTYPE_APERIODIC_INT32):
            fmt = _I32
    else:
        msg = f"unknown measurement type 0x{mtype:02X}"
        raise ProtocolError(msg)
    if length < header:
        msg = f"measurement packet of {length} bytes shorter than its {header}-byte header"
        raise ProtocolError(msg)
    count = struct.unpack_from("<b", packet, count_at)[0]
    if count < 0 or not sensors:
        msg = f"measurement packet with count {count} and sensors {sensors}"
        raise ProtocolError(msg)
    need = header + 4 * count * len(sensors)
    if need > length:
        msg = f"{count} samples of {len(sensors)} sensors need {need} bytes, packet has {length}"
        raise ProtocolError(msg)
    samples = []
    idx = header
    for _ in range(count):
        row = []
        for _s in sensors:
            row.append(float(fmt.unpack_from(packet, idx)[0]))
            idx += 4
        samples.append(tuple(row))
    return Measurement(mtype=mtype, sensors=sensors, samples=tuple(samples))


# --------------------------------------------------------------------------- info records


def _cstr(raw: bytes) -> str:
    return raw.split(b"\x00", 1)[0].decode("utf-8", errors="replace")


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    order_code: str
    serial_number: str
    name: str
    firmware: str
    battery_percent: int

    @classmethod
    def from_replies(cls, status: bytes, info: bytes) -> DeviceInfo:
        """Decode the STATUS and DEVICE_INFO reply payloads.

        Raises:
            ProtocolError: a payload is shorter than its layout.
        """
        if len(status) < STATUS_STRUCT.size or len(info) < DEVICE_INFO_STRUCT.size:
            msg = f"status/device info replies of {len(status)}/{len(info)} bytes too short"
            raise ProtocolError(msg)
        st = STATUS_STRUCT.unpack_from(status)
        di = DEVICE_INFO_STRUCT.unpack_from(info)
        return cls(
            order_code=_cstr(di[0]),
            serial_number=_cstr(di[1]),
            name=_cstr(di[2]),
            firmware=f"{st[2]}.{st[3]}.{st[4]}",
            battery_percent=int(st[8]),
        )


@dataclass(frozen=True, slots=True)
class SensorInfo:
    number: int
    description: str
    unit: str
    min_value: float
    max_value: float
    min_period: float  # s
    max_period: float  # s
    typical_period: float  # s
    granularity: float  # s

    @classmethod
    def from_reply(cls, payload: bytes) -> SensorInfo:
        """Decode a SENSOR_INFO reply payload.

        Raises:
            ProtocolError: the payload is shorter than its layout.
        """
        if len(payload) < SENSOR_INFO_STRUCT.size:
            msg = f"sensor info reply of {len(payload)} bytes < {SENSOR_INFO_STRUCT.size}"
            raise ProtocolError(msg)
        f = SENSOR_INFO_STRUCT.unpack_from(payload)
        return cls(
            number=int(f[0]),
            description=_cstr(f[5]),
            unit=_cstr(f[6]),
            min_value=float(f[8]),
            max_value=float(f[9]),
            min_period=f[10] * 1e-6,
            max_period=f[11] * 1e-6,
            typical_period=f[12] * 1e-6,
            granularity=f[13] * 1e-6,
        )


# --------------------------------------------------------------------------- driver


def _default_factory() -> Any:
    try:
        import hid  # noqa: PLC0415  (optional dependency, imported when used)
    except ImportError as exc:  # pragma: no cover - depends on the machine
        msg = "backend 'hid' needs the hidapi package (pip install 'tdct[hw]')"
        raise ConfigError(msg) from exc
    return hid.device()


class GdxForceSensor:
    """Vernier GDX-FOR force sensor over USB HID (implements ``ForceSensor``).

    Args:
        vid, pid: USB ids (defaults: GDX-FOR).
        serial: open the device with this USB serial number (several sensors on one host).
        path: open by hidapi path instead (``hid.enumerate()[i]['path']``), wins over serial.
        channel: sensor number streamed (1 = force in N on a GDX-FOR).
        sign: +1 or -1, so that tendon tension reads positive for the way it is mounted.
        period: default sampling period in s used by :meth:`start` and :meth:`reconnect`.
        timeout: default read timeout in s.
        command_timeout: time allowed for each command reply, s.
        verify_checksum: also check byte 3 of packets from the device (the public clients
            do not, so this is off by default).
        expected_unit: refuse a sensor channel whose unit string differs (None: no check).
        device_factory: returns a new ``hid.device``-like handle (default ``hid.device``);
            tests pass the simulator's factory.
        reconnect_backoff: (first delay, max delay) in s of :meth:`reconnect`.
    """

    def __init__(
        self,
        *,
        vid: int = GDX_VID,
        pid: int = GDX_PID,
        serial: str | None = None,
        path: bytes | None = None,
        channel: int = 1,
        sign: float = 1.0,
        period: float = 0.01,
        timeout: float = 1.0,
        command_timeout: float = 1.0,
        verify_checksum: bool = False,
        expected_unit: str | None = "N",
        device_factory: Callable[[], Any] | None = None,
        reconnect_backoff: tuple[float, float] = (0.05, 1.0),
        max_queue: int = 10000,
    ) -> None:
        if not isinstance(channel, int) or not 0 <= channel <= 15:
            msg = f"channel must be an int in 0..15, got {channel!r}"
            raise ConfigError(msg)
        if sign not in (1, -1, 1.0, -1.0):
            msg = f"sign must be +1 or -1, got {sign!r}"
            raise ConfigError(msg)
        for name, val in (
            ("period", period),
            ("timeout", timeout),
            ("command_timeout", command_timeout),
        ):
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                msg = f"{name} must be a positive number of seconds, got {val!r}"
                raise ConfigError(msg)
        if not (0 < reconnect_backoff[0] <= reconnect_backoff[1]):
            msg = f"reconnect_backoff must be (first, max), 0 < first <= max: {reconnect_backoff}"
            raise ConfigError(msg)
        self.vid, self.pid, self.serial, self.path = vid, pid, serial, path
        self.channel = channel
        self.sign = float(sign)
        self.period = float(period)
        self.timeout = float(timeout)
        self.command_timeout = float(command_timeout)
        self.verify_checksum = verify_checksum
        self.expected_unit = expected_unit
        self._factory = device_factory or _default_factory
        self._backoff = reconnect_backoff
        self._dev: Any = None
        self._asm = PacketAssembler()
        self._counter = 0xFF
        self._samples: deque[ForceSample] = deque(maxlen=max_queue)
        self._replies: deque[Reply] = deque(maxlen=64)
        self._lock = threading.RLock()
        self._closing = threading.Event()
        self._streaming = False
        self._want_streaming = False  # survives a dropped handle, so reconnect() restarts
        self._offset = 0.0
        self.device_info: DeviceInfo | None = None
        self.sensor_info: SensorInfo | None = None
        self.protocol_errors = 0

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> GdxForceSensor:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self._dev is not None

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def offset(self) -> float:
        """Tare offset in N subtracted from every (signed) reading."""
        return self._offset

    @offset.setter
    def offset(self, value: float) -> None:
        if not math.isfinite(value):
            msg = f"offset must be finite, got {value!r}"
            raise ConfigError(msg)
        self._offset = float(value)

    def connect(self) -> None:
        """Open the HID device, initialise it and read device and sensor information.

        Raises:
            DeviceDisconnected: no such device (or it went away during the handshake).
            DriverTimeout: the device did not answer a command.
            ConfigError: the channel's unit is not ``expected_unit``.
        """
        with self._lock:
            if self._dev is not None:
                return
            self._closing.clear()
            dev = self._factory()
            try:
                if self.path is not None:
                    dev.open_path(self.path)
                else:
                    dev.open(self.vid, self.pid, self.serial)
            except (OSError, ValueError) as exc:
                msg = (
                    f"cannot open GDX-FOR (vid 0x{self.vid:04X} pid 0x{self.pid:04X} "
                    f"serial {self.serial}): {exc}"
                )
                raise DeviceDisconnected(msg) from exc
            self._dev = dev
            self._asm.reset()
            self._samples.clear()
            self._replies.clear()
            self._streaming = False
            try:
                self._counter = 0xFF  # INIT resets the rolling counter
                self._command(CMD_INIT)
                status = self._command(CMD_STATUS)
                info = self._command(CMD_DEVICE_INFO)
                self.device_info = DeviceInfo.from_replies(status.payload, info.payload)
                sinfo = self._command(CMD_SENSOR_INFO, self.channel)
                self.sensor_info = SensorInfo.from_reply(sinfo.payload)
                if self.sensor_info.number != self.channel:
                    msg = f"sensor info for channel {self.sensor_info.number}, asked {self.channel}"
                    raise ProtocolError(msg)
                if self.expected_unit is not None and self.sensor_info.unit != self.expected_unit:
                    msg = (
                        f"channel {self.channel} measures {self.sensor_info.description!r} in "
                        f"{self.sensor_info.unit!r}, expected {self.expected_unit!r}"
                    )
                    raise ConfigError(msg)
            except BaseException:
                self._drop_handle()
                raise

    def close(self) -> None:
        """Stop streaming, send DISCONNECT and close the handle. Safe to call twice."""
        self._closing.set()
        with self._lock:
            self._want_streaming = False
            if self._dev is None:
                return
            try:
                if self._streaming:
                    self._command(CMD_STOP, timeout=0.2)
                self._command(CMD_DISCONNECT, timeout=0.2)
            except DriverError:
                pass
            self._drop_handle()

    def reconnect(self, *, attempts: int = 5) -> None:
        """Reopen the device with exponential backoff and restore streaming and the tare offset.

        Raises:
            DeviceDisconnected / DriverTimeout: the last attempt's error.
        """
        was_streaming, period = self._want_streaming, self.period
        delay, max_delay = self._backoff
        with self._lock:
            self._drop_handle()
        self._closing.clear()
        last: DriverError | None = None
        for i in range(max(1, attempts)):
            try:
                self.connect()
                if was_streaming:
                    self.start(period)
                return
            except (DeviceDisconnected, DriverTimeout) as exc:
                last = exc
                with self._lock:
                    self._drop_handle()
            if i + 1 < attempts and self._closing.wait(delay):
                break
            delay = min(2 * delay, max_delay)
        assert last is not None
        raise last

    def _drop_handle(self) -> None:
        dev, self._dev = self._dev, None
        self._streaming = False
        self._asm.reset()
        if dev is not None:
            with contextlib.suppress(OSError, ValueError):
                dev.close()

    # ------------------------------------------------------------------ measurement
    def start(self, period: float | None = None) -> None:
        """Set the sampling period (s, rounded to the sensor's granularity) and start streaming.

        Raises:
            ConfigError: period outside the sensor's range.
            CommandRejected / DriverTimeout / DeviceDisconnected.
        """
        with self._lock:
            self._require()
            p = self.period if period is None else float(period)
            info = self.sensor_info
            assert info is not None
            if info.granularity > 0:
                p = max(1, round(p / info.granularity)) * info.granularity
            if not (
                math.isfinite(p)
                and info.min_period - 1e-9 <= p <= max(info.max_period, info.min_period)
            ):
                msg = f"period {p} s outside the sensor's {info.min_period}..{info.max_period} s"
                raise ConfigError(msg)
            if self._streaming:
                self._command(CMD_STOP)
                self._streaming = False
            self._command(CMD_SET_PERIOD, round(p * 1e6))
            self._samples.clear()
            self._command(CMD_START, 1 << self.channel)
            self.period = p
            self._streaming = self._want_streaming = True

    def stop(self) -> None:
        """Stop streaming (no-op if not streaming)."""
        with self._lock:
            self._want_streaming = False
            if self._dev is None or not self._streaming:
                self._streaming = False
                return
            self._command(CMD_STOP)
            self._streaming = False
            self._samples.clear()

    def read(self, timeout: float | None = None) -> ForceSample:
        """Next force sample in N (tension positive, tare applied), oldest first.

        Raises:
            DriverTimeout: no sample within ``timeout`` (default: the configured timeout).
            DeviceDisconnected: the device went away (unplugged); call :meth:`reconnect`.
            ProtocolError: a garbled packet arrived; the stream carries on after it.
            DriverError: not streaming.
        """
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        with self._lock:
            self._require()
            if not self._streaming:
                msg = "read() called while not streaming; call start() first"
                raise DriverError(msg)
            while not self._samples:
                if not self._pump(deadline):
                    msg = f"no force sample from GDX-FOR within {wait} s"
                    raise DriverTimeout(msg)
            return self._samples.popleft()

    def read_latest(self, timeout: float | None = None) -> ForceSample:
        """Newest sample: drain what the device has sent, drop older samples.

        Raises:
            Same as :meth:`read`.
        """
        with self._lock:
            # A garbled packet ahead of good ones must not hide them (the FBGS reader skips
            # garbled frames the same way): raise it only if no good sample follows.
            sample: ForceSample | None = None
            garbled: ProtocolError | None = None
            try:
                sample = self.read(timeout)
            except ProtocolError as exc:
                garbled = exc
            # Drain reports already waiting (1 ms polls: timeout_ms=0 would block forever).
            while True:
                try:
                    if not self._pump(time.monotonic() + 0.001):
                        break
                except ProtocolError as exc:
                    garbled = garbled or exc
            if self._samples:
                sample = self._samples[-1]
                self._samples.clear()
            if sample is None:
                assert garbled is not None
                raise garbled
            return sample

    def tare(self, samples: int = 20, timeout: float | None = None) -> float:
        """Zero the reading: average ``samples`` readings and use the mean as the offset.

        Starts streaming at :attr:`period` for the duration if it was not streaming.

        Returns:
            The new offset in N.
        """
        if samples < 1:
            msg = f"samples must be >= 1, got {samples}"
            raise ConfigError(msg)
        with self._lock:
            was_streaming = self._streaming
            if not was_streaming:
                self.start()
            try:
                per = self.timeout if timeout is None else timeout
                raw = [self.read(per).force + self._offset for _ in range(samples)]
            finally:
                if not was_streaming:
                    self.stop()
            self._offset = math.fsum(raw) / len(raw)
            return self._offset

    # ------------------------------------------------------------------ internals
    def _require(self) -> None:
        if self._dev is None:
            msg = "GDX-FOR not connected"
            raise DeviceDisconnected(msg)

    def _next_counter(self) -> int:
        self._counter = (self._counter - 1) & 0xFF
        return self._counter

    def _write_packet(self, packet: bytes) -> None:
        for report in packet_to_reports(packet):
            try:
                n = self._dev.write(report)
            except (OSError, ValueError) as exc:
                self._drop_handle()
                msg = f"HID write failed: {exc}"
                raise DeviceDisconnected(msg) from exc
            if n is None or n < 0:
                self._drop_handle()
                msg = "HID write failed (device unplugged?)"
                raise DeviceDisconnected(msg)

    def _command(self, cmd: int, arg: int = 0, *, timeout: float | None = None) -> Reply:
        self._require()
        counter = self._next_counter()
        self._write_packet(build_command(cmd, command_payload(cmd, arg), counter))
        deadline = time.monotonic() + (self.command_timeout if timeout is None else timeout)
        while True:
            while self._replies:
                rep = self._replies.popleft()
                if rep.cmd == cmd and rep.counter == counter:
                    if cmd in (CMD_START, CMD_STOP, CMD_SET_PERIOD, CMD_INIT) and rep.payload[
                        :1
                    ] not in (b"", b"\x00"):
                        msg = f"GDX-FOR rejected command 0x{cmd:02X} with status {rep.payload[0]}"
                        raise CommandRejected(msg)
                    if cmd == CMD_SENSOR_INFO and len(rep.payload) < SENSOR_INFO_STRUCT.size:
                        msg = f"GDX-FOR has no sensor {arg} (short sensor info reply)"
                        raise CommandRejected(msg)
                    return rep
            try:
                got = self._pump(deadline)
            except ProtocolError:
                got = True  # a garbled packet while waiting: keep waiting for the reply
            if not got:
                msg = f"GDX-FOR did not answer command 0x{cmd:02X} within the timeout"
                raise DriverTimeout(msg)

    def _pump(self, deadline: float) -> bool:
        """Read one HID report before ``deadline``; False if none came (timeout)."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        timeout_ms = max(1, math.ceil(remaining * 1000))  # never 0: that blocks forever
        try:
            report = self._dev.read(REPORT_SIZE + 1, timeout_ms)
        except (OSError, ValueError) as exc:
            self._drop_handle()
            msg = f"HID read failed (device unplugged?): {exc}"
            raise DeviceDisconnected(msg) from exc
        if not report:
            return False
        arrival = time.monotonic()
        try:
            packet = self._asm.feed(report)
            if packet is None:
                return True
            parsed = parse_packet(packet, verify_checksum=self.verify_checksum)
        except ProtocolError:
            self.protocol_errors += 1
            raise
        if isinstance(parsed, Reply):
            self._replies.append(parsed)
            return True
        if not parsed.samples or self.channel not in parsed.sensors:
            return True
        j = parsed.sensors.index(self.channel)
        n = len(parsed.samples)
        values = [row[j] for row in parsed.samples]
        if not all(math.isfinite(v) for v in values):
            self.protocol_errors += 1
            msg = f"non-finite force value in measurement packet: {values}"
            raise ProtocolError(msg)
        for k, v in enumerate(values):
            stamp = arrival - (n - 1 - k) * self.period
            self._samples.append(ForceSample(force=self.sign * v - self._offset, stamp=stamp))
        return True
