#!/usr/bin/env python3
"""Benchmark of tip-load estimation from shape: prints median and p95 wall times (not a test).

    .venv/bin/python bench/bench_load_estimate.py [--repeat N]

Shapes of the perturbed robot (body E +2 %, tendon offset -0.1 mm) at 50 points with 0.2 mm
noise, tendon 1 at 0/5/10 N, depths 0/40/80/120 mm, payloads 0/20/40/60 g. ``cold``: no guess
(a single estimate); ``warm``: started from the previous frame's estimate of the same payload
(what the model node does on the FBGS stream; the goal is <= 5 ms so it keeps up with 200 Hz).
Also the mass error over the grid. The JIT is warmed up first.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tdct_model import TDCTModel, load_params  # noqa: E402
from tdct_model.load_estimate import estimate_tip_load  # noqa: E402


def _stats(ts: list[float]) -> str:
    ts = sorted(ts)
    p95 = ts[min(len(ts) - 1, int(0.95 * len(ts)))]
    return f"median {statistics.median(ts) * 1e3:6.2f} ms   p95 {p95 * 1e3:6.2f} ms   (n={len(ts)})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="noise draws per case")
    args = ap.parse_args()
    p = load_params()
    truth = TDCTModel(p.with_overrides([f"body_youngs_modulus={p.body_youngs_modulus * 1.02!r}",
                                        f"tendon_offset={p.tendon_offset - 1e-4!r}", "steps=200"]))
    model = TDCTModel(p)
    s = np.linspace(0.0, p.length, 50)
    rng = np.random.default_rng(0)
    shapes = []
    for d in (0.0, 0.04, 0.08, 0.12):
        for t in (0.0, 5.0, 10.0):
            for m in (0.0, 0.02, 0.04, 0.06):
                r = truth.solve([t, 0, 0, 0], d, tip_force=(0, -9.81 * m, 0))
                clean = np.column_stack([np.interp(s, r.s, r.positions[:, i]) for i in range(3)])
                shapes.append((d, t, m, clean))
    kw = {"load": "mass", "moment": True, "noise": 2e-4}
    estimate_tip_load(model, s, shapes[5][3], [5, 0, 0, 0], 0.0, **kw)  # JIT warm-up
    cold, warm, errs, iters = [], [], [], []
    for d, t, m, clean in shapes:
        prev = None
        for _ in range(args.repeat):
            pos = clean + rng.normal(0.0, 2e-4, clean.shape)
            t0 = time.perf_counter()
            est = estimate_tip_load(model, s, pos, [t, 0, 0, 0], d, **kw)
            cold.append(time.perf_counter() - t0)
            errs.append(abs(est.tip_mass - m))
            pos = clean + rng.normal(0.0, 2e-4, clean.shape)
            t0 = time.perf_counter()
            est = estimate_tip_load(model, s, pos, [t, 0, 0, 0], d, guess=prev or est, **kw)
            warm.append(time.perf_counter() - t0)
            iters.append(est.iterations)
            errs.append(abs(est.tip_mass - m))
            prev = est
    print("tip-load estimate from 50 points (load=mass, tendon-moment nuisance)")
    print(f"  cold (no guess)             {_stats(cold)}")
    print(f"  warm (previous frame's)     {_stats(warm)}   iterations median "
          f"{statistics.median(iters):.0f}")
    print(f"  mass error over the grid    median {np.median(errs) * 1e3:.2f} g   "
          f"worst {np.max(errs) * 1e3:.2f} g   (48 cases x {2 * args.repeat} noise draws)")
    coverage(model, truth, s, rng)


def coverage(model: TDCTModel, truth: TDCTModel, s: np.ndarray, rng) -> None:
    """Is the reported std honest? 0-160 mm x 1-10 N x 0-60 g on the perturbed robot."""
    grid = []
    for d in (0.0, 0.04, 0.08, 0.12, 0.16):
        for t in (1.0, 4.0, 7.0, 10.0):
            for m in (0.0, 0.02, 0.04, 0.06):
                r = truth.solve([t, 0, 0, 0], d, tip_force=(0, -9.81 * m, 0))
                clean = np.column_stack([np.interp(s, r.s, r.positions[:, i]) for i in range(3)])
                grid.append((d, t, m, clean + rng.normal(0.0, 2e-4, clean.shape)))
    print(f"honesty over {len(grid)} cases (0-160 mm x 1-10 N x 0-60 g, perturbed robot): "
          "true mass within 2 reported std | worst error where std <= 1 g | median std")
    for load, moment in (("mass", True), ("mass", False), ("force", False), ("force", True)):
        z, small, stds, refused = [], [], [], 0
        for d, t, m, pos in grid:
            est = estimate_tip_load(model, s, pos, [t, 0, 0, 0], d, noise=2e-4, load=load,
                                    moment=moment)
            if not est.converged:
                refused += 1
                continue
            z.append(abs(est.tip_mass - m) / est.tip_mass_std)
            stds.append(est.tip_mass_std)
            if est.tip_mass_std <= 1e-3:
                small.append(abs(est.tip_mass - m))
        name = f"{load}{' + moment' if moment else ''}"
        print(f"  {name:<16s} {100 * np.mean(np.asarray(z) <= 2):5.1f} %   "
              f"{max(small, default=0) * 1e3:5.2f} g ({len(small)} cases)   "
              f"{np.median(stds) * 1e3:.2f} g   refused {refused}")


if __name__ == "__main__":
    main()
