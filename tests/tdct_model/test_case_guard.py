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

