"""tdct-bringup: start the whole suite as separate processes, without ROS launch.

ROS launch is not on PyPI, so on a laptop or in CI this is how the suite comes up: every node
runs through its own console script (as ``ros2 run`` would), talks over real DDS on loopback,
and, with the default ``config/sim.yaml``, each driver starts its simulator. With
``--experiment NAME`` (one of :mod:`tdct_ros.experiments`, or ``all``) the experiment runs on
that rig while the recorder writes an MCAP bag, and its per-case table is printed when it ends
(``--experiment none``: just the suite, until Ctrl-C or ``--duration``). Ctrl-C (or SIGTERM)
stops everything cleanly; node logs go to ``<out>/logs``.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path

from . import experiments, installed, teardown_watchdog
from .child_diagnostics import ChildDiagnostics
from .graph_check import choose_domain, twin_nodes
from .stop_signals import PARENT_ENV
from .stop_signals import stop as stop_request

__all__ = ["NODES", "main"]


def _default_params() -> Path:
    """The installed sim.yaml (share/tdct_ros/config), found like ``ros2 launch`` finds it."""
    try:
        return installed.config_file("sim.yaml")
    except FileNotFoundError:
        return Path("sim.yaml")  # main() says it is not found


DEFAULT_PARAMS = _default_params()
# (executable, takes simulate)
NODES: tuple[tuple[str, bool], ...] = (  # (in start order: the drivers head the data chain)
    ("tendon_driver_node", True),
    ("insertion_driver_node", True),
    ("force_sensor_node", True),
    ("fbgs_node", True),
    ("model_node", False),
    ("tip_controller_node", False),
    ("stiffness_scheduler_node", False),
    ("recorder_node", False),
)
# started only when simulating: the simulated rig that owns the truth the drivers measure
SIM_NODES: tuple[str, ...] = ("sim_rig_node",)
# the simulated world's topics (namespace /tdct), private to one run: remapped to
# sim_<run id>/..., so two suites on one domain never read each other's devices
SIM_TOPICS: tuple[str, ...] = ("sim/tendon_forces", "sim/fbgs_endpoint", "sim/true_tip",
                               "sim/payload")
# the full names of the suite's nodes (for the twin check)
NODE_NAMES: tuple[str, ...] = ("/tdct/model", "/tdct/tendon_driver", "/tdct/insertion_driver",
                               "/tdct/force_sensor", "/tdct/fbgs", "/tdct/stiffness_scheduler",
                               "/tdct/tip_controller", "/tdct/recorder", "/tdct/sim_rig")


def sim_remaps(run_id: str) -> list[str]:
    """ROS remapping arguments that make the simulated world's topics private to a run."""
    out: list[str] = []
    for topic in SIM_TOPICS:
        out += ["-r", f"/tdct/{topic}:=/tdct/sim_{run_id}/{topic.split('/', 1)[1]}"]
    return out


def _exe(name: str) -> str:
    """The node's script where ``ros2 run`` finds it (lib/tdct_ros/ of the install)."""
    try:
        path = installed.executable(name)
    except FileNotFoundError as exc:
        raise SystemExit(f"tdct-bringup: {exc}") from None
    if not path.is_file():
        msg = f"console script {name!r} not found in {path.parent} (run scripts/bootstrap)"
        raise SystemExit(msg)
    return str(path)


def popen_signals_held(cmd: list[str], **kwargs) -> subprocess.Popen:
    """Start a node with SIGINT/SIGTERM blocked: the child inherits the mask, so a Ctrl-C in
    its interpreter's first moments (before Python or tdct_ros has a handler: up to ~1 s on
    a loaded machine) stays pending until its handler takes it (stop_signals.py), instead
    of killing it or raising in site.py. Signals to this process wait the few ms too."""
    held = signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))
    try:
        return subprocess.Popen(cmd, **kwargs)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


