"""tdct-bringup's status per child: a child that ended before the stop began ended early,
however soon after its death the stop came (CI: a killed fbgs_node read "exited with an
error while stopping" when the experiment gave up on it within the 10 Hz look)."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402

from tdct_ros.child_diagnostics import ChildDiagnostics  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402

# a child that never ends by itself, with SIGINT at its default whatever it inherited; it
# says "ready" once it is
SLEEPER = [sys.executable, "-c", "import signal, time; signal.signal(signal.SIGINT, "
           "signal.SIG_DFL); print('ready', flush=True); time.sleep(600)"]


def _sleeper() -> subprocess.Popen:
    p = subprocess.Popen(SLEEPER, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline() == "ready\n"
    return p


def test_a_child_dead_before_the_stop_is_early_the_others_stopped(ros_context):
    watcher = Node("_child_watcher", context=ros_context)
    diags = Collector()
    watcher.create_subscription(DiagnosticArray, "/diagnostics", diags, 100)
    # children that never end by themselves (killed in the finally): with "sleep 30" the
    # survivor once ended on its own first (exit 0, not the SIGINT's -2) when this test's
    # first status took ~30 s to arrive in a full run. SIGINT at its default in them: a
    # test run started in the background of a non-interactive shell has SIGINT ignored,
    # children inherit that, and a "sleep" that ignores the stop's SIGINT never ends
    dead = _sleeper()
    alive = _sleeper()
    procs = {"victim": dead, "other": alive}
    children = None
    try:
        with Spinner(ros_context, watcher):
            children = ChildDiagnostics(lambda: procs, period=0.1)
            diags.wait_for(lambda m: any(s.name == "tdct/bringup/victim"
                                         and s.message == "running"
                                         for msg in m for s in msg.status), timeout=30)
            dead.kill()  # killed ...
            dead.wait()
            children.begin_stopping()  # ... and the stop begun before its next 10 Hz look
            alive.send_signal(signal.SIGINT)
            alive.wait(timeout=30)
            children.close()  # its last publication: the final states
            final = diags.wait_for(lambda m: any(
                all(s.message != "running" for s in msg.status) for msg in m))
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
            p.wait()
            p.stdout.close()
        watcher.destroy_node()
    last = {s.name: s for msg in final for s in msg.status}  # the newest of each
    assert last["tdct/bringup/victim"].level == DiagnosticStatus.ERROR
    assert last["tdct/bringup/victim"].message == "exited early (exit code -9)"
    assert last["tdct/bringup/other"].level == DiagnosticStatus.OK
    assert last["tdct/bringup/other"].message == f"stopped (exit code {-signal.SIGINT})"
