"""``tdct-model solve`` and ``tdct-model compliance``: one forward solve."""

from __future__ import annotations

import argparse
import io
import math
import sys

from ..jsonout import dump_json
from . import plots
from .parsing import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    EXIT_UNSTABLE,
    PROG,
    check_depths,
    check_plot_path,
    mm,
    model_from_args,
    number,
    tension_vector,
    tip_wrench,
)

__all__ = ["cmd_compliance", "cmd_solve"]


def _solve(args: argparse.Namespace, out: io.TextIOBase):
    model = model_from_args(args)
    tau = tension_vector(args, model)
    f, mt = tip_wrench(args)
    depth = number(args.depth, "--depth")
    check_depths(model, [depth], "--depth")
    model.check_inputs(tau, depth, f, mt)
    check_plot_path(args.plot)
    return model, model.solve(tau, depth, tip_force=f, tip_moment=mt)


def _unstable(args: argparse.Namespace, res) -> bool:
    """An unstable equilibrium is refused (exit 1, why on stderr) unless --allow-unstable."""
    if res.stable is not False or args.allow_unstable:
        return False
    where = ("" if res.conjugate_point is None
             else f" (conjugate point near s = {res.conjugate_point * 1e3:.1f} mm)")
    sys.stderr.write(f"{PROG} {args.command}: the equilibrium found is unstable{where}: the "
                     "robot would buckle away from it; no stable one was reached by load "
                     "continuation. --allow-unstable accepts it.\n")
    return True


def cmd_solve(args: argparse.Namespace, out: io.TextIOBase) -> int:
    model, res = _solve(args, out)
    if args.json:
        dump_json(res.to_dict(), out)
    else:
        out.write(f"converged   {res.converged}  ({res.message})\n"
                  f"residual    {res.residual:.3e} N   iterations {res.iterations}\n"
                  f"tensions    {', '.join(f'{t:g}' for t in res.tensions)} N   "
                  f"depth {res.depth * 1e3:g} mm\n")
        if res.converged:
            p = res.tip_position
            out.write(f"tip         x {mm(p[0]):.3f}  y {mm(p[1]):.3f}  z {mm(p[2]):.3f} mm\n"
                      f"tip angle   {math.degrees(res.tip_angle):.3f} deg\n"
                      f"stable      {'unchecked' if res.stable is None else res.stable}\n")
        else:
            out.write("tip         none: no equilibrium found (the last iterate is no pose)\n")
    if args.plot:
        plots.plot_shape(model, res, args.plot)
    if not res.converged:
        return EXIT_NOT_CONVERGED
    return EXIT_UNSTABLE if _unstable(args, res) else EXIT_OK


def cmd_compliance(args: argparse.Namespace, out: io.TextIOBase) -> int:
    from ..tip_compliance import compliance, compliance_fd

    model, res = _solve(args, out)
    if not res.converged:
        dump_json({"converged": False, "message": res.message, "residual": res.residual,
                    "iterations": res.iterations, "tip_position": None}, out)
        return EXIT_NOT_CONVERGED
    fn = compliance_fd if args.method == "fd" else compliance
    c = fn(model, result=res)
    d = c.to_dict()
    d.update({"method": args.method, "units": "m/N", "residual": res.residual,
              "iterations": res.iterations, "tensions": res.tensions.tolist(),
              "depth": res.depth, "stable": res.stable,
              "conjugate_point": res.conjugate_point})
    if args.json:
        dump_json(d, out)
    else:
        out.write(f"compliance ({args.method}) at depth {res.depth * 1e3:g} mm, tensions "
                  f"{', '.join(f'{t:g}' for t in res.tensions)} N  [mm/N]\n")
        for row in c.matrix * 1e3:
            out.write("  " + "  ".join(f"{v:10.4f}" for v in row) + "\n")
        out.write("CE semi-axes (ascending) [mm/N] and axes:\n")
        for lam, ax in zip(c.eigenvalues, c.axes, strict=True):
            out.write(f"  {lam * 1e3:10.4f}   [{ax[0]:+.4f}, {ax[1]:+.4f}, {ax[2]:+.4f}]\n")
    if args.plot:
        plots.plot_compliance(model, res, c, args.plot)
    return EXIT_UNSTABLE if _unstable(args, res) else EXIT_OK