class Suite:
    """The child processes of one bringup, started and stopped together."""

    def __init__(self, params: Path, out: Path, simulate: bool, env: dict[str, str],
                 run_id: str = "") -> None:
        """``run_id``: make the simulated world's topics private to this run (sim_remaps)."""
        self.run_id = run_id
        self.params = params
        self.out = out
        self.simulate = simulate
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs = out / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)

    def start(self, bag_name: str) -> None:
        # the simulated rig first: every driver waits for its devices (it heads the chain)
        nodes = ([(n, False) for n in SIM_NODES] if self.simulate else []) + list(NODES)
        exes = {name: _exe(name) for name, _ in nodes}  # all found before any starts
        for name, takes_sim in nodes:
            # this interpreter, whatever the script's shebang (colcon writes the one it ran
            # with, which need not have rclpy)
            cmd = [sys.executable, exes[name], "--ros-args", "--params-file", str(self.params)]
            if self.run_id and self.simulate:
                cmd += sim_remaps(self.run_id)
            if takes_sim:
                cmd += ["-p", f"simulate:={'true' if self.simulate else 'false'}"]
            if name == "recorder_node":
                cmd += ["-p", f"output_dir:={self.out}", "-p", f"bag_name:={bag_name}"]
            with (self.logs / f"{name}.log").open("w") as log:  # the child keeps its own fd
                self.procs[name] = popen_signals_held(cmd, env=self.env, stdout=log,
                                                      stderr=subprocess.STDOUT)

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def log(self, name: str) -> str:
        try:
            return (self.logs / f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""

    def tail(self, name: str, lines: int = 15) -> str:
        return "\n".join(self.log(name).splitlines()[-lines:])

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """SIGINT every node, the recorder last so it records the others' final messages."""
        others = [n for n in self.procs if n != "recorder_node"]
        codes = self._interrupt(others, timeout)
        codes.update(self._interrupt(["recorder_node"], timeout))
        return codes

    def _interrupt(self, names: list[str], timeout: float) -> dict[str, int]:
        procs = {n: self.procs[n] for n in names if n in self.procs}
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        codes = {}
        for name, p in procs.items():
            try:
                codes[name] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
        return codes


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tdct-bringup", description=__doc__.split("\n\n")[0])
    p.add_argument("--params", type=Path, default=DEFAULT_PARAMS,
                   help="ROS 2 params file for every node (default: the installed "
                        "share/tdct_ros/config/sim.yaml)")
    p.add_argument("--no-simulate", action="store_true",
                   help="drive real hardware (drivers with simulate:=false)")
    p.add_argument("--experiment", choices=(*experiments.names(), experiments.ALL, "none"),
                   default="table3",
                   help="experiment to run (all = every one in turn), or none: just bring the "
                        "suite up")
    p.add_argument("--max-cases", type=int, default=0,
                   help="run only the first N cases of each experiment")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (bag, logs, summary CSV), one that holds no "
                        "earlier run (refused: nothing is overwritten); default "
                        "./out/<time>")
    p.add_argument("--domain-id", type=int, default=None,
                   help="ROS_DOMAIN_ID (default: a random free one in 101..149, outside the "
                        "tests' 1..100); a domain with other nodes on it is refused")
    p.add_argument("--duration", type=float, default=0.0,
                   help="with --experiment none: stop after this many seconds (0 = Ctrl-C)")
    return p


# The variable Fast DDS reads its XML profiles file from: FASTRTPS_DEFAULT_PROFILES_FILE in
# Fast DDS 2.x (Jazzy's rmw_fastrtps ships 2.14), FASTDDS_DEFAULT_PROFILES_FILE from 3.0 on.
# Setting only the 3.x name (as bringup did) left Jazzy's participants on the defaults: a new
# node then saw a running one after 0.07 s or ~2.4 s (4 of 10 tries, the second case the
# running one's next announcement), and the rig's FBGS endpoint reached the FBGS node ~2 s
# after it was sent. Both are set, so the file holds for either.
PROFILE_FILE_ENVS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def quick_discovery_env(environ: dict[str, str] | os._Environ = os.environ) -> None:
    """Point Fast DDS at config/fastdds_startup.xml (announce every 0.2 s for a participant's
    first 6 s: the file says why) in ``environ``, unless it names a profile file already (a
    lab's own wins). Bringup's own environment: its nodes inherit it."""
    if any(environ.get(name) for name in PROFILE_FILE_ENVS):
        return
    try:
        path = installed.config_file("fastdds_startup.xml")
    except FileNotFoundError:
        return
    if path.is_file():
        for name in PROFILE_FILE_ENVS:
            environ[name] = str(path)


def earlier_run(out: Path) -> list[str]:
    """What of an earlier run ``out`` holds (its bag, node logs, summary CSVs): a run there
    would overwrite its logs and summaries, and its recorder would refuse the bag only once
    every node had started. Checked before anything starts."""
    if not out.is_dir():
        return []
    found = [name for name in ("bag", "logs") if (out / name).exists()]
    return found + sorted(p.name for p in out.glob("summary*.csv"))


