"""A pseudo-terminal that stands in for a USB-serial device, and a threaded serial device sim.

The driver under test opens :attr:`PtyLink.path` exactly as it opens ``/dev/serial/by-id/...``
on the rig: a stable symlink to the current pty slave. ``unplug()`` closes the master side
(the driver's next read or write fails like a pulled cable) and removes the link; ``replug()``
makes a new pty and points the same link at it, so a reconnect uses the same config.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import tempfile
import threading
import tty

__all__ = ["PtyLink", "SerialDeviceSim"]


class PtyLink:
    """The device end of a pty pair behind a stable symlink path."""

    def __init__(self, *, name: str = "ttySIM", link_dir: str | None = None) -> None:
        self._own_dir = link_dir is None
        self._dir = link_dir or tempfile.mkdtemp(prefix="tdct-pty-")
        self.path = os.path.join(self._dir, name)
        self._master: int | None = None
        self._slave: int | None = None  # held open so the pty survives driver reconnects
        self._lock = threading.Lock()

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> None:
        with self._lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            tmp = self.path + ".new"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.path)
            self._master, self._slave = master, slave

    def unplug(self) -> None:
        with self._lock:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            for fd in (self._master, self._slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = None

    def read(self, timeout: float) -> bytes:
        """Bytes the driver wrote, or ``b""`` after ``timeout`` or while unplugged."""
        with self._lock:
            fd = self._master
        if fd is None:
            return b""
        # the wait outside the lock: holding it through select() starved unplug() of it for
        # seconds (the loop re-took it at once), long enough for a move to end before the
        # cable was "pulled"
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
        except (OSError, ValueError):  # closed by unplug() meanwhile
            return b""
        if not ready:
            return b""
        with self._lock:
            if self._master != fd:  # unplugged (and perhaps plugged again) meanwhile
                return b""
            try:
                return os.read(fd, 4096)
            except (BlockingIOError, OSError):
                return b""

    def write(self, data: bytes) -> None:
        with self._lock:
            fd = self._master
            if fd is None:
                return
            view = memoryview(data)
            while view:
                try:
                    n = os.write(fd, view)
                except BlockingIOError:
                    select.select([], [fd], [], 0.05)
                    continue
                except OSError:
                    return
                view = view[n:]

    def close(self) -> None:
        self.unplug()
        if self._own_dir:
            shutil.rmtree(self._dir, ignore_errors=True)


class SerialDeviceSim:
    """Base of the serial simulators: a thread moving bytes between a pty and a handler.

    Subclasses implement :meth:`handle` (bytes in, reply bytes out) and may override
    :meth:`on_link_lost` (the device's reaction to a pulled cable; default: nothing).
    ``responsive = False`` makes the device swallow requests (a hung device).
    """

    POLL = 0.01

    def __init__(self, *, name: str = "ttySIM") -> None:
        self.link = PtyLink(name=name)
        self.responsive = True
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # a request is handled whole before or after a pulled cable, never across it (bytes
        # read just before the unplug are lost with the link, as on a real cable)
        self._handling = threading.Lock()

    @property
    def port(self) -> str:
        """Path the driver opens (stable across unplug/replug)."""
        return self.link.path

    def start(self) -> SerialDeviceSim:
        self.link.plug()
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"sim-{type(self).__name__}",
                                            daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.link.close()

    def __enter__(self) -> SerialDeviceSim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def unplug(self) -> None:
        """Pull the cable: the driver's port fails, the device reacts (on_link_lost)."""
        with self._handling:
            self.link.unplug()
            self.on_link_lost()

    def replug(self) -> None:
        self.link.plug()

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.link.plugged:
                self._stop.wait(self.POLL)
                continue
            data = self.link.read(self.POLL)
            if not data or not self.responsive:
                continue
            with self._handling:
                if not self.link.plugged:  # pulled since the read: the request never arrived
                    continue
                reply = self.handle(data)
            if reply:
                self.link.write(reply)

    def handle(self, data: bytes) -> bytes:
        raise NotImplementedError

    def on_link_lost(self) -> None:
        """Hook: what the device does when its host link disappears."""
