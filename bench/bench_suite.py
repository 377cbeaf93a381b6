#!/usr/bin/env python3
"""Benchmark of the whole simulated suite: CPU per node, start-up, topic rates (not a test).

    .venv/bin/python bench/bench_suite.py [--runs 3] [--window 30] [--settle 10]
                                          [--table3 CASES] [--json FILE]

Each run starts ``tdct-bringup --experiment none`` (or, with ``--table3 N``, a Table 3 run
of N cases) on a private domain and measures, from outside the suite:

* start-up: seconds from bringup's exec until each node's first OK on ``/diagnostics``
  (and until every node is OK);
* CPU per node process, in cores (utime + stime from ``/proc/<pid>/stat`` over the window,
  after ``--settle`` s once every node is up), and inside each process the share of its
  threads named ``sim-*``: the in-process wire-level simulators (the simulated devices, which
  a rig does not run), so the driver code a rig runs is costed apart from them;
* message rates of the main topics over a second window (raw subscriptions, so this
  benchmark does not deserialize; the CPU window runs without them).

Figures are medians over ``--runs`` with [min, max]. The machine's load average is printed,
and a speed probe (a fixed single-thread workload timed every 2 s during each window): this
host's CPU speed varies by up to 2.5x within an hour, so compare only runs taken side by side.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy

from suite_tools import STATUS_PREFIX, SUITE, DiagWatcher, start_bringup, stop

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
CLK_TCK = os.sysconf("SC_CLK_TCK")

# the nodes the suite starts, each ready at its statuses' first OK
READY = {n: STATUS_PREFIX[n] for n in SUITE}
TOPICS = {  # topic: type, for the rate window
    "/tdct/tendons/joint_states": "sensor_msgs/msg/JointState",
    "/tdct/insertion/joint_states": "sensor_msgs/msg/JointState",
    "/tdct/force/tendon_1": "geometry_msgs/msg/WrenchStamped",
    "/tdct/shape/measured": "tdct_msgs/msg/RobotShape",
    "/tdct/shape/predicted": "tdct_msgs/msg/RobotShape",
    "/tdct/model/tip_wrench_estimate": "geometry_msgs/msg/WrenchStamped",
    "/tdct/shape/error": "tdct_msgs/msg/ShapeError",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


def _children(pid: int) -> dict[int, str]:
    """pid -> executable name of the direct children of ``pid``."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        names = [Path(a.decode()).name for a in argv[:2] if a]
        name = next((n for n in names if n in READY), names[-1] if names else entry)
        out[int(entry)] = name
    return out


def _ticks(stat_path: str) -> int:
    fields = Path(stat_path).read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15)


def _cpu_sample(pid: int) -> tuple[int, int, dict[str, int]]:
    """(process ticks, ticks of its threads named sim-*, ticks per thread name)."""
    total = _ticks(f"/proc/{pid}/stat")
    sim = 0
    threads: dict[str, int] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        tids = []
    for tid in tids:
        try:
            comm = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            ticks = _ticks(f"/proc/{pid}/task/{tid}/stat")
        except OSError:
            continue
        threads[comm] = threads.get(comm, 0) + ticks
        if comm.startswith("sim-"):
            sim += ticks
    return total, sim, threads


class Watcher(DiagWatcher):
    """/diagnostics (first OK per status) and, on demand, raw counts of the main topics."""

    def __init__(self, domain: int) -> None:
        self.counts: dict[str, int] = {}
        self._subs = []
        self._lock = threading.Lock()
        super().__init__(domain, "_bench_suite")

    def count_topics(self) -> None:
        import importlib  # noqa: PLC0415

        def get_message(typ: str):
            pkg, _, name = typ.split("/")
            return getattr(importlib.import_module(f"{pkg}.msg"), name)

        for topic, typ in TOPICS.items():
            if topic == "/diagnostics":
                continue
            self.counts[topic] = 0

            def cb(_data, t=topic) -> None:
                with self._lock:
                    self.counts[t] += 1
            self._subs.append(self.node.create_subscription(
                get_message(typ), topic, cb,
                QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True))

    def snapshot_counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counts)


