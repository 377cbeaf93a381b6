"""``--vary`` / ``--scheduler`` of ``sweep``, ``capacity``, ``optimal-depth``: design studies.

The rows go out as they finish (CSV by default, ``--json`` a JSON array written row by
row), to stdout or ``--out FILE.csv|.json``; the varied keys and the design index are
columns, so a reader gets one flat table (``pandas.read_csv``).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from typing import Any

from ..jsonout import jsonable
from .parsing import EXIT_NOT_CONVERGED, EXIT_OK, InputError, progress

__all__ = ["add_study_options", "run_cli_study"]

_FORMATS = (".csv", ".json")


def add_study_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("design study")
    g.add_argument("--vary", metavar="KEY=START:STOP:N", action="append", default=[],
                   help="vary a robot parameter (YAML key) over N values, both ends "
                        "included; repeat for a cartesian product of designs")
    g.add_argument("--scheduler", metavar="none|local|ADDRESS", default=None,
                   help="none: serial, in-process; local: a Dask LocalCluster on this "
                        "machine (default once there is more than one design); "
                        "tcp://host:port: an existing Dask cluster")
    g.add_argument("--workers", type=int, default=None,
                   help="worker processes of --scheduler local (default: one per core)")
    g.add_argument("--out", metavar="FILE.csv|FILE.json", default=None,
                   help="write the study's rows to a file instead of stdout")


def wants_study(args: argparse.Namespace) -> bool:
    return bool(args.vary)


class _RowWriter:
    """CSV (header from the first row) or a JSON array, one row at a time, flushed."""

    def __init__(self, out: io.TextIOBase, fmt: str) -> None:
        self.out = out
        self.fmt = fmt
        self.n = 0
        self._csv: Any = None

    def write(self, row: dict) -> None:
        if self.fmt == "json":
            self.out.write("[\n" if self.n == 0 else ",\n")
            self.out.write(json.dumps(jsonable(row), allow_nan=False))
        else:
            if self._csv is None:
                self._csv = csv.DictWriter(self.out, fieldnames=list(row),
                                           lineterminator="\n")
                self._csv.writeheader()
            self._csv.writerow({k: _cell(v) for k, v in row.items()})
        self.n += 1
        self.out.flush()

    def close(self) -> None:
        if self.fmt == "json":
            self.out.write("[]\n" if self.n == 0 else "\n]\n")
        self.out.flush()


def _cell(v: Any) -> Any:
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return repr(v)  # shortest exact: the CSV holds the same floats as the JSON
    return v


def run_cli_study(args: argparse.Namespace, out: io.TextIOBase, analysis: str, spec: dict,
                  params: Any) -> int:
    """Run one analysis over the designs of ``--vary``; exit 1 if any row did not converge."""
    from ..studies import parse_vary, run_study  # noqa: PLC0415 - dask only when asked

    varies = [parse_vary(v) for v in args.vary]
    if getattr(args, "plot", None):
        msg = "--plot draws one design; leave it out with --vary (plot the rows instead)"
        raise InputError(msg)
    if args.workers is not None and args.workers < 1:
        msg = f"--workers must be >= 1, got {args.workers!r}"
        raise InputError(msg)
    fmt = "json" if getattr(args, "json", False) else "csv"
    if args.out is not None:
        ext = args.out[args.out.rfind("."):].lower() if "." in args.out else ""
        if ext not in _FORMATS:
            msg = f"--out must end in {' or '.join(_FORMATS)}, got {args.out!r}"
            raise InputError(msg)
        fmt = ext[1:]
    rows = run_study(analysis, spec, params, varies, scheduler=args.scheduler,
                     workers=args.workers, progress=progress(args))
    failed = False
    with open(args.out, "w", newline="") if args.out else _NoClose(out) as target:  # noqa: SIM115
        writer = _RowWriter(target, fmt)
        for row in rows:
            writer.write(row)
            failed |= not row.get("converged", True)
        writer.close()
    return EXIT_NOT_CONVERGED if failed else EXIT_OK


class _NoClose:
    """stdout as a context manager that is not closed at the end."""

    def __init__(self, out: io.TextIOBase) -> None:
        self.out = out

    def __enter__(self) -> io.TextIOBase:
        return self.out

    def __exit__(self, *exc: object) -> None:
        return None
