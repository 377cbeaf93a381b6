"""Trinamic TMCL over a serial port (tendon lead-screw axis).

Wire format (TMCL firmware manuals): a request is 9 bytes ``>BBBBiB`` — module address,
command, type, motor/bank, int32 value (big endian), checksum = sum of the first 8 bytes
& 0xFF. The reply is 9 bytes: reply (host) address, module address, status (100 = OK,
101 = loaded into EEPROM), command echoed, int32 value, checksum.

Commands used: MVP = 4 (type 0 absolute, 1 relative), MST = 3, SAP = 5, GAP = 6.
Axis parameters: 0 target position, 1 actual position, 3 actual speed, 4 maximum
positioning speed, 5 maximum acceleration, 8 position reached flag. Speed and acceleration
are written in the module's internal units; the driver assumes the module is set to
pps / pps² (``counts/s``), see docs/hardware.md.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass
from typing import Any

from hw_drivers.axes.base import AxisBase, SerialAxisConfig, SerialLink, _int_range, build_config
from hw_drivers.errors import CommandRejected, ConfigError, ProtocolError

__all__ = [
    "GAP",
    "MST",
    "MVP",
    "SAP",
    "TmclAxis",
    "TmclConfig",
    "TmclReply",
    "encode_request",
    "parse_reply",
]

ROR, ROL, MST, MVP, SAP, GAP = 1, 2, 3, 4, 5, 6
MVP_ABS, MVP_REL = 0, 1
AP_TARGET_POSITION = 0
AP_ACTUAL_POSITION = 1
AP_ACTUAL_SPEED = 3
AP_MAX_POSITIONING_SPEED = 4
AP_MAX_ACCELERATION = 5
AP_POSITION_REACHED = 8

STATUS_OK = 100
STATUS_LOADED = 101
STATUS_TEXT = {
    1: "wrong checksum",
    2: "invalid command",
    3: "wrong type",
    4: "invalid value",
    5: "configuration EEPROM locked",
    6: "command not available",
}

FRAME = struct.Struct(">BBBBiB")
FRAME_LEN = FRAME.size  # 9


def checksum(data: bytes) -> int:
    """TMCL checksum: byte sum of the first 8 bytes, modulo 256."""
    return sum(data[:8]) & 0xFF


def encode_request(address: int, command: int, type_: int, motor: int, value: int) -> bytes:
    """Pack one 9-byte TMCL request.

    Raises:
        ValueError: a field does not fit its byte or ``value`` does not fit int32.
    """
    for name, field in (("address", address), ("command", command), ("type", type_),
                        ("motor", motor)):
        if not 0 <= field <= 0xFF:
            msg = f"TMCL {name} {field} does not fit a byte"
            raise ValueError(msg)
    if not -(2**31) <= value < 2**31:
        msg = f"TMCL value {value} does not fit int32"
        raise ValueError(msg)
    head = struct.pack(">BBBBi", address, command, type_, motor, value)
    return head + bytes([checksum(head)])


@dataclass(frozen=True, slots=True)
class TmclReply:
    """A decoded TMCL reply. ``ok`` is True for status 100 or 101."""

    host_address: int
    module_address: int
    status: int
    command: int
    value: int

    @property
    def ok(self) -> bool:
        return self.status in (STATUS_OK, STATUS_LOADED)


def parse_reply(
    data: bytes,
    *,
    expect_command: int | None = None,
    expect_module: int | None = None,
) -> TmclReply:
    """Decode one 9-byte TMCL reply. Never raises anything but :class:`ProtocolError`.

    A non-OK status is returned (see :attr:`TmclReply.ok`), not raised: it is a valid reply.

    Raises:
        ProtocolError: wrong length, bad checksum, or the reply echoes another command or
            comes from another module than expected.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        msg = f"TMCL reply must be bytes, got {type(data).__name__}"
        raise ProtocolError(msg)
    data = bytes(data)
    if len(data) != FRAME_LEN:
        msg = f"TMCL reply must be {FRAME_LEN} bytes, got {len(data)}"
        raise ProtocolError(msg)
    host, module, status, command, value, csum = FRAME.unpack(data)
    if csum != checksum(data):
        msg = f"TMCL reply checksum 0x{csum:02X} != 0x{checksum(data):02X}"
        raise ProtocolError(msg)
    if expect_command is not None and command != expect_command:
        msg = f"TMCL reply echoes command {command}, expected {expect_command}"
        raise ProtocolError(msg)
    if expect_module is not None and module != expect_module:
        msg = f"TMCL reply from module {module}, expected {expect_module}"
        raise ProtocolError(msg)
    return TmclReply(host, module, status, command, value)


