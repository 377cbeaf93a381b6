"""Shared parsing of the ``tdct-model`` subcommands: numbers, vectors and ranges, the model
from ``--params``/``--set``, tensions, tip wrench, depth and plot-path checks, exit codes.

Every check raises :class:`InputError` (a ``ValueError``) naming the option: one line on
stderr, exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from ..number_checks import finite_float

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_NOT_CONVERGED",
    "EXIT_OK",
    "EXIT_UNSTABLE",
    "InputError",
    "Parser",
    "parse_numbers",
    "parse_vector",
]

PROG = "tdct-model"
PLOT_SUFFIXES = (".png", ".pdf", ".svg")

EXIT_OK, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_UNSTABLE = EXIT_NOT_CONVERGED  # an unstable equilibrium is not a usable solution either


class InputError(ValueError):
    """Bad command-line input: reported as one line, exit code 2."""


def one_line(text: str) -> str:
    return " ".join(str(text).split())


def number(text: str, what: str) -> float:
    """A finite number given on the command line (:func:`tdct_model.number_checks.finite_float`)."""
    try:
        return finite_float(text.strip(), what)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def parse_vector(text: str, what: str, size: int | None = None) -> list[float]:
    """``"a,b,c"`` -> floats (finite); ``size`` checks the count."""
    items = [t for t in text.split(",")]
    if not text.strip() or any(not t.strip() for t in items):
        msg = f"{what}: expected comma-separated numbers, got {text!r}"
        raise InputError(msg)
    out = [number(t, what) for t in items]
    if size is not None and len(out) != size:
        msg = f"{what}: expected {size} comma-separated values, got {len(out)} ({text!r})"
        raise InputError(msg)
    return out


def parse_numbers(text: str, what: str) -> list[float]:
    """A list ``a,b,c`` or an inclusive range ``start:stop:step`` (items may mix, comma-
    separated: ``0:0.1:0.05,0.15``). The stop is included when it is on the step grid."""
    if not text.strip():
        msg = f"{what}: empty list"
        raise InputError(msg)
    out: list[float] = []
    for item in text.split(","):
        if ":" not in item:
            out.extend(parse_vector(item, what))
            continue
        parts = item.split(":")
        if len(parts) != 3:
            msg = f"{what}: a range is start:stop:step, got {item!r}"
            raise InputError(msg)
        start, stop, step = (number(p, what) for p in parts)
        if step <= 0:
            msg = f"{what}: range step must be > 0, got {step!r} in {item!r}"
            raise InputError(msg)
        if stop < start:
            msg = f"{what}: range stop {stop!r} is below its start {start!r} in {item!r}"
            raise InputError(msg)
        n = math.floor((stop - start) / step + 1e-9) + 1
        if n > 1_000_000:
            msg = f"{what}: range {item!r} has {n} points (limit 1000000)"
            raise InputError(msg)
        vals = [start + k * step for k in range(n)]
        # land exactly on the stop when it is on the grid (0:0.15:0.01 ends at 0.15, not
        # 0.15000000000000002, which would fall outside [0, L] for stop = L)
        if abs(vals[-1] - stop) <= 1e-9 * max(1.0, abs(stop)):
            vals[-1] = stop
        out.extend(round(v, 12) for v in vals)
    return out


class Parser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {one_line(message)}\n")


def model_from_args(args: argparse.Namespace):
    """The forward model of ``--params`` / ``--set``."""
    from ..params import load_params
    from ..forward_model import TDCTModel

    params = load_params(args.params, args.set or None)
    return TDCTModel(params)


def tension_vector(args: argparse.Namespace, model) -> np.ndarray:
    nt = model.n_tendons
    if args.tensions is not None and args.tension is not None:
        msg = "give either --tensions T1,...,Tn or --tension T (with --tendon), not both"
        raise InputError(msg)
    if args.tensions is not None:
        tau = parse_vector(args.tensions, "--tensions")
        if len(tau) != nt:
            msg = (f"--tensions: expected {nt} comma-separated values (one per tendon), "
                   f"got {len(tau)} ({args.tensions!r})")
            raise InputError(msg)
        for i, t in enumerate(tau):
            if t < 0:
                msg = f"--tensions: tension {i + 1} must be >= 0 N (tendons only pull), got {t!r}"
                raise InputError(msg)
        return np.asarray(tau)
    t = number(args.tension, "--tension") if args.tension is not None else 0.0
    return on_tendon(model, t, args.tendon)


def on_tendon(model, tension: float, tendon: int) -> np.ndarray:
    from ..paper_analyses import tendon_tensions

    check_tendon(model, tendon)
    return tendon_tensions(model, tension, tendon)


def check_tendon(model, tendon: int) -> None:
    if not 1 <= tendon <= model.n_tendons:
        msg = f"--tendon must be in 1..{model.n_tendons}, got {tendon}"
        raise InputError(msg)


def tip_wrench(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    from ..paper_analyses import tip_weight

    f = np.asarray(parse_vector(args.tip_force, "--tip-force", 3)) if args.tip_force \
        else np.zeros(3)
    mt = np.asarray(parse_vector(args.tip_moment, "--tip-moment", 3)) if args.tip_moment \
        else np.zeros(3)
    if args.tip_mass is not None:
        mass = number(args.tip_mass, "--tip-mass")
        if mass < 0:
            msg = f"--tip-mass must be >= 0 kg, got {mass!r}"
            raise InputError(msg)
        f = f + tip_weight(mass)
    return f, mt


def check_depths(model, depths: Sequence[float], what: str) -> None:
    L = model.max_depth
    for d in depths:
        if not 0.0 <= d <= L:
            msg = f"{what}: depth must be in [0, max depth] = [0, {L!r}] m, got {d!r}"
            raise InputError(msg)


def check_plot_path(path: str | None) -> None:
    if path is None:
        return
    p = Path(path)
    if p.suffix.lower() not in PLOT_SUFFIXES:
        msg = f"--plot: file must end in {', '.join(PLOT_SUFFIXES)}, got {path!r}"
        raise InputError(msg)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        msg = f"--plot: directory {str(parent)!r} does not exist"
        raise InputError(msg)
    if not os.access(parent, os.W_OK):
        msg = f"--plot: directory {str(parent)!r} is not writable"
        raise InputError(msg)


def progress(args: argparse.Namespace) -> bool:
    return not args.quiet and sys.stderr.isatty()


def mm(v: float, nd: int = 3) -> float:
    """m -> mm rounded to ``nd`` decimals, without printing -0.000 for round-off."""
    return round(float(v) * 1e3, nd) + 0.0


def optional_vector(text: str | None, what: str, size: int) -> list[float] | None:
    """:func:`parse_vector` for an option that may be absent (None stays None)."""
    return None if text is None else parse_vector(text, what, size)


def optional_number(text: str | None, what: str) -> float | None:
    """A single finite number, or None when the option is absent."""
    return None if text is None else number(text, what)


def add_option_unless_given(p: argparse.ArgumentParser, *flags: str, **kwargs: Any) -> None:
    """``p.add_argument(*flags, **kwargs)`` unless a parent parser already gave the option:
    argparse refuses a second action with the same option string (``ArgumentError``, before
    it registers anything), so that refusal is the public test of "already there"."""
    with contextlib.suppress(argparse.ArgumentError):
        p.add_argument(*flags, **kwargs)


def add_model_options(p: argparse.ArgumentParser) -> None:
    """``--params`` / ``--set`` on a subcommand parser, unless a parent parser gave them."""
    # SUPPRESS: do not clobber --params/--set given to a parent parser
    add_option_unless_given(p, "--params", metavar="FILE", default=argparse.SUPPRESS,
                            help="robot parameter YAML (default: the packaged copy of "
                                 "config/tdct_paper.yaml)")
    add_option_unless_given(p, "--set", metavar="KEY=VALUE", action="append",
                            default=argparse.SUPPRESS,
                            help="override a parameter (YAML key names); repeatable")


def load_model_params(args: argparse.Namespace):
    """The :class:`RobotParams` of ``--params`` / ``--set`` (either may be absent)."""
    from ..params import load_params  # noqa: PLC0415

    sets = getattr(args, "set", None) or None
    return load_params(getattr(args, "params", None), sets)


def cli_error(prog: str, exc: Exception) -> int:
    """Report bad input as one line on stderr; the exit code for it."""
    sys.stderr.write(f"{prog}: error: {one_line(str(exc))}\n")
    return EXIT_BAD_INPUT
