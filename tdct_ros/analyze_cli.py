"""tdct-analyze: a recorded bag -> one section per experiment found in it, and calibration.

Reads the MCAP bag the recorder wrote (no ROS graph needed, only the message types). Each
``experiment/case`` message opens a case window; its id ``<experiment>/<case>`` says which
experiment it belongs to (an id without ``/``, from older bags, is table3). The case's settled
state is the last ``--samples`` messages of its window (the experiment runner moves on right
after sampling a settled case, so those are the samples it took). Each experiment's windows
go to its section (:mod:`tdct_ros.experiment_reports`): ``--json`` prints ``{"table3": {"cases": [...]},
...}`` (the top-level ``cases`` is kept as an alias of ``table3.cases``), ``--plot DIR`` writes
``DIR/<experiment>.png``. ``--calibrate FIELDS`` turns the last measured shape of every case,
with the actuation measured with it, into calibration cases and fits those RobotParams fields
(tdct_model.calibration), e.g. ``--calibrate body_youngs_modulus``.
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tdct_model import load_params
from tdct_model.calibration import ShapeCase, calibrate
from tdct_model.jsonout import dump_json

from . import experiment_reports
from .bag_io import BagReader, UnfinalizedBag
from .conversions import shape_arrays

__all__ = ["CaseWindow", "by_experiment", "case_windows", "main"]

TOPICS = ["/tdct/experiment/case", "/tdct/shape/error", "/tdct/shape/measured",
          "/tdct/tendons/joint_states", "/tdct/insertion/joint_states"]
DEFAULT_EXPERIMENT = "table3"  # cases announced without an "<experiment>/" prefix
END_CASE = "_end"  # the runner's marker closing an experiment's last window (not a case)


@dataclass
class CaseWindow:
    """What the bag holds for one case: its inputs and the messages recorded during it."""

    case_id: str
    start: int  # ns
    tensions: np.ndarray
    depth: float
    tip_force: np.ndarray
    end: int = 0
    errors: list[tuple[int, float, float]] = field(default_factory=list)  # t, rmse, tip
    shapes: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)
    tensions_measured: list[tuple[int, np.ndarray]] = field(default_factory=list)
    depths_measured: list[tuple[int, float]] = field(default_factory=list)
    experiment: str = DEFAULT_EXPERIMENT
    # the sections' extra topics: topic -> [(t, msg)]
    messages: dict[str, list[tuple[int, object]]] = field(default_factory=dict)

    @staticmethod
    def settled(items: list, samples: int) -> list:
        if samples < 1:  # items[-0:] would be every item
            msg = f"samples must be >= 1, got {samples}"
            raise ValueError(msg)
        return items[-samples:]


def case_windows(bag: str | Path) -> list[CaseWindow]:
    """Split a bag into case windows (messages before the first case are ignored)."""
    cases: list[CaseWindow] = []
    last = 0
    # Order by the messages' own header stamps (source time): receipt order across topics
    # is not their order in time when the recorder was busy.
    records = []
    extra = [t for t in experiment_reports.topics() if t not in TOPICS]
    for topic, stamp, msg in BagReader(bag).messages(TOPICS + extra):
        st = msg.header.stamp
        source = st.sec * 1_000_000_000 + st.nanosec
        records.append((source or stamp, topic, msg))
    records.sort(key=lambda r: r[0])
    for stamp, topic, msg in records:
        last = max(last, stamp)
        if topic.endswith("experiment/case"):
            if cases:
                cases[-1].end = stamp
            w = msg.tip_wrench.force
            experiment, _, case_id = msg.case_id.partition("/")
            if not case_id:  # no "<experiment>/" prefix
                experiment, case_id = DEFAULT_EXPERIMENT, experiment
            cases.append(CaseWindow(case_id, stamp, np.asarray(msg.tendon_tensions, float),
                                    float(msg.insertion_depth),
                                    np.array([w.x, w.y, w.z], dtype=float),
                                    experiment=experiment))
            continue
        if not cases:
            continue
        cur = cases[-1]
        if topic.endswith("shape/error"):
            cur.errors.append((stamp, float(msg.rmse), float(msg.tip_error)))
        elif topic.endswith("shape/measured"):
            cur.shapes.append((stamp, *shape_arrays(msg)))
        elif topic.endswith("tendons/joint_states"):
            cur.tensions_measured.append((stamp, np.asarray(msg.effort, dtype=float)))
        elif topic.endswith("insertion/joint_states") and len(msg.position):
            cur.depths_measured.append((stamp, float(msg.position[0])))
        elif topic in extra:
            cur.messages.setdefault(topic, []).append((stamp, msg))
    if cases:
        cases[-1].end = last
    # a case announced twice in a row was re-run after a failure: its last attempt counts
    kept = [c for c, nxt in zip(cases, [*cases[1:], None], strict=True)
            if nxt is None or (nxt.experiment, nxt.case_id) != (c.experiment, c.case_id)]
    return [c for c in kept if c.case_id != END_CASE]


def by_experiment(cases: list[CaseWindow]) -> dict[str, list[CaseWindow]]:
    """The windows of each experiment, in the order the experiments first appear."""
    out: dict[str, list[CaseWindow]] = {}
    for c in cases:
        out.setdefault(c.experiment, []).append(c)
    return out


def _calibration_cases(cases: list[CaseWindow], settled: int) -> list[ShapeCase]:
    out = []
    for c in cases:
        shapes = c.settled(c.shapes, settled)
        taus = [t for _, t in c.settled(c.tensions_measured, settled) if np.all(np.isfinite(t))]
        depths = [d for _, d in c.settled(c.depths_measured, settled) if np.isfinite(d)]
        if not shapes or not taus or not depths:
            continue
        _, s, p = shapes[-1]
        tau = np.maximum(np.mean(taus, axis=0), 0.0)  # measured, not commanded
        out.append(ShapeCase(tensions=tau, depth=float(np.mean(depths)), s=s, positions=p,
                             tip_force=c.tip_force, name=c.case_id))
    return out


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        msg = f"must be a whole number >= 1, got {text!r}"
        raise argparse.ArgumentTypeError(msg)
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tdct-analyze", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, help="bag directory written by the recorder")
    p.add_argument("--samples", type=_positive_int, default=5,
                   help="messages at the end of each case that count as settled (>= 1)")
    p.add_argument("--csv", action="store_true", help="print the table3 per-case table as CSV")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--calibrate", metavar="FIELDS", default=None,
                   help="fit these RobotParams fields (comma-separated) to the bag's shapes")
    p.add_argument("--params", type=Path, default=None, help="robot parameter YAML")
    p.add_argument("--plot", type=Path, default=None, metavar="DIR",
                   help="write one PNG per experiment (DIR/<experiment>.png)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not (args.bag / "metadata.yaml").exists() and not list(args.bag.glob("*.mcap")):
        print(f"tdct-analyze: {args.bag} is not a bag directory (no metadata.yaml)",
              file=sys.stderr)
        return 2
    try:
        cases = case_windows(args.bag)
    except UnfinalizedBag as exc:
        print(f"tdct-analyze: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a damaged bag: say so in one line
        print(f"tdct-analyze: cannot read {args.bag}: {exc}", file=sys.stderr)
        return 2
    if not cases:
        print(f"tdct-analyze: {args.bag} holds no experiment/case messages", file=sys.stderr)
        return 2
    groups = by_experiment(cases)
    out: dict = {}
    for name, windows in groups.items():
        mod = experiment_reports.load(name)
        if mod is None:
            print(f"tdct-analyze: no analysis section for experiment {name!r} "
                  f"({len(windows)} cases skipped)", file=sys.stderr)
            continue
        out[name] = mod.section(windows, args.samples)
    if "table3" in out:  # alias kept for one release
        out["cases"] = out["table3"]["cases"]
        for key in ("mean_rmse", "mean_tip_error"):
            if key in out["table3"]:
                out[key] = out["table3"][key]
    if args.calibrate:
        try:
            params = load_params(args.params)
            ccases = _calibration_cases(groups.get("table3", cases), args.samples)
            res = calibrate(params, ccases, fit=args.calibrate.split(","))
        except ValueError as exc:
            print(f"tdct-analyze: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        out["calibration"] = res.to_dict()
    if args.plot is not None:
        args.plot.mkdir(parents=True, exist_ok=True)
        for name in groups:
            mod = experiment_reports.load(name)
            if name in out and mod is not None and hasattr(mod, "plot"):
                mod.plot(out[name], args.plot / f"{name}.png")
    if args.json:
        dump_json(out, sys.stdout)
    elif args.csv:
        rows = out.get("table3", {}).get("cases", [])
        if rows:
            w = csv.DictWriter(sys.stdout, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    else:
        for name in groups:
            mod = experiment_reports.load(name)
            if name in out and mod is not None:
                if len(groups) > 1:
                    print(f"== {name}")
                mod.print_text(out[name])
        if "calibration" in out:
            cal = out["calibration"]
            for k in cal["fit"]:
                print(f"calibrated {k}: {cal['initial'][k]:.6g} -> {cal['fitted'][k]:.6g} "
                      f"(± {cal['standard_errors'][k]:.2g})")
            print(f"shape RMSE over the cases: {cal['rmse_before'] * 1e3:.2f} mm -> "
                  f"{cal['rmse_after'] * 1e3:.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
