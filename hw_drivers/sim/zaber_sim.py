"""Simulated Zaber stage speaking the ASCII protocol on a pty.

Understands the commands the driver sends (``get pos``/``maxspeed``/``accel``, ``set maxspeed``
/``accel``, ``move abs``/``rel``, ``stop``, ``home``, ``warnings [clear]``, empty = status).
Out-of-travel moves are rejected (``RJ ... BADDATA``), unknown commands ``BADCOMMAND``.
``inject_fault("FS")`` stalls the stage (stops, flag until cleared or the next move);
``inject_fault("FF")`` is a critical error that rejects moves. With ``alerts=True`` an
``!`` line is sent when a move finishes (``comm.alert 1``).
"""

from __future__ import annotations

import threading

from hw_drivers.axes.motion import TrapezoidAxisModel
from hw_drivers.axes.zaber import ACCEL_FACTOR, SPEED_FACTOR, lrc
from hw_drivers.sim.pty_link import SerialDeviceSim

__all__ = ["ZaberSimulator"]


class ZaberSimulator(SerialDeviceSim):
    """One Zaber device with one axis. Positions in microsteps."""

    def __init__(
        self,
        *,
        device: int = 1,
        axis: int = 1,
        max_speed: float = 20000.0,
        acceleration: float = 200000.0,
        min_count: float = 0.0,
        max_count: float = 2_000_000.0,
        homed: bool = True,
        alerts: bool = False,
        checksums: bool = False,
    ) -> None:
        super().__init__(name="ttyZaber")
        self.device = device
        self.axis = axis
        self.min_count, self.max_count = min_count, max_count
        self.motor = TrapezoidAxisModel(max_velocity=max_speed, acceleration=acceleration,
                                        position=min(max(0.0, min_count), max_count),
                                        min_position=min_count,
                                        max_position=max_count)
        self.homed = homed
        self.alerts = alerts
        self.checksums = checksums
        self.fault_flag: str | None = None
        self.notice: str | None = None
        self.commands: list[str] = []
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._was_moving = False

    # -- fault injection ------------------------------------------------------------------
    def inject_fault(self, flag: str = "FS") -> None:
        self.fault_flag = flag
        self.motor.stop(self.motor.acceleration * 10)

    # -- protocol -------------------------------------------------------------------------
    def _warning(self) -> str:
        if self.fault_flag:
            return self.fault_flag
        if not self.homed:
            return "WR"
        return self.notice or "--"

    def _line(self, kind: str, body: str) -> bytes:
        if self.checksums:
            body = f"{body}:{lrc(body.encode('ascii')):02X}"
        return f"{kind}{body}\r\n".encode("ascii")

    def _reply(self, mid: str | None, ok: bool, data: str, *, busy: bool | None = None) -> bytes:
        if busy is None:
            busy = self.motor.moving
        status = "BUSY" if busy else "IDLE"
        mid_s = f" {mid}" if mid is not None else ""
        body = f"{self.device:02d} {self.axis}{mid_s} {'OK' if ok else 'RJ'} {status} " \
               f"{self._warning()} {data}"
        return self._line("@", body)

    def handle(self, data: bytes) -> bytes:
        out = bytearray()
        with self._lock:
            self._buf += data
            while b"\n" in self._buf:
                raw, _, rest = bytes(self._buf).partition(b"\n")
                self._buf = bytearray(rest)
                out += self._command(raw.decode("ascii", "replace").strip())
        return bytes(out)

    def _command(self, line: str) -> bytes:  # noqa: PLR0911, PLR0912
        if not line.startswith("/"):
            return b""
        tokens = line[1:].split()
        dev = int(tokens[0]) if tokens and tokens[0].isdigit() else 0
        if dev not in (0, self.device):
            return b""
        tokens = tokens[1:]
        if tokens and tokens[0].isdigit() and len(tokens[0]) == 1:
            if int(tokens[0]) not in (0, self.axis):
                return b""
            tokens = tokens[1:]
        mid = None
        if tokens and tokens[0].isdigit():
            mid, tokens = tokens[0], tokens[1:]
        self.commands.append(" ".join(tokens))
        m = self.motor
        cmd = tokens[:2]
        arg = tokens[2] if len(tokens) > 2 else None
        try:
            value = int(arg) if arg is not None else None
        except ValueError:
            return self._reply(mid, ok=False, data="BADDATA")
        if not tokens:
            return self._reply(mid, ok=True, data="0")
        if cmd == ["get", "pos"]:
            # one instant for both fields: a position read mid-approach must not be paired
            # with the IDLE of a later instant (the driver would see a motion end short)
            pos, busy = m.snapshot()
            return self._reply(mid, ok=True, data=str(round(pos)), busy=busy)
        if cmd == ["get", "maxspeed"]:
            return self._reply(mid, ok=True, data=str(round(m.max_velocity * SPEED_FACTOR)))
        if cmd == ["get", "accel"]:
            return self._reply(mid, ok=True, data=str(round(m.acceleration * ACCEL_FACTOR)))
        if cmd in (["set", "maxspeed"], ["set", "accel"]):
            if value is None or value <= 0:
                return self._reply(mid, ok=False, data="BADDATA")
            if cmd[1] == "maxspeed":
                m.max_velocity = value / SPEED_FACTOR
            else:
                m.acceleration = value / ACCEL_FACTOR
            return self._reply(mid, ok=True, data="0")
        if cmd in (["move", "abs"], ["move", "rel"]):
            if value is None:
                return self._reply(mid, ok=False, data="BADDATA")
            if self.fault_flag == "FF":
                return self._reply(mid, ok=False, data="SYSTEMERROR")
            target = value if cmd[1] == "abs" else round(m.target) + value
            if not self.min_count <= target <= self.max_count:
                return self._reply(mid, ok=False, data="BADDATA")
            self.fault_flag = None
            self.notice = "NI" if m.moving else None
            m.set_target(target)
            return self._reply(mid, ok=True, data="0")
        if tokens == ["stop"]:
            self.notice = "NI" if m.moving else None
            m.stop()
            return self._reply(mid, ok=True, data="0")
        if tokens == ["home"]:
            self.homed = True
            m.set_position(0.0)  # homing is instant here: the home sensor defines 0
            return self._reply(mid, ok=True, data="0")
        if tokens[:1] == ["warnings"]:
            flags = [f for f in (self.fault_flag, None if self.homed else "WR", self.notice) if f]
            reply = self._reply(mid, ok=True, data=" ".join([f"{len(flags):02d}", *flags]))
            if tokens[1:] == ["clear"]:
                if self.fault_flag != "FF":
                    self.fault_flag = None
                self.notice = None
            return reply
        return self._reply(mid, ok=False, data="BADCOMMAND")

    def _run(self) -> None:  # add alert lines to the base loop
        import time  # noqa: PLC0415

        while not self._stop.is_set():
            if self.link.plugged:
                data = self.link.read(self.POLL)
                if data and self.responsive:
                    reply = self.handle(data)
                    if reply:
                        self.link.write(reply)
                moving = self.motor.moving
                if self.alerts and self._was_moving and not moving and self.responsive:
                    status = f"{self.device:02d} {self.axis} IDLE {self._warning()}"
                    self.link.write(self._line("!", status))
                self._was_moving = moving
            else:
                time.sleep(self.POLL)

    def on_link_lost(self) -> None:
        self.motor.stop()

    @property
    def position_counts(self) -> float:
        return self.motor.position

    @property
    def moving(self) -> bool:
        return self.motor.moving


def start_for_config(config: dict, options: dict) -> object:
    """Registry hook: a running Zaber simulator matching a :class:`ZaberAxis` config."""
    from hw_drivers.axes.base import build_config  # noqa: PLC0415
    from hw_drivers.axes.zaber import ZaberConfig  # noqa: PLC0415
    from hw_drivers.registry import SimulatorHandle  # noqa: PLC0415

    cfg = build_config(ZaberConfig, {"port": "sim", **config})
    lo, hi = sorted((cfg.to_counts(cfg.min_position), cfg.to_counts(cfg.max_position)))
    margin = (hi - lo) // 10
    options = {"device": cfg.device, "axis": cfg.axis, "min_count": min(0, lo - margin),
               "max_count": hi + margin, **options}
    sim = ZaberSimulator(**options).start()
    return SimulatorHandle(sim, {**config, "port": sim.port}, sim.close)
