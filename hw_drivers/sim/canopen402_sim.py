"""Simulated CiA 402 drive: a ``canopen.LocalNode`` on a python-can virtual bus.

Follows CiA 301 (communication) and CiA 402 (drive profile):

- *NMT* (CiA 301 7.2.8.3): at power-up (``start()``) the node sends its boot-up frame
  (0x700+id, ``[0]``) and enters PRE-OPERATIONAL. Start / stop / enter pre-operational
  switch states; *reset communication* restores the communication objects 0x1000-0x1FFF to
  their defaults, *reset node* also the drive (power-up state: SWITCH ON DISABLED, motion
  stopped, fault cleared, every object at its default); both send a new boot-up frame and
  end in PRE-OPERATIONAL. SDO is not answered in STOPPED; PDOs run only in OPERATIONAL.
- *Heartbeat* (0x1017, CiA 301 7.2.8.3.2.2): produced with the NMT state.
- *PDOs* (CiA 301 7.2.2): the mappings and communication parameters are read from the
  node's own objects (0x1400-0x1401/0x1600-0x1601, 0x1800-0x1801/0x1A00-0x1A01, writable by
  SDO) when it enters OPERATIONAL. TPDOs of transmission type 254/255 are sent every event
  timer (sub 5) ms and at once when the statusword changes (TPDO2 position/velocity first,
  then TPDO1 statusword, so a master that sees a statusword already has the position of
  the same instant). RPDOs of type 254/255 apply on reception, the controlword last.
  Defaults: TPDO1 statusword + mode display, TPDO2 position + velocity actual, RPDO1
  controlword + target position, RPDO2 modes of operation.
- *EMCY* (CiA 301 7.2.7): a fault sends its error code with the error register (0x1001
  bit 0 generic, bit 4 communication); a fault reset sends the error-reset EMCY (code 0).
- *State machine* (CiA 402 6.3, figure "state machine"): shutdown / switch on / enable
  operation / disable voltage / quick stop / fault reset (rising edge of bit 7); quick stop
  decelerates at 0x6085 and with 0x605A = 1..3 (default 2) ends in SWITCH ON DISABLED, with
  5..7 stays in QUICK STOP ACTIVE, with 0 the drive coasts to SWITCH ON DISABLED at once.
- *Profile position* (CiA 402 12): the new-set-point / set-point-acknowledge handshake,
  controlword bit 6 relative (to the current target), bit 8 halt, statusword bit 10 target
  reached, bit 11 internal limit (the target is clamped to 0x607D). 0x6060 only accepts the
  modes advertised in 0x6502 (and 0): any other value is SDO abort 0x06090030.

``inject_fault()`` trips the drive (bit 3, error code 0x603F, EMCY, quick stop);
``unplug()`` takes the node off the bus (heartbeats stop) and the drive reacts to the lost
master as 0x6007 "abort connection" = fault + quick stop; ``responsive = False`` keeps
heartbeats but drops SDO requests and stops the PDOs (a hung drive application).
"""

from __future__ import annotations

