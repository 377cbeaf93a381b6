"""Optional GDX-FOR backend over Vernier's own ``godirect`` package (backend ``godirect``).

``godirect`` is GPL-3.0; this project is Apache-2.0, so it is never a dependency: it is
imported only in :meth:`GodirectForceSensor.connect`, and only if the user installed it
(``pip install godirect``). The default backend is :mod:`hw_drivers.godirect_hid`, which
speaks the protocol itself. This one is useful to cross-check that driver on a rig, or for
a sensor over Bluetooth (``use_ble=True``).

Limits of the vendor API (godirect-py 1.x): ``read`` returns only True/False, so a timeout
and an unplugged sensor look alike (both raise :class:`DriverTimeout` here); samples carry
the arrival time of the packet they came in.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import deque
from typing import Any

from hw_drivers.device_link import DeviceLink
from hw_drivers.errors import (
    CommandRejected,
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
)
from hw_drivers.interfaces import ForceSample

__all__ = ["GodirectForceSensor"]


def _import_godirect() -> Any:
    try:
        import godirect  # noqa: PLC0415  (optional GPL package, imported only when used)
    except ImportError as exc:
        msg = (
            "backend 'godirect' needs Vernier's GPL-3.0 'godirect' package, which tdct does "
            "not install (pip install godirect); the default backend 'hid' needs only hidapi"
        )
        raise ConfigError(msg) from exc
    return godirect


class GodirectForceSensor(DeviceLink):
    """GDX-FOR through the vendor library (implements ``ForceSensor``).

    Args:
        channel: sensor number (1 = force, N).
        sign: +1 or -1 so that tension reads positive.
        period: default sampling period, s.
        timeout: default read timeout, s.
        serial: pick the device whose serial number matches (None: the first one found).
        use_ble: also search over Bluetooth.
    """

    def __init__(
        self,
        *,
        channel: int = 1,
        sign: float = 1.0,
        period: float = 0.01,
        timeout: float = 1.0,
        serial: str | None = None,
        use_ble: bool = False,
        expected_unit: str | None = "N",
    ) -> None:
        if not isinstance(channel, int) or not 0 <= channel <= 31:
            msg = f"channel must be an int in 0..31, got {channel!r}"
            raise ConfigError(msg)
        if sign not in (1, -1, 1.0, -1.0):
            msg = f"sign must be +1 or -1, got {sign!r}"
            raise ConfigError(msg)
        for name, val in (("period", period), ("timeout", timeout)):
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                msg = f"{name} must be a positive number of seconds, got {val!r}"
                raise ConfigError(msg)
        self.channel, self.sign = channel, float(sign)
        self.period, self.timeout = float(period), float(timeout)
        self.serial, self.use_ble, self.expected_unit = serial, use_ble, expected_unit
        self._gd: Any = None
        self._dev: Any = None
        self._sensor: Any = None
        self._samples: deque[ForceSample] = deque(maxlen=10000)
        self._streaming = False
        self._offset = 0.0

    @property
    def offset(self) -> float:
        return self._offset

    def connect(self) -> None:
        """Find and open the device through ``godirect``.

        Raises:
            ConfigError: godirect not installed, or the channel's unit is wrong.
            DeviceDisconnected: no device found or it failed to open.
        """
        if self._dev is not None:
            return
        gd_mod = _import_godirect()
        self._gd = gd_mod.GoDirect(use_ble=self.use_ble, use_usb=True)
        devices = list(self._gd.list_devices() or [])
        for dev in devices:
            if not dev.open(auto_start=False):
                continue
            if self.serial is None or getattr(dev, "serial_number", None) == self.serial:
                self._dev = dev
                break
            dev.close()
        if self._dev is None:
            self._gd.quit()
            self._gd = None
            msg = f"no Go Direct device found (serial {self.serial}) among {len(devices)}"
            raise DeviceDisconnected(msg)
        self._dev.enable_sensors([self.channel])
        try:
            self._sensor = self._dev.get_sensor(self.channel)
        except (KeyError, IndexError) as exc:
            self.close()
            msg = f"device has no sensor {self.channel}"
            raise CommandRejected(msg) from exc
        unit = getattr(self._sensor, "sensor_units", None)
        if self.expected_unit is not None and unit != self.expected_unit:
            self.close()
            msg = f"channel {self.channel} measures in {unit!r}, expected {self.expected_unit!r}"
            raise ConfigError(msg)

    def close(self) -> None:
        """Stop, close the device and the library's backends. Safe to call twice."""
        dev, gd = self._dev, self._gd
        self._dev = self._gd = self._sensor = None
        self._streaming = False
        calls = [dev.stop, dev.close] if dev is not None else []
        if gd is not None:
            calls.append(gd.quit)
        for call in calls:
            # vendor code raises anything; close() must not
            with contextlib.suppress(Exception):
                call()

    def start(self, period: float | None = None) -> None:
        """Start streaming (``period`` in s).

        Raises:
            CommandRejected: the library reported failure.
        """
        self._require()
        p = self.period if period is None else float(period)
        self._sensor.clear()
        self._samples.clear()
        if not self._dev.start(period=round(p * 1000)):
            msg = f"godirect refused to start at {p} s"
            raise CommandRejected(msg)
        self.period, self._streaming = p, True

    def stop(self) -> None:
        if self._dev is not None and self._streaming:
            self._dev.stop()
        self._streaming = False

    def read(self, timeout: float | None = None) -> ForceSample:
        """Next force sample in N.

        Raises:
            DriverTimeout: nothing within ``timeout`` (or the device is gone).
        """
        self._require()
        if not self._streaming:
            msg = "read() called while not streaming; call start() first"
            raise DriverError(msg)
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        while not self._samples:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                msg = f"no force sample from godirect within {wait} s"
                raise DriverTimeout(msg)
            try:
                ok = self._dev.read(timeout=max(1, round(remaining * 1000)))
            except TypeError:  # older godirect: read() without a timeout argument
                ok = self._dev.read()
            now = time.monotonic()
            values = list(self._sensor.values)
            self._sensor.clear()
            n = len(values)
            for k, v in enumerate(values):
                if not math.isfinite(v):
                    continue
                stamp = now - (n - 1 - k) * self.period
                self._samples.append(ForceSample(self.sign * float(v) - self._offset, stamp))
            if not ok and not values:
                msg = "godirect read failed (timeout or device gone)"
                raise DriverTimeout(msg)
        return self._samples.popleft()

    def tare(self, samples: int = 20, timeout: float | None = None) -> float:
        """Software zero: average ``samples`` readings into the offset. Returns it (N)."""
        if samples < 1:
            msg = f"samples must be >= 1, got {samples}"
            raise ConfigError(msg)
        was = self._streaming
        if not was:
            self.start()
        try:
            raw = [self.read(timeout).force + self._offset for _ in range(samples)]
        finally:
            if not was:
                self.stop()
        self._offset = math.fsum(raw) / len(raw)
        return self._offset

    def _require(self) -> None:
        if self._dev is None:
            msg = "godirect device not connected"
            raise DeviceDisconnected(msg)
