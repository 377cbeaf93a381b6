"""What the suite benchmarks share (not a benchmark): the nodes' status names, a watcher of
``/diagnostics`` on one domain, and stopping a started process.

``bench_startup.py`` and ``bench_suite.py`` import it from this folder (a script's own folder
is first on ``sys.path``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from tdct_ros.bringup import quick_discovery_env

OK = int.from_bytes(DiagnosticStatus.OK, "little")
# the watchers announce themselves as tdct-bringup's nodes do (config/fastdds_startup.xml):
# a watcher that waited for a node's 3 s announcement would time its own discovery
quick_discovery_env(os.environ)

# executable: the prefix of its status names on /diagnostics (a node is up when every status
# under it has been seen; ready when each was OK once)
STATUS_PREFIX = {
    "model_node": "tdct/model",
    "tendon_driver_node": "tdct/tendon_driver",
    "insertion_driver_node": "tdct/insertion_driver",
    "force_sensor_node": "tdct/force_sensor",
    "fbgs_node": "tdct/fbgs",
    "stiffness_scheduler_node": "tdct/stiffness_scheduler",
    "tip_controller_node": "tdct/tip_controller",
    "recorder_node": "tdct/recorder",
    "sim_rig_node": "tdct/sim_rig",
    "experiment_runner": "tdct/experiment_runner",
}
# what `tdct-bringup --experiment none` starts
SUITE = [n for n in STATUS_PREFIX if n != "experiment_runner"]


class DiagWatcher:
    """First status, first OK and last level per status name on /diagnostics of one domain.

    Its node (``self.node``, spun on a thread of its own) may take more subscriptions.
    """

    def __init__(self, domain: int, name: str = "_bench_diag_watch") -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain,
                   signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.ctx, start_parameter_services=False)
        self.first: dict[str, float] = {}
        self.first_ok: dict[str, float] = {}
        self.levels: dict[str, int] = {}
        self.node.create_subscription(
            DiagnosticArray, "/diagnostics", self._on_diag,
            QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # torn down at shutdown
            pass

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for st in msg.status:
            level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) \
                else int(st.level)
            self.levels[st.name] = level
            self.first.setdefault(st.name, now)
            if level == OK:
                self.first_ok.setdefault(st.name, now)

    def when(self, prefix: str, ok: bool = True) -> float | None:
        """When every status under ``prefix`` seen so far had been seen (``ok``: been OK)
        once, in ``time.monotonic()``; None if not yet."""
        seen = self.first_ok if ok else self.first
        names = [n for n in self.first if n == prefix or n.startswith(prefix + "/")]
        if not names or any(n not in seen for n in names):
            return None
        return max(seen[n] for n in names)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)  # out of spin before the node goes
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def stop(proc: subprocess.Popen, timeout: float = 20.0) -> tuple[float, int]:
    """SIGINT (as Ctrl-C), then SIGKILL if it has not exited within ``timeout`` s: (seconds
    from the signal to its exit, its exit code)."""
    t = time.monotonic()
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    return time.monotonic() - t, proc.returncode


def start_bringup(cmd: list[str], env: dict[str, str]) -> tuple[subprocess.Popen, str]:
    """Start ``tdct-bringup`` and return once it has printed its first line (the domain it
    found empty), its output drained from then on. A watcher should join the domain only
    after that: one already there makes bringup look at the graph for its 5 s window."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    line = proc.stdout.readline()
    threading.Thread(target=proc.stdout.read, daemon=True).start()  # (table3 prints a lot)
    return proc, line

