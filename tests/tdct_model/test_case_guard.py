"""The per-case guard: a bad case stands out against its neighbours, good ones never do."""

from __future__ import annotations

import math

from tdct_model.case_guard import suspect_cases


def test_the_issue_s_bad_cases_are_flagged_and_the_quiet_grid_is_not():
    # the quiet run's RMSEs (0.4-0.9 mm, growing with tension) with the loaded run's bad case
    quiet = [0.4e-3, 0.5e-3, 0.6e-3, 0.8e-3, 0.9e-3]
    groups = ["d40_m20"] * 5
    assert suspect_cases(quiet, groups) == [""] * 5
    loaded = [0.4e-3, 27.6e-3, 0.6e-3, 0.8e-3, 0.9e-3]
    why = suspect_cases(loaded, groups)
    assert why[1].startswith("suspect: RMSE 27.60 mm") and not any(why[:1] + why[2:])


def test_failed_cases_neither_judge_nor_are_judged_and_a_lone_case_uses_the_rest():
    rmse = [math.nan, 12.3e-3, 0.5e-3, 0.6e-3]
    groups = ["a", "b", "c", "c"]  # case 1 has no neighbour of its own: judged by all
    why = suspect_cases(rmse, groups)
    assert why[0] == "" and why[1].startswith("suspect") and why[2:] == ["", ""]
    assert suspect_cases([1e-3], ["x"]) == [""]  # nothing to compare with


def test_every_experiment_guards_its_own_error_in_its_own_unit():
    """pick_place (tip error, m), payload (mass error, kg shown in g) and orientation
    (closed-loop error, deg) flag the outlier among ok cases, with the reason in its unit;
    a failed case is neither judged nor judges."""
    from dataclasses import dataclass

    from tdct_ros.experiments import flag_suspects, orientation, payload

    @dataclass
    class R:
        ok: bool
        message: str
        err: float

    def run(errors, **guard):
        rs = [R(True, "ok", e) for e in errors] + [R(False, "tension did not settle", 99.0)]
        return [r.message for r in flag_suspects(rs, lambda r: r.err, **guard)]

    out = run([0.5e-3, 0.6e-3, 0.4e-3, 9e-3], label="tip error")
    assert out[:3] == ["ok"] * 3 and out[4] == "tension did not settle"
    assert out[3].startswith("suspect: tip error 9.00 mm, above 3 x")
    out = run([0.3e-3, 0.2e-3, 0.4e-3, 4e-3], margin=payload.SUSPECT_MARGIN, label="mass error",
              unit="g", scale=1e3)
    assert out[3].startswith("suspect: mass error 4.00 g") and out[:3] == ["ok"] * 3
    out = run([0.05, 0.08, 0.06, 0.4], margin=orientation.SUSPECT_MARGIN_DEG,
              label="closed-loop error", unit="deg", scale=1.0)
    assert out == ["ok"] * 4 + ["tension did not settle"]  # 0.4 deg: within the budget
    out = run([0.05, 0.08, 0.06, 2.0], margin=orientation.SUSPECT_MARGIN_DEG,
              label="closed-loop error", unit="deg", scale=1.0)
    assert out[3].startswith("suspect: closed-loop error 2.00 deg")
