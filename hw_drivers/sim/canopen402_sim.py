"""Simulated CiA 402 drive: a ``canopen.LocalNode`` on a python-can virtual bus.

The node's SDO server answers in the bus notifier thread; reads of the statusword, position
and velocity are computed from a trapezoidal drive model at that moment, and controlword
writes run the CiA 402 state machine (shutdown / switch on / enable operation, quick stop,
disable voltage, fault reset on the rising edge of bit 7) and the profile-position
new-set-point / acknowledge handshake. The drive clamps targets to 0x607D (statusword bit 11).
``inject_fault()`` trips the drive (bit 3, error code 0x603F, quick stop); ``unplug()`` takes
the node off the bus (heartbeats stop) and the drive reacts to the lost master as 0x6007
"abort connection" = fault + quick stop; ``responsive = False`` keeps heartbeats but drops
SDO requests (a hung drive).
"""

from __future__ import annotations

import threading
import uuid
from typing import Any

from hw_drivers.axes.canopen402 import (
    CW_FAULT_RESET,
    CW_HALT,
    CW_NEW_SET_POINT,
    PROFILE_POSITION,
    SW_FAULT,
    SW_INTERNAL_LIMIT,
    SW_SET_POINT_ACK,
    SW_TARGET_REACHED,
    make_object_dictionary,
)
from hw_drivers.axes.motion import TrapezoidAxisModel

__all__ = ["Canopen402Simulator"]

STATE_BITS = {
    "NOT READY TO SWITCH ON": 0x00,
    "SWITCH ON DISABLED": 0x40,
    "READY TO SWITCH ON": 0x21,
    "SWITCHED ON": 0x23,
    "OPERATION ENABLED": 0x27,
    "QUICK STOP ACTIVE": 0x07,
    "FAULT": 0x08,
}
VOLTAGE_ENABLED = 0x0010
REMOTE = 0x0200
ERROR_COMMUNICATION = 0x8130  # life guard / heartbeat error
ERROR_GENERIC = 0x1000


