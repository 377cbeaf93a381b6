"""Axes on CAN, CiA 402 profile position mode, through the ``canopen`` package.

Objects used: 0x6040 controlword, 0x6041 statusword, 0x6060/0x6061 mode of operation
(1 = profile position), 0x607A target position, 0x6064 position actual value, 0x606C
velocity actual value, 0x607D software position limits, 0x6081 profile velocity, 0x6083/
0x6084 profile acceleration/deceleration, 0x603F error code, 0x1017 heartbeat producer time,
0x1000 device type (low word 402). All access is by expedited SDO (0x600+id request,
0x580+id response).

Enable: fault reset (rising edge of controlword bit 7) if needed, then 0x06 -> 0x07 -> 0x0F
until the statusword reads 0x27 under mask 0x6F (the state tables of
:class:`canopen.profiles.p402.State402`). A set-point: write 0x607A, set controlword bit 4
(new set-point) and bit 5 (change immediately), wait for statusword bit 12 (set-point
acknowledge), clear bit 4; statusword bit 10 is target reached. ``stop()`` sets halt (bit 8).

Why not :class:`canopen.BaseNode402`: without the statusword mapped in a TPDO it logs a
warning on every statusword read, its ``op_mode`` setter logs and swallows SDO errors and
time-outs, and ``reset_from_fault`` waits on a known FIXME. The same state tables are used
here with typed errors instead.

A lost node is told apart from a slow one by its heartbeat (0x700+id): the driver sets the
producer time (``heartbeat_period``) and a request that times out while heartbeats are stale
raises :class:`DeviceDisconnected`, otherwise :class:`DriverTimeout`.
"""

from __future__ import annotations

import contextlib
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

__all__ = ["Canopen402Axis", "Canopen402Config", "make_object_dictionary", "state_name"]

# Controlword bits
CW_NEW_SET_POINT = 0x0010
CW_CHANGE_IMMEDIATELY = 0x0020
CW_FAULT_RESET = 0x0080
CW_HALT = 0x0100
CW_ENABLE_OPERATION = 0x000F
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


def make_object_dictionary() -> Any:
    """The objects of a CiA 402 profile-position drive this project uses.

    Shared by the driver (data types for SDO access) and the simulator (its ``LocalNode``).
    """
    from canopen import ObjectDictionary  # noqa: PLC0415
    from canopen.objectdictionary import (  # noqa: PLC0415
        INTEGER8,
        INTEGER32,
        UNSIGNED8,
        UNSIGNED16,
        UNSIGNED32,
        ODRecord,
        ODVariable,
    )

    od = ObjectDictionary()

    def var(name: str, index: int, dtype: int, access: str, default: int,  # noqa: PLR0917
            subindex: int = 0) -> ODVariable:
        v = ODVariable(name, index, subindex)
        v.data_type, v.access_type, v.default = dtype, access, default
        return v

    for v in (
        var("Device type", 0x1000, UNSIGNED32, "ro", 0x00020192),
        var("Producer heartbeat time", 0x1017, UNSIGNED16, "rw", 0),
        var("Error code", 0x603F, UNSIGNED16, "ro", 0),
        var("Controlword", 0x6040, UNSIGNED16, "rw", 0),
        var("Statusword", 0x6041, UNSIGNED16, "ro", 0),
        var("Modes of operation", 0x6060, INTEGER8, "rw", 0),
        var("Modes of operation display", 0x6061, INTEGER8, "ro", 0),
        var("Position actual value", 0x6064, INTEGER32, "ro", 0),
        var("Velocity actual value", 0x606C, INTEGER32, "ro", 0),
        var("Target position", 0x607A, INTEGER32, "rw", 0),
        var("Profile velocity", 0x6081, UNSIGNED32, "rw", 0),
        var("Profile acceleration", 0x6083, UNSIGNED32, "rw", 0),
        var("Profile deceleration", 0x6084, UNSIGNED32, "rw", 0),
        var("Supported drive modes", 0x6502, UNSIGNED32, "ro", 0x1),
    ):
        od.add_object(v)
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
    (0 disables heartbeat supervision).
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 500_000
    node_id: int = 1
    heartbeat_period: float = 0.1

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


class Canopen402Axis(AxisBase):
    """A lead-screw axis behind a CiA 402 drive (profile position mode)."""

    config: Canopen402Config

    def __init__(self, **config: Any) -> None:
        super().__init__(build_config(Canopen402Config, config))
        self._network: Any = None
        self._node: Any = None
        self._last_heartbeat = 0.0
        self._heartbeat_seen = threading.Event()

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

    def statusword(self) -> int:
        return self._sdo(0x6041)

    def _controlword(self, value: int) -> None:
        self._sdo(0x6040, value=value)

    def _wait_status(self, predicate: Any, what: str, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        while True:
            sw = self.statusword()
            if predicate(sw):
                return sw
            if time.monotonic() > deadline:
                msg = (f"{self.config.name}: {what} not seen within {timeout:.3g} s "
                       f"(statusword 0x{sw:04X}, {state_name(sw)})")
                raise DriverTimeout(msg)
            if self._closing.wait(self.config.poll_period / 5):
                msg = f"{self.config.name}: closed"
                raise DeviceDisconnected(msg)

    def _on_heartbeat(self, _state: int) -> None:
        self._last_heartbeat = time.monotonic()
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
        node = canopen.RemoteNode(cfg.node_id, make_object_dictionary())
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

    def _close(self) -> None:
        network, self._network, self._node = self._network, None, None
        if network is not None:
            with contextlib.suppress(Exception):  # a dead bus may fail to shut down
                network.disconnect()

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
                self._controlword(command)
                self._wait_status(lambda s, n=nxt: state_name(s) == n or s & SW_FAULT,
                                  f"state {nxt}", cfg.timeout)

    def _require_enabled(self) -> None:
        sw = self.statusword()
        if sw & SW_FAULT:
            code = self._sdo(0x603F)
            msg = f"{self.config.name}: drive in FAULT (error code 0x{code:04X}); call enable()"
            raise DeviceFault(msg)
        if state_name(sw) != "OPERATION ENABLED":
            msg = f"{self.config.name}: drive not enabled ({state_name(sw)}); call enable()"
            raise DeviceFault(msg)

    def _send_target(self, counts: int) -> None:
        self._require_enabled()
        self._sdo(0x607A, value=counts)
        self._controlword(CW_ENABLE_OPERATION | CW_NEW_SET_POINT | CW_CHANGE_IMMEDIATELY)
        try:
            self._wait_status(lambda sw: sw & (SW_SET_POINT_ACK | SW_FAULT),
                              "set-point acknowledge", self.config.timeout)
        finally:
            self._controlword(CW_ENABLE_OPERATION)
        if self.statusword() & SW_FAULT:
            msg = f"{self.config.name}: drive faulted on new set-point"
            raise DeviceFault(msg)

    def _stop(self) -> None:
        if state_name(self.statusword()) == "OPERATION ENABLED":
            self._controlword(CW_ENABLE_OPERATION | CW_HALT)

    def _read_counts(self) -> tuple[float, float, bool, bool]:
        sw = self.statusword()
        pos = self._sdo(0x6064)
        vel = self._sdo(0x606C)
        moving = vel != 0 or (state_name(sw) == "OPERATION ENABLED"
                              and not sw & SW_TARGET_REACHED)
        return float(pos), float(vel), moving, bool(sw & SW_FAULT)

    def _target_reached(self) -> bool:
        sw = self.statusword()
        return bool(sw & SW_TARGET_REACHED) and state_name(sw) == "OPERATION ENABLED"
