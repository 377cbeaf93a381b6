"""Ctrl-C as a terminal and ``ros2 launch`` deliver it, to the suite's real node processes.

The nodes run from ``<prefix>/lib/tdct_ros/`` (where ``ros2 run``/``ros2 launch`` start them)
with config/sim.yaml, in one process group of their own, like a foreground job: a terminal's
Ctrl-C signals the whole group, and launch may add its own SIGINT and later SIGTERM. Whatever
arrives, and whenever, every node must exit 0 with no traceback and the recorder must leave
a finalized bag (metadata.yaml, MCAP footer, every message readable). The moments are events,
not delays: "running" is the recorder publishing shape errors (model, FBGS and recorder all
working), "start-up" is every process having reached tdct_ros' first line (its SIGTERM
handler shows in /proc/<pid>/status) or the recorder having opened its bag.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from tdct_msgs.msg import ShapeError  # noqa: E402

from tdct_ros import bringup  # noqa: E402

from .ros_helpers import Collector, Spinner, cut_by_watchdog  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "config" / "sim.yaml"
MCAP_MAGIC = b"\x89MCAP0\r\n"


class Suite:
    """The suite's node processes in a new process group (the first one leads it)."""

    def __init__(self, tmp: Path, env: dict[str, str]) -> None:
        from ament_index_python.packages import get_package_prefix

        lib = Path(get_package_prefix("tdct_ros")) / "lib" / "tdct_ros"
        self.bag = tmp / "bag"
        self.logs = tmp / "logs"
        self.logs.mkdir(parents=True)
        self.procs: dict[str, subprocess.Popen] = {}
        # a node that does not exit is sent SIGABRT: its threads' stacks go to its log
        env = {**env, "PYTHONFAULTHANDLER": "1"}
        group = 0
        # what tdct-bringup starts on simulated hardware
        nodes = [(e[0], e[1]) for e in bringup.NODES]
        nodes += [(n, False) for n in getattr(bringup, "SIM_NODES", ())]
        for name, takes_sim in nodes:
            cmd = [str(lib / name), "--ros-args", "--params-file", str(PARAMS)]
            if takes_sim:
                cmd += ["-p", "simulate:=true"]
            if name == "recorder_node":
                cmd += ["-p", f"output_dir:={tmp}", "-p", "bag_name:=bag"]
            with (self.logs / f"{name}.log").open("w") as log:
                proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                        process_group=group)
            group = group or proc.pid
            self.procs[name] = proc
        self.pgid = group

    def killpg(self, sig: int) -> None:
        os.killpg(self.pgid, sig)

    def wait(self, timeout: float = 120.0) -> dict[str, int | None]:
        """Exit codes; None for a node still running ``timeout`` s from now (a hang bound,
        generous: a loaded 2-core machine has taken 15 s to get 7 nodes out)."""
        deadline = time.monotonic() + timeout
        codes = {}
        for name, p in self.procs.items():
            try:
                codes[name] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                codes[name] = None
                p.send_signal(signal.SIGABRT)  # faulthandler: where it is stuck, in its log
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(timeout=5.0)
        return codes

    def kill(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()

    def log(self, name: str) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")

    def all_logs(self) -> str:
        return "\n".join(f"--- {n}\n{self.log(n)[-3000:]}" for n in self.procs)


def _catches_sigterm(pid: int) -> bool:
    """tdct_ros' stop_signals handler is installed (Python alone never catches SIGTERM)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    caught = int(next(line.split()[1] for line in status.splitlines()
                      if line.startswith("SigCgt:")), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _until(predicate, timeout: float, what: str, step: float = 0.005) -> None:
    """Bounded wait on a condition only the OS shows (a file, /proc): no event to wait on."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"not within {timeout} s: {what}"
        time.sleep(step)


@pytest.fixture
def suite(tmp_path, ros_env):
    s = Suite(tmp_path, ros_env)
    try:
        yield s
    finally:
        s.kill()


def _check_clean_exit(suite: Suite, codes: dict) -> None:
    """Exit 0, no traceback, the node said a signal stopped it. (Which one it names first is
    not checked: signals pending together are handled lowest number first, SIGINT before
    SIGTERM, whatever order they were sent in.)"""
    logs = suite.all_logs()
    # Fast DDS 2.14's participant-deletion livelock (teardown_watchdog.py), bounded: the
    # node's own shutdown had finished; said, not failed (the bag is checked by the caller)
    cut = {n for n, c in codes.items() if cut_by_watchdog(c, suite.log(n))}
    assert codes == {n: 1 if n in cut else 0 for n in suite.procs}, f"exit codes {codes}\n{logs}"
    for name in set(suite.procs) - cut:
        text = suite.log(name)
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, logs
        assert re.search(rf"^{name}: stopped by SIG(INT|TERM)\b", text, re.M), logs
        assert "did not stop within" not in text, logs  # an axis worker left running


def _check_bag(bag: Path, topics: tuple[str, ...] = ()) -> dict[str, int]:
    """Finalized: metadata.yaml, the MCAP footer, and every message it counts is readable."""
    from rosbags.rosbag2 import Reader

    assert (bag / "metadata.yaml").is_file(), f"no metadata.yaml in {bag}"
    (mcap,) = bag.glob("*.mcap")
    data = mcap.read_bytes()
    assert data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC), "MCAP not finalized"
    with Reader(bag) as reader:
        counted = {c.topic: c.msgcount for c in reader.connections}
        read: dict[str, int] = {}
        for conn, _stamp, _raw in reader.messages():
            read[conn.topic] = read.get(conn.topic, 0) + 1
    assert {t: n for t, n in counted.items() if n} == read
    for t in topics:
        assert read.get(t, 0) > 0, (t, read)
    return read


