"""Section ``table3``: per case, the mean Eq. (39) RMSE and tip error of ``shape/error`` in
its settled state (the last ``samples`` messages of its window)."""

from __future__ import annotations

import numpy as np

from tdct_model.case_guard import suspect_cases

__all__ = ["TOPICS", "print_text", "rows", "section"]

TOPICS: list[str] = []


def rows(windows, samples: int) -> list[dict]:
    out = []
    for c in windows:
        errs = c.settled(c.errors, samples)
        out.append({
            "case_id": c.case_id, "tension": float(c.tensions.max()), "depth": c.depth,
            "tip_force_y": float(c.tip_force[1]), "samples": len(errs),
            "rmse": float(np.mean([e[1] for e in errs])) if errs else float("nan"),
            "tip_error": float(np.mean([e[2] for e in errs])) if errs else float("nan"),
        })
    why = suspect_cases([r["rmse"] for r in out],  # the runner's guard, on the recording
                        [(round(r["depth"], 6), round(r["tip_force_y"], 6)) for r in out])
    for r, w in zip(out, why, strict=True):
        r["suspect"] = w
    return out


def section(windows, samples: int) -> dict:
    table = rows(windows, samples)
    out: dict = {"cases": table}
    good = [r for r in table if r["samples"] and not r["suspect"]]
    if good:
        out["mean_rmse"] = float(np.mean([r["rmse"] for r in good]))
        out["mean_tip_error"] = float(np.mean([r["tip_error"] for r in good]))
    return out


def print_text(sec: dict) -> None:
    print(f"{'case':<18}{'tension N':>10}{'depth mm':>10}{'F_y N':>8}{'RMSE mm':>10}"
          f"{'tip mm':>9}{'n':>5}")
    for r in sec["cases"]:
        print(f"{r['case_id']:<18}{r['tension']:>10.2f}{r['depth'] * 1e3:>10.1f}"
              f"{r['tip_force_y']:>8.3f}{r['rmse'] * 1e3:>10.2f}{r['tip_error'] * 1e3:>9.2f}"
              f"{r['samples']:>5}" + (f"  {r['suspect']}" if r.get("suspect") else ""))
    if "mean_rmse" in sec:
        n = sum(1 for r in sec["cases"] if r["samples"] and not r.get("suspect"))
        print(f"mean over {n} cases: RMSE {sec['mean_rmse'] * 1e3:.2f} mm, "
              f"tip error {sec['mean_tip_error'] * 1e3:.2f} mm")


def plot(sec: dict, path) -> None:
    """Per-case RMSE and tip error (mm), as the paper's Table 3 columns."""
    from .plotting import pyplot  # noqa: PLC0415

    plt = pyplot()
    cases = sec["cases"]
    x = np.arange(len(cases))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.18 * len(cases)), 3.5))
    ax.bar(x - 0.2, [c["rmse"] * 1e3 for c in cases], 0.4, label="RMSE (Eq. 39)")
    ax.bar(x + 0.2, [c["tip_error"] * 1e3 for c in cases], 0.4, label="tip error")
    ax.set_xticks(x, [c["case_id"] for c in cases], rotation=90, fontsize=6)
    ax.set_ylabel("mm")
    ax.set_title("Table 3: measured shape vs model")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
