#!/usr/bin/env python3
"""Benchmark of design studies: the same 10^4-solve design sweep serially and on Dask.

    .venv/bin/python bench/bench_studies.py [--repeat N] [--workers W] [--designs D]

A design sweep of D x D designs (body Young's modulus x backbone outer diameter; default
10 x 10) with a 10 tension x 10 depth grid each (tendon 1, no tip mass): 10^4 forward
solves. Run with ``--scheduler none`` (in-process) and ``local`` (a LocalCluster of W
single-threaded worker processes, default 2), ``repeat`` times each, alternating; prints
median and range of the wall time side by side (the study on a started cluster whose
workers have loaded the numba kernels; the start-up and warm-up, a fixed cost per cluster,
separately), and checks that the rows are identical. Also the CPU seconds of the serial
run and of the busiest worker: on a shared machine their ratio is the speed-up free
cores would give, where the wall times mostly measure the neighbours. Not a test: the machine is shared, timings are noisy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from distributed import Client  # noqa: E402

from tdct_model import load_params  # noqa: E402
from tdct_model.studies import Vary, local_cluster, run_study, warm_numba  # noqa: E402


def _key(r: dict) -> tuple:
    return (r["design"], r["tension_1"], r["depth"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--designs", type=int, default=10, help="values per varied key")
    args = ap.parse_args()
    base = load_params()
    n = args.designs
    varies = [Vary("body_youngs_modulus", tuple(np.linspace(0.7e6, 1.0e6, n).tolist())),
              Vary("backbone_outer_diameter", tuple(np.linspace(1.2e-3, 2.0e-3, n).tolist()))]
    spec = {"tensions": np.linspace(0.0, 10.0, 10).tolist(),
            "depths": np.linspace(0.0, 0.16, 10).tolist(), "tip_masses": [0.0], "tendon": 1}
    solves = n * n * len(spec["tensions"]) * len(spec["depths"])
    warm_numba()
    print(f"design sweep: {n * n} designs x {len(spec['tensions'])} tensions x "
          f"{len(spec['depths'])} depths = {solves} solves; {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    serial_t, local_t, start_t = [], [], []
    serial_cpu, worker_cpu = [], []
    reference = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        c0 = time.process_time()
        rows = sorted(run_study("sweep", spec, base, varies, scheduler="none"), key=_key)
        serial_cpu.append(time.process_time() - c0)
        serial_t.append(time.perf_counter() - t0)
        reference = reference or rows
        assert rows == reference
        t0 = time.perf_counter()
        with local_cluster(args.workers) as cluster, Client(cluster) as client:
            client.run(warm_numba)  # what the study's worker plugin does first
            cpu0 = client.run(time.process_time)
            t1 = time.perf_counter()
            got = sorted(run_study("sweep", spec, base, varies,
                                   scheduler=cluster.scheduler_address), key=_key)
            t2 = time.perf_counter()
            cpu1 = client.run(time.process_time)
            # the busiest worker's CPU seconds: the wall time on free cores
            worker_cpu.append(max(cpu1[w] - cpu0[w] for w in cpu0))
        start_t.append(t1 - t0)
        local_t.append(t2 - t1)
        assert got == reference, "local rows differ from the serial rows"

    def fmt(ts: list[float]) -> str:
        return f"{statistics.median(ts):7.2f} s  [{min(ts):.2f} .. {max(ts):.2f}]"

    print(f"{'':28s} median     [range] over {args.repeat} runs")
    print(f"{'--scheduler none':28s} {fmt(serial_t)}")
    print(f"{f'--scheduler local ({args.workers} w)':28s} {fmt(local_t)}   "
          f"(+ cluster start and kernel warm-up {fmt(start_t).strip()})")
    sp = [s / ll for s, ll in zip(serial_t, local_t, strict=True)]
    print(f"speed-up (paired runs): median {statistics.median(sp):.2f}x "
          f"[{min(sp):.2f} .. {max(sp):.2f}]; incl. start-up "
          f"{statistics.median(serial_t) / statistics.median([a + b for a, b in zip(local_t, start_t, strict=True)]):.2f}x")
    cs = [a / b for a, b in zip(serial_cpu, worker_cpu, strict=True)]
    print(f"CPU seconds: serial {fmt(serial_cpu).strip()}, busiest worker "
          f"{fmt(worker_cpu).strip()}: speed-up on free cores {statistics.median(cs):.2f}x "
          f"[{min(cs):.2f} .. {max(cs):.2f}]")
    print(f"rows identical to serial: yes ({len(reference)} rows); "
          f"per solve serial {statistics.median(serial_t) / solves * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
