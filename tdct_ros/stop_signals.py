"""Ctrl-C and SIGTERM in the node executables: recorded, never raised.

A terminal's Ctrl-C signals the whole process group, ``ros2 launch`` may forward its own
SIGINT and escalates to SIGTERM: a node can get any number of them, at any point of its life
(importing, building the node, spinning, inside ``destroy_node``). Python's default turns a
SIGINT into a ``KeyboardInterrupt`` wherever the main thread happens to be, which tore nodes
down half-way (a traceback, exit code -2, a bag without its footer). Here a signal only
appends to ``received`` and, through the interpreter's wakeup fd, calls the ``on_stop``
callbacks from a thread of its own (``run_node`` registers its executor's ``wake``: the main
thread may be blocked in rcl_wait, where no Python signal handler runs). ``run_node``
(node_support.py) checks ``requested`` between its steps and destroys the node once, in
full, with the ROS context still valid, then exits 0.

rclpy's own handlers are not used: they shut the context down the moment the signal lands,
so every publish of a node still running (axis workers, timers) fails until its
``destroy_node`` gets to them, and they wake the executor *before* shutting the context
down, so a ``spin()`` that re-enters its wait in between sleeps on.

Light on purpose (no imports beyond the standard library): ``tdct_ros/__init__.py`` installs
it before a node executable imports rclpy, numpy or numba. A signal while those imports run
(nothing started yet, nothing to stop) ends the process at once: one line, exit 0
(``os._exit`` from the handler), instead of finishing seconds of imports first.

Before tdct_ros' first line: in the dev venv a ``.pth`` (``scripts/bootstrap``,
``BLOCK_PTH``) blocks SIGINT/SIGTERM while the interpreter reads its site-packages, for the
node executables only; a signal then stays pending (through ros-wheels-bootstrapper's
re-exec: the mask and pending signals survive ``execve``) until :meth:`StopRequest.install`
unblocks it into the handler. Only the interpreter's own first milliseconds, before it reads
its site-packages, keep the default (the process ends by the signal).
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path

__all__ = ["BLOCK_PTH", "PARENT_ENV", "STOP_SIGNALS", "BuildAbandoned", "StopRequest",
           "install", "install_for_node_executable", "stop", "stop_with_parent"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

# One line of a site-packages .pth (scripts/bootstrap writes it, ``{names}`` = the node
# executables): block the stop signals from the interpreter's site import on, so one landing
# before tdct_ros' handler is pending, not a KeyboardInterrupt in site.py ("Fatal Python
# error: init_import_site") or a SIGTERM death. install() unblocks them.
BLOCK_PTH = ("import signal, sys; sys.argv and sys.argv[0].rsplit('/', 1)[-1] in {names!r} "
             "and signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))\n")
# programs that are not nodes but start them: until their own handlers are set, a signal
# ends them at once too (tdct-bringup before it has started any node)
LAUNCHERS = ("tdct-bringup",)


def block_pth(nodes: list[str] | tuple[str, ...]) -> str:
    """The .pth line for these node executables (and LAUNCHERS)."""
    return BLOCK_PTH.format(names=tuple(sorted({*nodes, *LAUNCHERS})))


class BuildAbandoned(BaseException):  # noqa: N818 - not an error: the stop asked for
    """Raised in the main thread while a node is built, when a stop signal came and the
    build did not finish within its grace (:meth:`StopRequest.abandon_build_after`)."""


# Python code a C library calls back (llvmlite's object-cache hooks, run by ctypes while numba
# loads its kernel cache): an exception raised there cannot unwind the C caller. ctypes prints
# it ("Exception ignored on calling ctypes callback function ... Traceback") and the C code
# carries on, so a BuildAbandoned raised there is lost and the build goes on. The handler puts
# it off until the main thread is back in our own Python code.
_C_CALLBACK_PACKAGES = ("llvmlite",)
_RETRY_ABANDON = 0.05  # s between the grace timer's interrupts while the raise is put off


def _in_c_callback(frame: object) -> bool:
    """Whether a frame on the main thread's stack belongs to a _C_CALLBACK_PACKAGES module."""
    roots = tuple(os.path.dirname(m.__file__) + os.sep for name in _C_CALLBACK_PACKAGES
                  if (m := sys.modules.get(name)) is not None and getattr(m, "__file__", None))
    while roots and frame is not None:
        if frame.f_code.co_filename.startswith(roots):
            return True
        frame = frame.f_back
    return False


