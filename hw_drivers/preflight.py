"""Preflight of the rig without ROS: is every configured device there, and who is it?

``tdct-rig check`` reads the node parameter file (ROS 2 params-file YAML), opens each device
of the tendon, insertion, force sensor and FBGS sections directly through ``hw_drivers``,
and makes one :class:`Row` per device: identity read from the device, its state, one live
reading, and for a device that is not OK the cause and the fix a lab needs. ``simulate``
runs the same checks against the wire-level simulators. Nothing moves unless ``move`` is
given (then each axis jogs a small bounded step and back).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import math
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hw_drivers import registry
from hw_drivers.errors import DriverError, DriverTimeout

__all__ = ["JOG", "Row", "axis_cause", "check", "fbgs_cause", "force_cause", "load_node_params",
           "rows_ok"]

JOG = 0.0005  # m, the --move step (and back)
FRAME_WAIT = 2.0  # s, an FBGS server that sends no frame in this long is "no frames"
SECTIONS = ("tendon_driver", "insertion_driver", "force_sensor", "fbgs")
GDX_VID, GDX_PID = 0x08F7, 0x0010


@dataclass
class Row:
    """One device: where it is configured, what it said, and the verdict."""

    role: str
    backend: str
    address: str
    identity: str = ""
    state: str = ""
    reading: str = ""
    ok: bool = False
    cause: str = ""  # cause and fix when not ok
    moved: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": "OK" if self.ok else "FAIL"}


def rows_ok(rows: list[Row]) -> bool:
    return bool(rows) and all(r.ok for r in rows)


def load_node_params(path: str | Path) -> dict[str, dict[str, Any]]:
    """``{node name: parameters}`` of a ROS 2 params file (``/tdct/fbgs:`` -> ``fbgs``).

    Raises:
        ValueError: unreadable file or not a params file (the message says which).
    """
    from tdct_model.params import read_yaml_file  # noqa: PLC0415 - the one reader

    data = read_yaml_file(path)
    if not isinstance(data, dict):
        msg = f"parameter file {path} holds no node sections"
        raise ValueError(msg)
    out: dict[str, dict[str, Any]] = {}
    for key, section in data.items():
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            out[str(key).strip("/").rsplit("/", 1)[-1]] = dict(section["ros__parameters"])
    return out


# -- configs, as the driver nodes build them ---------------------------------------------------

_AXIS_KEYS = ("screw_lead", "counts_per_rev", "gear_ratio", "invert", "min_position",
              "max_position", "max_velocity", "acceleration", "timeout")
_AXIS_DEFAULTS = {"screw_lead": 0.002, "counts_per_rev": 4000, "gear_ratio": 1.0,
                  "invert": False, "max_velocity": 0.005, "acceleration": 0.05, "timeout": 0.5}


def _axis_devices(node: str, p: Mapping[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(role, backend, driver config) per axis of a tendon or insertion driver section."""
    backend = str(p.get("backend", "canopen402"))
    common = {k: p.get(k, _AXIS_DEFAULTS.get(k)) for k in _AXIS_KEYS}
    common["min_position"] = float(p.get("min_position", 0.0))
    if node == "tendon_driver":
        n = int(p.get("tendon_count", 4))
        common["max_position"] = float(p.get("max_position", 0.02))
        roles = [f"tendon_{i + 1}" for i in range(n)]
        ids = list(p.get("node_ids", [1, 2, 3, 4]))
        ports = list(p.get("ports", [f"/dev/ttyACM{i}" for i in range(n)]))
        addresses = list(p.get("module_addresses", [1] * n))
    else:
        common["max_position"] = float(p.get("max_position", 0.16))
        roles = ["insertion"]
        ids, ports, addresses = [p.get("node_id", 5)], [p.get("port", "/dev/ttyUSB0")], [1]
    out = []
    for i, role in enumerate(roles):
        cfg = {**common, "name": role}
        if backend == "canopen402":
            cfg.update(interface=p.get("can_interface", "socketcan"),
                       channel=p.get("can_channel", "can0"),
                       node_id=ids[i] if i < len(ids) else i + 1,
                       heartbeat_period=p.get("heartbeat_period", 0.1))
            if "bitrate" in p:
                cfg["bitrate"] = p["bitrate"]
        elif backend == "tmcl":
            cfg.update(port=ports[i] if i < len(ports) else "", baudrate=p.get("baudrate", 9600),
                       module_address=addresses[i] if i < len(addresses) else 1)
        else:  # zaber
            cfg.update(port=ports[0], baudrate=p.get("baudrate", 115200),
                       device=p.get("device_number", 1), axis=p.get("axis_number", 1),
                       home_on_enable=p.get("home_on_enable", True))
        out.append((role, backend, cfg))
    return out


