"""Vernier Go Direct force sensor (GDX-FOR) over USB HID: the driver.

The project is Apache-2.0 and Vernier's ``godirect`` package is GPL-3.0, so the wire protocol
is implemented here (:mod:`hw_drivers.godirect_codec`, pure: packets, checksums, HID framing,
parsing) and this module only drives a device with it over ``hidapi`` (cython-hidapi,
``hid.device``); the vendor package is only an optional backend
(:mod:`hw_drivers.godirect_vendor`).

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
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from hw_drivers.backoff import check_backoff, retry_with_backoff
from hw_drivers.device_link import DeviceLink
from hw_drivers.errors import (
    CommandRejected,
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    ProtocolError,
)
from hw_drivers.godirect_codec import (
    CMD_DEVICE_INFO,
    CMD_DISCONNECT,
    CMD_INIT,
    CMD_SENSOR_INFO,
    CMD_SET_PERIOD,
    CMD_START,
    CMD_STATUS,
    CMD_STOP,
    GDX_PID,
    GDX_VID,
    REPORT_SIZE,
    SENSOR_INFO_STRUCT,
    DeviceInfo,
    PacketAssembler,
    Reply,
    SensorInfo,
    build_command,
    command_payload,
    packet_to_reports,
    parse_packet,
)
from hw_drivers.interfaces import ForceSample

__all__ = ["GdxForceSensor"]


# --------------------------------------------------------------------------- driver


def _default_factory() -> Any:
    try:
        import hid  # noqa: PLC0415  (optional dependency, imported when used)
    except ImportError as exc:  # pragma: no cover - depends on the machine
        msg = "backend 'hid' needs the hidapi package (pip install 'tdct[hw]')"
        raise ConfigError(msg) from exc
    return hid.device()


class GdxForceSensor(DeviceLink):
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
        self.vid, self.pid, self.serial, self.path = vid, pid, serial, path
        self.channel = channel
        self.sign = float(sign)
        self.period = float(period)
        self.timeout = float(timeout)
        self.command_timeout = float(command_timeout)
        self.verify_checksum = verify_checksum
        self.expected_unit = expected_unit
        self._factory = device_factory or _default_factory
        self._backoff = check_backoff(reconnect_backoff)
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
        with self._lock:
            self._drop_handle()
        self._closing.clear()

        def attempt() -> None:
            self.connect()
            if was_streaming:
                self.start(period)

        def drop() -> None:
            with self._lock:
                self._drop_handle()

        retry_with_backoff(attempt, self._backoff, attempts=attempts, closing=self._closing,
                           after_failure=drop)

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
            # Drain the reports already waiting, without waiting for more: non-blocking
            # reads (hidapi's non-blocking mode; a read with timeout_ms=0 otherwise blocks
            # forever). A 1 ms timed poll instead held every sample 1 ms and cost a wake.
            self._set_nonblocking(True)
            try:
                while True:
                    try:
                        if not self._pump(None):
                            break
                    except ProtocolError as exc:
                        garbled = garbled or exc
            finally:
                self._set_nonblocking(False)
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

    def _set_nonblocking(self, on: bool) -> None:
        """hidapi's non-blocking mode on or off (no handle: nothing to set)."""
        if self._dev is None:
            return
        try:
            self._dev.set_nonblocking(1 if on else 0)
        except (OSError, ValueError) as exc:
            self._drop_handle()
            msg = f"HID set_nonblocking failed (device unplugged?): {exc}"
            raise DeviceDisconnected(msg) from exc

    def _pump(self, deadline: float | None) -> bool:
        """Read one HID report before ``deadline`` (None: only one already waiting, the
        device in non-blocking mode); False if none came."""
        if deadline is None:
            timeout_ms = 0  # (non-blocking mode: returns at once)
        else:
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
