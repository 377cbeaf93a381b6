"""Experiment ``pick_place`` (the paper's Fig. 12): a payload lifted by stiffening the robot.

10 N on tendon 1 and a 50 g payload hung on the simulated robot (``sim/payload``; the model's
stream is told nothing), then the backbone inserted 0 -> 40 -> 80 -> 120 mm. Per step, the
measured tip (object) position (mean of the settled measured shapes' tips) beside the model's
prediction for the known object at the measured actuation, and their distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tdct_model.loads import mass_from_force, weight

from . import flag_suspects

if TYPE_CHECKING:
    from ..experiment_runner import ExperimentRunner

__all__ = ["DEPTHS", "MASS", "TENSION", "StepResult", "format_table", "planned", "run"]

NAME = "pick_place"
TENSION = 10.0  # N on tendon 1
MASS = 0.050  # kg
DEPTHS = (0.0, 0.04, 0.08, 0.12)  # m


@dataclass
class StepResult:
    case_id: str
    depth: float
    measured_x: float
    measured_y: float
    measured_z: float
    predicted_x: float
    predicted_y: float
    predicted_z: float
    error: float
    estimated_mass: float
    samples: int
    ok: bool
    message: str


def planned(runner: ExperimentRunner) -> int:
    limit = int(runner.get_parameter("max_cases").value)
    return min(limit, len(DEPTHS)) if limit else len(DEPTHS)


def _tensions(runner: ExperimentRunner) -> list[float]:
    tau = [0.0] * runner.n_tendons
    tau[runner.tendon - 1] = TENSION
    return tau


def run_step(runner: ExperimentRunner, depth: float) -> StepResult:
    case_id = f"d{depth * 1e3:.0f}"
    tau = _tensions(runner)
    force = tuple(weight(MASS, runner.model.params.gravity))
    nan = math.nan

    def failed(why: str) -> StepResult:
        return StepResult(case_id, depth, nan, nan, nan, nan, nan, nan, nan, nan, 0, False, why)

    runner.announce(case_id, tau, depth, force)
    runner.set_payload(force)
    timeout = runner.case_timeout
    ok, why = runner.move_insertion(depth, timeout)
    if not ok:
        return failed(f"insertion: {why}")
    if not runner.settle(tau, timeout):
        return failed("tension did not settle")
    n = int(runner.get_parameter("samples").value)
    shapes, why = runner.wait_sound_shapes(n, timeout, hold=tau)
    if shapes is None:
        return failed(why)
    tip = np.mean([p[-1] for _, _, p in shapes], axis=0)
    measured_tau = runner.measured_tensions
    d_meas = runner.measured_depth
    if measured_tau is None or not math.isfinite(d_meas):
        return failed("no measured actuation")
    res = runner.model.solve(np.maximum(measured_tau, 0.0), min(max(d_meas, 0.0),
                             runner.model.max_depth), tip_force=force)
    if not res.converged:
        return failed(f"model: {res.message}")
    pred = res.tip_position
    est = runner.wait_estimates(n, 2.0, since_ns=shapes[0][0] - 1)
    mass = (mass_from_force(np.mean([f for _, f in est], axis=0), runner.model.params.gravity)
            if est else nan)
    return StepResult(case_id, d_meas, *map(float, tip), *map(float, pred),
                      float(np.linalg.norm(tip - pred)), mass, len(shapes), True, "ok")


def run(runner: ExperimentRunner) -> list[StepResult]:
    runner.tell_model_load((0.0, 0.0, 0.0))  # the model's stream is told nothing
    out = []
    for i, depth in enumerate(DEPTHS[:planned(runner)]):
        if runner.stopping:
            break
        runner.status(f"step {i + 1}/{planned(runner)}: insertion {depth * 1e3:.0f} mm")
        res = runner.with_retries(run_step, runner, depth)
        out.append(res)
        runner.get_logger().info(
            f"pick_place d={depth * 1e3:.0f} mm: tip y measured {res.measured_y * 1e3:.2f} mm, "
            f"model {res.predicted_y * 1e3:.2f} mm ({res.message})")
    runner.close_window()
    runner.set_payload((0.0, 0.0, 0.0))
    # the guard on the results: a step far above the others' tip error is suspect
    return flag_suspects(out, lambda r: r.error, label="tip error")


def format_table(results: list[StepResult]) -> str:
    """Fig. 12: the object's position per insertion step (mm)."""
    lines = [f"pick_place: {TENSION:g} N on tendon 1, {MASS * 1e3:g} g payload (the model's "
             "stream not told)",
             f"{'depth mm':>9}{'measured y':>12}{'z':>9}{'model y':>10}{'z':>9}{'error':>8}"
             f"{'est. g':>8}  status"]
    for r in results:
        lines.append(f"{r.depth * 1e3:>9.1f}{r.measured_y * 1e3:>12.2f}{r.measured_z * 1e3:>9.2f}"
                     f"{r.predicted_y * 1e3:>10.2f}{r.predicted_z * 1e3:>9.2f}"
                     f"{r.error * 1e3:>8.2f}{r.estimated_mass * 1e3:>8.1f}  "
                     f"{'ok' if r.ok else r.message}")
    return "\n".join(lines)
