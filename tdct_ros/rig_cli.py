"""tdct-rig: the rig's tools that need no ROS graph; ``tdct-rig check`` is the preflight.

``check`` opens every device configured in the node parameter file (default: the installed
``share/tdct_ros/config/rig.yaml``) directly through hw_drivers (:mod:`hw_drivers.preflight`)
and prints one row per device; exit 0 only if every row is OK. Run it with the suite
stopped: it opens the same ports and buses as the driver nodes. Also ``ros2 run tdct_ros
rig_check``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hw_drivers.preflight import Row, check, load_node_params, rows_ok

__all__ = ["check_main", "main"]

COLUMNS = ("role", "backend", "address", "identity", "state", "reading", "verdict")


def _default_params() -> Path | None:
    from . import installed  # noqa: PLC0415 - ament_index only when the default is needed

    try:
        return installed.config_file("rig.yaml")
    except FileNotFoundError:
        return None


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tdct-rig", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("check", help="preflight: every configured device, one row each")
    _check_options(c)
    return p


def _check_options(c: argparse.ArgumentParser) -> None:
    c.add_argument("--params", type=Path, default=None,
                   help="node parameter file (default: the installed "
                        "share/tdct_ros/config/rig.yaml)")
    c.add_argument("--simulate", action="store_true",
                   help="the same checks against the wire-level simulators")
    c.add_argument("--json", action="store_true", help="print the rows as JSON")
    c.add_argument("--move", action="store_true",
                   help=f"also jog each axis {0.5:g} mm and back (it MOVES the axes)")


def _table(rows: list[Row]) -> str:
    lines = []
    for r in rows:
        d = r.as_dict()
        lines.append("  ".join(f"{d[k]}" for k in COLUMNS if d[k]))
        if r.moved:
            lines.append(f"    moved: {r.moved}")
        if r.cause:
            lines.append(f"    {r.cause}")
    bad = sum(not r.ok for r in rows)
    lines.append(f"{len(rows) - bad}/{len(rows)} devices OK")
    return "\n".join(lines)


def run_check(args: argparse.Namespace) -> int:
    params = args.params or _default_params()
    if params is None:
        print("tdct-rig: no --params given and no installed rig.yaml (source the install's "
              "setup.bash)", file=sys.stderr)
        return 2
    try:
        nodes = load_node_params(params)
    except ValueError as exc:
        print(f"tdct-rig: {exc}", file=sys.stderr)
        return 2
    rows = check(nodes, simulate=args.simulate, move=args.move)
    if args.json:
        print(json.dumps({"params": str(params), "simulate": bool(args.simulate),
                          "ok": rows_ok(rows), "rows": [r.as_dict() for r in rows]}, indent=2))
    else:
        print(f"tdct-rig check: {params}" + (" (simulated devices)" if args.simulate else ""))
        print(_table(rows))
    return 0 if rows_ok(rows) else 1


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    return run_check(args)


def check_main(argv: list[str] | None = None) -> int:
    """``ros2 run tdct_ros rig_check``: ``tdct-rig check`` under another name."""
    p = argparse.ArgumentParser(prog="rig_check", description="tdct-rig check")
    _check_options(p)
    return run_check(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