def test_ctrl_c_twice_within_50_ms_while_running(suite, ros_context):
    """SIGTERM + SIGINT to one node, then SIGINT twice 20 ms apart to the whole group."""
    node = rclpy.create_node("signal_probe", context=ros_context)
    errors, forces = Collector(), Collector()
    node.create_subscription(ShapeError, "/tdct/shape/error", errors, 10)
    node.create_subscription(WrenchStamped, "/tdct/force/tendon_1", forces,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    with Spinner(ros_context, node):
        # the recorder comparing shapes (it has the model's and the FBGS' messages) for a while
        errors.wait_for(lambda m: len(m) >= 20, timeout=120.0)
        forces.wait_for(timeout=30.0)
        # one node alone, SIGTERM then SIGINT (launch's escalation, in the other order too)
        lone = suite.procs["insertion_driver_node"]
        lone.send_signal(signal.SIGTERM)
        time.sleep(0.01)
        lone.send_signal(signal.SIGINT)
        assert lone.wait(timeout=60.0) == 0, suite.log("insertion_driver_node")
        assert all(p.poll() is None for n, p in suite.procs.items()
                   if n != "insertion_driver_node"), suite.all_logs()
        # the terminal's Ctrl-C and launch's forwarded SIGINT
        suite.killpg(signal.SIGINT)
        time.sleep(0.02)
        suite.killpg(signal.SIGINT)
        codes = suite.wait()
    node.destroy_node()
    _check_clean_exit(suite, codes)
    # (only what the wait above proves reached the recorder: under load its force
    # subscription was seen still unmatched when the probe's already had messages)
    _check_bag(suite.bag, ("/tdct/shape/error", "/tdct/shape/measured", "/tdct/shape/predicted"))


def test_ctrl_c_during_the_imports(suite):
    """Every process is past Python's own start and importing: one SIGINT to the group."""
    for name, p in suite.procs.items():
        _until(lambda p=p: _catches_sigterm(p.pid) or p.poll() is not None, 60.0,
               f"{name} reaching tdct_ros")
    suite.killpg(signal.SIGINT)
    codes = suite.wait()
    _check_clean_exit(suite, codes)
    if suite.bag.exists():  # the recorder may have been stopped before it opened one
        _check_bag(suite.bag)


def test_ctrl_c_and_sigterm_while_nodes_are_being_built(suite):
    """The recorder has opened its bag, the others are somewhere in their start-up."""
    _until(lambda: "recording" in suite.log("recorder_node")
           or suite.procs["recorder_node"].poll() is not None, 120.0, "the recorder's bag")
    suite.killpg(signal.SIGINT)
    time.sleep(0.01)
    suite.killpg(signal.SIGTERM)
    codes = suite.wait()
    _check_clean_exit(suite, codes)
    _check_bag(suite.bag)


def test_a_moving_axis_is_stopped_and_its_device_closed(tmp_path, ros_env, ros_context):
    """Ctrl-C twice in 20 ms mid-move: the simulated drive ends at rest, short of the target,
    and the driver disconnected (what the drive shows after run_node returned)."""
    import json
    import sys

    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    probe = Path(__file__).with_name("driver_probe.py")
    log = tmp_path / "probe.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, str(probe), "--ros-args", "--params-file", str(PARAMS),
             "-r", "__ns:=/tdct", "-p", "simulate:=true", "-p", "max_velocity:=0.005"],
            env=ros_env, stdout=out, stderr=subprocess.STDOUT, process_group=0)
    node = rclpy.create_node("move_probe", context=ros_context)
    states = Collector()
    node.create_subscription(JointState, "/tdct/insertion/joint_states", states,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    setpoint = node.create_publisher(Float64, "/tdct/insertion/setpoint", 10)
    try:
        with Spinner(ros_context, node):
            states.wait_for(timeout=120.0)
            target = 0.1  # 20 s at 5 mm/s
            timer = node.create_timer(0.1, lambda: setpoint.publish(Float64(data=target)))
            states.wait_for(lambda m: m[-1].position[0] > 0.002, timeout=30.0)  # moving
            node.destroy_timer(timer)
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.02)
            os.killpg(proc.pid, signal.SIGINT)
            assert proc.wait(timeout=60.0) == 0, log.read_text()
    finally:
        node.destroy_node()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert "Traceback" not in text and "insertion_driver_node: stopped by SIGINT" in text, text
    report = json.loads(text.strip().splitlines()[-1])
    assert report["moving"] is False, report
    assert 0.002 < report["position"] < target / 2, report  # stopped mid-move
    assert report["driver_connected"] is False, report


