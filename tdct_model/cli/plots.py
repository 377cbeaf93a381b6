"""The pictures of ``tdct-model ... --plot FILE``: matplotlib (Agg), one function each."""

from __future__ import annotations

import math

import numpy as np

from .parsing import InputError

__all__ = ["plot_capacity", "plot_compliance", "plot_optimal_depth", "plot_shape", "plot_sweep"]


def save(plt, fig, path: str) -> None:
    """Write the figure; a path that cannot be written is bad input (one line, exit 2), not a
    traceback (and not exit 1, which means "not converged")."""
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        msg = f"--plot: cannot write {path!r}: {exc.strerror or exc}"
        raise InputError(msg) from None
    finally:
        plt.close(fig)


def pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_shape(model, res, path: str) -> None:
    plt = pyplot()
    P = res.positions * 1e3
    L = model.length * 1e3
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.5))
    n2 = int(np.searchsorted(res.s, res.depth, side="right")) if res.depth > 0 else 0
    for ax, (i, j), (xl, yl) in ((ax1, (2, 1), ("z (mm)", "y (mm)")),
                                 (ax2, (2, 0), ("z (mm)", "x (mm)"))):
        ax.plot(P[:, i], P[:, j], "-", color="0.6", lw=6, solid_capstyle="round",
                label="soft body")
        if n2 > 0:
            ax.plot(P[:n2, i], P[:n2, j], "-", color="tab:blue", lw=2,
                    label=f"Nitinol (d = {res.depth * 1e3:g} mm)")
        ax.plot(P[-1, i], P[-1, j], "o", color="k", ms=4)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlim(-0.1 * L, 1.1 * L)
        ax.grid(True, alpha=0.3)
    ax1.set_title("shape, z-y view")
    ax2.set_title("shape, z-x view")
    ax1.legend(loc="best", fontsize=8)
    tau = ", ".join(f"{t:g}" for t in res.tensions)
    status = "" if res.converged else "  [NOT CONVERGED]"
    fig.suptitle(f"tensions [{tau}] N, depth {res.depth * 1e3:g} mm{status}")
    fig.tight_layout()
    save(plt, fig, path)


def plot_compliance(model, res, c, path: str) -> None:
    plt = pyplot()
    th = np.linspace(0, 2 * np.pi, 181)
    lam = c.eigenvalues
    ax3, ax2 = c.axes[2], c.axes[1]
    # CE points in the plane of the two largest axes: lam3 cos, lam2 sin (mm/N)
    u, v = lam[2] * np.cos(th), lam[1] * np.sin(th)
    # the CE's projection on the z-y plane (image of the unit force sphere under the z, y
    # rows of CM: an ellipse from their SVD), scaled to ~L/5 at the tip
    uzy, szy, _ = np.linalg.svd(c.matrix[[2, 1], :])
    ring = uzy @ (szy[:, None] * np.vstack([np.cos(th), np.sin(th)]))
    scale = 0.2 * model.length / max(szy[0], 1e-300)
    tip = res.tip_position
    ez = (tip[2] + scale * ring[0]) * 1e3
    ey = (tip[1] + scale * ring[1]) * 1e3
    fig = plt.figure(figsize=(11, 4.5))
    a1 = fig.add_subplot(1, 2, 1)
    P = res.positions * 1e3
    n2 = int(np.searchsorted(res.s, res.depth, side="right")) if res.depth > 0 else 0
    a1.plot(P[:, 2], P[:, 1], "-", color="0.6", lw=6, solid_capstyle="round", label="soft body")
    if n2 > 0:
        a1.plot(P[:n2, 2], P[:n2, 1], "-", color="tab:blue", lw=2,
                label=f"Nitinol (d = {res.depth * 1e3:g} mm)")
    a1.plot(ez, ey, "-", color="tab:red", lw=1.2, label=f"CE projected on z-y (x{scale:.3g} N)")
    a1.set_xlabel("z (mm)")
    a1.set_ylabel("y (mm)")
    a1.set_aspect("equal", adjustable="datalim")
    a1.grid(True, alpha=0.3)
    a1.legend(loc="best", fontsize=8)
    a1.set_title("shape (z-y) with the CE at the tip")
    a2 = fig.add_subplot(1, 2, 2)
    a2.plot(u * 1e3, v * 1e3, "-", color="tab:red")
    a2.plot([-lam[2] * 1e3, lam[2] * 1e3], [0, 0], ":", color="k", lw=0.8)
    a2.plot([0, 0], [-lam[1] * 1e3, lam[1] * 1e3], ":", color="k", lw=0.8)
    a2.set_xlabel(f"along mu3 = [{ax3[0]:+.2f}, {ax3[1]:+.2f}, {ax3[2]:+.2f}] (mm/N)")
    a2.set_ylabel(f"along mu2 = [{ax2[0]:+.2f}, {ax2[1]:+.2f}, {ax2[2]:+.2f}] (mm/N)")
    a2.set_aspect("equal", adjustable="datalim")
    a2.grid(True, alpha=0.3)
    a2.set_title(f"CE in the mu2-mu3 plane: lambda = {lam[2] * 1e3:.1f}, "
                 f"{lam[1] * 1e3:.1f}, {lam[0] * 1e3:.2f} mm/N", fontsize=9)
    fig.suptitle(f"tensions [{', '.join(f'{t:g}' for t in res.tensions)}] N, "
                 f"depth {res.depth * 1e3:g} mm")
    fig.tight_layout()
    save(plt, fig, path)


