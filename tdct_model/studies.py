"""Design studies: one analysis over a cartesian product of robot designs, on Dask or serially.

A designer sweeps robot parameters, not only inputs (the paper's Sec. 4 question: which
backbone lifts a 50 g load highest?). A study is an analysis (``sweep``, ``capacity``,
``optimal-depth``: the CLI's own) run for every design of ``--vary KEY=START:STOP:N``
(any numeric YAML key, repeatable, cartesian product). One design's results are table rows
carrying the design's index and varied values, so the output is one flat table.

Each design is solved by the same function whether it runs in-process (``none``) or on a
Dask worker (a ``LocalCluster`` of single-threaded worker processes, or an existing
cluster at ``tcp://host:port``): a design's warm starts never cross designs, so the rows
are identical, bit for bit, to a serial run; only their order (completion order) differs.
Memory stays bounded: designs are generated lazily, a few batches per worker are in
flight, and rows are handed on as each batch finishes.
"""

from __future__ import annotations

import dataclasses
import importlib
import itertools
import logging
import math
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any

import numpy as np

from .forward_model import TDCTModel
from .params import RobotParams

__all__ = [
    "ANALYSES",
    "Vary",
    "count_designs",
    "designs",
    "local_cluster",
    "parse_vary",
    "resolve_scheduler",
    "run_study",
]

# fields a design may vary: the numeric scalars of RobotParams
_SCALARS = tuple(f.name for f in dataclasses.fields(RobotParams)
                 if f.name not in ("extra", "tendon_angles", "gravity", "tendon_offsets",
                                   "transition_model"))
_INTEGER = ("steps",)


@dataclass(frozen=True)
class Vary:
    """One varied key and its values (``KEY=START:STOP:N``: N values, both ends included)."""

    key: str
    values: tuple[float, ...]


def parse_vary(text: str) -> Vary:
    """``KEY=START:STOP:N`` -> Vary (numpy.linspace(START, STOP, N)).

    Raises:
        ValueError: malformed text, unknown or non-scalar key, N not an integer >= 1.
    """
    key, sep, rng = text.partition("=")
    key = key.strip()
    parts = rng.split(":")
    if not sep or not key or len(parts) != 3:
        msg = f"--vary expects KEY=START:STOP:N, got {text!r}"
        raise ValueError(msg)
    if key not in _SCALARS:
        msg = (f"--vary {key!r}: not a numeric robot parameter; one of "
               f"{', '.join(sorted(_SCALARS))}")
        raise ValueError(msg)
    try:
        start, stop = float(parts[0]), float(parts[1])
        n = int(parts[2])
    except ValueError:
        msg = f"--vary {text!r}: START and STOP must be numbers and N an integer"
        raise ValueError(msg) from None
    if not (math.isfinite(start) and math.isfinite(stop)) or n < 1:
        msg = f"--vary {text!r}: START and STOP must be finite and N >= 1"
        raise ValueError(msg)
    values = np.linspace(start, stop, n)
    if key in _INTEGER:
        out = tuple(float(round(v)) for v in values)
    else:
        out = tuple(float(v) for v in values)
    return Vary(key, out)


def count_designs(varies: Sequence[Vary]) -> int:
    return math.prod(len(v.values) for v in varies)


def _design(base: RobotParams, varies: Sequence[Vary], combo: Sequence[float]) -> RobotParams:
    changes: dict[str, Any] = {}
    for v, x in zip(varies, combo, strict=True):
        changes[v.key] = int(x) if v.key in _INTEGER else x
    try:
        return base.replace(**changes)
    except ValueError as exc:
        what = ", ".join(f"{k}={x!r}" for k, x in changes.items())
        msg = f"design {what}: {exc}"
        raise ValueError(msg) from None


def designs(base: RobotParams, varies: Sequence[Vary]) -> Iterator[tuple[int, dict, RobotParams]]:
    """(index, varied values, params) for every design, last key fastest; lazily."""
    keys = [v.key for v in varies]
    for i, combo in enumerate(itertools.product(*(v.values for v in varies))):
        yield i, dict(zip(keys, combo, strict=True)), _design(base, varies, combo)


def check_designs(base: RobotParams, varies: Sequence[Vary], depths: Sequence[float] = ()) -> None:
    """Validate every design before anything is solved (names the bad design and field),
    and that each design reaches the study's ``depths``."""
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        msg = "--vary names a key twice"
        raise ValueError(msg)
    deepest = max(depths, default=0.0)
    for combo in itertools.product(*(v.values for v in varies)):
        p = _design(base, varies, combo)
        if deepest > p.depth_limit:
            what = ", ".join(f"{k}={x!r}" for k, x in zip(keys, combo, strict=True))
            msg = (f"design {what}: depth {deepest!r} m is beyond its insertion "
                   f"(max depth {p.depth_limit!r} m)")
            raise ValueError(msg)


