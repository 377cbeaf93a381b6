"""Simulated Trinamic TMCL stepper module on a pty.

Speaks the 9-byte binary TMCL datagram (see :mod:`hw_drivers.axes.tmcl`): MVP (abs/rel),
MST, SAP/GAP for the axis parameters the driver uses. A bad checksum is answered with status 1,
an unknown command with status 2, an unknown parameter with status 3. The motor is a
trapezoidal profile in microsteps (:class:`TrapezoidAxisModel`). When the cable is pulled
the module stops the motor (modelled link-loss reaction, see docs/hardware.md).
"""

from __future__ import annotations

import struct
import threading

from hw_drivers.axes.motion import TrapezoidAxisModel
from hw_drivers.axes.tmcl import (
    AP_ACTUAL_POSITION,
    AP_ACTUAL_SPEED,
    AP_MAX_ACCELERATION,
    AP_MAX_POSITIONING_SPEED,
    AP_POSITION_REACHED,
    AP_TARGET_POSITION,
    FRAME_LEN,
    GAP,
    MST,
    MVP,
    MVP_ABS,
    MVP_REL,
    SAP,
    STATUS_OK,
    checksum,
)
from hw_drivers.sim.pty_link import SerialDeviceSim

__all__ = ["TmclSimulator"]

HOST_ADDRESS = 2


class TmclSimulator(SerialDeviceSim):
    """A one-motor TMCL module. Units: microsteps, microsteps/s, microsteps/s²."""

    def __init__(
        self,
        *,
        module_address: int = 1,
        motor: int = 0,
        max_speed: float = 20000.0,
        max_acceleration: float = 200000.0,
        min_count: float = -(2**31),
        max_count: float = 2**31 - 1,
        position: float = 0.0,
    ) -> None:
        super().__init__(name="ttyTMCL")
        self.module_address = module_address
        self.motor_number = motor
        self.motor = TrapezoidAxisModel(max_velocity=max_speed, acceleration=max_acceleration,
                                        position=position, min_position=min_count,
                                        max_position=max_count)
        self._buf = bytearray()
        self._lock = threading.Lock()
        self.requests: list[tuple[int, int, int, int]] = []  # (command, type, motor, value)

    # -- device behaviour -----------------------------------------------------------------
    def handle(self, data: bytes) -> bytes:
        out = bytearray()
        with self._lock:
            self._buf += data
            while len(self._buf) >= FRAME_LEN:
                frame, self._buf = bytes(self._buf[:FRAME_LEN]), self._buf[FRAME_LEN:]
                addr, cmd, typ, motor, value, csum = struct.unpack(">BBBBiB", frame)
                if addr != self.module_address:
                    continue  # another module on the bus
                if csum != checksum(frame):
                    out += self._reply(1, cmd, 0)
                    continue
                self.requests.append((cmd, typ, motor, value))
                status, result = self._execute(cmd, typ, motor, value)
                out += self._reply(status, cmd, result)
        return bytes(out)

    def _reply(self, status: int, command: int, value: int) -> bytes:
        head = struct.pack(">BBBBi", HOST_ADDRESS, self.module_address, status, command, value)
        return head + bytes([checksum(head)])

    def _execute(self, cmd: int, typ: int, motor: int, value: int) -> tuple[int, int]:  # noqa: PLR0911, PLR0912
        if cmd not in (MVP, MST, SAP, GAP):
            return 2, 0
        if motor != self.motor_number:
            return 4, 0
        m = self.motor
        if cmd == MST:
            m.stop()
            return STATUS_OK, 0
        if cmd == MVP:
            if typ == MVP_ABS:
                m.set_target(value)
            elif typ == MVP_REL:
                m.set_target(m.target + value)
            else:
                return 3, 0
            return STATUS_OK, value
        if cmd == SAP:
            if typ == AP_MAX_POSITIONING_SPEED and value > 0:
                m.max_velocity = float(value)
            elif typ == AP_MAX_ACCELERATION and value > 0:
                m.acceleration = float(value)
            elif typ in (AP_MAX_POSITIONING_SPEED, AP_MAX_ACCELERATION):
                return 4, 0
            elif typ == AP_ACTUAL_POSITION:
                m.set_position(value)
            else:
                return 3, 0
            return STATUS_OK, value
        # GAP
        getters = {
            AP_TARGET_POSITION: lambda: round(m.target),
            AP_ACTUAL_POSITION: lambda: round(m.position),
            AP_ACTUAL_SPEED: lambda: round(m.velocity),
            AP_MAX_POSITIONING_SPEED: lambda: round(m.max_velocity),
            AP_MAX_ACCELERATION: lambda: round(m.acceleration),
            AP_POSITION_REACHED: lambda: int(not m.moving),
        }
        if typ not in getters:
            return 3, 0
        return STATUS_OK, getters[typ]()

    def on_link_lost(self) -> None:
        self.motor.stop()

    # -- for tests and the tension-loop spring --------------------------------------------
    @property
    def position_counts(self) -> float:
        return self.motor.position

    @property
    def moving(self) -> bool:
        return self.motor.moving


def start_for_config(config: dict, options: dict) -> object:
    """Registry hook: a running TMCL simulator matching a :class:`TmclAxis` config."""
    from hw_drivers.axes.base import build_config  # noqa: PLC0415
    from hw_drivers.axes.tmcl import TmclConfig  # noqa: PLC0415
    from hw_drivers.registry import SimulatorHandle  # noqa: PLC0415

    cfg = build_config(TmclConfig, {"port": "sim", **config})
    lo, hi = sorted((cfg.to_counts(cfg.min_position), cfg.to_counts(cfg.max_position)))
    margin = (hi - lo) // 10
    options = {"module_address": cfg.module_address, "motor": cfg.motor,
               "min_count": lo - margin, "max_count": hi + margin, **options}
    sim = TmclSimulator(**options).start()
    return SimulatorHandle(sim, {**config, "port": sim.port}, sim.close)
