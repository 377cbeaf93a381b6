"""The bound on rclpy's part of a node's shutdown (tdct_ros/teardown_watchdog.py).

The livelock it bounds (Fast DDS 2.14 deleting a participant while a discovery callback is in
flight, eProsima/Fast-DDS#6513) holds the GIL in C++. Here rclpy's teardown is replaced, in a
real node process run by ``run_node``, by a pure-Python busy loop: it holds the GIL as well
(a Python thread gets it only at the interpreter's switch interval), and a Python-level
watchdog could not be relied on to end it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from tdct_ros import teardown_watchdog

pytestmark = pytest.mark.usefixtures("ros_domain_id")

NODE = textwrap.dedent("""
    import sys
    import rclpy.node
    from tdct_ros import node_support, teardown_watchdog

    teardown_watchdog.LIMIT = 0.5
    if sys.argv[1] == "hang":
        def rclpy_teardown_that_hangs(self):
            while True:  # (holds the GIL, as the C++ livelock does)
                pass
        rclpy.node.Node.destroy_node = rclpy_teardown_that_hangs

    class Probe(rclpy.node.Node):
        def __init__(self):
            super().__init__("teardown_probe")
            self.create_timer(0.05, self._tick)
            self._said = False

        def _tick(self):
            if not self._said:
                self._said = True
                print("spinning", flush=True)

        def destroy_node(self):
            print("own shutdown done", flush=True)  # (a driver stops its axes here)
            super().destroy_node()

    node_support.run_node(Probe, [], name="teardown_probe")
""")


def _run_and_interrupt(mode: str) -> tuple[int, str, str, float]:
    """Start the probe node, SIGINT it once it spins; (exit code, stdout, stderr, seconds
    from the signal to its exit)."""
    proc = subprocess.Popen([sys.executable, "-c", NODE, mode], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        assert proc.stdout.readline().strip() == "spinning", proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        # (a bound on a hang, not a timing assert: the watchdog fires at 0.5 s)
        out, err = proc.communicate(timeout=60)
        return proc.returncode, out, err, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_hung_rclpy_teardown_ends_the_process_after_the_nodes_own_shutdown():
    code, out, err, _ = _run_and_interrupt("hang")
    assert code == 1, (code, out, err)
    assert "own shutdown done" in out  # the node's part ran before the guarded one
    assert "Timeout (0:00:00.500000)!" in err, err
    assert "in rclpy_teardown_that_hangs" in err  # every thread's stack, in the node's log
    assert teardown_watchdog.cut_in(err), err


def test_a_normal_shutdown_is_not_cut_and_exits_0():
    code, out, err, _ = _run_and_interrupt("normal")
    assert code == 0, (code, out, err)
    assert "own shutdown done" in out
    assert "Timeout (" not in err, err
    assert "teardown_probe: stopped by SIGINT" in err
    assert not teardown_watchdog.cut_in(err)


def test_cut_in_tells_the_watchdog_from_other_exits_with_code_1():
    crash = ('Traceback (most recent call last):\n  File "/x/tdct_ros/node_support.py", '
             'line 5 in run_node\nRuntimeError: boom\n')
    assert not teardown_watchdog.cut_in(crash)
    # faulthandler's header without a stack through the armed places (someone else's dump)
    other = 'Timeout (0:00:05)!\nThread 0x00007f (most recent call first):\n  File "/a.py", ' \
            'line 3 in spin\n'
    assert not teardown_watchdog.cut_in(other)
    cut = ('Timeout (0:00:05)!\nThread 0x00007f61 (most recent call first):\n'
           '  File "/v/site-packages/rclpy/node.py", line 1965 in destroy_node\n'
           '  File "/w/tdct_ros/teardown_watchdog.py", line 62 in destroy_node\n'
           '  File "/w/tdct_ros/recorder_node.py", line 456 in destroy_node\n'
           '  File "/w/tdct_ros/node_support.py", line 178 in run_node\n')
    assert teardown_watchdog.cut_in(cut)


def test_bringup_says_a_cut_teardown_and_fails_only_a_real_failure(tmp_path, capsys):
    from tdct_ros.bringup import _judge_exits

    code, _out, err, _ = _run_and_interrupt("hang")  # a real cut, as a node's log holds it
    assert code == 1, err

    class Logs:
        logs = tmp_path

        def log(self, name: str) -> str:
            return {"recorder_node": err, "model_node": "Traceback (most recent call last):\n"
                    "RuntimeError: boom\n"}.get(name, "")

    bad, cut = _judge_exits({"recorder_node": 1, "model_node": 1, "fbgs_node": 0,
                             "sim_rig_node": -signal.SIGINT}, Logs())
    assert cut == ["recorder_node"]
    assert bad == {"model_node": 1}
    said = capsys.readouterr().err
    assert "recorder_node: the middleware's teardown of its DDS participant hung" in said, said
    assert "model_node" not in said
