"""Section ``pick_place`` (Fig. 12): per insertion step the measured tip (object) position,
the model's prediction for the known payload at the measured actuation, and their distance."""

from __future__ import annotations

import math

import numpy as np

from tdct_model import TDCTModel, load_params

__all__ = ["TOPICS", "plot", "print_text", "section"]

TOPICS: list[str] = []


def _settled_actuation(c, samples: int) -> tuple[np.ndarray | None, float]:
    taus = [t for _, t in c.settled(c.tensions_measured, samples) if np.all(np.isfinite(t))]
    depths = [d for _, d in c.settled(c.depths_measured, samples) if np.isfinite(d)]
    tau = np.maximum(np.mean(taus, axis=0), 0.0) if taus else None
    return tau, float(np.mean(depths)) if depths else math.nan


def section(windows, samples: int, model: TDCTModel | None = None) -> dict:
    model = model or TDCTModel(load_params())
    steps = []
    for c in windows:
        shapes = c.settled(c.shapes, samples)
        tau, depth = _settled_actuation(c, samples)
        row = {"case_id": c.case_id, "depth": depth, "measured_tip": None,
               "predicted_tip": None, "error": math.nan, "samples": len(shapes)}
        if shapes and tau is not None and math.isfinite(depth):
            tip = np.mean([p[-1] for _, _, p in shapes], axis=0)
            res = model.solve(tau, min(max(depth, 0.0), model.max_depth), tip_force=c.tip_force)
            row["measured_tip"] = tip.tolist()
            row["measured_shape"] = shapes[-1][2].tolist()  # the last settled backbone
            if res.converged:
                row["predicted_tip"] = res.tip_position.tolist()
                row["predicted_shape"] = res.positions.tolist()
                row["error"] = float(np.linalg.norm(tip - res.tip_position))
        steps.append(row)
    return {"steps": steps}


def print_text(sec: dict) -> None:
    print(f"{'step':<8}{'depth mm':>9}{'meas y':>9}{'meas z':>9}{'model y':>9}{'model z':>9}"
          f"{'err mm':>8}")
    for r in sec["steps"]:
        m = r["measured_tip"] or [math.nan] * 3
        p = r["predicted_tip"] or [math.nan] * 3
        print(f"{r['case_id']:<8}{r['depth'] * 1e3:>9.1f}{m[1] * 1e3:>9.2f}{m[2] * 1e3:>9.2f}"
              f"{p[1] * 1e3:>9.2f}{p[2] * 1e3:>9.2f}{r['error'] * 1e3:>8.2f}")


def plot(sec: dict, path) -> None:
    """Fig. 12 style: the robot's backbone (z, y) per insertion step, measured (solid) and the
    model's for the known object (dashed), the object at the tip."""
    from .plotting import pyplot  # noqa: PLC0415

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    for k, r in enumerate(sec["steps"]):
        if r["measured_tip"] is None:
            continue
        col = f"C{k % 10}"
        shape = np.asarray(r.get("measured_shape") or [r["measured_tip"]]) * 1e3
        ax.plot(shape[:, 2], shape[:, 1], "-", color=col,
                label=f"{r['depth'] * 1e3:.0f} mm (error {r['error'] * 1e3:.1f} mm)")
        m = np.asarray(r["measured_tip"]) * 1e3
        ax.plot(m[2], m[1], "s", color=col, ms=8)
        if r.get("predicted_shape") is not None:
            pred = np.asarray(r["predicted_shape"]) * 1e3
            ax.plot(pred[:, 2], pred[:, 1], "--", color=col, lw=1)
    ax.set_xlabel("z (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("pick and place (Fig. 12): 50 g object at the tip; solid measured, dashed "
                 "model", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(title="insertion", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