# ---------------------------------------------------------------- any moment, every executable
# The spread, 0.05-8 s after exec, across every executable: each process gets one
# delay and one way of being stopped per round; the rounds rotate both, so every delay and
# every executable is covered in two rounds (bench/bench_startup.py --signals runs the full
# grid: every delay on every executable). The nodes of a round run side by side, as in the
# suite, on the test's domain.
DELAYS = (0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2, 1.8, 2.5, 3.5, 5.0, 8.0)
WAYS = ((signal.SIGINT,), (signal.SIGINT, signal.SIGINT), (signal.SIGTERM,),
        (signal.SIGINT, signal.SIGTERM))
EXECUTABLES = (*(e[0] for e in bringup.NODES), *getattr(bringup, "SIM_NODES", ()),
               "experiment_runner")


@pytest.mark.parametrize("round_", [0, 1])
def test_signals_at_a_spread_of_delays_after_exec(round_, tmp_path, ros_env):
    from ament_index_python.packages import get_package_prefix

    lib = Path(get_package_prefix("tdct_ros")) / "lib" / "tdct_ros"
    takes_sim = {e[0] for e in bringup.NODES if e[1]}
    plan = {}
    for i, name in enumerate(EXECUTABLES):
        k = i + round_ * len(EXECUTABLES)
        plan[name] = (DELAYS[k % len(DELAYS)], WAYS[(i + round_) % len(WAYS)])
    procs, started, logs = {}, {}, {}
    env = {**ros_env, "PYTHONFAULTHANDLER": "1"}
    for name in EXECUTABLES:
        cmd = [str(lib / name), "--ros-args", "--params-file", str(PARAMS)]
        if name in takes_sim:
            cmd += ["-p", "simulate:=true"]
        if name == "recorder_node":
            cmd += ["-p", f"output_dir:={tmp_path}", "-p", "bag_name:=bag"]
        if name == "experiment_runner":
            cmd += ["-p", f"output:={tmp_path / 'summary.csv'}"]
        logs[name] = tmp_path / f"{name}.log"
        with logs[name].open("w") as log:  # as tdct-bringup starts them (signals held)
            procs[name] = bringup.popen_signals_held(cmd, env=env, stdout=log,
                                                     stderr=subprocess.STDOUT)
        started[name] = time.monotonic()
    signalled: dict[str, float] = {}
    ended: dict[str, float] = {}
    try:
        # send each process its signals at its delay after its own exec; note each end
        while len(ended) < len(procs):
            now = time.monotonic()
            for name, p in procs.items():
                delay, way = plan[name]
                if name not in signalled and now - started[name] >= delay:
                    for n, sig in enumerate(way):
                        if n:
                            time.sleep(0.01)
                        if p.poll() is None:
                            p.send_signal(sig)
                    signalled[name] = time.monotonic()
                if name in signalled and name not in ended and p.poll() is not None:
                    ended[name] = time.monotonic()
                elif name in signalled and name not in ended and \
                        time.monotonic() - signalled[name] > 60.0:  # a hang, not a speed limit
                    p.send_signal(signal.SIGABRT)  # faulthandler: its stacks, in its log
                    p.wait(timeout=10.0)
                    ended[name] = float("inf")
            time.sleep(0.002)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    report = []
    for name, p in procs.items():
        delay, way = plan[name]
        text = logs[name].read_text(errors="replace")
        said = re.search(rf"^{name}: stopped by .*$", text, re.M)
        report.append(f"{name:<26s} {delay:5.2f} s {'+'.join(signal.Signals(s).name for s in way):<15s}"
                      f" exit {p.returncode} after {ended[name] - signalled[name]:.2f} s: "
                      f"{said.group(0) if said else '(said nothing)'}")
    print("\n" + "\n".join(report))
    everything = "\n".join(f"--- {n}\n{logs[n].read_text(errors='replace')[-2000:]}"
                           for n in procs)
    assert {n: p.returncode for n, p in procs.items()} == {n: 0 for n in procs}, \
        "\n".join(report) + everything
    for name in procs:
        text = logs[name].read_text(errors="replace")
        assert "Traceback" not in text and "KeyboardInterrupt" not in text \
            and "Fatal Python error" not in text, everything
        assert re.search(rf"^{name}: stopped by SIG(INT|TERM)\b", text, re.M), everything
    if (tmp_path / "bag" / "metadata.yaml").exists() or list((tmp_path / "bag").glob("*.mcap")):
        _check_bag(tmp_path / "bag")  # the recorder had opened its bag: finalized