# ---------------------------------------------------------------------------- analyses
def _sweep(model: TDCTModel, spec: dict) -> list[dict]:
    from .paper_analyses import Sweep

    rows = []
    for r in Sweep(model, spec["tensions"], spec["depths"], spec["tip_masses"],
                   tendon=spec["tendon"]):
        row: dict[str, Any] = {f"tension_{i + 1}": t for i, t in enumerate(r.tensions)}
        row.update(depth=r.depth, tip_mass=r.tip_mass, tip_x=r.tip_x, tip_y=r.tip_y,
                   tip_z=r.tip_z, tip_angle=r.tip_angle, converged=r.converged,
                   residual=r.residual, iterations=r.iterations)
        rows.append(row)
    return rows


def _capacity(model: TDCTModel, spec: dict) -> list[dict]:
    from .paper_analyses import AnalysisError, load_capacity

    rows = []
    for t in spec["tensions"]:
        for d in spec["depths"]:
            try:
                lc = load_capacity(model, t, d, spec["tendon"], spec["target_y"])
                rows.append({"tension": t, "depth": d, "mass": lc.mass, "reached": lc.reached,
                             "converged": True, "y_tip": lc.y_tip,
                             "y_tip_unloaded": lc.y_tip_unloaded,
                             "target_y": spec["target_y"], "message": lc.message})
            except AnalysisError as exc:
                rows.append({"tension": t, "depth": d, "mass": math.nan, "reached": False,
                             "converged": False, "y_tip": math.nan,
                             "y_tip_unloaded": math.nan, "target_y": spec["target_y"],
                             "message": " ".join(str(exc).split())})
    return rows


def _optimal_depth(model: TDCTModel, spec: dict) -> list[dict]:
    from .paper_analyses import AnalysisError, optimal_depth

    rows = []
    for m in spec["tip_masses"]:
        try:
            od = optimal_depth(model, spec["tension"], m, spec["tendon"],
                               grid_step=spec["grid_step"])
            rows.append({"tension": spec["tension"], "tip_mass": m, "depth": od.depth,
                         "delta_y_max": od.delta_y_max, "y_tip": od.y_tip,
                         "y_tip0": od.y_tip0, "converged": True, "message": "converged"})
        except AnalysisError as exc:
            rows.append({"tension": spec["tension"], "tip_mass": m, "depth": math.nan,
                         "delta_y_max": math.nan, "y_tip": math.nan, "y_tip0": math.nan,
                         "converged": False, "message": " ".join(str(exc).split())})
    return rows


ANALYSES: dict[str, Callable[[TDCTModel, dict], list[dict]]] = {
    "sweep": _sweep,
    "capacity": _capacity,
    "optimal-depth": _optimal_depth,
}


def run_batch(analysis: str, spec: dict, batch: list[tuple[int, dict, RobotParams]]) -> list[dict]:
    """The rows of a few designs (what one Dask task computes)."""
    out = []
    for index, values, params in batch:
        model = TDCTModel(params)
        for row in ANALYSES[analysis](model, spec):
            out.append({"design": index, **values, **row})
    return out


def warm_numba() -> str:
    """Load the compiled kernels (numba's on-disk cache) before the first task: one
    solve of the paper's robot at d = 0 and d = L/2 touches both segments' kernels, and a
    warm-started one the Broyden kernel a sweep's later cases use; and the analyses' module
    with the scipy.optimize it imports (0.21 s: left to the first task, it made a fresh
    cluster's first 10^4-solve study 0.25 s slower than the next)."""
    importlib.import_module(f"{__package__}.paper_analyses")
    model = TDCTModel(RobotParams())
    model.solve(np.zeros(model.n_tendons), 0.0)
    half = model.solve(np.ones(model.n_tendons), 0.5 * model.length)
    model.solve(2.0 * np.ones(model.n_tendons), 0.5 * model.length + 1e-3, guess=half)
    return "warm"


try:  # the plugin needs distributed; serial studies do not
    from distributed import WorkerPlugin as _WorkerPlugin
except ImportError:  # pragma: no cover - dask is a dependency of the [studies] extra
    _WorkerPlugin = object  # type: ignore[assignment,misc]


class WarmKernels(_WorkerPlugin):  # type: ignore[misc,valid-type]
    """Worker plugin: every worker (also one that joins later) warms the kernels once."""

    name = "tdct-warm-kernels"

    def setup(self, worker: Any) -> None:
        warm_numba()


# ---------------------------------------------------------------------------- scheduling
SCHEDULERS = ("none", "local")


def resolve_scheduler(scheduler: str | None, n_designs: int) -> str:
    """``None`` -> ``local`` for more than one design, ``none`` otherwise; else checked."""
    if scheduler is None:
        return "local" if n_designs > 1 else "none"
    s = scheduler.strip()
    if s in SCHEDULERS or "://" in s:
        return s
    msg = f"--scheduler must be none, local or an address like tcp://host:8786, got {scheduler!r}"
    raise ValueError(msg)