def _output_dir(given: Path | None, run_id: str) -> Path | None:
    """The run's output directory, made: ``given``, or ./out/<time> (-<run id> when two runs
    start in the same second); None (said why) when it holds an earlier run."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")  # noqa: UP017
    out = (given or Path("out") / stamp).resolve()
    if given is None and out.exists():
        out = out.with_name(f"{stamp}-{run_id}")
    if earlier := earlier_run(out):
        print(f"tdct-bringup: refused: {out} holds an earlier run ({', '.join(earlier)}); "
              "nothing was started or overwritten: give --out a new directory",
              file=sys.stderr)
        return None
    out.mkdir(parents=True, exist_ok=True)
    return out


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not args.params.exists():
        print(f"tdct-bringup: params file {args.params} not found", file=sys.stderr)
        return 2
    run_id = uuid.uuid4().hex[:8]
    if (out := _output_dir(args.out, run_id)) is None:
        return 2
    quick_discovery_env()
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if (domain := choose_domain(args.domain_id)) is None:  # refuses a domain in use
        return 2
    env["ROS_DOMAIN_ID"] = str(domain)
    env[PARENT_ENV] = str(os.getpid())  # the nodes stop if this process dies (stop_signals)
    os.environ.update({"ROS_DOMAIN_ID": env["ROS_DOMAIN_ID"],
                       "ROS_AUTOMATIC_DISCOVERY_RANGE": env["ROS_AUTOMATIC_DISCOVERY_RANGE"]})
    suite = Suite(args.params, out, not args.no_simulate, env, run_id=run_id)
    interrupted = threading.Event()
    # Ctrl-C/SIGTERM from now on set `interrupted` from stop_signals' relay thread, never from
    # the handler: Event.set() there takes the Event's lock, and a second Ctrl-C landing while
    # the main thread held that lock (in interrupted.wait(), just woken by the first) hung
    # bringup for good (seen once in a loaded CI run: two SIGINTs 20 ms apart at 0.3 s)
    stop_request.install()  # (done already when run as tdct-bringup: stop_signals.LAUNCHERS)
    stop_request.imports_done()  # a signal is recorded from here on, no longer an exit
    stop_request.on_stop(interrupted.set)
    print(f"tdct-bringup: domain {domain}, run {run_id}, output {out}", flush=True)
    suite.start(bag_name="bag")
    children = ChildDiagnostics(lambda: dict(suite.procs))  # a status per child process
    twins = _watch_for_twins(domain, interrupted)
    status = 0
    try:
        if args.experiment != "none":
            status = _run_experiment(suite, args, out, interrupted, twins)
        else:
            deadline = time.monotonic() + args.duration if args.duration else None
            while not interrupted.wait(0.5):
                if suite.dead() or twins:
                    break
                if deadline and time.monotonic() > deadline:
                    break
        if twins:
            status = 2
        dead = suite.dead()
        if dead and not interrupted.is_set():  # (a group Ctrl-C stops the nodes too)
            for name in dead:
                print(f"tdct-bringup: {name} exited early:\n{suite.tail(name)}", file=sys.stderr)
            status = status or 1
    finally:
        children.begin_stopping()
        codes = suite.stop()
        children.close()
    bad, cut = _judge_exits(codes, suite)
    if bad:
        print(f"tdct-bringup: nodes exited with errors: {bad} (logs in {suite.logs})",
              file=sys.stderr)
        status = status or 1
    bag = out / "bag"
    if bag.exists():
        print(f"tdct-bringup: bag {bag}")
        from .bag_io import stop_notes  # noqa: PLC0415 - (rosbags: only needed here)

        for note in stop_notes(bag):  # "disk full: bag <path> ends at <time>", ...
            print(f"tdct-bringup: {note}", file=sys.stderr, flush=True)
    if twins:
        print(f"tdct-bringup: refused: another suite on the domain ({', '.join(twins)})",
              file=sys.stderr, flush=True)
        return 2
    if interrupted.is_set():  # Ctrl-C/SIGTERM is how a user ends a run: 0 unless a node failed
        said = "" if bad else "; every node exited cleanly"
        if cut and not bad:  # (each said above: its own shutdown finished, rclpy's was cut)
            said = (f"; every node finished its own shutdown ({', '.join(cut)}: the "
                    "middleware's teardown cut)")
        print("tdct-bringup: stopped by signal" + said, flush=True)
        return 1 if bad else 0
    return status


def _judge_exits(codes: dict[str, int], suite: Suite) -> tuple[dict[str, int], list[str]]:
    """(the nodes that failed with their exit codes, the nodes whose rclpy teardown the
    watchdog cut). A cut node had finished its own shutdown (teardown_watchdog.py): said
    here, with where its stacks are, and not counted as a failure."""
    cut = sorted(n for n, c in codes.items()
                 if c == 1 and teardown_watchdog.cut_in(suite.log(n)))
    for name in cut:
        print(f"tdct-bringup: {name}: the middleware's teardown of its DDS participant hung "
              f"and was cut after {teardown_watchdog.LIMIT:g} s (Fast DDS 2.14 livelock, "
              "eProsima/Fast-DDS#6513); the node had finished its own shutdown (stacks in "
              f"{suite.logs / (name + '.log')})", file=sys.stderr, flush=True)
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT) and n not in cut}
    return bad, cut


def _watch_for_twins(domain: int, interrupted: threading.Event) -> list[str]:
    """Look (in a thread, for the first 30 s) for a second suite that started with this one:
    the list fills with the names found twice, and the run is refused."""
    twins: list[str] = []

    def look() -> None:
        found = twin_nodes(domain, list(NODE_NAMES), 30.0, interrupted)
        if found:
            print(f"tdct-bringup: another suite runs on ROS_DOMAIN_ID {domain} (two of each "
                  f"of {', '.join(found)}): refusing (results would mix); use --domain-id",
                  file=sys.stderr, flush=True)
            twins.extend(found)
            interrupted.set()  # ends the run's wait loops; the exit is not 0

    threading.Thread(target=look, name="twin-check", daemon=True).start()
    return twins


def _run_experiment(suite: Suite, args, out: Path, interrupted: threading.Event,
                    twins: list[str] | None = None) -> int:
    import rclpy  # noqa: PLC0415 - only this path needs ROS in-process
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415
    from rclpy.parameter import Parameter  # noqa: PLC0415

    from .experiment_runner import ExperimentRunner  # noqa: PLC0415

    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=rclpy.SignalHandlerOptions.NO)
    summary = out / "summary.csv"
    remaps = (["--ros-args", *sim_remaps(suite.run_id)] if suite.run_id and suite.simulate
              else None)
    runner = ExperimentRunner(context=ctx, cli_args=remaps, parameter_overrides=[
        Parameter("experiment", value=str(args.experiment)),
        Parameter("output", value=str(summary)),
        Parameter("max_cases", value=int(args.max_cases)),
        Parameter("simulated_payload", value=bool(suite.simulate))])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(runner)
    stopping = threading.Event()

    def spin_until_stopped() -> None:
        try:
            executor.spin()
        except Exception:  # rclpy can raise from a wait set torn down at shutdown
            if not stopping.is_set():
                raise

    spin = threading.Thread(target=spin_until_stopped, daemon=True)
    spin.start()
    reason = ""
    try:
        while not runner.finished.wait(0.5):
            if interrupted.is_set():
                reason = ("another suite on the domain: " + ", ".join(twins) if twins
                          else "stopped by signal")
                print(f"tdct-bringup: {reason}", file=sys.stderr)
                break
            dead = suite.dead()
            if dead:
                reason = ", ".join(f"{n} died (exit code {suite.procs[n].returncode})"
                                   for n in dead)
                print(f"tdct-bringup: {reason} during the experiment", file=sys.stderr)
                break
    finally:
        runner.stop(reason)  # the running case fails with the reason, finished ones stay
        runner.finished.wait(10.0)  # (its case ends at the next wait and is recorded)
        stopping.set()
        executor.shutdown(timeout_sec=5.0)
        spin.join(timeout=5.0)
        runner.destroy_node()
        rclpy.try_shutdown(context=ctx)
    for name in runner.names:
        results = list(runner.results[name])
        print(f"== {name}", flush=True)
        print(runner.modules[name].format_table(results), flush=True)
        path = runner.output_file(name)
        if results and path is not None:
            print(f"tdct-bringup: summary {path}")
    return 0 if runner.complete() else 1


if __name__ == "__main__":
    raise SystemExit(main())