def plot_sweep(rows, tensions, depths, masses, tendon: int, path: str) -> None:
    plt = pyplot()
    nm, nt, nd = len(masses), len(tensions), len(depths)
    arr = {k: np.array([getattr(r, k) for r in rows]).reshape(nm, nt, nd)
           for k in ("tip_z", "tip_y", "tip_angle", "converged")}
    fig, axes = plt.subplots(nm, 3, figsize=(13, 3.8 * nm), squeeze=False)
    cmap = plt.get_cmap("viridis")
    dmm = np.asarray(depths) * 1e3
    for im, mass in enumerate(masses):
        for it, tau in enumerate(tensions):
            col = cmap(it / max(nt - 1, 1))
            for ax, key, scale in zip(axes[im], ("tip_z", "tip_y", "tip_angle"),
                                      (1e3, 1e3, 180 / math.pi), strict=True):
                vals = np.where(arr["converged"][im, it], arr[key][im, it] * scale, np.nan)
                ax.plot(dmm, vals, "o-" if nd < 30 else "-", ms=3, color=col,
                        label=f"{tau:g} N")
        for ax, lab in zip(axes[im], ("z_tip (mm)", "y_tip (mm)", "theta_tip (deg)"),
                           strict=True):
            ax.set_xlabel("insertion depth d (mm)")
            ax.set_ylabel(lab)
            ax.grid(True, alpha=0.3)
            ax.set_title(f"{lab.split()[0]}, tip mass {mass * 1e3:g} g, tendon {tendon}",
                         fontsize=9)
    axes[0, 2].legend(title="tension", fontsize=7, ncol=2)
    fig.tight_layout()
    save(plt, fig, path)


def plot_capacity(items, tensions, depths, target: float, path: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    cmap = plt.get_cmap("viridis")
    dmm = np.asarray(depths) * 1e3
    for it, t in enumerate(tensions):
        mass = [np.nan if x["mass"] is None else x["mass"] * 1e3
                for x in items if x["tension"] == t]
        ax.plot(dmm, mass, "o-" if len(depths) < 30 else "-", ms=3,
                color=cmap(it / max(len(tensions) - 1, 1)), label=f"{t:g} N")
    ax.set_xlabel("insertion depth d (mm)")
    ax.set_ylabel(f"load capacity (g) to reach y = {target * 1e3:g} mm")
    ax.grid(True, alpha=0.3)
    ax.legend(title="tension", fontsize=8)
    ax.set_title("tip load capacity vs insertion depth (Fig 14)")
    fig.tight_layout()
    save(plt, fig, path)


def plot_optimal_depth(model, tau, tension: float, curves, path: str) -> None:
    """Fig 13: y_tip vs depth per tip mass, the optimum of each marked."""
    from ..paper_analyses import delta_y_max  # noqa: PLC0415

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    L = model.length
    dd = np.linspace(0.0, L, 81)
    cmap = plt.get_cmap("plasma")
    for k, (m, o) in enumerate(curves):
        col = cmap(k / max(len(curves), 1))
        dense = delta_y_max(model, tau, m, dd)
        ax.plot(dense.depths * 1e3, dense.y_tip * 1e3, "-", color=col,
                label=f"{m * 1e3:g} g")
        ax.plot([o.depth * 1e3], [o.y_tip * 1e3], "o", color="k", ms=5)
        ax.annotate(f"{o.depth * 1e3:.1f} mm", (o.depth * 1e3, o.y_tip * 1e3),
                    textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.set_xlabel("insertion depth d (mm)")
    ax.set_ylabel("y_tip (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(title="tip mass", fontsize=8)
    ax.set_title(f"y_tip vs depth, tension {tension:g} N (Fig 13); dots: optimum")
    fig.tight_layout()
    save(plt, fig, path)
