#!/usr/bin/env python3
"""Start-up of every node and of the simulated suite, and where it goes (not a test).

    .venv/bin/python bench/bench_startup.py [--runs 5] [--nodes model_node,...] [--no-suite]
                                            [--phases] [--cold] [--signals [--plain]]

Per node: the executable started alone, as ``tdct-bringup`` starts it (this interpreter,
``lib/tdct_ros/<node>``, the installed ``sim.yaml``, ``simulate:=true`` for the drivers) on a
private domain; seconds from its exec until

* *ready*: its first status on ``/diagnostics`` (built and spinning: a node alone may stay
  WARN, e.g. the model waiting for actuation, the FBGS node for the simulated rig), and
* *OK*: its first OK status, where it reaches one alone;

then its exit after SIGINT. Suite: ``tdct-bringup --experiment none`` until every node's
first OK (``bench_suite.py`` does the same with its CPU window).

``--phases`` splits one node's start-up from inside (a wrapper runs the node's ``main`` with
``run_node``'s factory timed): interpreter start until the first line (``python -c pass``
alone is printed too), the imports (``python -X importtime``: the top packages by self time),
``rclpy.init`` + building the node (numba kernels from their cache, the model's warm-up
solve, the simulators' first steps), and building until the first ``/diagnostics`` seen from
outside (the first timer period, DDS discovery). ``--cold`` first points ``NUMBA_CACHE_DIR``
at an empty directory: what a first run without a kernel cache costs.

``--signals``: Ctrl-C at any moment, the full grid: for each of 22 delays (0.05-8 s after
exec) every executable is started (side by side, signals held as tdct-bringup starts them;
``--plain``: as ``ros2 launch`` does, which leaves the interpreter's first moments to the
default disposition) and stopped at that delay, in one of four ways (SIGINT, SIGINT twice,
SIGTERM, SIGINT + SIGTERM; rotating); the table gives, per executable, the exit codes, the
seconds from the signal to its exit (median, max), tracebacks seen and what the nodes said.

Median [max] over ``--runs``; the machine's load average is printed (2 cores shared: compare
only runs taken side by side).
"""

from __future__ import annotations

import argparse
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from suite_tools import STATUS_PREFIX, SUITE, DiagWatcher, start_bringup, stop

from tdct_ros import bringup, installed

BIN = Path(sys.executable).parent
# executables that take `simulate` (the drivers), as bringup starts them
SIMULATED = {name for name, takes_sim in bringup.NODES if takes_sim}

# Runs a node's main() with run_node's factory timed (--phases); prints PHASE lines.
PHASE_WRAPPER = r"""
import sys, time
t_first = time.monotonic()
exe, argv = sys.argv[1], sys.argv[2:]
sys.argv = [exe, *argv]                     # so tdct_ros treats it as that node executable
import importlib
mod = importlib.import_module("tdct_ros." + exe)
t_imported = time.monotonic()
real = mod.run_node
def timed(factory, *a, **k):
    def build():
        t0 = time.monotonic()
        node = factory()
        print(f"PHASE build_start {t0:.6f} built {time.monotonic():.6f}", file=sys.stderr,
              flush=True)
        return node
    return real(build, *a, **k)
mod.run_node = timed
print(f"PHASE first {t_first:.6f} imported {t_imported:.6f}", file=sys.stderr, flush=True)
mod.main()
"""


def _env(domain: int, extra: dict[str, str] | None = None) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                **(extra or {}))


def _node_cmd(name: str, out: Path) -> list[str]:
    cmd = ["--ros-args", "--params-file", str(installed.config_file("sim.yaml"))]
    if name in SIMULATED:
        cmd += ["-p", "simulate:=true"]
    if name == "recorder_node":
        cmd += ["-p", f"output_dir:={out}", "-p", "bag_name:=bag"]
    return cmd


