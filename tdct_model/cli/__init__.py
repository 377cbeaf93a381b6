"""``tdct-model``: the TDCT mechanics model from the command line.

Layout: ``parsing`` (shared option parsing and checks), one module per subcommand group
(``forward``: solve, compliance; ``analyses``: sweep, table3, capacity, optimal-depth;
``inverse``; ``calibrate``), ``plots`` (every picture).

Subcommands: ``solve``, ``compliance``, ``sweep``, ``capacity``, ``optimal-depth``, ``table3``.
Output is JSON (``--json``), CSV (``--csv``, grids) or a human table; ``--plot FILE.png``
draws the picture a user wants. SI units everywhere (m, N, kg, rad, m/N).

Exit codes: 0 ok; 1 a forward solve did not converge (the output still says which, with
``converged: false``) or, for ``solve``/``compliance``, converged to an unstable equilibrium
(``stable: false``; ``--allow-unstable`` accepts it); 2 bad input (one line on stderr naming
what is wrong, e.g. a ``--plot`` file that cannot be written).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Sequence

from .forward import cmd_compliance, cmd_solve
from .paper_analyses import cmd_capacity, cmd_optimal_depth, cmd_sweep, cmd_table3
from .parsing import EXIT_BAD_INPUT, EXIT_OK, PROG, Parser, one_line, parse_numbers, parse_vector
from .studies import add_study_options

__all__ = ["build_parser", "main", "parse_numbers", "parse_vector"]


def build_parser() -> argparse.ArgumentParser:
    common = Parser(add_help=False)
    g = common.add_argument_group("model")
    g.add_argument("--params", metavar="FILE", default=None,
                   help="robot parameter YAML (default: the packaged copy of "
                        "config/tdct_paper.yaml)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override a parameter (YAML key names; vectors comma-separated); "
                        "repeatable")
    g.add_argument("--quiet", "-q", action="store_true", help="no progress bar")

    inputs = Parser(add_help=False)
    h = inputs.add_argument_group("inputs")
    h.add_argument("--tensions", metavar="T1,...,Tn", default=None,
                   help="one tension per tendon, N")
    h.add_argument("--tension", metavar="T", default=None,
                   help="a single tension on --tendon (instead of --tensions), N")
    h.add_argument("--tendon", type=int, default=1, help="tendon for --tension (1-based)")
    h.add_argument("--depth", metavar="D", required=True, help="insertion depth in [0, L], m")
    h.add_argument("--tip-force", metavar="FX,FY,FZ", default=None,
                   help="force on the tip, world frame, N")
    h.add_argument("--tip-moment", metavar="MX,MY,MZ", default=None,
                   help="moment on the tip, world frame, N m")
    h.add_argument("--tip-mass", metavar="M", default=None,
                   help="mass hung at the tip, kg (adds (0, -9.81 M, 0) N to the tip force)")
    h.add_argument("--json", action="store_true", help="print JSON")
    h.add_argument("--plot", metavar="FILE.png", default=None, help="write a picture")
    h.add_argument("--allow-unstable", action="store_true",
                   help="accept an unstable equilibrium (exit 0; default: exit 1, why on stderr)")

    p = Parser(prog=PROG, description=__doc__.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog="exit codes: 0 ok, 1 a solve did not converge (or is unstable), 2 bad input")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True

    s = sub.add_parser("solve", parents=[common, inputs], help="forward solve: shape")
    s.set_defaults(func=cmd_solve)

    c = sub.add_parser("compliance", parents=[common, inputs],
                       help="tip compliance matrix and ellipsoid")
    c.add_argument("--method", choices=("exact", "fd"), default="exact",
                   help="exact (propagated tangents) or finite differences")
    c.set_defaults(func=cmd_compliance)

    w = sub.add_parser("sweep", parents=[common], help="grid of cases -> rows (CSV/JSON)")
    w.add_argument("--tensions", required=True, metavar="RANGE|LIST",
                   help="tensions on --tendon, N: start:stop:step (stop included) or a,b,c")
    w.add_argument("--depths", required=True, metavar="RANGE|LIST", help="depths, m")
    w.add_argument("--tip-masses", default="0", metavar="RANGE|LIST", help="tip masses, kg")
    w.add_argument("--tendon", type=int, default=1, help="actuated tendon (1-based)")
    fmt = w.add_mutually_exclusive_group()
    fmt.add_argument("--csv", action="store_true", help="print CSV")
    fmt.add_argument("--json", action="store_true", help="print JSON")
    w.add_argument("--plot", metavar="FILE.png", default=None,
                   help="tip z, y, theta vs depth per tension (Fig 9)")
    add_study_options(w)
    w.set_defaults(func=cmd_sweep)

    t3 = sub.add_parser("table3", parents=[common],
                        help="the paper's 60 Table 3 cases: tip positions")
    t3.add_argument("--tendon", type=int, default=1, help="actuated tendon (1-based)")
    fmt = t3.add_mutually_exclusive_group()
    fmt.add_argument("--csv", action="store_true", help="print CSV")
    fmt.add_argument("--json", action="store_true", help="print JSON")
    t3.set_defaults(func=cmd_table3)

    k = sub.add_parser("capacity", parents=[common],
                       help="largest tip mass the tendon lifts to y = target (Fig 14)")
    k.add_argument("--tension", required=True, metavar="T[,T...]",
                   help="tension(s) on --tendon, N (list or range)")
    k.add_argument("--depth", required=True, metavar="D[,D...]", help="depth(s), m")
    k.add_argument("--tendon", type=int, default=1, help="actuated tendon (1-based)")
    k.add_argument("--target-y", default="0", metavar="Y", help="target tip height y, m")
    k.add_argument("--json", action="store_true", help="print JSON")
    k.add_argument("--plot", metavar="FILE.png", default=None, help="mass vs depth")
    add_study_options(k)
    k.set_defaults(func=cmd_capacity)

    o = sub.add_parser("optimal-depth", parents=[common],
                       help="depth that lifts a tip mass highest; delta_y_max (Eq. 44)")
    o.add_argument("--tension", required=True, metavar="T", help="tension on --tendon, N")
    o.add_argument("--tip-mass", required=True, metavar="M[,M...]",
                   help="tip mass, kg (several: a list of results)")
    o.add_argument("--tendon", type=int, default=1, help="actuated tendon (1-based)")
    o.add_argument("--grid-step", default="0.01", metavar="H",
                   help="coarse grid step before refinement, m")
    o.add_argument("--json", action="store_true", help="print JSON")
    o.add_argument("--plot", metavar="FILE.png", default=None,
                   help="y_tip vs depth with the optimum marked")
    add_study_options(o)
    o.set_defaults(func=cmd_optimal_depth)

    from .calibrate import add_calibrate_parser  # noqa: PLC0415 - keeps CLI start-up lean
    from .inverse import add_inverse_parser  # noqa: PLC0415

    add_inverse_parser(sub, parents=[common])
    add_calibrate_parser(sub, parents=[common])
    from .estimate_load import add_estimate_load_parser  # noqa: PLC0415

    add_estimate_load_parser(sub, parents=[common])
    return p


_NEGATIVE_VALUE = re.compile(r"-(\d|\.\d|inf|nan)", re.IGNORECASE)


def _glue_negative_values(argv: list[str]) -> list[str]:
    """``--tip-force -1,0,0`` -> ``--tip-force=-1,0,0``: argparse would read a value that
    starts with '-' and is not a plain number as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if (tok.startswith("--") and "=" not in tok and i + 1 < len(argv)
                and _NEGATIVE_VALUE.match(argv[i + 1])):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (never raises for bad input)."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(_glue_negative_values(argv))
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, one line printed)
        return int(exc.code) if isinstance(exc.code, int) else EXIT_BAD_INPUT
    out = sys.stdout
    prog = f"{PROG} {args.command}"
    try:
        return int(args.func(args, out))
    except ValueError as exc:  # InputError, and the model's validation (names field + value)
        sys.stderr.write(f"{prog}: error: {one_line(str(exc))}\n")
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # stdout closed early (e.g. | head): not an error of ours
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
