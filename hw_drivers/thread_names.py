"""OS-level names for Python threads, so per-thread CPU can be read from ``/proc``.

Why: Python 3.11 names threads only inside the interpreter; ``top -H``, ``py-spy`` and
``bench/bench_suite.py`` see every thread of a node as the executable. With the OS name
set, ``/proc/<pid>/task/<tid>/comm`` tells the driver's threads from the in-process
simulators' (named ``sim-*``), so the two are costed apart. Linux only; elsewhere a no-op.
"""

from __future__ import annotations

import contextlib
import threading

__all__ = ["install", "set_os_name"]

_installed = False


def set_os_name(thread: threading.Thread, name: str | None = None) -> None:
    """Write ``name`` (default: the thread's Python name; 15 bytes at most, the kernel's
    limit) as the OS name of a started ``thread``."""
    tid = thread.native_id
    if tid is None:
        return
    text = (name or thread.name).encode("ascii", "replace")[:15]
    with contextlib.suppress(OSError), open(f"/proc/self/task/{tid}/comm", "wb") as f:
        f.write(text)


def install() -> None:
    """From now on every started thread of this process carries its Python name in the OS
    too (``Thread.start`` returns once ``native_id`` is known). Idempotent."""
    global _installed  # noqa: PLW0603 - one switch per process
    if _installed:
        return
    _installed = True
    start = threading.Thread.start

    def start_and_name(self: threading.Thread) -> None:
        start(self)
        set_os_name(self)

    threading.Thread.start = start_and_name  # type: ignore[method-assign]