def local_cluster(workers: int) -> Any:
    """A LocalCluster of ``workers`` single-threaded processes on the loopback interface
    only, without the dashboard (the scheduler's small HTTP server for health and metrics
    still listens, on 127.0.0.1 too: nothing listens beyond the loopback)."""
    import warnings

    import dask
    from distributed import LocalCluster

    # the workers' statistical profiler (every stack every 10 ms) and the frequent health
    # ticks cost CPU for nothing here (no dashboard to show them); the nannies hand this
    # config to their workers
    quiet = {"distributed.worker.profile.enabled": False,
             "distributed.admin.tick.interval": "200ms",
             "distributed.admin.system-monitor.interval": "2s"}
    with warnings.catch_warnings(), dask.config.set(quiet):
        # that HTTP server moves off 8787 when another cluster holds it: not our concern
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                            host="127.0.0.1", dashboard_address=None,
                            silence_logs=logging.ERROR)


def _batches(items: Iterable, size: int) -> Iterator[list]:
    it = iter(items)
    while chunk := list(itertools.islice(it, size)):
        yield chunk


def run_study(analysis: str, spec: dict, base: RobotParams, varies: Sequence[Vary], *,
              scheduler: str | None = None, workers: int | None = None,
              batch_size: int | None = None, progress: bool = False) -> Iterator[dict]:
    """Rows of ``analysis`` for every design, as they finish (an iterator; the designs
    and the scheduler are checked at the call, before anything is solved).

    Args:
        analysis: a key of :data:`ANALYSES`. spec: its inputs (already validated).
        scheduler: ``none`` (in-process, serial), ``local`` (a LocalCluster on 127.0.0.1,
            ``workers`` single-threaded processes, default one per core), an address of a
            running Dask scheduler, or None (``local`` once there is more than one design).
        batch_size: designs per task (default: about 200 solves per task, at least 4 tasks
            per worker).
        progress: a tqdm bar (designs) on stderr.

    Raises:
        ValueError: bad analysis, scheduler or design (before anything is solved).
    """
    if analysis not in ANALYSES:
        msg = f"analysis must be one of {', '.join(ANALYSES)}, got {analysis!r}"
        raise ValueError(msg)
    check_designs(base, varies, spec.get("depths", ()))
    n = count_designs(varies)
    sched = resolve_scheduler(scheduler, n)
    if workers is not None and workers < 1:
        msg = f"workers must be >= 1, got {workers!r}"
        raise ValueError(msg)
    return _rows(analysis, spec, base, varies, n, sched, workers, batch_size, progress)


def _rows(analysis: str, spec: dict, base: RobotParams, varies: Sequence[Vary], n: int,
          sched: str, workers: int | None, batch_size: int | None,
          progress: bool) -> Iterator[dict]:
    from tqdm import tqdm

    bar = tqdm(total=n, file=sys.stderr, disable=not progress, unit="design", leave=False,
               dynamic_ncols=True)
    with bar:
        if sched == "none":
            for item in designs(base, varies):
                yield from run_batch(analysis, spec, [item])
                bar.update(1)
            return
        yield from _run_dask(analysis, spec, base, varies, n, sched, workers, batch_size, bar)


def _solves_per_design(analysis: str, spec: dict) -> int:
    if analysis == "sweep":
        return len(spec["tensions"]) * len(spec["depths"]) * len(spec["tip_masses"])
    if analysis == "capacity":
        return 12 * len(spec["tensions"]) * len(spec["depths"])
    return 25 * len(spec["tip_masses"])


def _run_dask(analysis: str, spec: dict, base: RobotParams, varies: Sequence[Vary], n: int,
              sched: str, workers: int | None, batch_size: int | None, bar: Any) -> Iterator[dict]:
    from distributed import Client, as_completed

    with ExitStack() as stack:
        if sched == "local":
            nw = workers or os.cpu_count() or 1
            cluster = stack.enter_context(local_cluster(nw))
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(sched))
            nw = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
        client.register_plugin(WarmKernels())
        if batch_size is None:
            per = max(1, math.ceil(200 / max(1, _solves_per_design(analysis, spec))))
            batch_size = max(1, min(per, math.ceil(n / (4 * nw))))
        window = 4 * nw
        pending = _batches(designs(base, varies), batch_size)
        queue = as_completed(with_results=True)
        sizes: dict[str, int] = {}
        for batch in itertools.islice(pending, window):
            fut = client.submit(run_batch, analysis, spec, batch, pure=False)
            sizes[fut.key] = len(batch)
            queue.add(fut)
        for fut, rows in queue:
            bar.update(sizes.pop(fut.key))
            nxt = next(pending, None)
            if nxt is not None:
                new = client.submit(run_batch, analysis, spec, nxt, pure=False)
                sizes[new.key] = len(nxt)
                queue.add(new)
            fut.release()
            yield from rows
