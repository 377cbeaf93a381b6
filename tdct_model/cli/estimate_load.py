"""``tdct-model estimate-load``: the tip load from a measured shape file (CSV ``s,x,y,z``).

Kept in its own module and registered on the CLI's subparsers in one line, so the CLI's own
layout can change without touching it. Exit codes: 0 converged, 1 not converged (the reason
is printed / in JSON), 2 bad input (unreadable file, bad numbers).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..jsonout import dump_json
from ..load_estimate import estimate_tip_load
from ..number_checks import finite_float
from .parsing import add_option_unless_given

__all__ = ["add_estimate_load_parser", "read_shape_csv", "run_estimate_load"]

PROG = "tdct-model estimate-load"


def read_shape_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``s,x,y,z`` rows (header required, m, frame tdct_base) -> s (N,), positions (N, 3).

    Raises:
        ValueError: missing file/columns or a non-numeric cell (row named).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        msg = f"cannot read --shape {path}: {exc.strerror or exc}"
        raise ValueError(msg) from None
    reader = csv.DictReader(text.splitlines())
    need = ["s", "x", "y", "z"]
    header = [h.strip() for h in (reader.fieldnames or [])]
    if any(k not in header for k in need):
        msg = f"--shape {path}: header must have columns s,x,y,z, got {','.join(header) or 'none'}"
        raise ValueError(msg)
    rows = []
    for i, row in enumerate(reader, start=2):
        row = {(k or "").strip(): v for k, v in row.items()}
        try:
            rows.append([float(row[k]) for k in need])
        except (TypeError, ValueError):
            msg = f"--shape {path}, line {i}: non-numeric value in {row}"
            raise ValueError(msg) from None
    data = np.asarray(rows, dtype=float).reshape(-1, 4)
    return data[:, 0], data[:, 1:4]


def _numbers(text: str, name: str) -> list[float]:
    vals = [finite_float(v, name) for v in text.split(",") if v.strip()]
    if not vals:
        msg = f"{name} must be comma-separated numbers, got {text!r}"
        raise ValueError(msg)
    return vals


def add_estimate_load_parser(subparsers: Any, parents: tuple | list = ()) -> argparse.ArgumentParser:
    """Register ``estimate-load`` on the CLI's subparsers (``--params``/``--set`` come from
    the common parent)."""
    p = subparsers.add_parser(
        "estimate-load", parents=list(parents),
        help="tip load from a measured shape (deflection-based force sensing)",
        description="Estimate the tip force from a measured backbone (CSV s,x,y,z in m, frame "
                    "tdct_base), the measured tensions and depth. Exit 0 converged, 1 not "
                    "(reason given), 2 bad input.")
    p.add_argument("--shape", required=True, metavar="FILE.csv", help="measured shape")
    p.add_argument("--tensions", required=True, metavar="T1,...,Tn", help="tensions, N")
    p.add_argument("--depth", required=True, metavar="D", help="insertion depth, m")
    p.add_argument("--noise", default="0.0002", metavar="M",
                   help="sensor noise per coordinate, m (default 0.0002)")
    p.add_argument("--load", choices=("force", "mass"), default="mass",
                   help="mass (default): a payload along gravity (1 parameter, what the shape "
                        "tells best); force: 3 components")
    p.add_argument("--moment", action=argparse.BooleanOptionalAction, default=True,
                   help="fit a tendon-moment nuisance (default; absorbs a tendon offset or "
                        "stiffness error that would otherwise read as load); --no-moment: "
                        "marginalise it into the std instead")
    p.add_argument("--stiffness-std", default="0.03", metavar="REL",
                   help="how well the body's stiffness is known, relative 1 sigma (default "
                        "0.03; lower after calibrating): part of the reported std")
    add_option_unless_given(p, "--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_estimate_load)
    return p


def run_estimate_load(args: argparse.Namespace, out: Any = None) -> int:
    from ..params import load_params  # noqa: PLC0415
    from ..forward_model import TDCTModel  # noqa: PLC0415

    out = sys.stdout if out is None else out
    try:
        model = TDCTModel(load_params(args.params, getattr(args, "set", None) or None))
        s, pos = read_shape_csv(args.shape)
        tau = _numbers(args.tensions, "--tensions")
        depth = _numbers(args.depth, "--depth")
        noise = _numbers(args.noise, "--noise")
        stiffness_std = _numbers(args.stiffness_std, "--stiffness-std")
        if len(depth) != 1 or len(noise) != 1 or len(stiffness_std) != 1:
            msg = "--depth, --noise and --stiffness-std take one number each"
            raise ValueError(msg)
        if stiffness_std[0] < 0:
            msg = f"--stiffness-std must be >= 0, got {stiffness_std[0]!r}"
            raise ValueError(msg)
        if len(tau) != model.n_tendons:
            msg = f"--tensions needs {model.n_tendons} values, got {len(tau)}"
            raise ValueError(msg)
    except ValueError as exc:
        sys.stderr.write(f"{PROG}: error: {' '.join(str(exc).split())}\n")
        return 2
    est = estimate_tip_load(model, s, pos, tau, depth[0], noise=noise[0], load=args.load,
                            moment=args.moment, stiffness_std=stiffness_std[0])
    if args.json:
        dump_json(est.to_dict(), out)
    else:
        if est.converged:
            f = est.tip_force
            out.write(f"tip force {f[0]:+.4f} {f[1]:+.4f} {f[2]:+.4f} N "
                      f"(std {' '.join(f'{v:.4f}' for v in est.force_std)} N)\n"
                      f"tip mass {est.tip_mass * 1e3:.2f} g (std {est.tip_mass_std * 1e3:.2f} "
                      f"g), shape RMSE {est.rmse * 1e3:.3f} mm, {est.points} points, "
                      f"{est.iterations} iterations\n")
            if est.model_error:
                out.write(f"note: {est.model_error}\n")
        else:
            out.write(f"not converged: {est.message}\n")
    return 0 if est.converged else 1
