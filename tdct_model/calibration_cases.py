"""Calibration cases and their files: one measured shape with the inputs that made it.

A *case* is the inputs of one experiment (tensions, insertion depth, tip wrench) with the
measured backbone shape as arc lengths ``s_k`` and positions ``p_exp(s_k)`` (frame
``tdct_base``). This module reads, validates and writes them (CSV / JSON, formats in
``docs/inverse.md``); :mod:`tdct_model.calibration` fits parameters to them.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .number_checks import finite_float
from .params import RobotParams

__all__ = ["ShapeCase", "check_cases", "load_cases", "make_case", "save_cases"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ShapeCase:
    """Inputs of one experiment and its measured shape (SI, frame ``tdct_base``)."""

    tensions: Array
    depth: float
    s: Array
    positions: Array
    tip_force: Array = field(default_factory=lambda: np.zeros(3))
    tip_moment: Array = field(default_factory=lambda: np.zeros(3))
    name: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "tensions": self.tensions.tolist(), "depth": self.depth,
                "tip_force": self.tip_force.tolist(), "tip_moment": self.tip_moment.tolist(),
                "s": self.s.tolist(), "positions": self.positions.tolist()}


def _arr(where: str, what: str, value: Any, shape: tuple[int, ...] | None = None) -> Array:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        msg = f"{where}: {what} must be numbers, got {value!r}"
        raise ValueError(msg) from None
    if shape is not None and (a.ndim != len(shape) or any(
            n != -1 and a.shape[i] != n for i, n in enumerate(shape))):
        msg = f"{where}: {what} must have shape {shape} (-1: any), got {a.shape}"
        raise ValueError(msg)
    if not np.all(np.isfinite(a)):
        msg = f"{where}: {what} must be finite"
        raise ValueError(msg)
    return a


def make_case(where: str, data: dict[str, Any], n_tendons: int | None = None) -> ShapeCase:
    """A validated case from a mapping (the JSON form); ``where`` names it in errors."""
    if not isinstance(data, dict):
        msg = f"{where}: a case must be an object, got {type(data).__name__}"
        raise ValueError(msg)
    unknown = sorted(set(data) - {"name", "tensions", "depth", "tip_force", "tip_moment", "s",
                                  "positions"})
    if unknown:
        msg = f"{where}: unknown key(s) {', '.join(unknown)}"
        raise ValueError(msg)
    for key in ("tensions", "depth", "s", "positions"):
        if key not in data:
            msg = f"{where}: missing {key!r}"
            raise ValueError(msg)
    tau = _arr(where, "tensions", data["tensions"], (-1,))
    if n_tendons is not None and tau.size != n_tendons:
        msg = f"{where}: tensions must have {n_tendons} entries, got {tau.size}"
        raise ValueError(msg)
    if np.any(tau < 0):
        msg = f"{where}: tensions must be >= 0 N"
        raise ValueError(msg)
    depth = float(_arr(where, "depth", data["depth"], ()))
    s = _arr(where, "s", data["s"], (-1,))
    pos = _arr(where, "positions", data["positions"], (-1, 3))
    if s.size == 0 or s.size != pos.shape[0]:
        msg = f"{where}: s ({s.size}) and positions ({pos.shape[0]}) must have the same, >= 1, length"
        raise ValueError(msg)
    if np.any(s < 0):
        msg = f"{where}: arc lengths s must be >= 0 m"
        raise ValueError(msg)
    f = _arr(where, "tip_force", data.get("tip_force", [0, 0, 0]), (3,))
    mt = _arr(where, "tip_moment", data.get("tip_moment", [0, 0, 0]), (3,))
    return ShapeCase(tau, depth, s, pos, f, mt, str(data.get("name", where)))


def check_cases(cases: Sequence[ShapeCase], params: RobotParams) -> None:
    if not cases:
        raise ValueError("no calibration cases")
    L = params.length
    for c in cases:
        if c.tensions.size != params.n_tendons:
            msg = f"case {c.name}: tensions must have {params.n_tendons} entries, got {c.tensions.size}"
            raise ValueError(msg)
        if not 0.0 <= c.depth <= L:
            msg = f"case {c.name}: depth must be in [0, L] = [0, {L!r}] m, got {c.depth!r}"
            raise ValueError(msg)
        if c.s.max() > L * (1 + 1e-9):
            msg = f"case {c.name}: arc length {c.s.max()!r} m is beyond the robot length {L!r} m"
            raise ValueError(msg)


_CSV_BASE = ("case", "depth", "s", "x", "y", "z")
_CSV_OPT = ("tip_force_x", "tip_force_y", "tip_force_z", "tip_moment_x", "tip_moment_y",
            "tip_moment_z")


def _load_csv(path: Path) -> list[ShapeCase]:
    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's BOM is not a column
    except OSError as exc:
        msg = f"cannot read cases file {path}: {exc.strerror}"
        raise ValueError(msg) from None
    rows = list(csv.reader(line for line in text.splitlines() if line.strip()
                           and not line.lstrip().startswith("#")))
    if not rows:
        msg = f"{path}: empty CSV"
        raise ValueError(msg)
    header = [h.strip() for h in rows[0]]
    missing = [h for h in _CSV_BASE if h not in header]
    tcols = sorted((h for h in header if h.startswith("tension_")),
                   key=lambda h: int(h.split("_")[1]) if h.split("_")[1].isdigit() else 0)
    if missing or not tcols:
        need = ", ".join(missing + ([] if tcols else ["tension_1..tension_n"]))
        msg = f"{path}: CSV header lacks {need} (have {', '.join(header)})"
        raise ValueError(msg)
    expect = [f"tension_{i + 1}" for i in range(len(tcols))]
    if tcols != expect:
        msg = f"{path}: tension columns must be {', '.join(expect)}, got {', '.join(tcols)}"
        raise ValueError(msg)
    unknown = sorted(set(header) - set(_CSV_BASE) - set(_CSV_OPT) - set(tcols))
    if unknown:
        msg = f"{path}: unknown CSV column(s) {', '.join(unknown)}"
        raise ValueError(msg)
    col = {h: i for i, h in enumerate(header)}
    groups: dict[str, dict[str, Any]] = {}
    order: list[str] = []
    for ln, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            msg = f"{path}:{ln}: expected {len(header)} fields, got {len(row)}"
            raise ValueError(msg)

        def num(h: str, row=row, ln=ln) -> float:
            return finite_float(row[col[h]], f"{path}:{ln}: {h}")

        name = row[col["case"]].strip()
        inputs = ([num(h) for h in tcols], num("depth"),
                  [num(h) if h in col else 0.0 for h in _CSV_OPT])
        g = groups.get(name)
        if g is None:
            g = groups[name] = {"inputs": inputs, "s": [], "p": []}
            order.append(name)
        elif g["inputs"] != inputs:
            msg = f"{path}:{ln}: inputs of case {name!r} differ from its first row"
            raise ValueError(msg)
        g["s"].append(num("s"))
        g["p"].append([num("x"), num("y"), num("z")])
    out = []
    for name in order:
        g = groups[name]
        tau, depth, w = g["inputs"]
        out.append(make_case(f"{path}: case {name!r}", {
            "name": name, "tensions": tau, "depth": depth, "tip_force": w[:3],
            "tip_moment": w[3:], "s": g["s"], "positions": g["p"]}))
    return out


def load_cases(path: str | Path) -> list[ShapeCase]:
    """Read cases from ``.json`` or ``.csv`` (formats in ``docs/inverse.md``).

    Raises:
        ValueError: unreadable file or bad content (names the file, line/case and field).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _load_csv(path)
    if suffix != ".json":
        msg = f"cases file must end in .csv or .json, got {str(path)!r}"
        raise ValueError(msg)
    try:
        data = json.loads(path.read_text(encoding="utf-8-sig"))
    except OSError as exc:
        msg = f"cannot read cases file {path}: {exc.strerror}"
        raise ValueError(msg) from None
    except json.JSONDecodeError as exc:
        msg = f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})"
        raise ValueError(msg) from None
    if isinstance(data, dict):
        if "cases" not in data:
            msg = f"{path}: expected an object with 'cases' or a list of cases"
            raise ValueError(msg)
        data = data["cases"]
    if not isinstance(data, list) or not data:
        msg = f"{path}: 'cases' must be a non-empty list"
        raise ValueError(msg)
    return [make_case(f"{path}: case {i}", c) for i, c in enumerate(data)]


def save_cases(path: str | Path, cases: Sequence[ShapeCase]) -> None:
    """Write cases as ``.json`` or ``.csv`` (the formats :func:`load_cases` reads)."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps({"cases": [c.to_dict() for c in cases]}))
        return
    nt = cases[0].tensions.size
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", *[f"tension_{i + 1}" for i in range(nt)], "depth", *_CSV_OPT,
                    "s", "x", "y", "z"])
        for c in cases:
            for s, p in zip(c.s, c.positions, strict=True):
                w.writerow([c.name, *map(repr, c.tensions.tolist()), repr(c.depth),
                            *map(repr, c.tip_force.tolist()), *map(repr, c.tip_moment.tolist()),
                            repr(float(s)), *map(repr, p.tolist())])
