"""Small pieces every tdct node shares: parameter descriptors, reconnect backoff, main().

Kept here so each node file stays a thin adapter (parameters in, messages out).
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from hw_drivers import thread_names

from . import stop_signals, teardown_watchdog

__all__ = ["LATCHED_QOS", "Backoff", "call_from_thread", "descriptor", "run_node"]

# A state that changes rarely and must not be missed (the known tip load): reliable, and
# transient local so a node that starts later still receives the current value.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


def descriptor(description: str, *, fmin: float | None = None, fmax: float | None = None,
               imin: int | None = None, imax: int | None = None,
               read_only: bool = False) -> ParameterDescriptor:
    """A ParameterDescriptor with an optional float or integer range."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if fmin is not None or fmax is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=-1e300 if fmin is None else fmin,
            to_value=1e300 if fmax is None else fmax, step=0.0)]
    if imin is not None or imax is not None:
        d.integer_range = [IntegerRange(from_value=-(2**62) if imin is None else imin,
                                        to_value=2**62 if imax is None else imax, step=1)]
    return d


class Backoff:
    """Exponential reconnect backoff: ``ready()`` says whether to try now; ``failed()`` doubles
    the wait up to ``maximum``; ``succeeded()`` resets it."""

    def __init__(self, initial: float = 0.2, maximum: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.initial = initial
        self.maximum = maximum
        self._clock = clock
        self._delay = initial
        self._next = 0.0
        self.attempts = 0

    def ready(self) -> bool:
        return self._clock() >= self._next

    def failed(self) -> float:
        self.attempts += 1
        self._next = self._clock() + self._delay
        delay = self._delay
        self._delay = min(self.maximum, self._delay * 2)
        return delay

    def succeeded(self) -> None:
        self._delay = self.initial
        self._next = 0.0
        self.attempts = 0


def call_from_thread(node: Node, stopping: threading.Event, fn: Callable[..., Any],
                     *args: Any) -> None:
    """Call ``fn(*args)`` (a publisher) from a node's own thread, and quietly never again
    once the node's context has gone away: Ctrl-C shuts the context down before
    ``destroy_node`` stops the thread, and the call then raises. ``stopping`` is set then,
    and checked first; an error while the context is valid is raised."""
    if stopping.is_set():
        return
    try:
        fn(*args)
    except Exception:
        if node.context.ok():
            raise
        stopping.set()


def warm_up_kernels(node: Node, model: Any) -> None:
    """Compile (or load) every kernel ``model``'s solves use before ``node`` serves
    (:func:`tdct_model.kernel_warmup.warm_up_kernels`: a fresh install's first start compiles
    them one process at a time), logging what it cost when it compiled or waited.

    It runs on a thread of its own while the building thread waits in short joins: a stop
    signal that abandons the build (run_node's BUILD_GRACE) lands in that wait, not inside
    numba's compiler (once, a node stopped mid-compile died in an LLVM assertion, exit -6;
    not reproduced since, with the compile on the main thread either). A failure is logged
    (the first solve then compiles) and the node is still built."""
    from tdct_model.kernel_warmup import describe  # noqa: PLC0415
    from tdct_model.kernel_warmup import warm_up_kernels as warm  # noqa: PLC0415

    out: dict = {}

    def work() -> None:
        try:
            out.update(warm(model, stop=lambda: stop_signals.stop.requested))
        except Exception as exc:  # (the node works without it, slower at first)
            out["error"] = exc

    t = threading.Thread(target=work, name="kernel-warm-up", daemon=True)
    t.start()
    while t.is_alive():
        t.join(0.1)
    log = node.get_logger()
    if "error" in out:
        log.warning(f"kernel warm-up failed (the first solves compile instead): "
                    f"{out['error']!r}")
    elif describe(out):
        log.info(describe(out))


def run_node(factory: Callable[[], Node], args: list[str] | None = None, *,
             threads: int = 1, name: str = "node") -> None:
    """The Jazzy main() idiom: init, spin, exit cleanly on Ctrl-C or SIGTERM (exit 0),
    report a bad configuration (ValueError) in one line (exit 2).

    Signals (any number of SIGINT/SIGTERM, at any time: stop_signals.py) are recorded, never
    raised (one during the imports, before this runs, has already ended the process): a
    signal while the node is being built lets the build finish within BUILD_GRACE (a driver
    does not stop half-connected) and then goes straight to destroying it, and abandons a
    build that takes longer (``_build``); once it is built, a signal wakes the executor and
    the spin loop ends after the callback in progress (a bag record is never cut in two).
    The node is then destroyed exactly once, in full, while its context is still valid
    (drivers stop their axes and close their devices, the recorder finalizes its bag),
    whatever else arrives meanwhile; then the context is shut down. rclpy's part of that
    (the DDS entities and participant, the context) runs under ``teardown_watchdog``: a
    middleware livelock there ends the process (exit 1, every stack in the log) after
    ``teardown_watchdog.LIMIT`` s instead of hanging it. ``factory`` may build
    any rclpy Node subclass (a LifecycleNode too).

    ``threads=1`` (the default) spins a SingleThreadedExecutor. Measured here (Jazzy rclpy
    7.1 wheels, bench/bench_ros.py and a 500 Hz publisher): the MultiThreadedExecutor
    delivered 84 of 2000 best-effort messages where the single-threaded one delivered 2041,
    so nodes keep callbacks short and do slow work on their own threads; only a node whose
    callbacks must block (an action execute loop) asks for more threads."""
    if _asks_for_help(sys.argv[1:] if args is None else list(args)):
        print(_usage(factory, name))
        return
    stop = stop_signals.install()
    stop.imports_done()  # from here on a signal is recorded and the node stopped in order
    teardown_watchdog.guard_node_teardown()  # rclpy's part of destroy_node: bounded
    thread_names.install()  # per-thread CPU in /proc (bench/bench_suite.py)
    node = None
    spinning = False
    code = 0
    if stop.requested:  # during the imports: nothing was started, nothing to stop
        _say_stopped(name, stop, "before start-up")
        stop.ignore_from_now()
        return
    # no rclpy signal handlers (stop_signals.py says why)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    executor = None
    try:
        if not stop.requested:
            node = _build(factory, stop, name)
        if not stop.requested:
            # Move everything alive after start-up (numba, numpy, rclpy modules and the
            # node) out of the collector's reach: a full collection over it held the GIL
            # for 40-50 ms (measured in the model node at a 500 Hz stream), stalling every
            # thread.
            gc.collect()
            gc.freeze()
            executor = (SingleThreadedExecutor() if threads <= 1
                        else MultiThreadedExecutor(num_threads=threads))
            executor.add_node(node)
            stop.on_stop(executor.wake)  # a signal wakes the wait below
            spinning = not stop.requested
            # (Executor.spin() is this loop on context.ok() alone)
            while not stop.requested and executor.context.ok():
                executor.spin_once()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        if not (stop.requested or _caused_by_interrupt(exc)):
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            code = 2
    except Exception as exc:
        # RCLError "context is not valid" when something else shut the context down while
        # the executor built its wait set (ros2/rclpy#1166), or an error from a callback cut
        # short by a signal: the shutdown asked for. (A SystemError or RuntimeError caused by
        # a KeyboardInterrupt can only come from a caller that raises one itself.) Anything
        # else is a real fault. RCLError is caught by its public base, RuntimeError (rclpy
        # exports it from no public module), and only once the context is down.
        if not (stop.requested or _caused_by_interrupt(exc)
                or (isinstance(exc, RuntimeError) and not rclpy.ok())):
            raise
    finally:
        try:
            if executor is not None:
                executor.shutdown(timeout_sec=0)  # dispatch no more callbacks
        finally:
            try:
                if node is not None:
                    node.destroy_node()
            finally:
                with teardown_watchdog.armed():
                    rclpy.try_shutdown()
                if stop.requested:
                    _say_stopped(name, stop, "" if spinning else "during start-up")
                    stop.ignore_from_now()
    if code:
        raise SystemExit(code)


# s a node may go on building after a stop signal before the build is abandoned: the
# builds measured here take 0.1-0.7 s (bench/bench_startup.py --phases), the node must be
# gone within 2 s of the signal
BUILD_GRACE = 1.0


def _build(factory: Callable[[], Node], stop: stop_signals.StopRequest, name: str) -> Node:
    """``factory()``; a stop signal during it lets it finish within BUILD_GRACE (then the
    node is destroyed in full, as after spinning), else the build is abandoned: what the
    half-built node holds is destroyed as far as it goes (its ``destroy_node``, else the
    rclpy entities), the context shut down, and the process ends at once (exit 0), since a
    half-built node's threads are unknown and need not be daemons."""
    partial: list[Node] = []
    init = Node.__init__

    def capture(self, *a, **kw) -> None:  # the node being built, for the cleanup below
        if not partial:
            partial.append(self)
        init(self, *a, **kw)

    Node.__init__ = capture  # (this process builds one node; restored right after)
    try:
        with stop.abandon_build_after(BUILD_GRACE):
            return factory()
    except stop_signals.BuildAbandoned:
        pass
    finally:
        Node.__init__ = init
    stop.ignore_from_now()
    for n in partial:
        try:
            n.destroy_node()
        except Exception:  # noqa: BLE001 - half-built: its own teardown may trip on it
            with contextlib.suppress(Exception):
                Node.destroy_node(n)
    with contextlib.suppress(Exception), teardown_watchdog.armed():
        rclpy.try_shutdown()
    _say_stopped(name, stop, "while building (abandoned)")
    sys.stdout.flush()
    os._exit(0)


def _asks_for_help(argv: list[str]) -> bool:
    """``-h``/``--help`` before any ``--ros-args``: the user asks what the node is, and must
    not get it started instead (a driver would open its device on its default, real, port)."""
    own = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    return "-h" in own or "--help" in own


def _usage(factory: Callable[[], Node], name: str) -> str:
    """What ``<node> --help`` prints: how to run it, what it is (its class docstring), where
    its parameters are described. Nothing is built: listing the parameters would mean
    building the node, and a driver's build opens its device."""
    doc = (getattr(factory, "__doc__", None) or "").strip()
    return "\n".join([
        f"usage: {name} [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] "
        "[-r FROM:=TO ...]]",
        "       (ros2 run tdct_ros " + name + " ...; Ctrl-C or SIGTERM stops it cleanly)",
        "",
        doc or f"{name}: a tdct node.",
        "",
        "Parameters are declared with descriptions and ranges: on a running node,",
        "  ros2 param list / ros2 param describe <node> <name>; the suite's values are in",
        "  share/tdct_ros/config/sim.yaml (simulated rig) and rig.yaml (the lab rig).",
    ])


def _say_stopped(name: str, stop: stop_signals.StopRequest, when: str) -> None:
    when = f" {when}" if when else ""
    print(f"{name}: stopped by {stop.describe()}{when}; exiting", file=sys.stderr, flush=True)


def _caused_by_interrupt(exc: BaseException) -> bool:
    seen = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        if isinstance(cur, (KeyboardInterrupt, ExternalShutdownException)):
            return True
        cur = cur.__cause__ or cur.__context__
    return False
