"""One exception tree for every device driver (modelled on ``can.exceptions``).

Callers catch :class:`DriverError` to handle any device failure; the subclasses say what
went wrong so a node can decide between retrying, reconnecting and stopping motion.
"""

from __future__ import annotations

__all__ = [
    "CommandRejected",
    "ConfigError",
    "DeviceDisconnected",
    "DeviceFault",
    "DriverError",
    "DriverTimeout",
    "LimitError",
    "ProtocolError",
]


class DriverError(Exception):
    """Base class of every error raised by :mod:`hw_drivers`."""


class ConfigError(DriverError, ValueError):
    """A driver was configured with a bad value (the message names the field)."""


class DeviceDisconnected(DriverError):
    """The transport went away (bus closed, pty hung up, socket reset, HID unplugged)."""


class DriverTimeout(DriverError, TimeoutError):
    """The device did not answer, or a motion did not finish, within the allowed time."""


class ProtocolError(DriverError):
    """A frame or reply from the device is malformed (bad checksum, length, field count)."""


class CommandRejected(DriverError):
    """The device understood the command but refused it (Zaber RJ, TMCL error status)."""


class DeviceFault(DriverError):
    """The device reports a fault state (CiA 402 fault bit, Zaber FF/FS flags)."""


class LimitError(DriverError, ValueError):
    """A command was refused before it was sent because it breaks a soft limit."""
