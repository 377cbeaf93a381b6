#!/usr/bin/env python3
"""Benchmark of the TDCT model: prints median and p95 wall times (not a test).

    .venv/bin/python bench/bench_model.py [--repeat N] [--params FILE] [--set KEY=VALUE ...]

Measured: cold forward solve (no guess), warm-started forward solve (guess = the solution
1 mm of insertion away), both also without the stability verdict (``stability=False``), a
chain of warm solves along a tension ramp (0.4 N steps: 20 N/s at 50 Hz), with the secant
predictor and with the shift predictor alone, the same for the smooth actuation stream of
``bench/bench_ros.py``, the shooting passes each takes (independent
of the machine's speed), exact compliance (propagated tangents, given the solved shape) and
finite-difference compliance (6 warm re-solves), each at several depths and tensions; the
paper's 60-case Table 3 grid and the 176-case Fig 9 sweep (warm-started Sweep). The JIT is
warmed up first. The paper's MATLAB solver took 0.82 +- 0.04 s per solve.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tdct_model import TDCTModel, compliance, compliance_fd, load_params  # noqa: E402
from tdct_model.paper_analyses import (  # noqa: E402
    FIG9_DEPTHS,
    FIG9_TENSIONS,
    Sweep,
    table3,
    tendon_tensions,
    tip_weight,
)

PAPER_SOLVE_S = 0.82
DEPTHS = (0.0, 0.04, 0.08, 0.12, 0.16)
CASES = ((0.0, 0.0), (5.0, 0.02), (10.0, 0.05))  # (tension on tendon 1 N, tip mass kg)


def stats(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples)
    return float(np.median(a)), float(np.percentile(a, 95))


def fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.3f} ms"
    return f"{seconds:8.3f} s "


def report(name: str, samples: list[float], per: int | None = 1) -> None:
    """``per``: forward solves the sample stands for (None: no comparison with the paper)."""
    med, p95 = stats(samples)
    line = f"  {name:<38s} median {fmt(med)}   p95 {fmt(p95)}   n={len(samples):<5d}"
    if per:
        line += f" vs paper {PAPER_SOLVE_S * per:g} s: {PAPER_SOLVE_S * per / med:,.0f}x faster"
    print(line)


def forget_predecessor(result):
    """``result`` without the record of the result it was warm started from: the next warm
    start from it uses the shift predictor alone (a bench-only A/B of the secant)."""
    derivs = copy.copy(result._derivs)
    derivs.origin = None
    return dataclasses.replace(result, _derivs=derivs)


def smooth_stream(model, shift_only: bool, n: int = 600) -> tuple[list[float], float]:
    """The actuation stream of ``bench/bench_ros.py`` (tendon 1 at 2 + 2 sin, depth
    50 + 30 sin mm, one sample per ms), each solve warm from the one before: the times
    and the mean residual passes per solve (the first 10 left out)."""
    prev, times, passes = None, [], []
    for k in range(n):
        tau = [2.0 + 2.0 * np.sin(k * 0.01), 0.5, 0.0, 0.3]
        depth = 0.05 + 0.03 * np.sin(k * 0.003)
        guess = forget_predecessor(prev) if shift_only and prev is not None else prev
        t0 = time.perf_counter()
        prev = model.solve(tau, depth, guess=guess)
        times.append(time.perf_counter() - t0)
        passes.append(prev.iterations + 1)
    return times[10:], float(np.mean(passes[10:]))


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=50, help="repeats per single-solve case")
    ap.add_argument("--grid-repeat", type=int, default=10, help="repeats of the grids")
    ap.add_argument("--params", default=None)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    model = TDCTModel(load_params(args.params, args.set or None))
    r = model.solve([1, 0, 0, 0], 0.05)
    compliance(model, result=r)
    compliance_fd(model, result=r)
    jit = time.perf_counter() - t0

    print("TDCT model benchmark")
    print(f"  python {platform.python_version()}, numpy {np.__version__}, "
          f"{os.cpu_count()} CPUs, {platform.machine()}; steps={model.params.steps}")
    print(f"  import + JIT warm-up (first solve + compliance): {jit:.2f} s")
    print(f"  single solves over depths {', '.join(f'{d * 1e3:g}' for d in DEPTHS)} mm x "
          f"(tension N, tip mass g) {', '.join(f'({t:g}, {m * 1e3:g})' for t, m in CASES)}")
    print(f"  paper (MATLAB, i9 2.3 GHz): {PAPER_SOLVE_S} s per forward solve")
    print()

    cold, warm, exact, fd, exact_solve = [], [], [], [], []
    cold_nv, warm_nv = [], []
    pass_res, pass_full = [], []  # one shooting pass at the solution: residual-only, full
    ramp, ramp_shift = [], []
    passes = {"cold": [], "warm": [], "ramp": [], "ramp_shift": []}
    unconverged = 0
    for tension, mass in CASES:
        tau = tendon_tensions(model, tension, 1)
        f = tip_weight(mass)
        for d in DEPTHS:
            nb = d - 0.001 if d > 0 else 0.001
            neighbour = model.solve(tau, nb, tip_force=f)
            res = model.solve(tau, d, tip_force=f)
            unconverged += (not res.converged) + (not neighbour.converged)
            # passes: Newton's full passes (its iterations + the first), Broyden's residual
            # passes (its steps + the first); the machine-independent cost of each
            passes["cold"].append(res.iterations + 1)
            passes["warm"].append(model.solve(tau, d, tip_force=f, guess=neighbour).iterations
                                  + 1)
            # the model node's stream: tension ramping at 20 N/s, states at 50 Hz (0.4 N
            # apart), each solve warm from the one before (a chain of 5 from the cold solve,
            # so the verdict is checked anew as often as in the node); and the same chain
            # with each result's predecessor forgotten (the shift predictor alone)
            for _ in range(max(1, args.repeat // 5)):
                for key, out in (("ramp", ramp), ("ramp_shift", ramp_shift)):
                    prev = res
                    for k in range(1, 6):
                        t_k = tendon_tensions(model, tension + 0.4 * k, 1)
                        if key == "ramp_shift":
                            prev = forget_predecessor(prev)
                        t0 = time.perf_counter()
                        prev = model.solve(t_k, d, tip_force=f, guess=prev)
                        out.append(time.perf_counter() - t0)
                        if _ == 0:
                            passes[key].append(prev.iterations + 1)
            cold += timed(lambda tau=tau, d=d, f=f: model.solve(tau, d, tip_force=f),
                          args.repeat)
            warm += timed(lambda tau=tau, d=d, f=f, g=neighbour:
                          model.solve(tau, d, tip_force=f, guess=g), args.repeat)
            # the same without the stability verdict (interleaved: same machine state)
            cold_nv += timed(lambda tau=tau, d=d, f=f: model.solve(tau, d, tip_force=f,
                                                                   stability=False),
                             args.repeat)
            warm_nv += timed(lambda tau=tau, d=d, f=f, g=neighbour:
                             model.solve(tau, d, tip_force=f, guess=g, stability=False),
                             args.repeat)
            split, no_moment = model.split(d), np.zeros(3)
            for tangents, out in ((False, pass_res), (True, pass_full)):
                out += timed(lambda res=res, d=d, f=f, split=split, tangents=tangents:
                             model._evaluate(res.base_wrench, res.tensions, d, f, no_moment,
                                             model._g, split, tangents=tangents), args.repeat)
            exact += timed(lambda res=res: compliance(model, result=res), args.repeat)
            exact_solve += timed(lambda tau=tau, d=d, f=f, g=neighbour: compliance(
                model, result=model.solve(tau, d, tip_force=f, guess=g)), args.repeat)
            fd += timed(lambda res=res: compliance_fd(model, result=res),
                        max(args.repeat // 5, 3))
    print("per call")
    report("cold forward solve", cold)
    report("warm forward solve (guess 1 mm away)", warm)
    report("cold, without the stability verdict", cold_nv)
    report("warm, without the stability verdict", warm_nv)
    print(f"  warm / cold (median): {statistics.median(warm) / statistics.median(cold):.2f} "
          f"(goal <= 0.35); without the verdict "
          f"{statistics.median(warm_nv) / statistics.median(cold_nv):.2f}")
    print(f"  stability verdict overhead (median): cold "
          f"{100 * (statistics.median(cold) / statistics.median(cold_nv) - 1):+.1f} %, warm "
          f"{100 * (statistics.median(warm) / statistics.median(warm_nv) - 1):+.1f} % "
          "(goal <= 20 %)")
    report("warm, tension stream (0.4 N steps)", ramp)
    report("  the same, shift predictor only", ramp_shift)
    sine = {key: smooth_stream(model, key == "shift") for key in ("secant", "shift")}
    report("warm, smooth stream (bench_ros' sine)", sine["secant"][0])
    report("  the same, shift predictor only", sine["shift"][0])
    print(f"  passes per solve (median [max]): cold {statistics.median(passes['cold']):g} "
          f"[{max(passes['cold'])}] full, warm {statistics.median(passes['warm']):g} "
          f"[{max(passes['warm'])}] residual-only, tension stream "
          f"{statistics.median(passes['ramp']):g} [{max(passes['ramp'])}] "
          f"(shift only {statistics.median(passes['ramp_shift']):g} "
          f"[{max(passes['ramp_shift'])}]; mean {np.mean(passes['ramp']):.2f} vs "
          f"{np.mean(passes['ramp_shift']):.2f}) (a stream solve's verdict check is a full "
          f"pass); smooth stream mean {sine['secant'][1]:.2f} vs {sine['shift'][1]:.2f}")
    report("one pass, residual only", pass_res, per=None)
    report("one pass with the 6 tangent columns", pass_full, per=None)
    print(f"    residual-only / full (median): "
          f"{statistics.median(pass_res) / statistics.median(pass_full):.2f}")
    report("exact compliance (given the shape)", exact, per=None)
    report("exact compliance incl. warm solve", exact_solve)
    report("FD compliance (6 warm re-solves)", fd, per=None)

    rows: list = []

    def run_table3() -> None:
        rows[:] = table3(model)

    t3 = timed(run_table3, args.grid_repeat)
    t3_ok = sum(r.converged for r in rows)
    t3_res = max(r.residual for r in rows)

    def run_fig9() -> None:
        rows[:] = list(Sweep(model, FIG9_TENSIONS, FIG9_DEPTHS, (0.0,)))

    f9 = timed(run_fig9, args.grid_repeat)
    f9_ok = sum(r.converged for r in rows)
    f9_res = max(r.residual for r in rows)
    print("grids (warm-started Sweep, whole grid per sample)")
    report(f"Table 3 grid, 60 cases ({t3_ok}/60 conv.)", t3, per=60)
    report(f"Fig 9 sweep, 176 cases ({f9_ok}/176 conv.)", f9, per=176)
    print(f"  per case: Table 3 {fmt(statistics.median(t3) / 60).strip()}, "
          f"Fig 9 {fmt(statistics.median(f9) / 176).strip()}; max residual "
          f"{max(t3_res, f9_res):.1e} N")
    if unconverged:
        print(f"  WARNING: {unconverged} single solves did not converge")
    print("targets (issue 2): warm <= 1 ms, cold <= 3 ms, compliance <= 3 ms, Table 3 < 0.5 s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
