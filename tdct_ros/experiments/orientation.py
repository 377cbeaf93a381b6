"""Experiment ``orientation``: the paper's tip-orientation study (Sec. 5.2, Fig. 16).

Targets: tip angles theta_tip spread over tendon 1's reachable range, taken from the model's
workspace (Fig. 8): the angle the *model* gives at tendon 1 tensions ``orientation_tensions``
for each depth of ``orientation_depths``. Each target is reached twice:

1. open loop (``tNN_open``): the inverse alone; for an angle at a fixed depth that is the
   tension the model needs, set on the tendon driver after the insertion moved;
2. closed loop (``tNN_closed``): a ``tip_controller/move_tip`` goal (same angle, mode fixed at
   the same depth), started from the open-loop pose, so its duration is the feedback's
   settle time; then ``tNN_hold`` while the controller holds.

The reached angle of a window is measured from its last ``orientation_samples`` measured
shapes (:func:`tdct_model.tip_control.measure_tip`, with the model at the *measured*
actuation as the prior; the controller's own estimate is not used). Case ids carry the wanted
angle: ``orientation/t03_open@35.200`` (degrees), read back by ``tdct-analyze``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from tdct_msgs.action import MoveTip

from tdct_model import TDCTModel
from tdct_model.tip_control import measure_tip

from ..action_calls import ActionCaller
from . import flag_suspects
from ..node_support import descriptor

if TYPE_CHECKING:
    from ..experiment_runner import ExperimentRunner

__all__ = ["Target", "TargetResult", "declare", "format_table", "planned", "run", "run_target",
           "targets"]

NAME = "orientation"
# deg: a closed-loop error above 3 x the other targets' median + this is suspect (the loop
# settles within its 0.15 deg tolerance)
SUSPECT_MARGIN_DEG = 0.5


@dataclass(frozen=True)
class Target:
    case: str
    angle: float  # rad
    depth: float  # m
    tensions: tuple[float, ...]  # the open-loop (model) inputs


@dataclass
class TargetResult:
    case_id: str
    target_deg: float
    depth: float
    open_deg: float
    closed_deg: float
    open_error_deg: float
    closed_error_deg: float
    settle_time: float
    corrections: int
    ok: bool
    message: str


def targets(model: TDCTModel, tensions: list[float], depths: list[float], tendon: int = 1
            ) -> list[Target]:
    """The model's tip angle at each (depth, tension of ``tendon``), ordered by depth."""
    out = []
    n = model.n_tendons
    for d in depths:
        for t in tensions:
            tau = [0.0] * n
            tau[tendon - 1] = float(t)
            fr = model.solve(tau, float(d))
            if not fr.converged:
                msg = f"model did not converge at tension {t} N, depth {d} m: {fr.message}"
                raise ValueError(msg)
            out.append(Target(f"t{len(out):02d}", fr.tip_angle, float(d), tuple(tau)))
    return out


def declare(runner: ExperimentRunner) -> None:
    runner.declare_parameter("orientation_tensions", [2.0, 5.0, 8.0], descriptor(
        "Tendon tensions whose model tip angles are the targets [N]", read_only=True))
    runner.declare_parameter("orientation_depths", [0.0, 0.03, 0.06, 0.09], descriptor(
        "Insertion depths of the targets [m]", read_only=True))
    runner.declare_parameter("orientation_samples", 25, descriptor(
        "Measured shapes averaged per reached angle", imin=1, imax=10000, read_only=True))
    runner.declare_parameter("orientation_goal_timeout", 20.0, descriptor(
        "Closed-loop goal timeout [s]", fmin=0.1, fmax=3600.0, read_only=True))
    runner._move_tip = ActionCaller(runner, MoveTip, "tip_controller/move_tip")


def _targets(runner: ExperimentRunner) -> list[Target]:
    ts = targets(runner.model,
                 [float(x) for x in runner.get_parameter("orientation_tensions").value],
                 [float(x) for x in runner.get_parameter("orientation_depths").value],
                 runner.tendon)
    limit = int(runner.get_parameter("max_cases").value)
    return ts[:limit] if limit else ts


def planned(runner: ExperimentRunner) -> int:
    return len(_targets(runner))


def _measure(runner: ExperimentRunner, n: int, timeout: float, hold
             ) -> tuple[float | None, str]:
    """theta_tip from the next ``n`` measured shapes (stamped from now), with the model at
    the measured actuation as the fit's prior; (None, why) on timeout or an unsound window
    (runner.wait_sound_shapes: the tensions held at ``hold``, the robot still, frames at
    rate)."""
    shapes, why = runner.wait_sound_shapes(n, timeout, hold=hold)
    if shapes is None:
        return None, why
    tau = runner.measured_tensions
    d = runner.measured_depth
    if tau is None or not np.all(np.isfinite(tau)) or not math.isfinite(d):
        return None, "no measured actuation"
    model = runner.model
    prior = model.solve(np.maximum(tau, 0.0), min(max(d, 0.0), model.max_depth))
    angles = [measure_tip(s, p, prior=prior if prior.converged else None).angle
              for _, s, p in shapes]
    return float(np.mean(angles)), ""