def one_run(args, domain: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix="bench_suite_"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [str(BIN / "tdct-bringup"), "--domain-id", str(domain), "--out", str(out)]
    if args.table3:
        cmd += ["--experiment", "table3", "--max-cases", str(args.table3)]
    else:
        cmd += ["--experiment", "none", "--duration",
                str(args.startup_timeout + args.settle + 2 * args.window + 30)]
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    t0 = time.monotonic()
    proc, _ = start_bringup(cmd, env)
    watcher = Watcher(domain)
    result: dict = {"domain": domain}
    try:
        deadline = t0 + args.startup_timeout
        while time.monotonic() < deadline and not all(
                watcher.when(s) is not None for s in READY.values()):
            time.sleep(0.05)
        result["startup"] = {n: (None if (t := watcher.when(s)) is None else t - t0)
                             for n, s in READY.items()}
        up = [v for v in result["startup"].values() if v is not None]
        result["suite_up"] = max(up) if len(up) == len(READY) else None
        time.sleep(args.settle)
        pids = _children(proc.pid)
        before = {p: _cpu_sample(p) for p in pids}
        t_a = time.monotonic()
        probe = ProbeDuring()
        probe.start()
        time.sleep(args.window)
        t_b = time.monotonic()
        result["probe_ms"] = probe.finish()
        cpu = {}
        for p, name in pids.items():
            try:
                total, sim, threads = _cpu_sample(p)
            except OSError:
                continue
            span = (t_b - t_a) * CLK_TCK
            cpu[name] = {"cores": (total - before[p][0]) / span,
                         "sim_cores": (sim - before[p][1]) / span,
                         "threads": {t: (v - before[p][2].get(t, 0)) / span
                                     for t, v in threads.items()}}
        result["cpu"] = cpu
        result["levels"] = dict(watcher.levels)
        if not args.table3:
            watcher.count_topics()
            time.sleep(2.0)  # discovery
            c0, ta = watcher.snapshot_counts(), time.monotonic()
            time.sleep(min(args.window, 10.0))
            c1, tb = watcher.snapshot_counts(), time.monotonic()
            result["rates"] = {t: (c1[t] - c0[t]) / (tb - ta) for t in c1}
        result["loadavg"] = os.getloadavg()
    finally:
        stop(proc, timeout=30)
        watcher.close()
    result["exit"] = proc.returncode
    return result


# ms the speed probe takes on this host at full speed (the fastest of 12 runs over 2026-12-24,
# with the suite running). Not a normalisation: the suite's total moved with the probe, but
# not in proportion (0.09-0.13 cores per probe ms over probes of 3.3-12.3 ms), so only runs
# with similar probes compare
PROBE_FULL_SPEED_MS = 3.4


def speed_probe(reps: int = 3) -> float:
    """ms of a fixed single-thread workload like the nodes' (interpreted loops, small numpy
    arrays), the median of ``reps``: how fast this machine runs right now."""
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        s = 0
        for i in range(100_000):
            s += i * i
        a = np.arange(64.0)
        for _ in range(500):
            a = np.sqrt(a * a + 1.0)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


class ProbeDuring(threading.Thread):
    """The speed probe every ``period`` s while a window runs (~15 ms of one core each time,
    in this process): the mean says how fast the machine ran during the window."""

    def __init__(self, period: float = 2.0) -> None:
        super().__init__(name="speed-probe", daemon=True)
        self.period = period
        self.samples: list[float] = []
        self._done = threading.Event()

    def run(self) -> None:
        while not self._done.wait(self.period):
            self.samples.append(speed_probe())

    def finish(self) -> float:
        self._done.set()
        self.join()
        return statistics.fmean(self.samples) if self.samples else math.nan


def _med(values: list[float]) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{statistics.median(values):.3f} [{min(values):.3f}, {max(values):.3f}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--window", type=float, default=30.0, help="CPU window, s")
    ap.add_argument("--settle", type=float, default=10.0, help="s after start-up, before it")
    ap.add_argument("--startup-timeout", type=float, default=60.0)
    ap.add_argument("--table3", type=int, default=0,
                    help="measure during a Table 3 run of this many cases instead of idle")
    ap.add_argument("--threads", action="store_true", help="print the busiest threads")
    ap.add_argument("--json", type=Path, default=None, help="write every run's figures here")
    args = ap.parse_args(argv)

    runs = []
    for i in range(args.runs):
        domain = random.randint(150, 230)
        r = one_run(args, domain)
        runs.append(r)
        total = sum(v["cores"] for v in r["cpu"].values())
        print(f"run {i + 1}/{args.runs}: domain {domain}, suite up "
              f"{r['suite_up'] if r['suite_up'] is None else round(r['suite_up'], 2)} s, "
              f"total {total:.3f} cores, load average {r['loadavg'][0]:.2f}, speed probe "
              f"{r['probe_ms']:.2f} ms", flush=True)
    what = f"Table 3 ({args.table3} cases)" if args.table3 else "idle simulated suite"
    print(f"\n{what}: CPU per node (cores: median [min, max] over {len(runs)} runs, "
          f"{args.window:g} s windows), of it in-process simulators; start-up to first OK")
    names = sorted({n for r in runs for n in r["cpu"]},
                   key=lambda n: -statistics.median(r["cpu"].get(n, {"cores": 0})["cores"]
                                                    for r in runs))
    print(f"  {'node':<26s} {'cores':<24s} {'simulators':<24s} {'start-up s':<24s}")
    for n in names:
        cores = [r["cpu"][n]["cores"] for r in runs if n in r["cpu"]]
        sims = [r["cpu"][n]["sim_cores"] for r in runs if n in r["cpu"]]
        ups = [r["startup"].get(n) for r in runs]
        print(f"  {n:<26s} {_med(cores):<24s} {_med(sims):<24s} {_med(ups):<24s}")
    totals = [sum(v["cores"] for v in r["cpu"].values()) for r in runs]
    sims = [sum(v["sim_cores"] for v in r["cpu"].values()) for r in runs]
    print(f"  {'total':<26s} {_med(totals):<24s} {_med(sims):<24s} "
          f"{_med([r['suite_up'] for r in runs]):<24s}")
    print(f"  speed probe during the windows {_med([r['probe_ms'] for r in runs])} ms (this "
          f"host at full speed: {PROBE_FULL_SPEED_MS} ms; a run with a larger probe ran on a "
          "slower machine)")
    if not args.table3:
        print("\n  topic rates (messages/s, median [min, max])")
        for t in TOPICS:
            vals = [r["rates"].get(t) for r in runs if "rates" in r and t in r["rates"]]
            if vals:
                print(f"  {t:<40s} {_med(vals)}")
    if args.threads:
        print("\n  busiest threads per node (cores, last run)")
        for n in names:
            th = runs[-1]["cpu"].get(n, {}).get("threads", {})
            top = sorted(th.items(), key=lambda kv: -kv[1])[:5]
            print(f"  {n:<26s} " + ", ".join(f"{t} {v:.3f}" for t, v in top))
    not_ok = {n: lv for r in runs for n, lv in r["levels"].items() if lv != 0}
    if not_ok:
        print(f"\n  statuses not OK at the end of a window: {not_ok}")
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
