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

* until the cache is known whole, :func:`warm_up_kernels` runs every path of every node
  once (:func:`run_every_path`: a cold solve with its stability verdict, a warm solve
  (Broyden), one without the verdict, the compliance, the tip sensitivities, the
  quaternions of a shape, a load estimate from the solved shape), then writes a marker
  beside numba's cache (:func:`warm_marker`: named after the kernels' sources and numba's
  version, so an edited ``kernels.py`` or another numba needs a new one; numba's own index
  files exist before every signature is in them, and stay after the source changed);
* under a lock (:func:`kernel_lock`, a file in the temporary directory named after the
  kernels' source path and the user): the first process compiles and writes the cache, the
  next ones wait, find the marker and load lazily instead of compiling beside it (several
  compiles at once on two cores each took that many times as long);
* with the marker present it does nothing (no lock, no paths): the kernels load lazily.

:func:`missing_caches` names the kernels with no cache file (a fresh install).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numba
import numpy as np

from . import kernels, rotations
from .forward_model import TDCTModel

try:
    import fcntl
except ImportError:  # (not POSIX: no lock, each process compiles for itself)
    fcntl = None

__all__ = ["compiling", "entry_points", "kernel_lock", "lock_path", "missing_caches",
           "run_every_path", "warm_marker", "warm_up_kernels"]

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


def warm_marker() -> Path | None:
    """The file that says every path ran against this cache: in numba's cache directory of
    :func:`kernels.shoot` (wherever numba put it: ``NUMBA_CACHE_DIR``, the source tree's
    ``__pycache__`` or the user's cache), named after a hash of the kernels' sources and the
    numba and Python versions. None when numba's cache cannot be located."""
    try:
        cache_dir = Path(kernels.shoot._cache._cache_path)
    except AttributeError:
        return None
    h = hashlib.sha1()
    for mod in (kernels, rotations):
        h.update(Path(mod.__file__).read_bytes())
    h.update(f"{numba.__version__} {sys.version_info[:2]}".encode())
    return cache_dir / f"tdct-kernels-warm-{h.hexdigest()[:16]}"


def _mark_warm(marker: Path | None) -> None:
    """Write the marker (atomically; a directory numba could write to but this cannot only
    means the next start runs the paths again)."""
    if marker is None:
        return
    tmp = marker.with_name(f"{marker.name}.{os.getpid()}.tmp")
    with contextlib.suppress(OSError):
        tmp.write_text("every node path ran against this cache\n")
        os.replace(tmp, marker)


def lock_path() -> Path:
    """The lock file for this install's kernels (one per source path and user)."""
    key = hashlib.sha1(str(Path(kernels.__file__).resolve()).encode()).hexdigest()[:12]
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"tdct-kernels-{uid}-{key}.lock"


@contextlib.contextmanager
def kernel_lock(timeout: float = LOCK_TIMEOUT, stop: Callable[[], bool] | None = None,
                path: Path | None = None) -> Iterator[bool]:
    """Hold the kernel lock (per user and temporary directory) for the block; yields whether
    it is held (False: not within ``timeout`` s, ``stop()`` became true while waiting, or no
    lock could be had at all (no fcntl, the file cannot be opened): the block runs anyway,
    compiling for itself). Waits by polling every LOCK_POLL s, so a stop is seen while
    waiting. ``path``: the lock file (default :func:`lock_path`)."""
    path = lock_path() if path is None else path
    fd = -1
    if fcntl is not None:
        with contextlib.suppress(OSError):  # (a temp dir not writable, a file not ours)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o600)
    if fd < 0:
        yield False
        return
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
            except OSError:  # (a file system without locks)
                break
        yield held
    finally:
        if held:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def compiling(path: Path | None = None) -> bool:
    """Whether a process holds the kernel lock now: it is compiling the kernels (a fresh
    install's first start: a minute, several under load) and the processes that solve wait
    for it, so a wait for them to serve should not count that time. A shared try-lock, held
    for no time (a compiler's own try, every LOCK_POLL s, goes through at its next one).
    ``path``: the lock file (default :func:`lock_path`)."""
    if fcntl is None:
        return False
    try:
        fd = os.open(lock_path() if path is None else path, os.O_RDONLY)
    except OSError:  # (no file: nobody ever compiled here)
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def run_every_path(model: TDCTModel) -> bool:
    """Every solve path of every node once (the kernels' argument types, not the values,
    decide what is compiled): afterwards no node path compiles or loads a kernel. Returns
    whether every path ran (False: a solve did not converge for this robot, so the paths
    after it did not run)."""
    from .load_estimate import estimate_tip_load  # noqa: PLC0415 - only here

    tau = np.zeros(model.n_tendons)
    tau[0] = 1.0
    depth = 0.5 * model.max_depth
    cold = model.solve(tau, depth)
    warm = model.solve(tau * 1.1, depth, guess=cold)
    if not (cold.converged and warm.converged):
        return False
    model.solve(tau, depth, guess=warm, stability=False)
    model.compliance_matrix(warm)
    model.tip_sensitivities(warm)
    rotations.quaternions_xyzw(warm.rotations)
    warm.internal_force  # noqa: B018 - the node strains and wrench, computed on first use
    s, pos = warm.s, warm.positions
    est = estimate_tip_load(model, s, pos, tau * 1.1, depth, load="mass")
    estimate_tip_load(model, s, pos, tau * 1.1, depth, load="force", moment=True, guess=est)
    return True


def _misses() -> dict[str, int]:
    """Compiles so far in this process, per entry point (numba counts a cache miss per
    signature it had to compile)."""
    return {d.py_func.__name__: sum(d.stats.cache_misses.values()) for d in entry_points()}


def warm_up_kernels(model: TDCTModel, *, stop: Callable[[], bool] | None = None) -> dict:
    """Until the cache is known whole (no :func:`warm_marker`: a fresh install, an edited
    ``kernels.py``, another numba): run every path of every node (:func:`run_every_path`)
    under the lock, then write the marker; the first process compiles, the next ones wait
    for the lock, find the marker and run nothing. With the marker present, nothing: each
    kernel then loads from its cache at its first call (~30 ms each, measured), and running
    every path up front cost each node ~0.7 s of start-up (the suite's start-up 7.3 -> 9.3 s
    side by side, loaded machine).

    Returns what it did: ``missing`` (kernels without a cache file when it began), ``ran``
    (whether it ran the paths), ``compiled`` (the kernels it compiled rather than loaded),
    ``locked`` (whether it held the lock), ``stopped`` (``stop()`` ended it before the
    paths), ``waited`` and ``seconds`` (wall time of the wait and of the whole warm-up).
    ``stop``: asked while waiting for the lock."""
    t0 = time.monotonic()
    marker = warm_marker()
    out = {"missing": missing_caches(), "ran": False, "compiled": [], "locked": False,
           "stopped": False, "waited": 0.0, "seconds": 0.0}
    if marker is not None and marker.exists():
        out["seconds"] = time.monotonic() - t0
        return out
    before = _misses()
    with kernel_lock(stop=stop) as held:
        out["locked"] = held
        out["waited"] = time.monotonic() - t0
        if stop is not None and stop():
            out["stopped"] = True
        elif marker is None or not marker.exists():  # (another process may have finished)
            out["ran"] = True
            if run_every_path(model):
                _mark_warm(marker)
    after = _misses()
    out["compiled"] = [k for k in after if after[k] > before[k]]
    out["seconds"] = time.monotonic() - t0
    return out


def describe(out: dict) -> str:
    """One log line for a :func:`warm_up_kernels` result ('' when it had nothing to do)."""
    wait = f"waited {out['waited']:.1f} s for the kernel lock"
    if out["stopped"]:
        return f"model kernels: warm-up skipped, a stop came ({wait})"
    if out["ran"]:
        why = (f"no cache for {', '.join(out['missing'])}" if out["missing"]
               else "the cache not known whole")
        got = (f"compiled {', '.join(out['compiled'])}" if out["compiled"]
               else "every kernel loaded from the cache")
        return (f"model kernels: {why}: ran every node path ({wait}), {got}; "
                f"{out['seconds']:.1f} s in all")
    if out["locked"] or out["waited"] > LOCK_POLL:
        return (f"model kernels: another process compiled them while this one {wait}; "
                "they load from its cache")
    return ""