def one_node(name: str, timeout: float, ok_wait: float, extra_env=None,
             phases: bool = False) -> dict:
    domain = random.randint(150, 230)
    out = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    watcher = DiagWatcher(domain, "_bench_startup")
    if phases:
        cmd = [sys.executable, "-c", PHASE_WRAPPER, name, *_node_cmd(name, out)]
    else:
        cmd = [sys.executable, str(installed.executable(name)), *_node_cmd(name, out)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=_env(domain, extra_env), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    prefix = STATUS_PREFIX[name]
    r: dict = {"load": os.getloadavg()[0]}
    try:
        deadline = t0 + timeout
        while time.monotonic() < deadline and watcher.when(prefix, False) is None:
            time.sleep(0.01)
        ready = watcher.when(prefix, False)
        r["ready"] = None if ready is None else ready - t0
        end = time.monotonic() + ok_wait
        while time.monotonic() < end and watcher.when(prefix, True) is None:
            time.sleep(0.02)
        ok = watcher.when(prefix, True)
        r["ok"] = None if ok is None else ok - t0
    finally:
        r["exit_s"], r["code"] = stop(proc)
        err = proc.stderr.read()
        watcher.close()
    if phases:
        marks = {}
        for line in err.splitlines():
            if line.startswith("PHASE "):
                f = line.split()[1:]
                marks.update({f[i]: float(f[i + 1]) - t0 for i in range(0, len(f), 2)})
        r["marks"] = marks
    r["traceback"] = "Traceback" in err
    return r


def _fmt(values: list[float | None]) -> str:
    got = [v for v in values if v is not None]
    if not got:
        return "-"
    miss = len(values) - len(got)
    return f"{statistics.median(got):.2f} [{max(got):.2f}]" + (f" ({miss} none)" if miss else "")


def bench_nodes(args) -> None:
    print(f"per node, alone (s from exec; median [max] of {args.runs}):")
    print(f"  {'node':<26s} {'ready (1st status)':<20s} {'first OK':<20s} "
          f"{'exit after SIGINT':<18s} exit codes")
    for name in args.nodes:
        runs = [one_node(name, args.timeout, args.ok_wait) for _ in range(args.runs)]
        codes = sorted({r["code"] for r in runs})
        print(f"  {name:<26s} {_fmt([r['ready'] for r in runs]):<20s} "
              f"{_fmt([r['ok'] for r in runs]):<20s} {_fmt([r['exit_s'] for r in runs]):<18s} "
              f"{codes}{' TRACEBACK' if any(r['traceback'] for r in runs) else ''} "
              f"(load {statistics.median(r['load'] for r in runs):.1f})", flush=True)


def bench_suite(args) -> None:
    ups, exits = [], []
    per: dict[str, list[float | None]] = {n: [] for n in SUITE}
    for _ in range(args.runs):
        domain = random.randint(150, 230)
        out = Path(tempfile.mkdtemp(prefix="bench_startup_suite_"))
        watcher = DiagWatcher(domain, "_bench_startup") if args.watch_first else None
        t0 = time.monotonic()
        proc, line = start_bringup([str(BIN / "tdct-bringup"), "--experiment", "none",
                                    "--domain-id", str(domain), "--out", str(out)],
                                   _env(domain))
        try:
            if watcher is None:  # (--watch-first: the watcher was there before: the window)
                watcher = DiagWatcher(domain, "_bench_startup")
            if "domain" not in line:
                print(f"  tdct-bringup said {line!r}", flush=True)
            deadline = t0 + args.timeout
            while time.monotonic() < deadline and any(
                    watcher.when(STATUS_PREFIX[n], True) is None for n in SUITE):
                time.sleep(0.02)
            for n in SUITE:
                w = watcher.when(STATUS_PREFIX[n], True)
                per[n].append(None if w is None else w - t0)
            got = [per[n][-1] for n in SUITE]
            ups.append(None if None in got else max(got))
        finally:
            dt, _code = stop(proc)
            exits.append(dt)
            if watcher is not None:
                watcher.close()
    print(f"\nsuite through tdct-bringup --experiment none (s from exec to each node's first OK; "
          f"median [max] of {args.runs}):")
    for n in SUITE:
        print(f"  {n:<26s} {_fmt(per[n])}")
    print(f"  {'every node OK':<26s} {_fmt(ups)}")
    print(f"  {'exit after SIGINT':<26s} {_fmt(exits)}  (load {os.getloadavg()[0]:.1f})")


def bench_phases(args) -> None:
    def bare(extra: dict[str, str]) -> float:
        times = []
        for _ in range(args.runs):
            t = time.monotonic()
            subprocess.run([sys.executable, "-c", "pass"], env=dict(os.environ, **extra),
                           check=True)
            times.append(time.monotonic() - t)
        return statistics.median(times)
    env_first = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    t = time.monotonic()
    subprocess.run([sys.executable, "-c", "pass"], env=env_first, check=True)
    print(f"python -c pass: {bare({}) * 1e3:.0f} ms (as tdct-bringup's children start); "
          f"{(time.monotonic() - t) * 1e3:.0f} ms from a shell (ros-wheels-bootstrapper's "
          "re-exec: two interpreter starts)")
    extra = None
    if args.cold:
        extra = {"NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="numba_cold_")}
    print(f"\nphases (s from exec, median of {args.runs}{', cold numba cache' if args.cold else ''})"
          ": first line | imported | rclpy.init done, building | built | 1st status seen")
    for name in args.nodes:
        runs = [one_node(name, args.timeout, 0.0, extra, phases=True) for _ in range(args.runs)]
        def med(key: str, runs=runs) -> str:
            v = [r["marks"].get(key) for r in runs if r["marks"].get(key) is not None]
            return f"{statistics.median(v):6.2f}" if v else "     -"
        print(f"  {name:<26s} {med('first')} | {med('imported')} | {med('build_start')} | "
              f"{med('built')} | {_fmt([r['ready'] for r in runs])}", flush=True)
        if args.cold:  # later nodes would find the kernels this one compiled
            extra = {"NUMBA_CACHE_DIR": tempfile.mkdtemp(prefix="numba_cold_")}
    print("\nimports (python -X importtime, one run each): top packages by self time, ms")
    for name in args.nodes:
        res = subprocess.run([sys.executable, "-X", "importtime", "-c",
                              f"import tdct_ros.{name}"], capture_output=True, text=True,
                             env=dict(os.environ, **(extra or {})))
        self_us: Counter = Counter()
        total = 0
        for line in res.stderr.splitlines():
            m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
            if m:
                self_us[m[4].split(".")[0]] += int(m[1])
                total += int(m[1])
        top = ", ".join(f"{k} {v / 1e3:.0f}" for k, v in self_us.most_common(6))
        print(f"  {name:<26s} {total / 1e3:5.0f} ms: {top}", flush=True)


SIGNAL_DELAYS = tuple(round(0.05 * (8.0 / 0.05) ** (i / 21), 3) for i in range(22))
WAYS = ((signal.SIGINT,), (signal.SIGINT, signal.SIGINT), (signal.SIGTERM,),
        (signal.SIGINT, signal.SIGTERM))


def bench_signals(args) -> None:
    from tdct_ros.bringup import popen_signals_held

    start = subprocess.Popen if args.plain else popen_signals_held
    rows: dict[str, list[tuple[float, int, float, bool, str]]] = {n: [] for n in args.nodes}
    for k, delay in enumerate(SIGNAL_DELAYS):
        domain = random.randint(150, 230)
        out = Path(tempfile.mkdtemp(prefix="bench_signals_"))
        procs, t0, sent, ended = {}, {}, {}, {}
        for i, name in enumerate(args.nodes):
            cmd = [sys.executable, str(installed.executable(name)), *_node_cmd(name, out)]
            if name == "experiment_runner":
                cmd += ["-p", f"output:={out / 'summary.csv'}"]
            procs[name] = start(cmd, env=_env(domain), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
            t0[name] = time.monotonic()
        while len(ended) < len(procs):
            now = time.monotonic()
            for i, (name, p) in enumerate(procs.items()):
                if name not in sent and now - t0[name] >= delay:
                    for j, sig in enumerate(WAYS[(i + k) % len(WAYS)]):
                        if j:
                            time.sleep(0.01)
                        if p.poll() is None:
                            p.send_signal(sig)
                    sent[name] = time.monotonic()
                if name in sent and name not in ended:
                    if p.poll() is not None:
                        ended[name] = time.monotonic()
                    elif time.monotonic() - sent[name] > 30.0:
                        p.kill()
                        p.wait()
                        ended[name] = float("inf")
            time.sleep(0.002)
        for i, (name, p) in enumerate(procs.items()):
            err = p.stderr.read()
            said = re.findall(r"stopped by \S+(?: \(\+\d+ more\))?( [^;]*)?;", err)
            rows[name].append((delay, p.returncode, ended[name] - sent[name],
                               "Traceback" in err or "Fatal Python" in err,
                               (said[-1].strip() or "running") if said else "-"))
        print(f"  delay {delay:5.2f} s: exit codes "
              f"{sorted({r[-1][1] for r in rows.values()})}", flush=True)
    how = "plain exec (as ros2 launch)" if args.plain else "signals held (as tdct-bringup)"
    print(f"\nCtrl-C at {len(SIGNAL_DELAYS)} delays {SIGNAL_DELAYS[0]}-{SIGNAL_DELAYS[-1]} s "
          f"after exec, {how}; s from the signal to the exit:")
    print(f"  {'executable':<26s} {'exit codes':<14s} {'median':>7s} {'max':>7s} "
          f"{'tracebacks':>10s}  stopped while")
    for name, rs in rows.items():
        times = [r[2] for r in rs]
        phases = Counter(r[4] for r in rs)
        print(f"  {name:<26s} {str(sorted({r[1] for r in rs})):<14s} "
              f"{statistics.median(times):7.2f} {max(times):7.2f} {sum(r[3] for r in rs):10d}  "
              + ", ".join(f"{k} {v}" for k, v in phases.most_common()))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--nodes", default=",".join(STATUS_PREFIX),
                    help="comma-separated executables (default: every node)")
    ap.add_argument("--no-suite", action="store_true", help="nodes alone only")
    ap.add_argument("--no-nodes", action="store_true", help="the suite only")
    ap.add_argument("--watch-first", action="store_true",
                    help="suite: the watcher joins the domain before tdct-bringup starts (a "
                         "domain in use: bringup looks at the graph for its window)")
    ap.add_argument("--phases", action="store_true", help="where the start-up goes, per node")
    ap.add_argument("--cold", action="store_true", help="--phases without a numba cache")
    ap.add_argument("--signals", action="store_true",
                    help="Ctrl-C at 22 delays after exec on every executable")
    ap.add_argument("--plain", action="store_true",
                    help="--signals with the nodes started as ros2 launch does")
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--ok-wait", type=float, default=3.0,
                    help="s after ready to wait for a node's first OK")
    args = ap.parse_args(argv)
    args.nodes = [n for n in args.nodes.split(",") if n]
    unknown = set(args.nodes) - set(STATUS_PREFIX)
    if unknown:
        ap.error(f"unknown node(s) {sorted(unknown)}")
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    if args.signals:
        bench_signals(args)
        return 0
    if args.phases or args.cold:
        bench_phases(args)
        return 0
    if not args.no_nodes:
        bench_nodes(args)
    if not args.no_suite:
        bench_suite(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