def _address(backend: str, cfg: Mapping[str, Any]) -> str:
    if backend == "canopen402":
        return f"{cfg['interface']}:{cfg['channel']} node {cfg['node_id']}"
    if backend == "tmcl":
        return f"{cfg['port']} address {cfg['module_address']}"
    if backend == "zaber":
        return f"{cfg['port']} device {cfg['device']} axis {cfg['axis']}"
    if backend in ("hid", "godirect"):
        return f"GDX-FOR serial {cfg.get('serial')}"
    return f"{cfg.get('host') or '(host unset)'}:{cfg.get('port')}"


# -- cause and fix ---------------------------------------------------------------------------


def _errno(exc: BaseException) -> int | None:
    """The errno of the first OSError in the exception's chain."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno is not None:
            return exc.errno
        exc = exc.__cause__ or exc.__context__
    return None


def axis_cause(config: Any, exc: BaseException) -> str:
    """Cause and fix of an axis connect failure, from the driver's config (object or dict);
    shared with the driver nodes' log lines."""
    cfg = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else dict(config)
    backend = ("canopen402" if "channel" in cfg else "tmcl" if "module_address" in cfg
               else "zaber")
    return _axis_cause(backend, cfg, exc)


def _axis_cause(backend: str, cfg: Mapping[str, Any], exc: BaseException) -> str:
    code = _errno(exc)
    if backend == "canopen402":
        ch, bitrate = cfg["channel"], cfg.get("bitrate", 500_000)
        up = f"sudo ip link set {ch} up type can bitrate {bitrate}"
        if code == errno.ENODEV:
            return f"{ch}: no such interface: plug the CAN adapter in, then {up}"
        if code == errno.ENETDOWN:
            return f"{ch}: interface is down: {up}"
        if code == errno.EAFNOSUPPORT:
            return (f"{ch}: this kernel has no SocketCAN (address family not supported): "
                    f"sudo modprobe can_raw (and the adapter's driver, e.g. gs_usb), then {up}")
        if isinstance(exc, DriverError) and "cannot open CAN" in str(exc):
            return f"{ch}: cannot open the CAN interface ({exc}): {up}"
        if isinstance(exc, DriverError) and ("silent" in str(exc) or "did not answer" in str(exc)):
            return (f"node {cfg['node_id']} does not answer on {ch}: check the drive's power, "
                    f"CAN wiring and termination, node ID {cfg['node_id']}, bitrate {bitrate}")
        return f"{exc}"
    port = cfg["port"]
    if code == errno.ENOENT:
        return f"{port}: no such port: plug the USB cable in; ls -l /dev/serial/by-id/"
    if code == errno.EACCES:
        return (f"{port}: permission denied: add the user to dialout (sudo usermod -aG dialout "
                "$USER, then log in again)")
    if code == errno.EBUSY:
        return f"{port}: busy: another program has it open (a running driver node? stop it)"
    if isinstance(exc, DriverTimeout):
        who = (f"module address {cfg['module_address']}" if backend == "tmcl"
               else f"device {cfg['device']}")
        return (f"{port}: no reply at {cfg['baudrate']} baud from {who}: check the power, the "
                "baud rate and the address")
    return f"{exc}"


