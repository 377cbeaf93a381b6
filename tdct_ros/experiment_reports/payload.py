"""Section ``payload`` (Fig. 13, closed loop): per true mass the estimated mass, the depth
the scheduler chose, the measured tip height there, the model's tip height there for the true
mass, and the model's optimal depth and height for the true mass."""

from __future__ import annotations

import math

import numpy as np

from tdct_model import TDCTModel, load_params
from tdct_model.loads import mass_from_force
from tdct_model.paper_analyses import AnalysisError, delta_y_max, optimal_depth

__all__ = ["TOPICS", "plot", "print_text", "section"]

ESTIMATE = "/tdct/model/tip_wrench_estimate"
TOPICS: list[str] = [ESTIMATE]


def section(windows, samples: int, model: TDCTModel | None = None) -> dict:
    model = model or TDCTModel(load_params())
    g = np.asarray(model.params.gravity, dtype=float)
    cases = []
    for c in windows:
        true_mass = mass_from_force(c.tip_force, g)
        shapes = c.settled(c.shapes, samples)
        ests = c.settled(c.messages.get(ESTIMATE, []), samples)
        taus = [t for _, t in c.settled(c.tensions_measured, samples) if np.all(np.isfinite(t))]
        depths = [d for _, d in c.settled(c.depths_measured, samples) if np.isfinite(d)]
        row = {"case_id": c.case_id, "tension": float(c.tensions.max()), "true_mass": true_mass,
               "estimated_mass": math.nan, "depth": math.nan, "tip_y": math.nan,
               "predicted_tip_y": math.nan, "optimal_depth": math.nan,
               "optimal_tip_y": math.nan, "samples": len(shapes)}
        if ests:
            f = np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
                          for _, m in ests])
            row["estimated_mass"] = mass_from_force(f.mean(axis=0), g)
        if shapes:
            row["tip_y"] = float(np.mean([p[-1, 1] for _, _, p in shapes]))
        if taus and depths:
            tau = np.maximum(np.mean(taus, axis=0), 0.0)
            d = min(max(float(np.mean(depths)), 0.0), model.max_depth)
            row["depth"] = d
            res = model.solve(tau, d, tip_force=c.tip_force)
            if res.converged:
                row["predicted_tip_y"] = float(res.tip_position[1])
            try:
                opt = optimal_depth(model, tau, max(true_mass, 0.0))
                row["optimal_depth"], row["optimal_tip_y"] = opt.depth, opt.y_tip
                # the model's y_tip(d) for the true mass: Fig. 13's curve
                curve = delta_y_max(model, tau, max(true_mass, 0.0),
                                    np.linspace(0.0, model.max_depth, 17))
                row["model_curve"] = {"depth": curve.depths.tolist(),
                                      "tip_y": curve.y_tip.tolist()}
            except (ValueError, AnalysisError):
                pass
        cases.append(row)
    out: dict = {"cases": cases}
    good = [r for r in cases if math.isfinite(r["estimated_mass"])]
    if good:
        errs = [abs(r["estimated_mass"] - r["true_mass"]) for r in good]
        gaps = [abs(r["predicted_tip_y"] - r["optimal_tip_y"]) for r in good
                if math.isfinite(r["predicted_tip_y"] - r["optimal_tip_y"])]
        out["max_mass_error"] = float(max(errs))
        if gaps:
            out["max_height_gap"] = float(max(gaps))
    return out


def print_text(sec: dict) -> None:
    print(f"{'case':<10}{'true g':>8}{'est. g':>8}{'depth mm':>9}{'y meas':>9}{'y model':>9}"
          f"{'opt mm':>8}{'y opt':>8}")
    for r in sec["cases"]:
        print(f"{r['case_id']:<10}{r['true_mass'] * 1e3:>8.1f}{r['estimated_mass'] * 1e3:>8.2f}"
              f"{r['depth'] * 1e3:>9.1f}{r['tip_y'] * 1e3:>9.2f}{r['predicted_tip_y'] * 1e3:>9.2f}"
              f"{r['optimal_depth'] * 1e3:>8.1f}{r['optimal_tip_y'] * 1e3:>8.2f}")
    if "max_mass_error" in sec:
        print(f"worst mass error {sec['max_mass_error'] * 1e3:.2f} g; worst model height gap at "
              f"the chosen depth {sec.get('max_height_gap', math.nan) * 1e3:.3f} mm")


def plot(sec: dict, path) -> None:
    """Fig. 13 style: tip height vs depth; the chosen depth (measured and model) and the
    model's optimum per mass."""
    from .plotting import pyplot  # noqa: PLC0415

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for k, r in enumerate(sec["cases"]):
        col = f"C{k % 10}"
        lab = f"{r['true_mass'] * 1e3:.0f} g @ {r['tension']:g} N (est. {r['estimated_mass'] * 1e3:.1f} g)"
        if "model_curve" in r:
            c = r["model_curve"]
            ax.plot(np.asarray(c["depth"]) * 1e3, np.asarray(c["tip_y"]) * 1e3, "-", color=col,
                    lw=1, alpha=0.7)
        ax.plot(r["depth"] * 1e3, r["tip_y"] * 1e3, "o", color=col, label=lab)
        ax.plot(r["depth"] * 1e3, r["predicted_tip_y"] * 1e3, "x", color=col)
        ax.plot(r["optimal_depth"] * 1e3, r["optimal_tip_y"] * 1e3, "*", color=col, ms=10)
    ax.set_xlabel("insertion depth d (mm)")
    ax.set_ylabel("tip y (mm)")
    ax.set_title("payload (Fig. 13): model y_tip(d) for the true mass; o measured at the\n"
                 "depth the scheduler chose, x model there, * model optimum", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
