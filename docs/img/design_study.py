#!/usr/bin/env python3
"""docs/img/design_study.png: Fig. 14's load capacity over backbone diameters (README).

    .venv/bin/python docs/img/design_study.py [--scheduler none|local|tcp://host:port]

A design study of the same analysis as ``tdct-model capacity --tension 10 --depth
0:0.16:0.02 --vary backbone_outer_diameter=1.2e-3:2.0e-3:5`` (the tube's inner diameter,
1.118 mm, and its linear density kept as in Table 2): the largest tip mass 10 N on tendon 1
lifts to y = 0, per depth, one curve per backbone.
"""
import argparse
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from tdct_model import load_params
from tdct_model.studies import parse_vary, run_study


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scheduler", default=None)
    args = ap.parse_args()
    depths = np.round(np.arange(0.0, 0.1601, 0.02), 10).tolist()
    spec = {"tensions": [10.0], "depths": depths, "tendon": 1, "target_y": 0.0}
    vary = [parse_vary("backbone_outer_diameter=1.2e-3:2.0e-3:5")]
    rows = sorted(run_study("capacity", spec, load_params(), vary, scheduler=args.scheduler,
                            progress=sys.stderr.isatty()),
                  key=lambda r: (r["design"], r["depth"]))
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for od in sorted({r["backbone_outer_diameter"] for r in rows}):
        mine = [r for r in rows if r["backbone_outer_diameter"] == od]
        ax.plot([r["depth"] * 1e3 for r in mine], [r["mass"] * 1e3 for r in mine], "o-",
                ms=4, label=f"OD {od * 1e3:.1f} mm")
        best = max(mine, key=lambda r: r["mass"])
        print(f"| {od * 1e3:.1f} | {best['depth'] * 1e3:.0f} | {best['mass'] * 1e3:.1f} | "
              f"{mine[0]['mass'] * 1e3:.1f} |")
    ax.set_xlabel("insertion depth d (mm)")
    ax.set_ylabel("load capacity (g) lifted to y = 0")
    ax.set_title("10 N on tendon 1: capacity over backbone outer diameters", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig("docs/img/design_study.png", dpi=100)


if __name__ == "__main__":
    main()