# -- the checks, one per device class ---------------------------------------------------------


def _axis_identity(axis: Any, backend: str) -> tuple[str, str]:
    """(identity, state) read from the device."""
    if backend == "canopen402":
        from hw_drivers.axes.canopen402 import state_name  # noqa: PLC0415

        ident = axis.identity()
        state = state_name(axis.statusword())
        err = ident["error_code"]
        return (f"vendor 0x{ident['vendor_id']:08X} product 0x{ident['product_code']:08X} "
                f"revision 0x{ident['revision']:08X} serial {ident['serial_number']}",
                f"{state}, enabled {'yes' if state == 'OPERATION ENABLED' else 'no'}, "
                f"homed n/a, error code 0x{err:04X}")
    if backend == "tmcl":
        text = axis.firmware_version()  # e.g. 1140V148: module 1140, firmware 1.48
        product, _, fw = text.partition("V")
        fw = f"{fw[:1]}.{fw[1:]}" if fw.isdigit() else fw
        return f"Trinamic TMCM-{product} firmware {fw} (TMCL has no serial)", "homed n/a"
    device_id = axis.request("get deviceid").data
    version = axis.request("get version").data
    serial = axis.request("get system.serial").data
    flags = axis.request("get pos").warning
    homed = "no" if flags in ("WR", "WH") else "yes"
    return (f"Zaber device id {device_id} firmware {version} serial {serial}",
            f"homed {homed}, warning flag {flags}")


def _jog(axis: Any) -> tuple[bool, str]:
    """Enable, step JOG towards the middle of the soft limits and back; what happened."""
    cfg = axis.config
    axis.enable()
    p0 = axis.read_state().position
    step = JOG if p0 + JOG <= cfg.max_position else -JOG
    axis.move_to(p0 + step, wait=True, timeout=10.0)
    p1 = axis.read_state().position
    axis.move_to(p0, wait=True, timeout=10.0)
    p2 = axis.read_state().position
    tol = max(1e-4, 4.0 / abs(cfg.counts_per_m))
    ok = abs(p1 - p0 - step) <= tol and abs(p2 - p0) <= tol
    return ok, (f"jog {step * 1e3:+.2f} mm and back: reached {(p1 - p0) * 1e3:+.3f} mm, "
                f"back at {(p2 - p0) * 1e3:+.3f} mm")


def _probe(row: Row, kind: str, backend: str, cfg: dict[str, Any], simulate: bool, *,
           cause: Callable[[dict[str, Any], BaseException], str],
           look: Callable[[Any, dict[str, Any]], None],
           failed: Callable[[dict[str, Any], BaseException], str] | None = None,
           sim_address: bool = False) -> Row:
    """One device's check, the part every kind shares: start its simulator when
    ``simulate`` (``sim_address``: the row then shows the simulator's address), create the real
    driver on that config, connect (a failure: ``cause(cfg, exc)`` and done), ``look(device,
    cfg)`` fills the row; a later DriverError is ``failed(cfg, exc)`` (default ``cause``). The
    device is closed and the simulator stopped whatever happens."""
    sim = None
    device = None
    try:
        if simulate:
            sim = registry.start_simulator(kind, backend, **cfg)
            cfg = sim.config
            row.address = (_address(backend, cfg) if sim_address else row.address) \
                + " (simulated)"
        device = registry.create(kind, backend, **cfg)
        try:
            device.connect()
        except DriverError as exc:
            row.cause = cause(cfg, exc)
            return row
        look(device, cfg)
    except DriverError as exc:
        row.ok, row.cause = False, (failed or cause)(cfg, exc)
    finally:
        if device is not None:
            with contextlib.suppress(DriverError):
                device.close()
        if sim is not None:
            sim.close()
    return row