@dataclass(frozen=True, kw_only=True)
class TmclConfig(SerialAxisConfig):
    """TMCL axis: ``module_address`` (1..255), ``motor`` (0..255), default 9600 baud."""

    baudrate: int = 9600
    module_address: int = 1
    motor: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        _int_range(self, "module_address", 0, 255)
        _int_range(self, "motor", 0, 255)


class TmclAxis(AxisBase):
    """A stepper axis on a Trinamic TMCL module (e.g. TMCM-1160) over RS-232/RS-485/USB.

    Construct with keyword configuration (see :class:`TmclConfig`)::

        with TmclAxis(port="/dev/ttyACM0", screw_lead=0.002, counts_per_rev=51200,
                      min_position=0.0, max_position=0.02) as axis:
            axis.enable()
            axis.move_to(0.005, wait=True)
    """

    config: TmclConfig

    def __init__(self, **config: Any) -> None:
        super().__init__(build_config(TmclConfig, config))
        cfg = self.config
        self._link = SerialLink(cfg.port, baudrate=cfg.baudrate, timeout=cfg.timeout,
                                name=cfg.name)

    # -- one request/reply ---------------------------------------------------------------
    def request(self, command: int, type_: int, value: int = 0) -> int:
        """Send one TMCL command and return the reply value.

        Raises:
            CommandRejected: the module answered with an error status.
            ProtocolError: the reply is malformed.
            DriverTimeout, DeviceDisconnected.
        """
        cfg = self.config
        frame = encode_request(cfg.module_address, command, type_, cfg.motor, value)
        self._link.discard_input()
        self._link.write(frame)
        raw = self._link.read_exact(FRAME_LEN, time.monotonic() + cfg.timeout)
        reply = parse_reply(raw, expect_command=command, expect_module=cfg.module_address)
        if not reply.ok:
            text = STATUS_TEXT.get(reply.status, "unknown status")
            msg = f"{cfg.name}: TMCL command {command} type {type_} rejected: " \
                  f"status {reply.status} ({text})"
            raise CommandRejected(msg)
        return reply.value

    # -- AxisBase hooks -------------------------------------------------------------------
    def _open(self) -> None:
        self._link.open()
        self.request(GAP, AP_ACTUAL_POSITION)  # is anybody there?

    def _close(self) -> None:
        self._link.close()

    def _enable(self) -> None:
        cfg = self.config
        speed = round(cfg.max_velocity * abs(cfg.counts_per_m))
        accel = round(cfg.acceleration * abs(cfg.counts_per_m))
        if speed < 1 or accel < 1:
            msg = "max_velocity/acceleration round to 0 counts/s; check counts_per_rev"
            raise ConfigError(msg)
        self.request(SAP, AP_MAX_POSITIONING_SPEED, speed)
        self.request(SAP, AP_MAX_ACCELERATION, accel)

    def _send_target(self, counts: int) -> None:
        self.request(MVP, MVP_ABS, counts)

    def _stop(self) -> None:
        self.request(MST, 0, 0)

    def _read_counts(self) -> tuple[float, float, bool, bool]:
        pos = self.request(GAP, AP_ACTUAL_POSITION)
        vel = self.request(GAP, AP_ACTUAL_SPEED)
        return float(pos), float(vel), vel != 0, False

    def _target_reached(self) -> bool:
        return self.request(GAP, AP_POSITION_REACHED) == 1