BLOCKED_PROBE = '''\
import os, signal, sys
blocked = signal.pthread_sigmask(signal.SIG_BLOCK, [])
print("BLOCKED", sorted(int(s) for s in blocked if s in (signal.SIGINT, signal.SIGTERM)),
      flush=True)
os.kill(os.getpid(), signal.SIGTERM)  # blocked: stays pending
print("STILL HERE", flush=True)
import tdct_ros  # its handler, then unblocked: the pending SIGTERM ends the imports at once
print("NOT REACHED", flush=True)
'''


def test_a_signal_before_tdct_ros_waits_for_its_handler(tmp_path, ros_env):
    """From the interpreter's site import on, a node executable holds SIGINT/SIGTERM pending
    (the venv's .pth), through ros-wheels-bootstrapper's re-exec, until tdct_ros takes them:
    a SIGTERM there neither kills the process nor raises in site.py; it stops the node."""
    import sys

    script = tmp_path / "model_node"  # a node executable's name: the .pth blocks for it
    script.write_text(BLOCKED_PROBE)
    res = subprocess.run([sys.executable, str(script)], env=ros_env, capture_output=True,
                         text=True, timeout=120)
    out = res.stdout + res.stderr
    assert f"BLOCKED {[int(signal.SIGINT), int(signal.SIGTERM)]}" in out, \
        out + "\n(no 00_tdct_stop_signals.pth in the venv? run scripts/bootstrap)"
    assert "STILL HERE" in out and "NOT REACHED" not in out, out
    assert res.returncode == 0, out
    assert "model_node: stopped by SIGTERM while importing; exiting" in out, out
    assert "Traceback" not in out, out