def _check_axis(role: str, backend: str, cfg: dict[str, Any], simulate: bool,
                move: bool) -> Row:
    row = Row(role, backend, _address(backend, cfg))

    def look(axis: Any, _cfg: dict[str, Any]) -> None:
        row.identity, row.state = _axis_identity(axis, backend)
        state = axis.read_state()
        row.reading = f"position {state.position * 1e3:.3f} mm"
        row.ok = not state.fault
        if state.fault:
            row.cause = "the drive reports a fault: read its error code, clear it (~/enable)"
        if move and row.ok:
            row.ok, row.moved = _jog(axis)
            if not row.ok:
                row.cause = "the jog did not reach its target: check the mechanics and limits"

    return _probe(row, "axis", backend, cfg, simulate, look=look,
                  cause=lambda c, exc: _axis_cause(backend, c, exc))


def _hid_serials() -> list[str] | None:
    """Serials of the Go Direct force sensors on USB; None when hidapi is missing."""
    try:
        import hid  # noqa: PLC0415
    except ImportError:
        return None
    return sorted(str(d.get("serial_number") or "?") for d in hid.enumerate(GDX_VID, GDX_PID))


def _check_force(role: str, backend: str, cfg: dict[str, Any], simulate: bool) -> Row:
    row = Row(role, backend, _address(backend, cfg))

    def look(sensor: Any, cfg: dict[str, Any]) -> None:
        info = getattr(sensor, "device_info", None)
        if info is not None:
            row.identity = (f"Vernier {info.name} order code {info.order_code} serial "
                            f"{info.serial_number} firmware {info.firmware}")
            row.state = f"battery {info.battery_percent} %"
        sensor.start(float(cfg.get("period", 0.01)))
        sample = sensor.read(timeout=2.0)
        row.reading = f"tension {sample.force:.3f} N"
        row.ok = math.isfinite(sample.force)

    return _probe(row, "force", backend, cfg, simulate, look=look,
                  cause=lambda c, exc: force_cause(c.get("serial"), exc),
                  failed=lambda _c, exc: f"{exc}")


def force_cause(serial: str | None, exc: BaseException) -> str:
    """Cause and fix of a GDX-FOR that did not open (looks at the sensors on USB)."""
    present = _hid_serials()
    if present is None:
        return f"{exc} (hidapi missing: pip install hidapi)"
    if serial not in present:
        found = ", ".join(present) if present else "none"
        return (f"GDX-FOR serial {serial} not found: {len(present)} Go Direct devices present: "
                f"{found}; plug it in, or set serials in /tdct/force_sensor (tendon order)")
    return (f"GDX-FOR serial {serial} is present but cannot be opened ({exc}): permission "
            "denied? install Vernier's udev rule for hidraw (docs/hardware.md)")


def fbgs_cause(host: str, port: int, exc: BaseException) -> str:
    """Cause and fix of an FBGS server connection that failed."""
    code = _errno(exc)
    where = f"{host}:{port}"
    if code == errno.ECONNREFUSED:
        return (f"{where}: refused: start FBGS Shape Sensing and its TCP output on port {port} "
                "on the interrogator PC")
    if code in (errno.EHOSTUNREACH, errno.ENETUNREACH):
        return f"{where}: no route to host: check the Ethernet cable and this PC's address"
    if isinstance(exc, DriverTimeout) or code == errno.ETIMEDOUT:
        return (f"{where}: no answer (no route?): check the cable, the interrogator's IP and its "
                "firewall")
    return f"{where}: {exc}"


