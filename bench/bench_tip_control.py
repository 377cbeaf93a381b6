"""Tip control laws compared: Jacobian-mapped correction vs re-solving the inverse.

The plant is the model at the simulated rig's perturbed parameters (the FBGS simulator's
default: E x1.05, tendon offset -0.3 mm) sampled on the FBGS node's 2 mm grid with 0.2 mm
point noise; the actuators arrive at once, so this isolates the laws: corrections until
settled, control-law time per correction, and the true angle error at the end.

    .venv/bin/python bench/bench_tip_control.py
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from tdct_model import TDCTModel, load_params
from tdct_model.tip_control import (
    ControlLimits,
    Inputs,
    TipControlLaw,
    TipGoal,
    TipServo,
    angle_between,
)

OVERRIDES = ["body_youngs_modulus=892500.0", "tendon_offset=0.0067"]
GRID = np.append(np.arange(0.0, 0.16, 0.002), 0.16)


def run(law_name: str, goals: list[TipGoal], seed: int = 0) -> list[dict]:
    params = load_params()
    truth = TDCTModel(params.with_overrides(OVERRIDES))
    law = TipControlLaw(TDCTModel(params), ControlLimits(), feedback=law_name)
    rng = np.random.default_rng(seed)
    out = []
    u = Inputs(np.zeros(4), 0.0)
    for goal in goals:
        t0 = time.perf_counter()
        servo = TipServo(law, goal, u, frames=8)
        t_ff = time.perf_counter() - t0
        servo.command = servo.aim  # actuators arrive at once
        t_corr = []
        frames = 0
        while not servo.settled and not servo.failed and frames < 2000:
            servo.actuation(servo.command.tensions, servo.command.depth, frames)
            fr = truth.solve(servo.command.tensions, servo.command.depth,
                             tip_force=goal.tip_force)
            pts = np.column_stack([np.interp(GRID, fr.s, fr.positions[:, i]) for i in range(3)])
            n0 = servo.corrections
            t1 = time.perf_counter()
            servo.measurement(GRID, pts + rng.normal(0, 2e-4, pts.shape), frames + 0.5)
            if servo.corrections > n0:
                t_corr.append(time.perf_counter() - t1)
                servo.command = servo.aim
            frames += 1
        fr = truth.solve(servo.command.tensions, servo.command.depth, tip_force=goal.tip_force)
        if goal.angle is not None:
            err = abs(fr.tip_angle - goal.angle)
        elif goal.direction is not None:
            err = angle_between(fr.tip_direction, goal.direction)
        else:
            err = math.nan
        ff = truth.solve(servo.feedforward.tensions, servo.feedforward.depth,
                         tip_force=goal.tip_force)
        ff_err = (angle_between(ff.tip_direction, goal.direction)
                  if goal.direction is not None else math.nan)
        perr = (float(np.linalg.norm(fr.tip_position - goal.position))
                if goal.position is not None else math.nan)
        out.append({"corrections": servo.corrections, "frames": frames, "ff_s": t_ff,
                    "corr_s": statistics.median(t_corr) if t_corr else 0.0,
                    "true_angle_err_deg": math.degrees(err), "true_pos_err_mm": perr * 1e3,
                    "open_loop_err_deg": math.degrees(ff_err),
                    "settled": servo.settled, "failed": servo.failed})
        u = servo.command
    return out


def main() -> None:
    params = load_params()
    model = TDCTModel(params)
    angle_goals, pos_goals, dir_goals = [], [], []
    for tau, d in [(2, 0.0), (5, 0.0), (8, 0.0), (3, 0.04), (6, 0.04), (8, 0.04),
                   (4, 0.08), (8, 0.08), (5, 0.1), (8, 0.1)]:
        fr = model.solve([tau, 0, 0, 0], d)
        angle_goals.append(TipGoal(angle=fr.tip_angle, mode="fixed", depth=d))
        pos_goals.append(TipGoal(position=fr.tip_position, mode="free"))
    # tip directions in other bending planes: azimuth from +y toward +x, tilt off the axis
    for az, tilt, d in [(45, 30, 0.03), (90, 20, 0.0), (135, 25, 0.0), (-45, 35, 0.0),
                        (-90, 15, 0.06), (60, 20, 0.09), (180, 20, 0.03), (-135, 30, 0.0),
                        (20, 10, 0.12), (110, 40, 0.0)]:
        a, b = math.radians(az), math.radians(tilt)
        dir_goals.append(TipGoal(direction=[math.sin(b) * math.sin(a),
                                            math.sin(b) * math.cos(a), math.cos(b)],
                                 mode="fixed", depth=d))
    for name, goals in (("angle targets (mode fixed)", angle_goals),
                        ("position targets (mode free)", pos_goals),
                        ("direction targets, any bending plane (mode fixed)", dir_goals)):
        print(name)
        for law in ("jacobian", "resolve"):
            rs = run(law, goals)
            oriented = goals[0].position is None
            key = "true_angle_err_deg" if oriented else "true_pos_err_mm"
            unit = "deg" if oriented else "mm"
            errs = [r[key] for r in rs]
            corr = [r["corrections"] for r in rs]
            frames = statistics.mean(r["frames"] for r in rs)
            t_corr = 1e3 * statistics.median(r["corr_s"] for r in rs)
            t_ff = 1e3 * statistics.median(r["ff_s"] for r in rs)
            settled = sum(r["settled"] for r in rs)
            print(f"  {law:9s} corrections per target {statistics.mean(corr):.1f} "
                  f"(max {max(corr)}), frames {frames:.1f}, law time per correction "
                  f"{t_corr:.1f} ms, feed-forward {t_ff:.1f} ms, true error "
                  f"{statistics.mean(errs):.3f} +- {statistics.pstdev(errs):.3f} {unit}, "
                  f"settled {settled}/{len(rs)}")
            if goals[0].direction is not None:
                ol = [r["open_loop_err_deg"] for r in rs]
                print(f"            open loop (feed-forward alone) true error "
                      f"{statistics.mean(ol):.3f} +- {statistics.pstdev(ol):.3f} deg")
            for r in rs:
                if r["failed"]:
                    print(f"    failed: {r['failed']}")


if __name__ == "__main__":
    main()
