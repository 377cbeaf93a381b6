"""What every device driver shares for its link's lifecycle: ``with driver:`` connects and
closes it; a dropped link is reopened by :func:`hw_drivers.backoff.retry_with_backoff`.

The drivers (an axis, the FBGS client, both Go Direct drivers) implement ``connect()`` and
``close()`` for their own transport; this base gives them the context protocol once, as
python-can's ``BusABC`` does for its buses.
"""

from __future__ import annotations

from typing import TypeVar

__all__ = ["DeviceLink"]

_Link = TypeVar("_Link", bound="DeviceLink")


class DeviceLink:
    """A device connection: ``connect()`` opens it, ``close()`` (idempotent) closes it."""

    def connect(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self: _Link) -> _Link:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
