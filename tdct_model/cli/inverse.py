"""``tdct-model inverse``: tensions and depth for a target tip pose."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from ..inverse import MODES, InverseSolver
from ..jsonout import dump_json
from .parsing import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    add_model_options,
    add_option_unless_given,
    cli_error,
    load_model_params,
    optional_number,
    optional_vector,
)

__all__ = ["add_inverse_parser", "run_inverse"]

def add_inverse_parser(subparsers: Any, parents: tuple = ()) -> argparse.ArgumentParser:
    """Register ``tdct-model inverse`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "inverse", parents=list(parents), help="tensions and depth for a target tip pose",
        description="Inverse solve: tendon tensions and insertion depth that put the tip at "
                    "--target (m, frame tdct_base). Exit 0 converged, 1 not (closest pose "
                    "and reason printed), 2 bad input.")
    p.add_argument("--target", metavar="X,Y,Z", default=None, help="target tip position, m")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--direction", metavar="DX,DY,DZ", default=None,
                   help="target tip tangent (normalised)")
    g.add_argument("--tip-angle", metavar="THETA", default=None,
                   help="target theta_tip in the z-y plane, rad (Fig. 8a)")
    p.add_argument("--mode", default="free", metavar="|".join(MODES),
                   help="insertion mode (default free)")
    p.add_argument("--depth", metavar="D", default=None,
                   help="insertion depth, m (required for --mode fixed; else a start guess)")
    p.add_argument("--depth-range", metavar="DMIN,DMAX", default=None,
                   help="allowed insertion depths, m (default 0,L)")
    p.add_argument("--max-tension", metavar="T", default=None,
                   help="tau_max, N (default: the parameter file's max_tension)")
    p.add_argument("--no-preload", action="store_true",
                   help="never pull antagonistic tendons together (pure pair rule)")
    p.add_argument("--tip-force", metavar="FX,FY,FZ", default=None, help="tip force, N")
    p.add_argument("--tip-moment", metavar="MX,MY,MZ", default=None, help="tip moment, N m")
    p.add_argument("--tol", metavar="M", default=None, help="position tolerance, m (1e-9)")
    add_model_options(p)
    add_option_unless_given(p, "--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_inverse)
    return p


def run_inverse(args: argparse.Namespace, out: Any = None) -> int:
    """``tdct-model inverse``: JSON (``--json``) or a short table on ``out`` (stdout)."""
    out = sys.stdout if out is None else out
    prog = "tdct-model inverse"
    try:
        if args.target is None:
            raise ValueError("--target X,Y,Z is required")
        target = optional_vector(args.target, "--target", 3)
        direction = optional_vector(args.direction, "--direction", 3)
        if direction is not None and np.linalg.norm(direction) < 1e-12:
            raise ValueError(f"--direction must be a non-zero vector, got {args.direction!r}")
        angle = optional_number(args.tip_angle, "--tip-angle")
        if args.mode not in MODES:
            raise ValueError(f"--mode must be one of {', '.join(MODES)}, got {args.mode!r}")
        depth = optional_number(args.depth, "--depth")
        if args.mode == "fixed" and depth is None:
            raise ValueError("--mode fixed needs --depth D")
        drange = optional_vector(args.depth_range, "--depth-range", 2)
        tmax = optional_number(args.max_tension, "--max-tension")
        if tmax is not None and tmax <= 0:
            raise ValueError(f"--max-tension must be > 0 N, got {args.max_tension!r}")
        f = optional_vector(args.tip_force, "--tip-force", 3)
        mt = optional_vector(args.tip_moment, "--tip-moment", 3)
        tol = optional_number(args.tol, "--tol")
        params = load_model_params(args)
        if depth is not None and not 0.0 <= depth <= params.depth_limit:
            raise ValueError(f"--depth must be in [0, max depth] = [0, {params.depth_limit!r}] m, "
                             f"got {depth!r}")
        inv = InverseSolver(params, max_tension=tmax,
                            depth_range=tuple(drange) if drange else None,  # type: ignore[arg-type]
                            preload=not args.no_preload, tol=tol if tol is not None else 1e-9)
        res = inv.solve(target, direction=direction, tip_angle=angle, mode=args.mode,
                        depth=depth, tip_force=f, tip_moment=mt, warm=False)
    except ValueError as exc:
        return cli_error(prog, exc)
    if getattr(args, "json", False):
        dump_json(res.to_dict(), out)
    else:
        p = res.tip_position
        out.write(f"converged       {res.converged}  ({res.message})\n"
                  f"mode            {res.mode}\n"
                  f"tensions        {', '.join(f'{t:.6g}' for t in res.tensions)} N\n"
                  f"depth           {res.depth * 1e3:.6g} mm\n"
                  f"tip             x {p[0] * 1e3:.4f}  y {p[1] * 1e3:.4f}  "
                  f"z {p[2] * 1e3:.4f} mm\n"
                  f"position error  {res.position_error:.3e} m\n")
        if res.direction_error is not None:
            out.write(f"direction error {res.direction_error:.3e} rad\n")
        if res.angle_error is not None:
            out.write(f"angle error     {res.angle_error:.3e} rad\n")
        if res.compliance_major is not None:
            out.write(f"major compliance {res.compliance_major * 1e3:.4g} mm/N\n")
    return EXIT_OK if res.converged else EXIT_NOT_CONVERGED
