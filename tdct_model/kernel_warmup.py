"""Compile every kernel a process's solves use before it serves, one compiling process at a
time on the machine.

numba compiles a kernel on its first call with a new argument type (``cache=True``: it loads
the machine code from the on-disk cache when an earlier process wrote one). A fresh install
has no cache, and the suite's processes that solve (model node, simulated rig, tip controller,
stiffness scheduler) compiled the same kernels at once; the paths a node met first mid-stream
(a warm solve's Broyden loop, the load estimate's shape tangents) then stalled its streams
for seconds while the compiler held the interpreter (a fresh colcon install beside a second
suite: the simulated rig up 122 s after the start, then no FBGS frame for over 1 s at its
first warm solve). Here:

* while a kernel's cache is missing, :func:`warm_up_kernels` runs every path of every node
  once (:func:`run_every_path`: a cold solve with its stability verdict, a warm solve
  (Broyden), one without the verdict, the compliance, the tip sensitivities, the
  quaternions of a shape, a load estimate from the solved shape), so the first process
  leaves a whole cache;
* under a machine-wide lock (:func:`kernel_lock`, a file in the temporary directory named
  after the kernels' source path): the first process compiles and writes the cache, the
  next ones wait and then load it instead of compiling beside it (several compiles at once
  on two cores each took that many times as long);
* with every cache present it does nothing (no lock, no paths): the kernels load lazily.

:func:`missing_caches` names the kernels with no cache file (a fresh install).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from . import kernels, rotations
from .forward_model import TDCTModel

try:
    import fcntl
except ImportError:  # (not POSIX: no lock, each process compiles for itself)
    fcntl = None

__all__ = ["entry_points", "kernel_lock", "lock_path", "missing_caches", "run_every_path",
           "warm_up_kernels"]

LOCK_POLL = 0.05  # s between tries for the lock (start-up only, never while serving)
LOCK_TIMEOUT = 600.0  # s; a holder stopped for longer (SIGSTOP, a debugger) is not waited on


def entry_points() -> tuple:
    """The kernels Python calls (numba dispatchers): each is compiled with everything it calls
    into one cached library, so these are the ones a warm-up must reach (the rest are inlined
    or compiled into them and never called alone)."""
    return (kernels.shoot, kernels.broyden, kernels.node_strains, kernels.rod_wrench,
            rotations._shepperd)


def missing_caches() -> list[str]:
    """Names of the kernels whose on-disk cache index does not exist yet (every kernel's on a
    fresh install; none after one process compiled them). A cache numba cannot be asked
    about counts as missing."""
    missing = []
    for disp in entry_points():
        try:
            present = os.path.exists(disp._cache._cache_file._index_path)
        except AttributeError:  # (numba's cache internals moved: assume a compile is due)
            present = False
        if not present:
            missing.append(disp.py_func.__name__)
    return missing


def lock_path() -> Path:
    """The lock file for this install's kernels (one per source path and user)."""
    key = hashlib.sha1(str(Path(kernels.__file__).resolve()).encode()).hexdigest()[:12]
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"tdct-kernels-{uid}-{key}.lock"


@contextlib.contextmanager
def kernel_lock(timeout: float = LOCK_TIMEOUT, stop: Callable[[], bool] | None = None,
                path: Path | None = None) -> Iterator[bool]:
    """Hold the machine-wide kernel lock for the block; yields whether it is held (False:
    not within ``timeout`` s, or ``stop()`` became true while waiting: the block runs anyway,
    compiling for itself). Waits by polling every LOCK_POLL s, so a stop is seen while
    waiting. ``path``: the lock file (default :func:`lock_path`)."""
    if fcntl is None:
        yield False
        return
    path = lock_path() if path is None else path
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    held = False
    try:
        deadline = time.monotonic() + timeout
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held = True
                break
            except BlockingIOError:
                if time.monotonic() >= deadline or (stop is not None and stop()):
                    break
                time.sleep(LOCK_POLL)
        yield held
    finally:
        if held:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def run_every_path(model: TDCTModel) -> None:
    """Every solve path of every node once (the kernels' argument types, not the values,
    decide what is compiled): afterwards no node path compiles or loads a kernel."""
    from .load_estimate import estimate_tip_load  # noqa: PLC0415 - only here

    tau = np.zeros(model.n_tendons)
    tau[0] = 1.0
    depth = 0.5 * model.max_depth
    cold = model.solve(tau, depth)
    warm = model.solve(tau * 1.1, depth, guess=cold)
    model.solve(tau, depth, guess=warm, stability=False)
    model.compliance_matrix(warm)
    model.tip_sensitivities(warm)
    rotations.quaternions_xyzw(warm.rotations)
    if warm.converged:
        s, pos = warm.s, warm.positions
        est = estimate_tip_load(model, s, pos, tau * 1.1, depth, load="mass")
        estimate_tip_load(model, s, pos, tau * 1.1, depth, load="force", moment=True,
                          guess=est)


def _misses() -> dict[str, int]:
    """Compiles so far in this process, per entry point (numba counts a cache miss per
    signature it had to compile)."""
    return {d.py_func.__name__: sum(d.stats.cache_misses.values()) for d in entry_points()}


def warm_up_kernels(model: TDCTModel, *, stop: Callable[[], bool] | None = None) -> dict:
    """On a fresh install (a kernel without a cache): compile every kernel ``model``'s solves
    use, under the machine-wide lock (:func:`run_every_path`: the first process leaves a
    whole cache, the next ones load it). With every cache present, nothing: each kernel then
    loads from its cache at its first call (~30 ms each, measured), and running every path
    up front cost each node ~0.7 s of start-up (the suite's start-up 7.3 -> 9.3 s side by
    side, loaded machine).

    Returns what it did: ``missing`` (kernels without a cache), ``compiled`` (those this
    process compiled rather than loaded), ``locked`` (whether it held the lock), ``waited``
    and ``seconds`` (wall time of the wait and of the whole warm-up). ``stop``: asked while
    waiting for the lock (a process shutting down stops waiting and skips the warm-up)."""
    t0 = time.monotonic()
    missing = missing_caches()
    if not missing:
        return {"missing": [], "compiled": [], "locked": False, "waited": 0.0,
                "seconds": time.monotonic() - t0}
    before = _misses()
    with kernel_lock(stop=stop) as held:
        waited = time.monotonic() - t0
        if not (stop is not None and stop()):
            run_every_path(model)
    after = _misses()
    return {"missing": missing, "compiled": [k for k in after if after[k] > before[k]],
            "locked": held, "waited": waited, "seconds": time.monotonic() - t0}