def _check_fbgs(role: str, backend: str, cfg: dict[str, Any], simulate: bool) -> Row:
    row = Row(role, backend, _address(backend, cfg))
    if not simulate and not cfg.get("host"):
        row.cause = ("not configured: set host (the interrogator PC's address) and port in "
                     "/tdct/fbgs of the parameter file")
        return row

    def look(sensor: Any, cfg: dict[str, Any]) -> None:
        row.identity = "FBGS Shape Sensing server (the protocol carries no identity)"
        try:
            first = sensor.read_raw(FRAME_WAIT)
        except DriverTimeout:
            row.cause = (f"{cfg['host']}:{cfg['port']}: connected but no frames in "
                         f"{FRAME_WAIT:g} s: start the acquisition in Shape Sensing")
            return
        t0, frames = time.monotonic(), 0
        while time.monotonic() - t0 < 0.5:
            sensor.read_raw(FRAME_WAIT)
            frames += 1
        rate = frames / (time.monotonic() - t0)
        gratings = sorted({len(c.wavelengths) for c in first.channels})
        row.state = (f"{len(first.channels)} channels, {'/'.join(map(str, gratings))} gratings "
                     f"per channel, {len(first.sensors)} sensor(s)")
        row.reading = f"{rate:.0f} frames/s, sample {first.sample}"
        row.ok = frames > 0 and len(first.channels) > 0
        if not row.ok:
            row.cause = "frames carry no channels: check the fiber connection in Shape Sensing"

    return _probe(row, "shape", backend, cfg, simulate, look=look, sim_address=True,
                  cause=lambda c, exc: fbgs_cause(c.get("host", ""), c.get("port", 0), exc))


def _force_devices(p: Mapping[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    backend = str(p.get("backend", "hid"))
    n = int(p.get("tendon_count", 4))
    serials = list(p.get("serials", []))
    out = []
    for i in range(n):
        serial = serials[i] if i < len(serials) else None
        cfg = {"period": float(p.get("period", 0.01)), "sign": float(p.get("sign", 1.0)),
               "serial": serial or None}
        out.append((f"force_{i + 1}", backend, cfg))
    return out


def _fbgs_device(p: Mapping[str, Any]) -> tuple[str, str, dict[str, Any]]:
    cfg = {"host": str(p.get("host", "") or ""), "port": int(p.get("port", 5001)),
           "rotation_rpy": list(p.get("rotation_rpy", [0.0, 0.0, 0.0])),
           "translation": list(p.get("translation", [0.0, 0.0, 0.0])),
           "arc_offset": float(p.get("arc_offset", 0.0))}
    return "fbgs", str(p.get("backend", "fbgs_tcp")), cfg


def check(nodes: Mapping[str, Mapping[str, Any]], *, simulate: bool = False,
          move: bool = False) -> list[Row]:
    """One row per device configured in ``nodes`` (see :func:`load_node_params`), checked
    in parallel (a device that does not answer costs its timeout once, not once per row)."""
    jobs: list[tuple[str, str, Callable[[], Row]]] = []
    try:
        for section in ("tendon_driver", "insertion_driver"):
            if section in nodes:
                for role, backend, cfg in _axis_devices(section, nodes[section]):
                    jobs.append((role, backend, lambda r=role, b=backend, c=cfg:
                                 _check_axis(r, b, c, simulate, move)))
        if "force_sensor" in nodes:
            for role, backend, cfg in _force_devices(nodes["force_sensor"]):
                jobs.append((role, backend, lambda r=role, b=backend, c=cfg:
                             _check_force(r, b, c, simulate)))
        if "fbgs" in nodes:
            role, backend, cfg = _fbgs_device(nodes["fbgs"])
            jobs.append((role, backend, lambda r=role, b=backend, c=cfg:
                         _check_fbgs(r, b, c, simulate)))
    except (ValueError, TypeError, IndexError) as exc:
        return [Row("config", "?", "?", cause=f"bad parameter file: {exc}")]
    if not jobs:
        return [Row("config", "?", "?", cause="no device sections (" + ", ".join(SECTIONS)
                    + ") in the parameter file")]
    with ThreadPoolExecutor(max_workers=len(jobs)) as pool:
        futures = [(role, backend, pool.submit(job)) for role, backend, job in jobs]
        return [_row_of(role, backend, f) for role, backend, f in futures]


def _row_of(role: str, backend: str, future: Any) -> Row:
    try:
        return future.result()  # type: ignore[no-any-return]
    except (DriverError, ValueError, TypeError, KeyError, OSError) as exc:  # a bad value
        return Row(role, backend, "?", cause=f"bad configuration: {exc}")
