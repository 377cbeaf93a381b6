"""tdct-bringup's own /diagnostics: one status per child process it started.

A node that dies cannot say so; the process that started it can. Node ``bringup``
(namespace /tdct) publishes, every ``period`` s and at once on a change, a status
``tdct/bringup/<executable>`` per child: OK "running (pid N)" while it runs, ERROR "exited
early (exit code C)" when it ended before bringup stopped it, OK "stopped (exit code C)"
after a clean stop. Its own context and thread: it reports whatever the rest of bringup is
doing (an experiment, or waiting for Ctrl-C).
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
import time
from collections.abc import Callable

__all__ = ["ChildDiagnostics", "child_status"]

CLEAN_CODES = (0, -signal.SIGINT)


def child_status(code: int | None, stopping: bool) -> tuple[int, str]:
    """(level 0 OK / 2 ERROR, message) of a child with exit ``code`` (None: running)."""
    if code is None:
        return 0, "running"
    if stopping and code in CLEAN_CODES:
        return 0, f"stopped (exit code {code})"
    if stopping:
        return 2, f"exited with an error while stopping (exit code {code})"
    return 2, f"exited early (exit code {code})"


class ChildDiagnostics:
    """Publishes the children's statuses until :meth:`close`.

    Args:
        procs: a callable giving the children now (name -> Popen).
        period: seconds between publications.
    """

    def __init__(self, procs: Callable[[], dict[str, subprocess.Popen]],
                 period: float = 1.0) -> None:
        self._procs = procs
        self._period = period
        self.stopping = False
        self._early: set[str] = set()  # children already ended when the stop began
        self._done = threading.Event()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bringup-diagnostics",
                                        daemon=True)
        self._thread.start()
        self._ready.wait(30.0)

    def _run(self) -> None:
        import rclpy  # noqa: PLC0415 - bringup's --help and a bad argument need no ROS
        from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415

        from .conversions import diagnostic_status  # noqa: PLC0415

        ctx = rclpy.Context()
        try:
            rclpy.init(context=ctx, signal_handler_options=rclpy.SignalHandlerOptions.NO)
            node = rclpy.create_node("bringup", namespace="/tdct", context=ctx,
                                     start_parameter_services=False)
            pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        except Exception:  # no ROS here (or shutting down): bringup runs on without it
            self._ready.set()
            return
        self._ready.set()

        def publish() -> dict:
            now = {name: (child_status(p.poll(), self._stopping(name)), p.pid)
                   for name, p in self._procs().items()}
            msg = DiagnosticArray()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.status = [diagnostic_status(f"tdct/bringup/{name}", bytes([lvl]), text,
                                            {"pid": pid}, f"pid {pid}")
                          for name, ((lvl, text), pid) in sorted(now.items())]
            with contextlib.suppress(Exception):
                pub.publish(msg)
            return {n: s for n, (s, _pid) in now.items()}

        last: dict | None = None
        next_at = 0.0
        try:
            while not self._done.wait(0.0 if last is None else 0.1):  # 10 Hz look, 1 Hz say
                states = {n: child_status(p.poll(), self._stopping(n))
                          for n, p in self._procs().items()}
                if states != last or time.monotonic() >= next_at:
                    last = publish()
                    next_at = time.monotonic() + self._period
            publish()  # the final states
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    def begin_stopping(self) -> None:
        """Bringup starts stopping its children: a child that has already ended ended early,
        whether or not this thread's 10 Hz look saw it before (a node killed just before
        the experiment gave up on it had read "exited ... while stopping")."""
        self._early = {n for n, p in self._procs().items() if p.poll() is not None}
        self.stopping = True

    def _stopping(self, name: str) -> bool:
        return self.stopping and name not in self._early

    def close(self) -> None:
        """One last publication (the final states), then stop."""
        self._done.set()
        self._thread.join(5.0)
