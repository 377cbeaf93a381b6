"""tdct-bringup under a terminal's Ctrl-C: the whole process group (bringup and every node)
gets SIGINT, twice; bringup must say it was stopped, exit 0, and leave a finalized bag."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from tdct_msgs.msg import ShapeError  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402
from .test_signals import _check_bag  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]


def _stopped_cleanly(stdout: str) -> bool:
    """Bringup's last word on a Ctrl-C: every node exited cleanly, or finished its own
    shutdown with rclpy's teardown cut by the watchdog (Fast DDS 2.14's participant-deletion
    livelock, teardown_watchdog.py; said, as a warning, not failed)."""
    if "tdct-bringup: stopped by signal; every node exited cleanly" in stdout:
        return True
    cut = re.search(r"^tdct-bringup: stopped by signal; every node finished its own shutdown "
                    r"\((.+): the middleware's teardown cut\)$", stdout, re.M)
    if cut:
        warnings.warn(f"{cut.group(1)}: rclpy's teardown cut by the watchdog (Fast-DDS#6513)",
                      stacklevel=2)
    return bool(cut)


def _start_bringup(out: Path, env: dict[str, str], domain: int,
                   popen=subprocess.Popen) -> subprocess.Popen:
    """``tdct-bringup --experiment none`` on the test's domain, in a process group of its
    own, its output piped."""
    exe = Path(sys.executable).parent / "tdct-bringup"
    return popen([str(exe), "--experiment", "none", "--out", str(out), "--domain-id",
                  str(domain)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                 text=True, process_group=0)


def test_ctrl_c_stops_bringup_cleanly(ros_env, ros_domain_id, ros_context, tmp_path):
    out = tmp_path / "run"
    proc = _start_bringup(out, ros_env, ros_domain_id)
    # the probe joins the domain only once bringup has checked it for nodes it did not start
    # (it refuses a domain in use, and the probe would be one of those)
    first = proc.stdout.readline() if proc.stdout else ""
    assert first.startswith("tdct-bringup: domain"), first + (proc.stderr.read()
                                                              if proc.stderr else "")
    node = rclpy.create_node("bringup_probe", context=ros_context)
    errors = Collector()
    node.create_subscription(ShapeError, "/tdct/shape/error", errors, 10)
    try:
        with Spinner(ros_context, node):
            # every node up, the recorder comparing shapes (and recording its own errors)
            errors.wait_for(lambda m: len(m) >= 20, timeout=150.0)
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.02)
            os.killpg(proc.pid, signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=120.0)
            stdout = first + stdout
    finally:
        node.destroy_node()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in (out / "logs").glob("*"))
    assert proc.returncode == 0, stdout + stderr + logs
    assert _stopped_cleanly(stdout), stdout + stderr
    assert "exited early" not in stderr and "exited with errors" not in stderr, stderr
    assert "Traceback" not in logs + stderr, logs + stderr
    _check_bag(out / "bag", ("/tdct/shape/error", "/tdct/shape/measured"))


@pytest.mark.parametrize("delay", [0.3, 2.5])
def test_ctrl_c_twice_at_any_moment_of_bringup(delay, ros_env, ros_domain_id, tmp_path):
    """Ctrl-C twice (20 ms apart) to bringup's whole group ``delay`` s after its exec: while
    it imports, while its nodes import or are built, or once some are up. Bringup and every
    node it started exit 0, no traceback; a bag the recorder opened is finalized. (Started
    with the signals held, as bringup starts its nodes: popen_signals_held.)"""
    from tdct_ros.bringup import popen_signals_held

    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = _start_bringup(out, ros_env, ros_domain_id, popen=popen_signals_held)
    try:
        time.sleep(max(0.0, delay - (time.monotonic() - t0)))
        os.killpg(proc.pid, signal.SIGINT)
        time.sleep(0.02)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        t = time.monotonic()
        stdout, stderr = proc.communicate(timeout=120.0)  # a hang bound; the time is printed
        print(f"\ntdct-bringup Ctrl-C at {delay} s: exit {proc.returncode} after "
              f"{time.monotonic() - t:.2f} s")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}"
                     for p in sorted((out / "logs").glob("*"))) if (out / "logs").exists() else ""
    assert proc.returncode == 0, stdout + stderr + logs
    assert "Traceback" not in logs + stderr + stdout, logs + stderr
    assert "exited with errors" not in stderr, stderr + logs
    if "tdct-bringup: domain" in stdout:  # it had started its nodes
        assert _stopped_cleanly(stdout), stdout + stderr + logs
    else:
        assert "tdct-bringup: stopped by SIGINT while importing; exiting" in stderr, stderr
    bag = out / "bag"
    if bag.exists() and list(bag.glob("*.mcap")):
        _check_bag(bag)


def _children(pid: int) -> list[int]:
    with contextlib.suppress(OSError):
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return []


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's parent is now init, which may not reap it)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG: Linux")
def test_the_nodes_stop_when_bringup_is_killed(ros_env, ros_domain_id, ros_context,
                                              tmp_path):
    """SIGKILL to tdct-bringup alone (the OOM killer, a CI job's timeout): it cannot stop its
    nodes, so the kernel tells each (SIGTERM, stop_signals.stop_with_parent); every one ends
    and the recorder finalizes its bag. Left running, they held the domain for the next run.
    Truth: the processes themselves (/proc) and the bag's footer."""
    from diagnostic_msgs.msg import DiagnosticArray  # noqa: PLC0415

    from .test_idle_diagnostics import EXPECTED  # noqa: PLC0415

    out = tmp_path / "run"
    proc = _start_bringup(out, ros_env, ros_domain_id)
    nodes: list[int] = []
    try:
        first = proc.stdout.readline() if proc.stdout else ""
        assert first.startswith("tdct-bringup: domain"), first
        # joins once bringup has checked the domain; hidden, so bringup does not count it
        watcher = rclpy.create_node("_killed_bringup_watch", context=ros_context)
        statuses = Collector()
        watcher.create_subscription(DiagnosticArray, "/diagnostics", statuses, 100)
        with Spinner(ros_context, watcher):
            # every node built and running (its first status), the bag written to
            statuses.wait_for(lambda ms: set(EXPECTED) <= {s.name for m in ms for s in m.status},
                              timeout=150.0)
        watcher.destroy_node()
        deadline = time.monotonic() + 120.0  # (a hang bound)
        while time.monotonic() < deadline and not any(
                p.stat().st_size > 0 for p in (out / "bag").glob("*.mcap")):
            time.sleep(0.1)
        nodes = _children(proc.pid)
        assert len(nodes) >= 9, nodes
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30.0)
        while time.monotonic() < deadline and any(_running(p) for p in nodes):
            time.sleep(0.1)
        left = [p for p in nodes if _running(p)]
    finally:
        if proc.poll() is None:  # (failed before the kill: its nodes stop with it)
            proc.kill()
            proc.communicate()
        for p in nodes:  # (never leave them to the next test)
            with contextlib.suppress(ProcessLookupError):
                if _running(p):
                    os.kill(p, signal.SIGKILL)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-800:]}"
                     for p in sorted((out / "logs").glob("*")))
    assert not left, f"still running after bringup died: {left}\n{logs}"
    assert "Traceback" not in logs, logs
    _check_bag(out / "bag")
