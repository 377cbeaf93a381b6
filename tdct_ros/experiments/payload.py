"""Experiment ``payload`` (the paper's Fig. 13, closed loop): an unknown payload, estimated.

The simulated payload is set to several masses in 0-60 g that only the simulator knows
(``sim/payload``; the model's stream is told nothing). The stiffness scheduler, in mode
``payload``, estimates each from the measured shape (``model/tip_wrench_estimate``) and moves
the backbone to the depth lifting it highest (Eq. 44). Per mass: the true mass, the
estimated mass, the depth chosen, the tip height measured there, the model's tip height there
for the true mass, and the model's optimal depth and height for the true mass, so the
scheduler's choice is judged apart from the model's own error.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tdct_model.loads import mass_from_force, weight
from tdct_model.paper_analyses import AnalysisError, optimal_depth

from . import flag_suspects

if TYPE_CHECKING:
    from ..experiment_runner import ExperimentRunner

__all__ = ["CASES", "MassResult", "format_table", "planned", "run"]

NAME = "payload"
SCHEDULER = "/tdct/stiffness_scheduler"
# (tension on tendon 1 N, true mass kg): Fig. 13 at 10 N, and 50 g at 5 N
CASES = ((10.0, 0.010), (10.0, 0.030), (10.0, 0.050), (10.0, 0.060), (10.0, 0.0),
         (5.0, 0.050), (5.0, 0.020))
MASS_TOLERANCE = 0.003  # kg, Done-when: estimate within 3 g of the truth
HEIGHT_TOLERANCE = 0.0005  # m, Done-when: the model's height at the chosen depth within 0.5 mm
STEADY_HOLD = 1.5  # s the scheduler's setpoint and the axis stay put before sampling
STEADY_TOLERANCE = 3e-4  # m
# kg: a mass error above 3 x the other cases' median + this is suspect (the estimator's own
# error is well under 1 g on the simulated rig)
SUSPECT_MARGIN = 0.001
REPLAN_DELAY = 1.0  # s: the scheduler's estimate window (0.5 s) + re-plan period (0.2 s)


@dataclass
class MassResult:
    case_id: str
    tension: float
    true_mass: float
    estimated_mass: float
    depth: float
    tip_y: float
    predicted_tip_y: float
    optimal_depth: float
    optimal_tip_y: float
    mass_ok: bool
    height_ok: bool
    samples: int
    ok: bool
    message: str


def planned(runner: ExperimentRunner) -> int:
    limit = int(runner.get_parameter("max_cases").value)
    return min(limit, len(CASES)) if limit else len(CASES)


def model_figures(model, tensions, depth: float, mass: float) -> tuple[float, float, float]:
    """(model tip y at ``depth`` for ``mass``, model's optimal depth, its tip y) for the truth."""
    force = weight(mass, model.params.gravity)
    res = model.solve(tensions, min(max(depth, 0.0), model.max_depth), tip_force=force)
    y = float(res.tip_position[1]) if res.converged else math.nan
    try:
        opt = optimal_depth(model, tensions, mass)
        return y, opt.depth, opt.y_tip
    except (ValueError, AnalysisError):
        return y, math.nan, math.nan


def run_case(runner: ExperimentRunner, tension: float, mass: float) -> MassResult:
    case_id = f"t{tension:g}_m{mass * 1e3:.0f}"
    tau = [0.0] * runner.n_tendons
    tau[runner.tendon - 1] = tension
    force = tuple(weight(mass, runner.model.params.gravity))
    nan = math.nan

    def failed(why: str) -> MassResult:
        return MassResult(case_id, tension, mass, nan, nan, nan, nan, nan, nan, False, False,
                          0, False, why)

    runner.announce(case_id, tau, runner.measured_depth, force)
    runner.set_payload(force)
    changed = time.monotonic()
    timeout = runner.case_timeout
    if not runner.settle(tau, timeout):
        return failed("tension did not settle")
    # estimates of the new payload first, then the scheduler's move to settle
    n = int(runner.get_parameter("samples").value)
    if runner.wait_estimates(n, timeout) is None:
        return failed("no model/tip_wrench_estimate (is the model node estimating?)")
    # the scheduler sees the new load only after its estimate window and a re-plan
    depth = runner.wait_setpoint_steady(STEADY_HOLD, STEADY_TOLERANCE, 3 * timeout,
                                        not_before=changed + REPLAN_DELAY)
    if depth is None:
        return failed("the scheduler's setpoint and the axis did not settle")
    since = runner.now_ns()
    shapes, why = runner.wait_sound_shapes(n, timeout, since, hold=tau)
    if shapes is None:
        return failed(f"at the chosen depth: {why}")
    est = runner.wait_estimates(n, timeout, since)
    if est is None:
        return failed("no estimates at the chosen depth")
    measured_tau = runner.measured_tensions
    d_meas = runner.measured_depth
    tip_y = float(np.mean([p[-1, 1] for _, _, p in shapes]))
    est_mass = mass_from_force(np.mean([f for _, f in est], axis=0), runner.model.params.gravity)
    tau_m = np.maximum(measured_tau, 0.0) if measured_tau is not None else np.asarray(tau)
    y_pred, d_opt, y_opt = model_figures(runner.model, tau_m, d_meas, mass)
    return MassResult(case_id, tension, mass, est_mass, d_meas, tip_y, y_pred, d_opt, y_opt,
                      abs(est_mass - mass) <= MASS_TOLERANCE,
                      abs(y_pred - y_opt) <= HEIGHT_TOLERANCE, len(shapes), True, "ok")


def run(runner: ExperimentRunner) -> list[MassResult]:
    runner.tell_model_load((0.0, 0.0, 0.0))  # the model's stream is told nothing
    out: list[MassResult] = []
    ok, why = runner.set_remote_parameter(SCHEDULER, "mode", "payload")
    if not ok:
        return [MassResult(f"t{t:g}_m{m * 1e3:.0f}", t, m, *[math.nan] * 6, False, False, 0,
                           False, f"cannot turn the scheduler to payload: {why}")
                for t, m in CASES[:planned(runner)]]
    try:
        for i, (tension, mass) in enumerate(CASES[:planned(runner)]):
            if runner.stopping:
                break
            runner.status(f"mass {i + 1}/{planned(runner)}: {mass * 1e3:g} g at {tension:g} N")
            res = runner.with_retries(run_case, runner, tension, mass)
            out.append(res)
            runner.get_logger().info(
                f"payload {res.case_id}: estimated {res.estimated_mass * 1e3:.2f} g, depth "
                f"{res.depth * 1e3:.1f} mm (model optimum {res.optimal_depth * 1e3:.1f} mm) "
                f"({res.message})")
    finally:
        runner.close_window()
        runner.set_remote_parameter(SCHEDULER, "mode", "off")
        runner.set_payload((0.0, 0.0, 0.0))
    # the guard on the results: a mass estimate far worse than the others' is suspect
    return flag_suspects(out, lambda r: abs(r.estimated_mass - r.true_mass),
                         margin=SUSPECT_MARGIN, label="mass error", unit="g", scale=1e3)


def format_table(results: list[MassResult]) -> str:
    """Fig. 13 closed loop: per true mass, the estimate, the depth chosen and the heights."""
    lines = ["payload: the scheduler (mode payload) on the estimated tip load; heights y (mm)",
             f"{'T N':>5}{'true g':>8}{'est. g':>8}{'depth mm':>10}{'y meas':>9}{'y model':>9}"
             f"{'opt mm':>9}{'y opt':>9}  checks"]
    for r in results:
        if not r.ok:
            lines.append(f"{r.tension:>5g}{r.true_mass * 1e3:>8.1f}  FAILED: {r.message}")
            continue
        checks = (f"mass {'ok' if r.mass_ok else 'OFF'} ({(r.estimated_mass - r.true_mass) * 1e3:+.2f} g)"
                  f", height {'ok' if r.height_ok else 'OFF'} "
                  f"({(r.predicted_tip_y - r.optimal_tip_y) * 1e3:+.3f} mm)")
        lines.append(f"{r.tension:>5g}{r.true_mass * 1e3:>8.1f}{r.estimated_mass * 1e3:>8.2f}"
                     f"{r.depth * 1e3:>10.1f}{r.tip_y * 1e3:>9.2f}{r.predicted_tip_y * 1e3:>9.2f}"
                     f"{r.optimal_depth * 1e3:>9.1f}{r.optimal_tip_y * 1e3:>9.2f}  {checks}")
    return "\n".join(lines)