def _move_tip(runner: ExperimentRunner, target: Target, timeout: float
              ) -> tuple[bool, str, float, int]:
    """One closed-loop goal; (success, reason, elapsed, corrections) of its result. Sent
    through the runner's :class:`~tdct_ros.action_calls.ActionCaller` (from this worker
    thread, rclpy could lose its answers)."""
    caller: ActionCaller = runner._move_tip
    goal = MoveTip.Goal(use_angle=True, target_angle=float(target.angle),
                        insertion_mode="fixed", insertion_depth=float(target.depth),
                        timeout=float(timeout))
    # the controller ends the goal itself after ``timeout``; 5 s more for its answer
    out = caller.call(goal, accept_timeout=5.0, result_timeout=timeout + 5.0,
                      stop=runner.stop_event, server_timeout=10.0)
    if out.result is None:
        why = "move_tip goal rejected" if out.reason == "rejected" else out.reason
        return False, why, math.nan, 0
    res = out.result
    return bool(res.success), res.reason, float(res.elapsed), int(res.corrections)


def run(runner: ExperimentRunner) -> list[TargetResult]:
    try:
        results = _run(runner)
    finally:
        runner.close_window()
    # the guard on the results: a closed-loop error far above the other targets' is suspect
    return flag_suspects(results, lambda r: r.closed_error_deg, margin=SUSPECT_MARGIN_DEG,
                         label="closed-loop error", unit="deg", scale=1.0)


def run_target(runner: ExperimentRunner, tg: Target, n: int, goal_timeout: float
               ) -> TargetResult:
    """One target: open loop, then closed loop from the open-loop pose, then hold."""
    timeout = runner.case_timeout
    want = math.degrees(tg.angle)

    def failed(why: str, open_deg: float = math.nan) -> TargetResult:
        return TargetResult(tg.case, want, tg.depth, open_deg, math.nan, abs(open_deg - want),
                            math.nan, math.nan, 0, False, why)

    zero = (0.0, 0.0, 0.0)
    runner.announce(f"{tg.case}_open@{want:.3f}", tg.tensions, tg.depth, zero)
    ok, why = runner.move_insertion(tg.depth, timeout)
    if not ok:
        return failed(f"insertion: {why}")
    if not runner.settle(tg.tensions, timeout):
        return failed("tension did not settle")
    open_angle, why = _measure(runner, n, timeout, tg.tensions)
    if open_angle is None:
        return failed(f"open loop: {why}")
    open_deg = math.degrees(open_angle)
    runner.announce(f"{tg.case}_closed@{want:.3f}", tg.tensions, tg.depth, zero)
    ok, why, elapsed, corr = _move_tip(runner, tg, goal_timeout)
    if not ok:
        return failed(f"closed loop: {why}", open_deg)
    held = runner.measured_tensions
    runner.announce(f"{tg.case}_hold@{want:.3f}",
                    held if held is not None else tg.tensions, runner.measured_depth, zero)
    closed_angle, why = _measure(runner, n, timeout, held)
    if closed_angle is None:
        return failed(f"while holding: {why}", open_deg)
    closed_deg = math.degrees(closed_angle)
    return TargetResult(tg.case, want, tg.depth, open_deg, closed_deg, abs(open_deg - want),
                        abs(closed_deg - want), elapsed, corr, True, "ok")


def _run(runner: ExperimentRunner) -> list[TargetResult]:
    n = int(runner.get_parameter("orientation_samples").value)
    goal_timeout = float(runner.get_parameter("orientation_goal_timeout").value)
    results: list[TargetResult] = []
    runner.tell_model_load((0.0, 0.0, 0.0))
    runner.set_payload((0.0, 0.0, 0.0))
    for i, tg in enumerate(ts := _targets(runner)):
        if runner.stopping:
            break
        runner.status(f"target {i + 1}/{len(ts)}: {math.degrees(tg.angle):.2f} deg at "
                      f"{tg.depth * 1e3:.0f} mm")
        # a failed target is re-run (its windows announced again; tdct-analyze keeps the last)
        res = runner.with_retries(run_target, runner, tg, n, goal_timeout)
        results.append(res)
        runner.get_logger().info(
            f"{tg.case}: want {res.target_deg:.2f} deg, open loop {res.open_deg:.2f}, closed "
            f"loop {res.closed_deg:.2f} (settled in {res.settle_time:.2f} s, "
            f"{res.corrections} corrections; {res.message})")
    return results


def format_table(results: list[TargetResult]) -> str:
    """Per target: wanted and reached angles (deg), open and closed loop."""
    lines = [f"{'target':<8}{'depth mm':>9}{'want deg':>10}{'open':>9}{'err':>7}"
             f"{'closed':>9}{'err':>7}{'settle s':>10}  status"]
    for r in results:
        lines.append(f"{r.case_id:<8}{r.depth * 1e3:>9.1f}{r.target_deg:>10.2f}"
                     f"{r.open_deg:>9.2f}{r.open_error_deg:>7.2f}{r.closed_deg:>9.2f}"
                     f"{r.closed_error_deg:>7.2f}{r.settle_time:>10.2f}"
                     f"  {'ok' if r.ok else r.message}")
    good = [r for r in results if r.ok]
    if good:
        o = [r.open_error_deg for r in good]
        c = [r.closed_error_deg for r in good]
        lines.append(f"orientation error over {len(good)} targets: open loop {np.mean(o):.2f} "
                     f"+- {np.std(o):.2f} deg, closed loop {np.mean(c):.2f} +- {np.std(c):.2f}"
                     f" deg, settle time max {max(r.settle_time for r in good):.2f} s "
                     "(paper's rig: 0.77 +- 0.85 deg)")
    return "\n".join(lines)