class Canopen402Simulator:
    """One CiA 402 drive on ``can.Bus(interface="virtual", channel=channel)``."""

    def __init__(
        self,
        *,
        channel: str | None = None,
        node_id: int = 1,
        max_velocity: float = 20000.0,
        acceleration: float = 200000.0,
        min_count: float = -(2**31),
        max_count: float = 2**31 - 1,
        position: float = 0.0,
    ) -> None:
        self.channel = channel or f"tdct-sim-{uuid.uuid4().hex[:12]}"
        self.node_id = node_id
        self.motor = TrapezoidAxisModel(max_velocity=max_velocity, acceleration=acceleration,
                                        position=position, min_position=min_count,
                                        max_position=max_count)
        self.state = "SWITCH ON DISABLED"
        self.responsive = True
        self.error_code = 0
        self.set_points = 0  # latched new set-points, for tests
        self._lock = threading.RLock()
        self._cw = 0
        self._ack = False
        self._halted = False
        self._mode = 0
        self._target = 0
        self._limits = [-(2**31), 2**31 - 1]
        self._heartbeat_ms = 0
        self._network: Any = None
        self._node: Any = None

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> Canopen402Simulator:
        import canopen  # noqa: PLC0415

        if self._node is None:
            node = canopen.LocalNode(self.node_id, make_object_dictionary())
            node.add_read_callback(self._on_read)
            node.add_write_callback(self._on_write)
            self._node = node
        self._plug()
        return self

    def _plug(self) -> None:
        import canopen  # noqa: PLC0415

        if self._network is not None:
            return
        network = canopen.Network()
        network.NOTIFIER_CYCLE = 0.02  # bus.recv timeout; bounds how long disconnect() takes
        network.connect(interface="virtual", channel=self.channel, receive_own_messages=False)
        network.add_node(self._node)
        # route SDO requests through the responsive switch
        network.unsubscribe(self._node.sdo.rx_cobid, self._node.sdo.on_request)
        network.subscribe(self._node.sdo.rx_cobid, self._on_sdo_request)
        self._network = network
        self._node.nmt.state = "PRE-OPERATIONAL"
        if self._heartbeat_ms:
            self._node.nmt.start_heartbeat(self._heartbeat_ms)

    def unplug(self) -> None:
        """Take the drive off the bus; it loses its master and trips (quick stop)."""
        self._trip(ERROR_COMMUNICATION)
        self._detach()

    def replug(self) -> None:
        self._plug()

    def close(self) -> None:
        self._detach()

    def _detach(self) -> None:
        network, self._network = self._network, None
        if network is None:
            return
        node = self._node
        node.nmt.stop_heartbeat()
        network.unsubscribe(node.sdo.rx_cobid, self._on_sdo_request)
        network.subscribe(node.sdo.rx_cobid, node.sdo.on_request)
        node.remove_network()
        del network.nodes[node.id]
        network.disconnect()

    def __enter__(self) -> Canopen402Simulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- faults ---------------------------------------------------------------------------
    def inject_fault(self, error_code: int = ERROR_GENERIC) -> None:
        self._trip(error_code)

    def _trip(self, error_code: int) -> None:
        with self._lock:
            self.state = "FAULT"
            self.error_code = error_code
            self._ack = False
            self.motor.stop(self.motor.acceleration * 4)

    # -- SDO callbacks (notifier thread) ---------------------------------------------------
    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.responsive:
            self._node.sdo.on_request(can_id, data, timestamp)

    def statusword(self) -> int:
        with self._lock:
            sw = STATE_BITS[self.state] | REMOTE
            if self.state in ("READY TO SWITCH ON", "SWITCHED ON", "OPERATION ENABLED",
                              "QUICK STOP ACTIVE"):
                sw |= VOLTAGE_ENABLED
            if self.state == "OPERATION ENABLED" and not self.motor.moving:
                sw |= SW_TARGET_REACHED
            if self._ack:
                sw |= SW_SET_POINT_ACK
            if self.motor.limit_hit:
                sw |= SW_INTERNAL_LIMIT
            return sw

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        if index == 0x6041:
            return self.statusword()
        if index == 0x6064:
            return round(self.motor.position)
        if index == 0x606C:
            return round(self.motor.velocity)
        if index == 0x6061:
            return self._mode
        if index == 0x603F:
            return self.error_code
        return None

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        value = od.decode_raw(data)
        with self._lock:
            if index == 0x6040:
                self._on_controlword(int(value))
            elif index == 0x6060:
                self._mode = int(value)
            elif index == 0x607A:
                self._target = int(value)
            elif index == 0x6081 and value > 0:
                self.motor.max_velocity = float(value)
            elif index == 0x6083 and value > 0:
                self.motor.acceleration = float(value)
            elif index == 0x607D and subindex in (1, 2):
                self._limits[subindex - 1] = int(value)
            elif index == 0x1017:
                self._heartbeat_ms = int(value)

    def _on_controlword(self, cw: int) -> None:  # noqa: PLR0912
        prev, self._cw = self._cw, cw
        st = self.state
        if st == "FAULT":
            if cw & CW_FAULT_RESET and not prev & CW_FAULT_RESET:
                self.state, self.error_code = "SWITCH ON DISABLED", 0
            return
        if not cw & 0x02:  # disable voltage
            new = "SWITCH ON DISABLED"
        elif not cw & 0x04:  # quick stop
            new = "QUICK STOP ACTIVE" if st == "OPERATION ENABLED" else "SWITCH ON DISABLED"
        elif not cw & 0x01:  # shutdown
            new = "READY TO SWITCH ON" if st != "NOT READY TO SWITCH ON" else st
        elif not cw & 0x08:  # switch on / disable operation
            new = "SWITCHED ON" if st in ("READY TO SWITCH ON", "OPERATION ENABLED") else st
        else:  # enable operation
            ok = ("SWITCHED ON", "QUICK STOP ACTIVE", "OPERATION ENABLED", "READY TO SWITCH ON")
            new = "OPERATION ENABLED" if st in ok else st
        if st == "OPERATION ENABLED" and new != st:
            self.motor.stop(self.motor.acceleration * (4 if new == "QUICK STOP ACTIVE" else 1))
        self.state = new
        if new != "OPERATION ENABLED":
            self._ack = False
            return
        if cw & CW_HALT:
            if not self._halted:
                self.motor.stop()
            self._halted = True
        else:
            self._halted = False
        if cw & CW_NEW_SET_POINT and not prev & CW_NEW_SET_POINT:
            if self._mode == PROFILE_POSITION and not cw & CW_HALT:
                lo, hi = self._limits
                target = min(max(self._target, lo), hi)
                self.motor.set_target(target)
                if target != self._target:
                    self.motor.limit_hit = True
                self.set_points += 1
                self._ack = True
        elif not cw & CW_NEW_SET_POINT:
            self._ack = False

    # -- for tests and the tension-loop spring --------------------------------------------
    @property
    def position_counts(self) -> float:
        return self.motor.position

    @property
    def moving(self) -> bool:
        return self.motor.moving

    @property
    def fault(self) -> bool:
        return bool(self.statusword() & SW_FAULT)


def start_for_config(config: dict, options: dict) -> object:
    """Registry hook: a running CiA 402 drive matching a :class:`Canopen402Axis` config."""
    from hw_drivers.axes.base import build_config  # noqa: PLC0415
    from hw_drivers.axes.canopen402 import Canopen402Config  # noqa: PLC0415
    from hw_drivers.registry import SimulatorHandle  # noqa: PLC0415

    cfg = build_config(Canopen402Config, config)
    lo, hi = sorted((cfg.to_counts(cfg.min_position), cfg.to_counts(cfg.max_position)))
    margin = (hi - lo) // 10
    options = {"node_id": cfg.node_id, "min_count": lo - margin, "max_count": hi + margin,
               **options}
    sim = Canopen402Simulator(**options).start()
    return SimulatorHandle(sim, {**config, "interface": "virtual", "channel": sim.channel},
                           sim.close)
