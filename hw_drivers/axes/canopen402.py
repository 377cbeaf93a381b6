"""Axes on CAN, CiA 402 profile position mode, through the ``canopen`` package.

Objects used: 0x6040 controlword, 0x6041 statusword, 0x6060/0x6061 mode of operation
(1 = profile position), 0x607A target position, 0x6064 position actual value, 0x606C
velocity actual value, 0x607D software position limits, 0x6081 profile velocity, 0x6083/
0x6084 profile acceleration/deceleration, 0x603F error code, 0x1017 heartbeat producer time,
0x1000 device type (low word 402). Writes (configuration, controlword, target) are
expedited SDO (0x600+id request, 0x580+id response): each is confirmed by the drive.

Reads come from the drive's TPDOs (CiA 301 7.2.2), SDO only as a fallback: at ``connect()``
the driver uploads the drive's TPDO configuration (0x1800../0x1A00..), subscribes to the
event-driven ones (transmission type 254/255) that carry 0x6041 statusword, 0x6064
position and 0x606C velocity, and starts the node (NMT OPERATIONAL). A value is taken from
the last TPDO when it is younger than ``pdo_max_age``; otherwise (not mapped, drive silent,
``use_pdos: false``) it is read by SDO. Handshakes wait for a TPDO received *after* the
controlword write. EMCY frames (0x80+id, CiA 301 7.2.7) are kept (:attr:`last_emcy`) and
named in the fault errors; a boot-up frame (the drive was reset or power-cycled and lost
its configuration) makes the next call raise :class:`DeviceDisconnected`, so the caller
reconnects (which configures it again).

Enable: fault reset (rising edge of controlword bit 7) if needed, then 0x06 -> 0x07 -> 0x0F
until the statusword reads 0x27 under mask 0x6F (the state tables of
:class:`canopen.profiles.p402.State402`). A set-point: write 0x607A, set controlword bit 4
(new set-point) and bit 5 (change immediately), wait for statusword bit 12 (set-point
acknowledge), clear bit 4; statusword bit 10 is target reached. ``stop()`` sets halt (bit 8).

Why not :class:`canopen.BaseNode402` (it is checked against the simulator back to back
instead): its ``op_mode`` setter logs and swallows SDO errors and time-outs, it writes the
controlword by RPDO (unconfirmed), and ``reset_from_fault`` waits on a known FIXME. The same
state tables are used here with typed errors instead.

A lost node is told apart from a slow one by its heartbeat (0x700+id): the driver sets the
producer time (``heartbeat_period``) and a request that times out while heartbeats are stale
raises :class:`DeviceDisconnected`, otherwise :class:`DriverTimeout`.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

from hw_drivers.axes.base import AxisBase, AxisConfig, _int_range, _positive, build_config
from hw_drivers.errors import (
    CommandRejected,
    ConfigError,
    DeviceDisconnected,
    DeviceFault,
    DriverTimeout,
)

_LOG = logging.getLogger(__name__)

__all__ = ["Canopen402Axis", "Canopen402Config", "make_object_dictionary", "state_name"]

# Controlword bits
CW_NEW_SET_POINT = 0x0010
CW_CHANGE_IMMEDIATELY = 0x0020
CW_FAULT_RESET = 0x0080
CW_HALT = 0x0100
CW_ENABLE_OPERATION = 0x000F
CW_SHUTDOWN = 0x0006  # -> READY TO SWITCH ON (power stage off)
# Statusword bits
SW_FAULT = 0x0008
SW_TARGET_REACHED = 0x0400
SW_INTERNAL_LIMIT = 0x0800
SW_SET_POINT_ACK = 0x1000
PROFILE_POSITION = 1
DEVICE_PROFILE_402 = 402


def state_name(statusword: int) -> str:
    """CiA 402 state from a statusword (``State402.SW_MASK``), ``'UNKNOWN'`` if none fits."""
    from canopen.profiles.p402 import State402  # noqa: PLC0415

    for state, (mask, value) in State402.SW_MASK.items():
        if statusword & mask == value:
            return state
    return "UNKNOWN"


# Default PDO set of the drive (CiA 301 pre-defined connection set COB-IDs): mapping entries
# are index << 16 | subindex << 8 | bit length.
TPDO_DEFAULTS = (  # (COB-ID base, event timer ms, mapped objects)
    (0x180, 10, (0x60410010, 0x60610008)),  # statusword, mode of operation display
    (0x280, 10, (0x60640020, 0x606C0020)),  # position actual, velocity actual
)
RPDO_DEFAULTS = (
    (0x200, (0x60400010, 0x607A0020)),  # controlword, target position
    (0x300, (0x60600008,)),  # modes of operation
)
QUICK_STOP_TO_SWITCH_ON_DISABLED = 2  # 0x605A: quick-stop ramp, then SWITCH ON DISABLED


def make_object_dictionary(node_id: int = 1) -> Any:
    """The objects of a CiA 402 profile-position drive this project uses.

    Shared by the driver (data types for SDO access, PDO records) and the simulator (its
    ``LocalNode``). Communication objects follow CiA 301 (0x1000 device type, 0x1001 error
    register, 0x1017 heartbeat, 0x1018 identity, 0x1400/0x1600 RPDO and 0x1800/0x1A00 TPDO
    communication and mapping parameters with the pre-defined COB-IDs of ``node_id``),
    drive objects CiA 402 (0x603F..0x6502).
    """
    from canopen import ObjectDictionary  # noqa: PLC0415
    from canopen.objectdictionary import (  # noqa: PLC0415
        INTEGER8,
        INTEGER16,
        INTEGER32,
        UNSIGNED8,
        UNSIGNED16,
        UNSIGNED32,
        ODArray,
        ODRecord,
        ODVariable,
    )

    od = ObjectDictionary()
    od.node_id = node_id

    def var(name: str, index: int, dtype: int, access: str, default: int,  # noqa: PLR0917
            subindex: int = 0) -> ODVariable:
        v = ODVariable(name, index, subindex)
        v.data_type, v.access_type, v.default = dtype, access, default
        return v

    def record(name: str, index: int, members: list[tuple[str, int, str, int]]) -> None:
        rec = ODRecord(name, index)
        rec.add_member(var("Highest sub-index supported", index, UNSIGNED8, "ro",
                           len(members), 0))
        for sub, (mname, dtype, access, default) in enumerate(members, start=1):
            rec.add_member(var(mname, index, dtype, access, default, sub))
        od.add_object(rec)

    def mapping(index: int, entries: tuple[int, ...]) -> None:
        arr = ODArray("PDO mapping parameter", index)
        arr.add_member(var("Number of mapped objects", index, UNSIGNED8, "rw", len(entries), 0))
        for sub in range(1, 9):
            default = entries[sub - 1] if sub <= len(entries) else 0
            arr.add_member(var(f"Mapped object {sub}", index, UNSIGNED32, "rw", default, sub))
        od.add_object(arr)

    for v in (
        var("Device type", 0x1000, UNSIGNED32, "ro", 0x00020192),
        var("Error register", 0x1001, UNSIGNED8, "ro", 0),
        var("Producer heartbeat time", 0x1017, UNSIGNED16, "rw", 0),
        var("Abort connection option code", 0x6007, INTEGER16, "rw", 1),
        var("Error code", 0x603F, UNSIGNED16, "ro", 0),
        var("Controlword", 0x6040, UNSIGNED16, "rw", 0),
        var("Statusword", 0x6041, UNSIGNED16, "ro", 0),
        var("Quick stop option code", 0x605A, INTEGER16, "rw",
            QUICK_STOP_TO_SWITCH_ON_DISABLED),
        var("Modes of operation", 0x6060, INTEGER8, "rw", 0),
        var("Modes of operation display", 0x6061, INTEGER8, "ro", 0),
        var("Position actual value", 0x6064, INTEGER32, "ro", 0),
        var("Velocity actual value", 0x606C, INTEGER32, "ro", 0),
        var("Target position", 0x607A, INTEGER32, "rw", 0),
        var("Profile velocity", 0x6081, UNSIGNED32, "rw", 0),
        var("Profile acceleration", 0x6083, UNSIGNED32, "rw", 0),
        var("Profile deceleration", 0x6084, UNSIGNED32, "rw", 0),
        var("Quick stop deceleration", 0x6085, UNSIGNED32, "rw", 0),
        var("Supported drive modes", 0x6502, UNSIGNED32, "ro", 0x1),
    ):
        od.add_object(v)
    record("Identity object", 0x1018, [
        ("Vendor-ID", UNSIGNED32, "ro", 0), ("Product code", UNSIGNED32, "ro", 0),
        ("Revision number", UNSIGNED32, "ro", 0), ("Serial number", UNSIGNED32, "ro", 0)])
    for n, (base, entries) in enumerate(RPDO_DEFAULTS):
        record("RPDO communication parameter", 0x1400 + n, [
            ("COB-ID used by RPDO", UNSIGNED32, "rw", base + node_id),
            ("Transmission type", UNSIGNED8, "rw", 255)])
        mapping(0x1600 + n, entries)
    for n, (base, timer, entries) in enumerate(TPDO_DEFAULTS):
        record("TPDO communication parameter", 0x1800 + n, [
            ("COB-ID used by TPDO", UNSIGNED32, "rw", base + node_id),
            ("Transmission type", UNSIGNED8, "rw", 255),
            ("Inhibit time", UNSIGNED16, "rw", 0),
            ("Reserved", UNSIGNED8, "rw", 0),
            ("Event timer", UNSIGNED16, "rw", timer)])
        mapping(0x1A00 + n, entries)
    limits = ODRecord("Software position limit", 0x607D)
    limits.add_member(var("Number of entries", 0x607D, UNSIGNED8, "ro", 2, 0))
    limits.add_member(var("Min position limit", 0x607D, INTEGER32, "rw", -(2**31), 1))
    limits.add_member(var("Max position limit", 0x607D, INTEGER32, "rw", 2**31 - 1, 2))
    od.add_object(limits)
    return od


@dataclass(frozen=True, kw_only=True)
class Canopen402Config(AxisConfig):
    """CiA 402 axis on a CAN bus.

    ``interface``/``channel``/``bitrate`` go to :func:`can.Bus` (``socketcan``/``can0`` on the
    rig, ``virtual``/<name> for the simulator); ``node_id`` 1..127; ``heartbeat_period`` s
    (0 disables heartbeat supervision); ``use_pdos`` reads state and position from the
    drive's TPDOs (``pdo_max_age`` s: older values are read by SDO instead); ``tpdo_period``
    s, when > 0, sets those TPDOs' event timer (0x1800+n sub 5) at connect, so the drive
    sends state at the rate the driver reads it (0: keep the drive's own timer). A
    statusword change is still sent at once.
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500_000
    node_id: int = 1
    heartbeat_period: float = 0.1
    use_pdos: bool = True
    pdo_max_age: float = 0.05
    tpdo_period: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _int_range(self, "node_id", 1, 127)
        _int_range(self, "bitrate", 10_000, 1_000_000)
        for name in ("interface", "channel"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                msg = f"{name} must be a non-empty string, got {getattr(self, name)!r}"
                raise ConfigError(msg)
        if self.heartbeat_period != 0:
            _positive(self, "heartbeat_period")
        if not isinstance(self.use_pdos, bool):
            msg = f"use_pdos must be a bool, got {self.use_pdos!r}"
            raise ConfigError(msg)
        _positive(self, "pdo_max_age")
        if self.tpdo_period != 0:
            _positive(self, "tpdo_period")
            if self.tpdo_period >= self.pdo_max_age:
                msg = (f"tpdo_period ({self.tpdo_period} s) must be shorter than pdo_max_age "
                       f"({self.pdo_max_age} s), or every read falls back to SDO")
                raise ConfigError(msg)


class Canopen402Axis(AxisBase):
    """A lead-screw axis behind a CiA 402 drive (profile position mode)."""

    config: Canopen402Config

    def __init__(self, **config: Any) -> None:
        super().__init__(build_config(Canopen402Config, config))
        self._network: Any = None
        self._node: Any = None
        self._last_heartbeat = 0.0
        self._heartbeat_seen = threading.Event()
        self._rebooted = False
        self._pdo_lock = threading.Condition()
        self._pdo_values: dict[int, tuple[int, float]] = {}  # index -> (value, monotonic)
        self._pdo_indices: set[int] = set()
        self.last_emcy: Any = None  # canopen.EmcyError of the last fault EMCY, None after reset
        self.sdo_reads = 0  # reads that fell back to SDO (diagnostics, tests)

    # -- SDO with typed errors ------------------------------------------------------------
    def _comm_error(self, exc: BaseException, what: str) -> Exception:
        cfg = self.config
        if cfg.heartbeat_period > 0:
            # Alive but not answering, or gone? Give the heartbeat 3 periods to decide.
            limit = 3 * cfg.heartbeat_period
            silent = time.monotonic() - self._last_heartbeat
            if silent < limit:
                self._heartbeat_seen.clear()
                self._heartbeat_seen.wait(limit - silent)
            silent = time.monotonic() - self._last_heartbeat
            if silent >= limit:
                return DeviceDisconnected(
                    f"{cfg.name}: node {cfg.node_id} silent for {silent:.2f} s ({what}): {exc}")
        return DriverTimeout(f"{cfg.name}: node {cfg.node_id} did not answer {what}: {exc}")

    def _sdo(self, index: int, subindex: int | None = None, value: int | None = None) -> int:
        import can  # noqa: PLC0415
        from canopen import SdoAbortedError, SdoCommunicationError  # noqa: PLC0415

        if self._node is None:
            msg = f"{self.config.name}: not connected"
            raise DeviceDisconnected(msg)
        what = f"0x{index:04X}" + (f":{subindex}" if subindex is not None else "")
        entry = self._node.sdo[index]
        if subindex is not None:
            entry = entry[subindex]
        try:
            if value is None:
                return int(entry.raw)
            entry.raw = value
            return value
        except SdoAbortedError as exc:
            msg = f"{self.config.name}: SDO abort on {what}: {exc}"
            raise CommandRejected(msg) from exc
        except SdoCommunicationError as exc:
            raise self._comm_error(exc, what) from exc
        except (can.CanError, RuntimeError, OSError) as exc:
            msg = f"{self.config.name}: CAN bus error on {what}: {exc}"
            raise DeviceDisconnected(msg) from exc

    # -- reads: TPDO cache, SDO fallback ---------------------------------------------------
    def _on_tpdo(self, pdo_map: Any) -> None:
        now = time.monotonic()
        with self._pdo_lock:
            for v in pdo_map:
                if v.index in self._pdo_indices:
                    self._pdo_values[v.index] = (int(v.raw), now)
            self._pdo_lock.notify_all()

    def _cached(self, index: int, *, after: float | None = None) -> int | None:
        """The TPDO value of ``index`` received after ``after`` (default: within
        ``pdo_max_age``), waiting up to ``pdo_max_age`` for it; None if there is none."""
        if index not in self._pdo_indices:
            return None
        max_age = self.config.pdo_max_age
        now = time.monotonic()
        since = now - max_age if after is None else after
        deadline = now + max_age
        with self._pdo_lock:
            while True:
                entry = self._pdo_values.get(index)
                if entry is not None and entry[1] > since:
                    return entry[0]
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._closing.is_set():
                    return None
                self._pdo_lock.wait(remaining)

    def _read(self, index: int, *, after: float | None = None) -> int:
        self._check_rebooted()
        value = self._cached(index, after=after)
        if value is None:
            self.sdo_reads += 1
            value = self._sdo(index)
        return value

    def _check_rebooted(self) -> None:
        if self._rebooted:
            msg = (f"{self.config.name}: node {self.config.node_id} sent a boot-up frame (reset "
                   "or power cycle): its configuration is lost, reconnect")
            raise DeviceDisconnected(msg)

    def statusword(self, *, after: float | None = None) -> int:
        return self._read(0x6041, after=after)

    def identity(self) -> dict[str, int]:
        """The CiA 301 identity object 0x1018 read from the drive by SDO (vendor ID, product
        code, revision number, serial number) and the error code 0x603F.

        Raises:
            DriverError: not connected, no answer, or the drive refused a read.
        """
        names = {1: "vendor_id", 2: "product_code", 3: "revision", 4: "serial_number"}
        with self._lock:
            out = {name: self._guard(lambda sub=sub: self._sdo(0x1018, sub))
                   for sub, name in names.items()}
            out["error_code"] = self._guard(lambda: self._sdo(0x603F))
        return out

    def _controlword(self, value: int) -> float:
        """Write the controlword; returns the instant before the write (for ``after=``)."""
        sent = time.monotonic()
        self._sdo(0x6040, value=value)
        return sent

    def _wait_status(self, predicate: Any, what: str, timeout: float, *,
                     after: float | None = None) -> int:
        deadline = time.monotonic() + timeout
        while True:
            sw = self.statusword(after=after)
            if predicate(sw):
                return sw
            after = None
            if time.monotonic() > deadline:
                msg = (f"{self.config.name}: {what} not seen within {timeout:.3g} s "
                       f"(statusword 0x{sw:04X}, {state_name(sw)})")
                raise DriverTimeout(msg)
            if self._closing.wait(self.config.poll_period / 5):
                msg = f"{self.config.name}: closed"
                raise DeviceDisconnected(msg)

    def _on_emcy(self, entry: Any) -> None:
        self.last_emcy = None if entry.code & 0xFF00 == 0 else entry

    def _emcy_text(self) -> str:
        e = self.last_emcy
        return "" if e is None else f"; EMCY 0x{e.code:04X} {e.get_desc()} (register " \
                                    f"0x{e.register:02X})"

    def _on_heartbeat(self, state: int) -> None:
        self._last_heartbeat = time.monotonic()
        if state == 0 and self._connected:
            self._rebooted = True  # boot-up frame
        self._heartbeat_seen.set()

    # -- AxisBase hooks -------------------------------------------------------------------
    def _open(self) -> None:
        import can  # noqa: PLC0415
        import canopen  # noqa: PLC0415

        cfg = self.config
        network = canopen.Network()
        network.NOTIFIER_CYCLE = 0.05  # bus.recv timeout; bounds how long close() takes
        try:
            network.connect(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate)
        except (can.CanError, OSError, ValueError) as exc:
            msg = f"{cfg.name}: cannot open CAN {cfg.interface}:{cfg.channel}: {exc}"
            raise DeviceDisconnected(msg) from exc
        self._network = network
        node = canopen.RemoteNode(cfg.node_id, make_object_dictionary(cfg.node_id))
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = cfg.timeout
        node.sdo.MAX_RETRIES = 1
        node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self._node = node
        self._last_heartbeat = time.monotonic()
        device_type = self._sdo(0x1000)
        if device_type & 0xFFFF != DEVICE_PROFILE_402:
            msg = f"{cfg.name}: node {cfg.node_id} is not a CiA 402 drive (0x1000 = " \
                  f"0x{device_type:08X}); check node_id"
            raise ConfigError(msg)
        self._sdo(0x1017, value=round(cfg.heartbeat_period * 1000))
        node.emcy.add_callback(self._on_emcy)
        self._rebooted = False
        self._pdo_values.clear()
        self._pdo_indices = set()
        if cfg.use_pdos:
            self._setup_tpdos()
        node.nmt.state = "OPERATIONAL"  # PDOs run only in OPERATIONAL

    def _setup_tpdos(self) -> None:
        """Subscribe to the drive's event-driven TPDOs that carry what the driver reads."""
        wanted = {0x6041, 0x6064, 0x606C}
        for pdo_map in self._node.tpdo.map.values():
            try:
                pdo_map.read()  # by SDO: the drive's own configuration
            except Exception as exc:  # noqa: BLE001 - an unreadable PDO is just not used
                if isinstance(exc, (DeviceDisconnected, DriverTimeout)):
                    raise
                continue
            mapped = {v.index for v in pdo_map} & wanted
            if not (pdo_map.enabled and mapped and (pdo_map.trans_type or 0) >= 254):
                continue
            if self.config.tpdo_period > 0:  # (applied when the node enters OPERATIONAL)
                ms = max(1, round(self.config.tpdo_period * 1000))
                self._sdo(pdo_map.com_record.od.index, 5, value=ms)
                pdo_map.event_timer = ms
            pdo_map.add_callback(self._on_tpdo)
            self._pdo_indices |= mapped

    def _close(self) -> None:
        if self._node is not None:
            # leave the power stage off (CiA 402 "shutdown": READY TO SWITCH ON), as a
            # ros2_canopen or vendor tool does on exit: a drive left OPERATION ENABLED keeps
            # holding (and would follow a stray setpoint) with nobody watching. Best effort:
            # a dead bus is already as safe as it gets.
            with contextlib.suppress(Exception):
                self._power_off()
        network, self._network, self._node = self._network, None, None
        if network is not None:
            with contextlib.suppress(Exception):  # a dead bus may fail to shut down
                network.disconnect()

    def _power_off(self) -> None:
        """Controlword "shutdown", then read the statusword (SDO: the PDO cache is already
        closed) until the drive left OPERATION ENABLED, at most ``timeout``; a drive that
        does not is logged (the close goes on: nothing else can be done from here)."""
        cfg = self.config
        self._controlword(CW_SHUTDOWN)
        deadline = time.monotonic() + cfg.timeout
        state = state_name(self._sdo(0x6041))
        while state == "OPERATION ENABLED" and time.monotonic() < deadline:
            time.sleep(cfg.poll_period / 5)  # the close's own wait is already released
            state = state_name(self._sdo(0x6041))
        if state == "OPERATION ENABLED":
            _LOG.warning("%s: still OPERATION ENABLED %.3g s after the shutdown command",
                         cfg.name, cfg.timeout)

    def _enable(self) -> None:
        cfg = self.config
        from canopen.profiles.p402 import State402  # noqa: PLC0415

        self._sdo(0x6060, value=PROFILE_POSITION)
        self._wait_status(lambda _sw: self._sdo(0x6061) == PROFILE_POSITION,
                          "mode of operation = profile position", cfg.timeout)
        scale = abs(cfg.counts_per_m)
        self._sdo(0x6081, value=max(1, round(cfg.max_velocity * scale)))
        self._sdo(0x6083, value=max(1, round(cfg.acceleration * scale)))
        self._sdo(0x6084, value=max(1, round(cfg.acceleration * scale)))
        lo, hi = sorted((cfg.to_counts(cfg.min_position), cfg.to_counts(cfg.max_position)))
        self._sdo(0x607D, 1, lo)
        self._sdo(0x607D, 2, hi)
        deadline = time.monotonic() + 4 * cfg.timeout
        while True:
            sw = self.statusword()
            state = state_name(sw)
            if state == "OPERATION ENABLED":
                return
            if time.monotonic() > deadline:
                msg = f"{cfg.name}: drive stuck in {state} (statusword 0x{sw:04X})"
                raise DriverTimeout(msg)
            if state == "FAULT":
                self._controlword(0x0000)  # make the reset bit's rising edge certain
            nxt = State402.next_state_indirect(state)
            command = State402.TRANSITIONTABLE.get((state, nxt))
            if command is not None:
                sent = self._controlword(command)
                self._wait_status(lambda s, n=nxt: state_name(s) == n or s & SW_FAULT,
                                  f"state {nxt}", cfg.timeout, after=sent)

    def _require_enabled(self) -> None:
        sw = self.statusword()
        if sw & SW_FAULT:
            code = self._sdo(0x603F)
            msg = (f"{self.config.name}: drive in FAULT (error code 0x{code:04X}"
                   f"{self._emcy_text()}); call enable()")
            raise DeviceFault(msg)
        if state_name(sw) != "OPERATION ENABLED":
            msg = f"{self.config.name}: drive not enabled ({state_name(sw)}); call enable()"
            raise DeviceFault(msg)

    def _send_target(self, counts: int) -> None:
        self._require_enabled()
        self._sdo(0x607A, value=counts)
        sent = self._controlword(CW_ENABLE_OPERATION | CW_NEW_SET_POINT | CW_CHANGE_IMMEDIATELY)
        try:
            self._wait_status(lambda sw: sw & (SW_SET_POINT_ACK | SW_FAULT),
                              "set-point acknowledge", self.config.timeout, after=sent)
        finally:
            self._controlword(CW_ENABLE_OPERATION)
        if self.statusword() & SW_FAULT:
            msg = f"{self.config.name}: drive faulted on new set-point{self._emcy_text()}"
            raise DeviceFault(msg)

    def _disable(self) -> None:
        self._power_off()  # CiA 402 "shutdown": READY TO SWITCH ON, power stage off

    def _stop(self) -> None:
        if state_name(self.statusword()) == "OPERATION ENABLED":
            self._controlword(CW_ENABLE_OPERATION | CW_HALT)

    def _read_counts(self) -> tuple[float, float, bool, bool]:
        sw = self.statusword()
        pos = self._read(0x6064)
        vel = self._read(0x606C)
        moving = vel != 0 or (state_name(sw) == "OPERATION ENABLED"
                              and not sw & SW_TARGET_REACHED)
        return float(pos), float(vel), moving, bool(sw & SW_FAULT)

    def _target_reached(self) -> bool:
        sw = self.statusword()
        return bool(sw & SW_TARGET_REACHED) and state_name(sw) == "OPERATION ENABLED"