import threading
import time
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
CW_RELATIVE = 0x0040
ERROR_COMMUNICATION = 0x8130  # life guard / heartbeat error
ERROR_GENERIC = 0x1000
ERR_REG_GENERIC, ERR_REG_COMMUNICATION = 0x01, 0x10
ABORT_VALUE_RANGE = 0x06090030
VENDOR_ID, PRODUCT_CODE, REVISION = 0x00000E5A, 0x00000402, 0x00010000  # simulated identity
NMT_START, NMT_STOP, NMT_PRE_OP, NMT_RESET_NODE, NMT_RESET_COMM = 1, 2, 128, 129, 130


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
        serial_number: int = 1,
    ) -> None:
        self.channel = channel or f"tdct-sim-{uuid.uuid4().hex[:12]}"
        self.node_id = node_id
        self.serial_number = serial_number
        self.motor = TrapezoidAxisModel(max_velocity=max_velocity, acceleration=acceleration,
                                        position=position, min_position=min_count,
                                        max_position=max_count)
        self._profile = (max_velocity, acceleration)
        self.state = "SWITCH ON DISABLED"
        self.responsive = True
        self.error_code = 0
        self.error_register = 0
        self.set_points = 0  # latched new set-points, for tests
        self.emcy_sent: list[int] = []  # error codes sent, for tests
        self.last_tpdo_sent = 0.0  # time.monotonic() of the last TPDO sent, for tests
        self.boot_ups = 0
        self._lock = threading.RLock()
        self._reset_drive_objects()
        self._network: Any = None
        self._node: Any = None
        self._tpdos: list[Any] = []
        self._pdo_wake = threading.Event()
        self._pdo_stop = threading.Event()
        self._pdo_thread: threading.Thread | None = None
        self._last_sw: int | None = None

    def _reset_drive_objects(self) -> None:
        """Application state at power-up / reset node."""
        self._cw = 0
        self._ack = False
        self._halted = False
        self._mode = 0
        self._target = 0
        self._limits = [-(2**31), 2**31 - 1]
        self._quick_stop_option = 2
        self._quick_stop_decel = 0

    # -- lifecycle ------------------------------------------------------------------------
    def start(self) -> Canopen402Simulator:
        import canopen  # noqa: PLC0415

        if self._node is None:
            node = canopen.LocalNode(self.node_id, make_object_dictionary(self.node_id))
            node.add_read_callback(self._on_read)
            node.add_write_callback(self._on_write)
            self._node = node
            self._plug()
            self._boot()  # power-up
        else:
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
        node = self._node
        # route SDO requests through the responsive/NMT switch, NMT commands through _on_nmt
        network.unsubscribe(node.sdo.rx_cobid, node.sdo.on_request)
        network.subscribe(node.sdo.rx_cobid, self._on_sdo_request)
        network.unsubscribe(0, node.nmt.on_command)
        network.subscribe(0, self._on_nmt)
        self._network = network
        if node.nmt.state != "INITIALISING":
            node.nmt.start_heartbeat(int(node.sdo[0x1017].raw))
            if node.nmt.state == "OPERATIONAL":
                self._start_pdos()

    def _boot(self) -> None:
        """INITIALISING -> boot-up frame -> PRE-OPERATIONAL (heartbeat from 0x1017)."""
        nmt = self._node.nmt
        self._stop_pdos()
        nmt.stop_heartbeat()
        nmt.send_command(NMT_RESET_NODE)  # state 0: sends the boot-up frame
        self.boot_ups += 1
        nmt.send_command(NMT_PRE_OP)  # starts the heartbeat from 0x1017

    def unplug(self) -> None:
        """Take the drive off the bus; it loses its master and trips (quick stop)."""
        self._trip(ERROR_COMMUNICATION, ERR_REG_COMMUNICATION, send=False)
        self._detach()

    def replug(self) -> None:
        self._plug()

    def close(self) -> None:
        self._detach()

    def _detach(self) -> None:
        network, self._network = self._network, None
        if network is None:
            return
        self._stop_pdos()
        node = self._node
        node.nmt.stop_heartbeat()
        network.unsubscribe(node.sdo.rx_cobid, self._on_sdo_request)
        network.subscribe(node.sdo.rx_cobid, node.sdo.on_request)
        network.unsubscribe(0, self._on_nmt)
        network.subscribe(0, node.nmt.on_command)
        for pdo_map in node.rpdo.map.values():
            if pdo_map.cob_id:
                network.unsubscribe(pdo_map.cob_id, pdo_map.on_message)
        node.remove_network()
        del network.nodes[node.id]
        network.disconnect()

    def __enter__(self) -> Canopen402Simulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- NMT ------------------------------------------------------------------------------
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 2 or data[1] not in (0, self.node_id):
            return
        command = data[0]
        nmt = self._node.nmt
        if command == NMT_START:
            nmt.send_command(command)
            self._start_pdos()
        elif command in (NMT_STOP, NMT_PRE_OP):
            self._stop_pdos()
            nmt.send_command(command)
        elif command in (NMT_RESET_NODE, NMT_RESET_COMM):
            with self._lock:
                store = self._node.data_store
                for index in list(store):
                    if command == NMT_RESET_NODE or 0x1000 <= index <= 0x1FFF:
                        del store[index]
                if command == NMT_RESET_NODE:
                    self._reset_drive_objects()
                    self.motor.stop(self.motor.acceleration * 4)
                    self.motor.max_velocity, self.motor.acceleration = self._profile
                    self.motor.limit_hit = False
                    self.state = "SWITCH ON DISABLED"
                    self.error_code = self.error_register = 0
            self._boot()

    # -- PDOs -----------------------------------------------------------------------------
    def _start_pdos(self) -> None:
        node = self._node
        self._stop_pdos()
        node.tpdo.read(from_od=False)  # the node's own current mapping
        node.rpdo.read(from_od=False)
        for pdo_map in node.rpdo.map.values():
            pdo_map.callbacks = [self._on_rpdo] if pdo_map.enabled else []
        self._tpdos = [m for m in node.tpdo.map.values()
                       if m.enabled and m.trans_type is not None and m.trans_type >= 254]
        self._tpdos.sort(key=lambda m: 0x6041 in [v.index for v in m])  # statusword last
        self._last_sw = None
        self._pdo_stop.clear()
        self._pdo_thread = threading.Thread(target=self._pdo_loop, daemon=True,
                                            name=f"sim-cia402-{self.node_id}")
        self._pdo_thread.start()

    def _stop_pdos(self) -> None:
        self._pdo_stop.set()
        self._pdo_wake.set()
        thread, self._pdo_thread = self._pdo_thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
        self._pdo_wake.clear()
        self._tpdos = []

    def _pdo_loop(self) -> None:
        timers = [m.event_timer or 0 for m in self._tpdos]
        period = min((t for t in timers if t > 0), default=100) / 1000.0
        while not self._pdo_stop.is_set():
            self._send_tpdos()
            self._pdo_wake.wait(period)
            self._pdo_wake.clear()

    def _send_tpdos(self, *, only_on_change: bool = False) -> None:
        network = self._network
        if network is None or not self.responsive:
            return
        with self._lock:
            self.motor.advance()
            values = {0x6041: self.statusword(), 0x6061: self._mode,
                      0x6064: round(self.motor.position), 0x606C: round(self.motor.velocity)}
            if only_on_change and values[0x6041] == self._last_sw:
                return
            self._last_sw = values[0x6041]
            for pdo_map in list(self._tpdos):
                for v in pdo_map:
                    v.raw = values.get(v.index, 0)
                network.send_message(pdo_map.cob_id, bytes(pdo_map.data))
            if self._tpdos:
                self.last_tpdo_sent = time.monotonic()

    def _on_rpdo(self, pdo_map: Any) -> None:
        if self._node.nmt.state != "OPERATIONAL" or not self.responsive:
            return
        entries = sorted(pdo_map, key=lambda v: v.index == 0x6040)  # controlword last
        for v in entries:
            data = bytes(v.get_data())
            try:
                self._on_write(v.index, v.subindex, v.od, data)
            except Exception:  # noqa: BLE001 - an invalid PDO value is ignored, as by a drive
                continue
            self._node.data_store.setdefault(v.index, {})[v.subindex] = data

    # -- faults ---------------------------------------------------------------------------
    def inject_fault(self, error_code: int = ERROR_GENERIC) -> None:
        self._trip(error_code, ERR_REG_GENERIC)

    def _trip(self, error_code: int, register: int, *, send: bool = True) -> None:
        with self._lock:
            self.state = "FAULT"
            self.error_code = error_code
            self.error_register |= register
            self._ack = False
            self.motor.stop(self.motor.acceleration * 4)
        if send and self._network is not None:
            self._node.emcy.send(error_code, self.error_register)
            self.emcy_sent.append(error_code)
            self._send_tpdos(only_on_change=True)

    # -- SDO callbacks (notifier thread) ---------------------------------------------------
    def _on_sdo_request(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.responsive and self._node.nmt.state != "STOPPED":
            self._node.sdo.on_request(can_id, data, timestamp)

    def statusword(self) -> int:
        with self._lock:
            self._finish_quick_stop()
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

    def _finish_quick_stop(self) -> None:
        """0x605A 1..4: at rest after the quick-stop ramp, the drive disables itself."""
        if (self.state == "QUICK STOP ACTIVE" and 1 <= self._quick_stop_option <= 4
                and not self.motor.moving):
            self.state = "SWITCH ON DISABLED"

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        values = {
            0x6041: self.statusword, 0x6064: lambda: round(self.motor.position),
            0x606C: lambda: round(self.motor.velocity), 0x6061: lambda: self._mode,
            0x603F: lambda: self.error_code, 0x1001: lambda: self.error_register,
        }
        if index in values:
            return values[index]()
        if index == 0x1018:
            return {1: VENDOR_ID, 2: PRODUCT_CODE, 3: REVISION, 4: self.serial_number}.get(
                subindex)
        return None

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        from canopen import SdoAbortedError  # noqa: PLC0415

        value = od.decode_raw(data)
        with self._lock:
            if index == 0x6040:
                self._on_controlword(int(value))
            elif index == 0x6060:
                supported = int(self._node.sdo[0x6502].raw)
                if value != 0 and not (0 < value <= 32 and supported >> (value - 1) & 1):
                    raise SdoAbortedError(ABORT_VALUE_RANGE)
                self._mode = int(value)
            elif index == 0x605A:
                if not 0 <= value <= 8:
                    raise SdoAbortedError(ABORT_VALUE_RANGE)
                self._quick_stop_option = int(value)
            elif index == 0x607A:
                self._target = int(value)
            elif index == 0x6081 and value > 0:
                self.motor.max_velocity = float(value)
            elif index == 0x6083 and value > 0:
                self.motor.acceleration = float(value)
            elif index == 0x6085:
                self._quick_stop_decel = int(value)
            elif index == 0x607D and subindex in (1, 2):
                self._limits[subindex - 1] = int(value)

    def _quick_stop(self) -> None:
        m = self.motor
        if self._quick_stop_option == 0:
            m.stop(m.acceleration * 1e3)  # disable drive function: coast (modelled as a stop)
            self.state = "SWITCH ON DISABLED"
            return
        decel = self._quick_stop_decel or m.acceleration * 4
        m.stop(m.acceleration if self._quick_stop_option in (1, 5) else decel)

    def _on_controlword(self, cw: int) -> None:  # noqa: PLR0912
        prev, self._cw = self._cw, cw
        st = self.state
        if st == "FAULT":
            if cw & CW_FAULT_RESET and not prev & CW_FAULT_RESET:
                self.state, self.error_code, self.error_register = "SWITCH ON DISABLED", 0, 0
                if self._network is not None:
                    self._node.emcy.reset()
                    self.emcy_sent.append(0)
            self._send_tpdos(only_on_change=True)
            return
        if not cw & 0x02:  # disable voltage
            new = "SWITCH ON DISABLED"
        elif not cw & 0x04:  # quick stop
            new = "QUICK STOP ACTIVE" if st in ("OPERATION ENABLED",
                                                "QUICK STOP ACTIVE") else "SWITCH ON DISABLED"
        elif not cw & 0x01:  # shutdown
            new = "READY TO SWITCH ON" if st not in ("NOT READY TO SWITCH ON",
                                                     "QUICK STOP ACTIVE") else st
        elif not cw & 0x08:  # switch on / disable operation
            new = "SWITCHED ON" if st in ("READY TO SWITCH ON", "OPERATION ENABLED") else st
        else:  # enable operation
            ok = ("SWITCHED ON", "QUICK STOP ACTIVE", "OPERATION ENABLED", "READY TO SWITCH ON")
            new = "OPERATION ENABLED" if st in ok else st
        if st == "OPERATION ENABLED" and new != st:
            if new == "QUICK STOP ACTIVE":
                self.state = new
                self._quick_stop()
                new = self.state
            else:
                self.motor.stop()
        self.state = new
        if new != "OPERATION ENABLED":
            self._ack = False
            self._send_tpdos(only_on_change=True)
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
                demand = self._target + (round(self.motor.target) if cw & CW_RELATIVE else 0)
                target = min(max(demand, lo), hi)
                self.motor.set_target(target)
                if target != demand:
                    self.motor.limit_hit = True
                self.set_points += 1
                self._ack = True
        elif not cw & CW_NEW_SET_POINT:
            self._ack = False
        self._send_tpdos(only_on_change=True)

    # -- for tests and the tension-loop spring --------------------------------------------
    @property
    def nmt_state(self) -> str:
        return str(self._node.nmt.state) if self._node is not None else "INITIALISING"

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
