"""``tdct-model sweep``, ``table3``, ``capacity``, ``optimal-depth``: the paper's analyses."""

from __future__ import annotations

import argparse
import csv
import io
import math
import sys

from ..jsonout import dump_json
from . import plots
from .parsing import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    InputError,
    check_depths,
    check_plot_path,
    check_tendon,
    mm,
    model_from_args,
    number,
    on_tendon,
    one_line,
    parse_numbers,
    progress,
)
from .studies import run_cli_study, wants_study

__all__ = ["cmd_capacity", "cmd_optimal_depth", "cmd_sweep", "cmd_table3"]


def _rows_output(rows, nt: int, args: argparse.Namespace, out: io.TextIOBase,
                 human) -> None:
    cols = [f"tension_{i + 1}" for i in range(nt)] + [
        "depth", "tip_mass", "tip_x", "tip_y", "tip_z", "tip_angle", "converged", "residual",
        "iterations"]
    if args.csv:
        w = csv.writer(out, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([*(f"{t:.12g}" for t in r.tensions), f"{r.depth:.12g}",
                        f"{r.tip_mass:.12g}", f"{r.tip_x:.12g}", f"{r.tip_y:.12g}",
                        f"{r.tip_z:.12g}", f"{r.tip_angle:.12g}", int(r.converged),
                        f"{r.residual:.3e}", r.iterations])
    elif args.json:
        dump_json([r.as_dict() for r in rows], out)
    else:
        human(rows, out)


def _human_rows(rows, out: io.TextIOBase, tendon: int | None = None) -> None:
    out.write("  #  tension(N)  depth(mm)  mass(g)    x(mm)     y(mm)     z(mm)  "
              "theta(deg)  conv  residual  iter\n")
    for r in rows:
        tau = (r.tensions[tendon - 1] if tendon is not None else
               "/".join(f"{t:g}" for t in r.tensions))
        tau_s = f"{tau:10g}" if tendon is not None else f"{tau:>10}"
        out.write(f"{r.index + 1:3d}  {tau_s}  {r.depth * 1e3:9.1f}  {r.tip_mass * 1e3:7.1f}  "
                  f"{mm(r.tip_x):7.3f}  {mm(r.tip_y):8.3f}  {mm(r.tip_z):8.3f}  "
                  f"{math.degrees(r.tip_angle):10.3f}  {'yes' if r.converged else 'NO':>4}  "
                  f"{r.residual:8.1e}  {r.iterations:4d}\n")


def cmd_sweep(args: argparse.Namespace, out: io.TextIOBase) -> int:
    from ..paper_analyses import Sweep

    model = model_from_args(args)
    check_tendon(model, args.tendon)
    tensions = parse_numbers(args.tensions, "--tensions")
    depths = parse_numbers(args.depths, "--depths")
    masses = parse_numbers(args.tip_masses, "--tip-masses")
    check_depths(model, depths, "--depths")
    for m in masses:
        if m < 0:
            msg = f"--tip-masses: mass must be >= 0 kg, got {m!r}"
            raise InputError(msg)
    check_plot_path(args.plot)
    if wants_study(args):
        for t in tensions:
            on_tendon(model, t, args.tendon)
        spec = {"tensions": tensions, "depths": depths, "tip_masses": masses,
                "tendon": args.tendon}
        return run_cli_study(args, out, "sweep", spec, model.params)
    sweep = Sweep(model, tensions, depths, masses, tendon=args.tendon, progress=progress(args))
    rows = sweep.rows()
    _rows_output(rows, model.n_tendons, args, out,
                 lambda rs, o: _human_rows(rs, o, args.tendon))
    if args.plot:
        plots.plot_sweep(rows, tensions, depths, masses, args.tendon, args.plot)
    return EXIT_OK if all(r.converged for r in rows) else EXIT_NOT_CONVERGED


def cmd_table3(args: argparse.Namespace, out: io.TextIOBase) -> int:
    from ..paper_analyses import TABLE3_DEPTHS, TABLE3_TENSIONS, TABLE3_TIP_MASSES, table3

    model = model_from_args(args)
    check_tendon(model, args.tendon)
    rows = table3(model, tendon=args.tendon, progress=progress(args))

    def human(rs, o) -> None:
        o.write("TDCT model on the paper's Table 3 input grid (tendon "
                f"{args.tendon}; tip mass hung at the tip, weight along -y)\n")
        o.write(f"tensions {', '.join(f'{t:g}' for t in TABLE3_TENSIONS)} N x depths "
                f"{', '.join(f'{d * 1e3:g}' for d in TABLE3_DEPTHS)} mm x tip masses "
                f"{', '.join(f'{m * 1e3:g}' for m in TABLE3_TIP_MASSES)} g = {len(rs)} cases; "
                "tip position in mm, frame tdct_base\n")
        _human_rows(rs, o, args.tendon)
        ok = sum(r.converged for r in rs)
        o.write(f"{ok}/{len(rs)} converged, max residual "
                f"{max(r.residual for r in rs):.1e} N\n")

    _rows_output(rows, model.n_tendons, args, out, human)
    return EXIT_OK if all(r.converged for r in rows) else EXIT_NOT_CONVERGED


def cmd_capacity(args: argparse.Namespace, out: io.TextIOBase) -> int:
    from ..paper_analyses import AnalysisError, load_capacity

    model = model_from_args(args)
    check_tendon(model, args.tendon)
    tensions = parse_numbers(args.tension, "--tension")
    depths = parse_numbers(args.depth, "--depth")
    target = number(args.target_y, "--target-y")
    check_depths(model, depths, "--depth")
    for t in tensions:
        on_tendon(model, t, args.tendon)
    check_plot_path(args.plot)
    if wants_study(args):
        spec = {"tensions": tensions, "depths": depths, "tendon": args.tendon,
                "target_y": target}
        return run_cli_study(args, out, "capacity", spec, model.params)
    from tqdm import tqdm

    items: list[dict] = []
    failed = False
    cases = [(t, d) for t in tensions for d in depths]
    for t, d in tqdm(cases, file=sys.stderr, disable=not progress(args) or len(cases) < 2,
                     leave=False, unit="case"):
        try:
            lc = load_capacity(model, t, d, args.tendon, target)
            item = {"tension": t, "depth": d, "mass": lc.mass, "reached": lc.reached,
                    "converged": True, "y_tip": lc.y_tip,
                    "y_tip_unloaded": lc.y_tip_unloaded, "target_y": target,
                    "message": lc.message}
        except AnalysisError as exc:
            failed = True
            item = {"tension": t, "depth": d, "mass": None, "reached": False,
                    "converged": False, "y_tip": None, "y_tip_unloaded": None,
                    "target_y": target, "message": one_line(str(exc))}
        items.append(item)
    if args.json:
        dump_json(items, out)
    else:
        out.write(f"load capacity: largest tip mass lifted to y = {target * 1e3:g} mm "
                  f"(tendon {args.tendon})\n tension(N)  depth(mm)  mass(g)  note\n")
        for it in items:
            mass = "-" if it["mass"] is None else f"{it['mass'] * 1e3:.3f}"
            note = "" if it["reached"] else it["message"]
            out.write(f" {it['tension']:10g}  {it['depth'] * 1e3:9.1f}  {mass:>7}  {note}\n")
    if args.plot:
        plots.plot_capacity(items, tensions, depths, target, args.plot)
    return EXIT_NOT_CONVERGED if failed else EXIT_OK


def cmd_optimal_depth(args: argparse.Namespace, out: io.TextIOBase) -> int:
    from ..paper_analyses import AnalysisError, optimal_depth

    model = model_from_args(args)
    check_tendon(model, args.tendon)
    tension = number(args.tension, "--tension")
    tau = on_tendon(model, tension, args.tendon)
    masses = parse_numbers(args.tip_mass, "--tip-mass")
    for m in masses:
        if m < 0:
            msg = f"--tip-mass must be >= 0 kg, got {m!r}"
            raise InputError(msg)
    step = number(args.grid_step, "--grid-step")
    if step <= 0 or step > model.length:
        msg = f"--grid-step must be in (0, L], got {step!r}"
        raise InputError(msg)
    check_plot_path(args.plot)
    if wants_study(args):
        spec = {"tension": tension, "tip_masses": masses, "tendon": args.tendon,
                "grid_step": step}
        return run_cli_study(args, out, "optimal-depth", spec, model.params)
    results: list[dict] = []
    curves = []
    failed = False
    for m in masses:
        try:
            o = optimal_depth(model, tau, m, args.tendon, grid_step=step)
            d = o.to_dict()
            d.update({"tension": tension, "tendon": args.tendon, "converged": True,
                      "message": "converged"})
            results.append(d)
            curves.append((m, o))
        except AnalysisError as exc:
            failed = True
            results.append({"tension": tension, "tendon": args.tendon, "tip_mass": m,
                            "depth": None, "delta_y_max": None, "converged": False,
                            "message": one_line(str(exc))})
    if args.json:
        dump_json(results[0] if len(results) == 1 else results, out)
    else:
        out.write(f"optimal insertion depth (tension {tension:g} N on tendon {args.tendon})\n"
                  " mass(g)  depth(mm)  y_tip(mm)  y_tip(d=0)(mm)  delta_y_max(mm)\n")
        for r in results:
            if r["depth"] is None:
                out.write(f" {r['tip_mass'] * 1e3:7g}  not converged: {r['message']}\n")
                continue
            out.write(f" {r['tip_mass'] * 1e3:7g}  {r['depth'] * 1e3:9.3f}  "
                      f"{r['y_tip'] * 1e3:9.3f}  {r['y_tip0'] * 1e3:14.3f}  "
                      f"{r['delta_y_max'] * 1e3:15.3f}\n")
    if args.plot and curves:
        plots.plot_optimal_depth(model, tau, tension, curves, args.plot)
    return EXIT_NOT_CONVERGED if failed else EXIT_OK