def _sigint_at_first_line(script: Path, text: str, first: str,
                          env: dict[str, str]) -> tuple[int, str]:
    """Run ``text`` as ``script``; SIGINT once it has printed ``first`` (its first line);
    (exit code, everything it printed). The time from the signal to the exit is printed."""
    import sys

    script.write_text(text)
    proc = subprocess.Popen([sys.executable, str(script)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout.readline().strip() == first
        t = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60.0)  # a hang bound; the time is printed
        print(f"{script.stem}: exit {proc.returncode} {time.monotonic() - t:.2f} s after SIGINT")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out


SLOW_BUILD = '''\
import sys, time
from rclpy.node import Node
from tdct_ros.node_support import run_node

class NeverBuilt(Node):
    def __init__(self):
        super().__init__("never_built", namespace="/tdct_test")
        self.create_timer(1.0, lambda: None)
        print("BUILDING", flush=True)
        while True:  # a build that does not end (a device that never answers)
            time.sleep(0.01)

    def destroy_node(self):
        print("DESTROYED", flush=True)
        super().destroy_node()

run_node(NeverBuilt, name="never_built")
print("NOT REACHED", flush=True)
'''


def test_a_build_that_does_not_end_is_abandoned(tmp_path, ros_env):
    """A signal while a node is being built: the build gets run_node's grace, then is
    abandoned; what the half-built node holds is destroyed, exit 0, one line."""
    code, out = _sigint_at_first_line(tmp_path / "slow_build.py", SLOW_BUILD, "BUILDING",
                                      ros_env)
    assert code == 0, out
    assert "DESTROYED" in out and "NOT REACHED" not in out, out
    assert "never_built: stopped by SIGINT while building (abandoned); exiting" in out, out
    assert "Traceback" not in out, out


C_CALLBACK_BUILD = '''\
import time
import warnings
import llvmlite.binding as llvm
from rclpy.node import Node
from tdct_ros.node_support import run_node
from tdct_ros.stop_signals import stop

def in_the_callback(_module, _buf):  # llvmlite calls it from C (ctypes), as numba's cache load
    print("IN CALLBACK", flush=True)
    end = time.monotonic() + 30.0
    while not getattr(stop, "deferred", 0) and time.monotonic() < end:  # grace runs out here
        pass
    print("DEFERRED" if getattr(stop, "deferred", 0) else "NOT DEFERRED", flush=True)

class BuiltThroughACallback(Node):
    def __init__(self):
        super().__init__("c_callback_build", namespace="/tdct_test")
        llvm.initialize_native_target()
        llvm.initialize_native_asmprinter()
        mod = llvm.parse_assembly("define i32 @f() {\\n ret i32 1\\n}")
        tm = llvm.Target.from_default_triple().create_target_machine()
        self.engine = llvm.create_mcjit_compiler(mod, tm)
        self.engine.set_object_cache(notify_func=in_the_callback)
        self.engine.finalize_object()
        print("BACK FROM C", flush=True)
        end = time.monotonic() + 20.0
        while time.monotonic() < end:  # and the build goes on (a device that never answers)
            time.sleep(0.01)

    def destroy_node(self):
        print("DESTROYED", flush=True)
        super().destroy_node()

run_node(BuiltThroughACallback, name="c_callback_build")
print("NOT REACHED", flush=True)
'''


def test_a_build_abandoned_inside_a_c_callback_waits_until_it_returns(tmp_path, ros_env):
    """The grace runs out while the main thread is in Python code that a C library calls
    back (llvmlite's object-cache hook, as during numba's cache load): an exception there
    would be printed and dropped by ctypes, and the build would go on. The abandon waits until
    the callback has returned, then ends the build as usual: exit 0, one line, no traceback."""
    code, out = _sigint_at_first_line(tmp_path / "c_callback_build.py", C_CALLBACK_BUILD,
                                      "IN CALLBACK", ros_env)
    assert "DEFERRED" in out and "NOT DEFERRED" not in out, out
    assert "BACK FROM C" in out and "DESTROYED" in out and "NOT REACHED" not in out, out
    assert "c_callback_build: stopped by SIGINT while building (abandoned); exiting" in out, out
    assert "Traceback" not in out and "Exception ignored" not in out, out
    assert code == 0, out


LOCK_HELD_PROBE = '''\
import os, signal, threading
from tdct_ros.stop_signals import stop
stop.install()
stop.imports_done()
interrupted = threading.Event()
stop.on_stop(interrupted.set)  # as tdct-bringup sets its `interrupted`
with interrupted._cond:  # the main thread holds the Event's lock (as in interrupted.wait())
    os.kill(os.getpid(), signal.SIGINT)  # the handler runs here, at the next bytecode
    x = sum(range(1000))  # (bytecodes for it to land on)
print("SET" if interrupted.wait(30.0) else "NOT SET", flush=True)
'''


def test_a_stop_signal_while_the_main_thread_holds_the_lock_of_what_it_sets_is_heard(tmp_path):
    """tdct-bringup's Ctrl-C sets a threading.Event. Set from the signal handler (as it
    was), a second Ctrl-C landing while the main thread held that Event's lock (just woken
    from interrupted.wait() by the first) deadlocked bringup for good. stop_signals runs the
    callbacks from its relay thread: the signal is heard once the lock is free."""
    import sys

    script = tmp_path / "lock_held.py"
    script.write_text(LOCK_HELD_PROBE)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and "SET" in res.stdout and "NOT SET" not in res.stdout, \
        res.stdout + res.stderr


def test_ctrl_c_while_a_fresh_install_compiles_the_kernels(tmp_path, ros_env):
    """The model node on an empty numba cache (a fresh install: NUMBA_CACHE_DIR empty) gets
    Ctrl-C while it compiles its kernels (a colcon user's first start, stopped): the build
    is abandoned within the grace, exit 0, one line (once, a node stopped mid-compile died
    in an LLVM assertion, exit -6). The moment is an event: the node holds the kernel lock,
    which it takes only to compile."""
    from ament_index_python.packages import get_package_prefix

    from tdct_model.kernel_warmup import kernel_lock

    lib = Path(get_package_prefix("tdct_ros")) / "lib" / "tdct_ros"
    env = {**ros_env, "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    proc = subprocess.Popen([str(lib / "model_node"), "--ros-args", "--params-file",
                             str(PARAMS)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)

    def compiling() -> bool:
        assert proc.poll() is None, proc.communicate()[0]
        with kernel_lock(timeout=0.0) as held:
            return not held

    try:
        _until(compiling, 120.0, "the model node compiling its kernels (the lock held)",
               step=0.02)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert "model_node: stopped by SIGINT while building (abandoned)" in out, out
    assert "Traceback" not in out and "Assertion" not in out, out
