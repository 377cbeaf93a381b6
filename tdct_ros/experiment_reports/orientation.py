"""Section ``orientation``: wanted vs reached tip angle per target, open and closed loop.

Case windows ``tNN_open@<deg>``, ``tNN_closed@<deg>`` and ``tNN_hold@<deg>`` (see
:mod:`tdct_ros.experiments.orientation`). The reached angle of the open loop is measured from
the last ``samples`` shapes of its ``_open`` window, that of the closed loop from the last of
its ``_hold`` window (:func:`tdct_model.tip_control.measure_tip`, prior: the model at the
actuation measured in the window); the settle time is ``_hold`` start - ``_closed`` start
(the closed loop starts at the open-loop pose, so that is the feedback's time). A target the
runner re-ran after a failure announced its windows again: the last of each kind counts.
"""

from __future__ import annotations

import math

import numpy as np

from tdct_model import TDCTModel, load_params
from tdct_model.tip_control import measure_tip

__all__ = ["TOPICS", "print_text", "section"]

TOPICS: list[str] = []


def _angle(model: TDCTModel, w, samples: int) -> float:
    shapes = w.settled(w.shapes, samples)
    taus = [t for _, t in w.settled(w.tensions_measured, samples) if np.all(np.isfinite(t))]
    depths = [d for _, d in w.settled(w.depths_measured, samples) if math.isfinite(d)]
    if not shapes:
        return math.nan
    prior = None
    if taus and depths:
        fr = model.solve(np.maximum(np.mean(taus, axis=0), 0.0),
                         min(max(float(np.mean(depths)), 0.0), model.max_depth))
        prior = fr if fr.converged else None
    return float(np.mean([measure_tip(s, p, prior=prior).angle for _, s, p in shapes]))


def _stats(errs: list[float]) -> dict:
    return {"mean_deg": float(np.mean(errs)) if errs else math.nan,
            "sd_deg": float(np.std(errs)) if errs else math.nan}


def section(windows, samples: int, params=None) -> dict:
    model = TDCTModel(params or load_params())
    by: dict[str, dict] = {}
    for w in windows:
        name, _, want = w.case_id.partition("@")
        target, _, kind = name.rpartition("_")
        if not want or kind not in ("open", "closed", "hold"):
            continue
        by.setdefault(target, {"target": target, "wanted_deg": float(want),
                               "depth": w.depth})[kind] = w
    open_rows, closed_rows = [], []
    for target, d in by.items():
        want = d["wanted_deg"]
        if "open" in d:
            a = math.degrees(_angle(model, d["open"], samples))
            open_rows.append({"target": target, "depth": d["depth"], "wanted_deg": want,
                              "reached_deg": a, "error_deg": abs(a - want)})
        if "hold" in d:
            a = math.degrees(_angle(model, d["hold"], samples))
            settle = ((d["hold"].start - d["closed"].start) * 1e-9 if "closed" in d
                      else math.nan)
            closed_rows.append({"target": target, "depth": d["depth"], "wanted_deg": want,
                                "reached_deg": a, "error_deg": abs(a - want),
                                "settle_time_s": settle})
    ok_o = [r["error_deg"] for r in open_rows if math.isfinite(r["error_deg"])]
    ok_c = [r["error_deg"] for r in closed_rows if math.isfinite(r["error_deg"])]
    settle = [r["settle_time_s"] for r in closed_rows if math.isfinite(r["settle_time_s"])]
    return {"open_loop": {**_stats(ok_o), "targets": open_rows},
            "closed_loop": {**_stats(ok_c),
                            "settle_time_s": float(max(settle)) if settle else math.nan,
                            "targets": closed_rows}}


def print_text(sec: dict) -> None:
    closed = {r["target"]: r for r in sec["closed_loop"]["targets"]}
    print(f"{'target':<8}{'depth mm':>9}{'want deg':>10}{'open':>9}{'closed':>9}{'settle s':>10}")
    for r in sec["open_loop"]["targets"]:
        c = closed.get(r["target"], {})
        print(f"{r['target']:<8}{r['depth'] * 1e3:>9.1f}{r['wanted_deg']:>10.2f}"
              f"{r['reached_deg']:>9.2f}{c.get('reached_deg', math.nan):>9.2f}"
              f"{c.get('settle_time_s', math.nan):>10.2f}")
    o, c = sec["open_loop"], sec["closed_loop"]
    print(f"orientation error: open loop {o['mean_deg']:.2f} +- {o['sd_deg']:.2f} deg, closed "
          f"loop {c['mean_deg']:.2f} +- {c['sd_deg']:.2f} deg, settle time (max) "
          f"{c['settle_time_s']:.2f} s  (paper's rig: 0.77 +- 0.85 deg)")


def plot(sec: dict, path) -> None:
    """Wanted vs reached theta_tip, open and closed loop, like the paper's Fig. 16."""
    from .plotting import pyplot  # noqa: PLC0415

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    rows_o, rows_c = sec["open_loop"]["targets"], sec["closed_loop"]["targets"]
    allv = [r["wanted_deg"] for r in rows_o + rows_c] or [0.0, 1.0]
    lo, hi = min(allv) - 5, max(allv) + 5
    ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="wanted")
    ax.plot([r["wanted_deg"] for r in rows_o], [r["reached_deg"] for r in rows_o], "bo",
            mfc="none", label=f"open loop ({sec['open_loop']['mean_deg']:.2f} deg)")
    ax.plot([r["wanted_deg"] for r in rows_c], [r["reached_deg"] for r in rows_c], "r*",
            label=f"closed loop ({sec['closed_loop']['mean_deg']:.2f} deg)")
    ax.set_xlabel("wanted $\\theta_{tip}$ (deg)")
    ax.set_ylabel("reached $\\theta_{tip}$ (deg, FBGS)")
    ax.set_title("Tip orientation (cf. Fig. 16)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
