"""``tdct-model calibrate``: fit robot parameters to measured shapes."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..calibration import DEFAULT_FIT, FITTABLE, calibrate, check_cases, check_fit, load_cases
from ..jsonout import dump_json
from .parsing import (
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    add_model_options,
    add_option_unless_given,
    cli_error,
    load_model_params,
)

__all__ = ["add_calibrate_parser", "run_calibrate"]



def add_calibrate_parser(subparsers: Any, parents: tuple = ()) -> argparse.ArgumentParser:
    """Register ``tdct-model calibrate`` on an argparse subparsers object."""
    p = subparsers.add_parser(
        "calibrate", parents=list(parents), help="fit parameters to measured shapes",
        description="Fit robot parameters to measured shapes (CSV/JSON cases, see "
                    "docs/inverse.md). Exit 0 converged, 1 not, 2 bad input.")
    p.add_argument("cases", metavar="CASES.{csv,json}", nargs="?", default=None,
                   help="measured cases")
    p.add_argument("--fit", metavar="NAME[,NAME...]", default=",".join(DEFAULT_FIT),
                   help=f"parameters to fit (default {DEFAULT_FIT[0]}); fittable: "
                        f"{', '.join(FITTABLE)}")
    p.add_argument("--write-params", metavar="OUT.yaml", default=None,
                   help="write the calibrated parameter file")
    add_model_options(p)
    add_option_unless_given(p, "--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_calibrate)
    return p


def run_calibrate(args: argparse.Namespace, out: Any = None) -> int:
    """``tdct-model calibrate``: fitted values, standard errors, RMSE before/after."""
    out = sys.stdout if out is None else out
    prog = "tdct-model calibrate"
    try:
        if args.cases is None:
            raise ValueError("give the cases file: tdct-model calibrate CASES.{csv,json}")
        fit = check_fit(args.fit)
        params = load_model_params(args)
        cases = load_cases(args.cases)
        check_cases(cases, params)
        wp = getattr(args, "write_params", None)
        if wp is not None and not str(wp).endswith((".yaml", ".yml")):
            raise ValueError(f"--write-params: file must end in .yaml, got {wp!r}")
        res = calibrate(params, cases, fit)
    except ValueError as exc:
        return cli_error(prog, exc)
    if getattr(args, "write_params", None):
        import yaml

        d = res.params.to_dict()
        try:
            Path(args.write_params).write_text(yaml.safe_dump({"robot": d}, sort_keys=False))
        except OSError as exc:
            return cli_error(prog, ValueError(f"cannot write {args.write_params}: {exc.strerror}"))
    if getattr(args, "json", False):
        dump_json(res.to_dict(), out)
    else:
        out.write(f"converged  {res.converged}  ({res.message})\n")
        for k in res.fit:
            out.write(f"{k:26s} {res.initial[k]:.6g} -> {res.fitted[k]:.6g} "
                      f"+- {res.standard_errors[k]:.3g}\n")
        out.write(f"RMSE       {res.rmse_before * 1e3:.4f} mm -> {res.rmse_after * 1e3:.4f} mm "
                  f"({res.n_points} points, {len(res.cases)} cases)\n")
        for c in res.cases:
            out.write(f"  {c['name']:12s} RMSE {c['rmse_before'] * 1e3:.3f} -> "
                      f"{c['rmse_after'] * 1e3:.3f} mm   tip {c['tip_error_before'] * 1e3:.3f} -> "
                      f"{c['tip_error_after'] * 1e3:.3f} mm\n")
    return EXIT_OK if res.converged else EXIT_NOT_CONVERGED

