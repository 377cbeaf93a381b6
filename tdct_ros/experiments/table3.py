"""Experiment ``table3``: the paper's Table 3 cases, measured shape vs the model.

For each case (tendon tensions, insertion depth, tip load) the runner announces it, tells the
model the tip load (``model/tip_wrench``), moves the insertion axis, sets the tension
setpoints, waits for the measured tensions to settle, then averages the recorder's
``shape/error`` over a few measured shapes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from tdct_model.loads import weight
from tdct_model.paper_analyses import TABLE3_DEPTHS, TABLE3_TENSIONS, TABLE3_TIP_MASSES

from . import flag_suspects as guard_results

if TYPE_CHECKING:
    from ..experiment_runner import ExperimentRunner

__all__ = ["Case", "CaseResult", "format_table", "planned", "run", "table3_cases"]

NAME = "table3"


@dataclass(frozen=True)
class Case:
    case_id: str
    tensions: tuple[float, ...]
    depth: float
    tip_mass: float


@dataclass
class CaseResult:
    case_id: str
    tension: float
    depth: float
    tip_mass: float
    rmse: float
    tip_error: float
    max_error: float
    samples: int
    ok: bool
    message: str


def table3_cases(n_tendons: int = 4, tendon: int = 1) -> list[Case]:
    """Table 3: tendon ``tendon`` at 0/3/6/8/10 N, depths 0/40/80/120 mm, 0/20/50 g, ordered
    by depth so the insertion axis moves as little as possible."""
    cases = []
    for depth in TABLE3_DEPTHS:
        for mass in TABLE3_TIP_MASSES:
            for t in TABLE3_TENSIONS:
                tau = [0.0] * n_tendons
                tau[tendon - 1] = t
                cases.append(Case(f"d{depth * 1e3:.0f}_m{mass * 1e3:.0f}_t{t:g}", tuple(tau),
                                  depth, mass))
    return cases


def cases_for(runner: ExperimentRunner) -> list[Case]:
    cases = table3_cases(runner.n_tendons, runner.tendon)
    limit = int(runner.get_parameter("max_cases").value)
    return cases[:limit] if limit else cases


def planned(runner: ExperimentRunner) -> int:
    return len(cases_for(runner))


def run_case(runner: ExperimentRunner, case: Case) -> CaseResult:
    timeout = runner.case_timeout
    force = tuple(weight(case.tip_mass, runner.model.params.gravity))
    runner.announce(case.case_id, case.tensions, case.depth, force)
    runner.tell_model_load(force)
    runner.set_payload(force)  # Table 3: a known load, as in the paper (simulated rig: hung)
    tension = max(case.tensions)

    def failed(why: str) -> CaseResult:
        return CaseResult(case.case_id, tension, case.depth, case.tip_mass, math.nan,
                          math.nan, math.nan, 0, False, why)

    ok, why = runner.move_insertion(case.depth, timeout)
    if not ok:
        return failed(f"insertion: {why}")
    if not runner.settle(case.tensions, timeout):
        return failed("tension did not settle")
    runner.tell_model_load(force)
    errs, why = runner.wait_errors(int(runner.get_parameter("samples").value), timeout,
                                   hold=case.tensions)
    if errs is None:
        return failed(why)
    return CaseResult(case.case_id, tension, case.depth, case.tip_mass,
                      float(np.mean([e.rmse for e in errs])),
                      float(np.mean([e.tip_error for e in errs])),
                      float(np.max([e.max_error for e in errs])), len(errs), True, "ok")


def run(runner: ExperimentRunner) -> list[CaseResult]:
    cases = cases_for(runner)
    results = []
    for i, case in enumerate(cases):
        if runner.stopping:
            break
        runner.status(f"case {i + 1}/{len(cases)}: {case.case_id}")
        res = runner.with_retries(run_case, runner, case)
        results.append(res)
        level = "ok" if res.ok else f"FAILED: {res.message}"
        runner.get_logger().info(
            f"{case.case_id}: rmse {res.rmse * 1e3:.2f} mm, tip {res.tip_error * 1e3:.2f}"
            f" mm ({level})")
    return flag_suspects(results)


def flag_suspects(results: list[CaseResult]) -> list[CaseResult]:
    """A case far above its neighbours (same depth and tip load) is not ok, with the reason."""
    return guard_results(results, lambda r: r.rmse,
                                     lambda r: (round(r.depth, 6), round(r.tip_mass, 6)))


def format_table(results: list[CaseResult]) -> str:
    """Per-case table like the paper's Table 3 (mm)."""
    lines = [f"{'case':<18}{'tension N':>10}{'depth mm':>10}{'mass g':>8}{'RMSE mm':>10}"
             f"{'tip mm':>9}  status"]
    for r in results:
        lines.append(f"{r.case_id:<18}{r.tension:>10.2f}{r.depth * 1e3:>10.1f}"
                     f"{r.tip_mass * 1e3:>8.0f}{r.rmse * 1e3:>10.2f}{r.tip_error * 1e3:>9.2f}"
                     f"  {'ok' if r.ok else r.message}")
    good = [r for r in results if r.ok]
    if good:
        lines.append(f"mean over {len(good)} cases: RMSE {np.mean([r.rmse for r in good]) * 1e3:.2f}"
                     f" mm, tip error {np.mean([r.tip_error for r in good]) * 1e3:.2f} mm")
    return "\n".join(lines)