class StopRequest:
    """The stop signals this process received (set from the signal handler), in the order
    Python ran the handler: signals pending together run lowest number first.

    The handler takes no lock (it runs on the main thread between two bytecodes, possibly
    while that thread holds one): it appends to a list, which is atomic under the GIL."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self.installed = False
        self._callbacks: list[Callable[[], None]] = []
        self._lock = threading.Lock()
        self._wakeup: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        # while set (the node executable's imports, before run_node): a signal exits at once
        self._exit_while_importing: str | None = None
        self._building = False  # abandon_build_after(): the main thread is building a node
        self._abandon = False   # ... and is to raise BuildAbandoned at its next bytecode
        self._grace_timer: threading.Thread | None = None
        self.deferred = 0  # BuildAbandoned raises put off: the main thread was in a C callback

    @property
    def requested(self) -> bool:
        return bool(self.received)

    def describe(self) -> str:
        names = [signal.Signals(s).name for s in self.received]
        return names[0] if len(names) == 1 else f"{names[0]} (+{len(names) - 1} more)"

    def _handler(self, signum: int, frame: object) -> None:
        if self._abandon:  # (the grace timer's interrupt_main, not a signal of its own)
            if not self._building:
                self._abandon = False
            elif _in_c_callback(frame):
                self.deferred += 1  # stays set: the grace timer interrupts again soon
            else:
                self._abandon = False
                raise BuildAbandoned
            return
        self.received.append(signum)
        prog, self._exit_while_importing = self._exit_while_importing, None
        if prog is not None:
            # Nothing started yet (no device, no bag, no thread): no reason to finish seconds
            # of imports. Exit now, without the interpreter's finalization: half-imported
            # extension modules (llvmlite's) print "Exception ignored" tracebacks from their
            # __del__ when torn down.
            with contextlib.suppress(Exception):
                print(f"{prog}: stopped by {signal.Signals(signum).name} while importing; "
                      "exiting", file=sys.stderr, flush=True)
                sys.stdout.flush()
            os._exit(0)

    def exit_while_importing(self, prog: str) -> None:
        """Until :meth:`imports_done`: a stop signal ends the process at once (exit 0, one
        line ``<prog>: stopped by SIGINT while importing; exiting``)."""
        self._exit_while_importing = prog

    def imports_done(self) -> None:
        """From now on signals are only recorded (run_node stops the node itself)."""
        self._exit_while_importing = None

    def install(self) -> StopRequest:
        """Record SIGINT/SIGTERM from now on (main thread only; idempotent)."""
        if self.installed or threading.current_thread() is not threading.main_thread():
            return self
        r, w = os.pipe()
        os.set_blocking(w, False)  # the C-level handler writes one byte per signal
        self._wakeup = (r, w)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        for s in STOP_SIGNALS:
            signal.signal(s, self._handler)
        self.installed = True
        # blocked since the interpreter's site import (BLOCK_PTH)? A pending one runs the
        # handler now.
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        return self

    @contextlib.contextmanager
    def abandon_build_after(self, grace: float):
        """While the block runs (building a node on the main thread): if a stop signal comes
        and the block has not finished ``grace`` s later, raise :class:`BuildAbandoned` in
        it (at its next bytecode; a C call in progress, e.g. a compiled solve, ends first).
        A build that finishes within the grace is kept and then destroyed in full."""
        done = threading.Event()

        def expire() -> None:
            if done.wait(grace) or not self._building:
                return
            self._abandon = True
            # runs _handler on the main thread; again while it puts the raise off (it was in
            # a C library's callback) until the build is abandoned or finishes
            while self._abandon and self._building:
                _thread.interrupt_main(signal.SIGINT)
                if done.wait(_RETRY_ABANDON):
                    return

        def started() -> None:
            with self._lock:
                if self._grace_timer is None and not done.is_set():
                    self._grace_timer = threading.Thread(target=expire, daemon=True,
                                                         name="stop-grace")
                    self._grace_timer.start()

        self._grace_timer = None
        self._building = True
        self.on_stop(started)
        try:
            yield
        finally:
            self._building = False
            done.set()
            with self._lock:
                if started in self._callbacks:
                    self._callbacks.remove(started)
            self._abandon = False

    def on_stop(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` (from a helper thread) on every stop signal from now on, and
        once now if one has already arrived."""
        with self._lock:
            self._callbacks.append(callback)
            if self._thread is None and self._wakeup is not None:
                self._thread = threading.Thread(target=self._relay, name="stop-signals",
                                                daemon=True)
                self._thread.start()
        if self.requested:
            callback()

    def _relay(self) -> None:
        r = self._wakeup[0]
        while True:
            try:
                if not os.read(r, 64):
                    return
            except OSError:
                return
            with self._lock:
                callbacks = list(self._callbacks)
            for cb in callbacks:
                with contextlib.suppress(Exception):  # (an executor already shut down)
                    cb()

    def ignore_from_now(self) -> None:
        """After the node is gone: ignore further signals, so one landing while the
        interpreter finalizes (which restores the default handlers) cannot kill the exit."""
        with self._lock:
            self._callbacks.clear()
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                signal.signal(s, signal.SIG_IGN)


stop = StopRequest()


def install() -> StopRequest:
    return stop.install()


# tdct-bringup names itself here for the nodes it starts (its pid): a node whose parent dies
# without stopping it (SIGKILL, the OOM killer, a CI job's timeout) gets SIGTERM from the
# kernel and stops as on any SIGTERM (bag finalized, exit 0). Left running, such orphans held
# the domain and published into the next run on it (found: a killed bringup's nine nodes still
# running 7 minutes later, loading the machine and every benchmark after).
PARENT_ENV = "TDCT_STOP_WITH_PARENT"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def stop_with_parent() -> bool:
    """Ask the kernel for SIGTERM when the process named by PARENT_ENV ends; returns whether
    it was asked. Linux only (elsewhere, or unset, nothing changes)."""
    pid = os.environ.get(PARENT_ENV, "")
    if not pid.isdigit() or not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes  # noqa: PLC0415 - (only here, and light)

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != int(pid):  # it died before the request: the signal it would have sent
        os.kill(os.getpid(), signal.SIGTERM)
    return True


def install_for_node_executable() -> None:
    """Install when this process is one of the package's node executables.

    Their console scripts are named after the module whose ``main`` they run
    (``model_node`` -> ``tdct_ros/model_node.py``, setup.py); a launcher (tdct-bringup) gets
    the import-time exit only (its main sets its own handlers before it starts a node); any
    other program importing tdct_ros (pytest, a user's script) keeps its own signal
    handling."""
    prog = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else ""
    if prog in LAUNCHERS or prog and not prog.endswith(".py") and not prog.startswith("_") \
            and (Path(__file__).parent / f"{prog}.py").is_file():
        stop.exit_while_importing(prog)
        stop.install()
        if prog not in LAUNCHERS:
            stop_with_parent()
