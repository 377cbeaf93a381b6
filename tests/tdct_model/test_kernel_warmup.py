"""The kernel warm-up: it reaches every kernel a node's solves use, and processes starting
together on a fresh install compile them once (one compiles, the others load its cache).

Each case runs in fresh interpreters: this test process has compiled kernels already."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba

from tdct_model import kernel_warmup
from tdct_model.kernel_warmup import kernel_lock

ROOT = Path(__file__).resolve().parents[2]

# what a node does after its warm-up: the model node's stream, services and load estimate,
# the tip controller's law, the scheduler's plans; the signatures each entry point has
# compiled must not change from here on
NODE_PATHS = """
import numpy as np
from tdct_model.inverse import InverseSolver
from tdct_model.load_estimate import estimate_tip_load
from tdct_model.rotations import quaternions_xyzw
from tdct_model.stiffness import depth_for_compliance
prev = None
for k in range(5):
    tau = [1.0 + 0.5 * k, 0.2, 0.0, 0.1]
    prev = m.solve(tau, 0.03 + 0.01 * k, guess=prev, tip_force=[0.0, 0.0, -0.05])
cold = m.solve([2.0, 0.0, 0.0, 0.0], 0.16)
m.solve([2.0, 0.0, 0.0, 0.0], 0.0, guess=cold, stability=False)
m.compliance_matrix(prev)
m.tip_sensitivities(prev, depth=False)
quaternions_xyzw(prev.rotations)
tau = prev.tensions
est = estimate_tip_load(m, prev.s, prev.positions, tau, prev.depth)
est = estimate_tip_load(m, prev.s, prev.positions, tau, prev.depth, guess=est)
estimate_tip_load(m, prev.s, prev.positions, tau, prev.depth, load="force", moment=True)
InverseSolver(m).solve(prev.tip_position, mode="fixed", depth=prev.depth)
depth_for_compliance(m, [2.0, 0.0, 0.0, 0.0], 0.01)
from tdct_model.tip_control import ControlLimits, TipControlLaw
for feedback in ("jacobian", "resolve"):
    TipControlLaw(m, ControlLimits(), feedback=feedback).warm_up()
"""


def _python(code: str, env: dict | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT,
                            env={**os.environ, **(env or {})}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, stdin=subprocess.PIPE, text=True, **kw)


def _result(proc: subprocess.Popen, stdin: str = "", timeout: float = 600) -> dict:
    out, err = proc.communicate(stdin, timeout=timeout)
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_the_warm_up_reaches_every_kernel_a_node_solves_with():
    code = """
        import json
        from tdct_model import TDCTModel, load_params
        from tdct_model.kernel_warmup import entry_points, run_every_path
        m = TDCTModel(load_params(None))
        run_every_path(m)
        def compiled():
            return {d.py_func.__name__: len(d.signatures) for d in entry_points()}
        before = compiled()
    """ + textwrap.indent(NODE_PATHS, "        ") + """
        print(json.dumps({"before": before, "after": compiled()}))
    """
    out = _result(_python(code))
    assert out["after"] == out["before"], "a node path compiled a kernel after the warm-up"
    assert all(n >= 1 for n in out["before"].values()), out["before"]


def test_processes_starting_together_on_a_fresh_cache_compile_the_kernels_once(tmp_path):
    """Two processes warm up at once on an empty numba cache (a fresh install, here an empty
    NUMBA_CACHE_DIR): one compiles and writes the cache, the other waits for the lock and
    finds the cache whole when it gets it, and runs nothing (no cache misses; with the lock
    disabled by hand, both compiled). A third process then finds the marker and does
    nothing; with the marker removed (numba's index files all there, as after an
    interrupted first start or an edited kernels.py), a fourth runs every path again."""
    code = """
        import json, sys
        from tdct_model import TDCTModel, load_params
        from tdct_model.kernel_warmup import entry_points, missing_caches, warm_up_kernels
        m = TDCTModel(load_params(None))
        print("ready", flush=True)
        sys.stdin.readline()  # both start the warm-up together
        info = warm_up_kernels(m)
        misses = sum(sum(d.stats.cache_misses.values()) for d in entry_points())
        print(json.dumps({"misses": misses, "locked": info["locked"],
                          "compiled": info["compiled"], "ran": info["ran"],
                          "missing_before": info["missing"], "missing_after": missing_caches()}))
    """
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba-cache")}
    procs = [_python(code, env) for _ in range(2)]
    for p in procs:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()[-3000:]
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [_result(p) for p in procs]
    assert all(o["missing_before"] for o in outs), outs  # both began on the empty cache
    assert all(o["locked"] for o in outs), outs
    assert all(o["missing_after"] == [] for o in outs), outs
    assert sorted(o["misses"] > 0 for o in outs) == [False, True], outs  # one compiled
    assert sorted(bool(o["compiled"]) for o in outs) == [False, True], outs
    assert sorted(o["ran"] for o in outs) == [False, True], outs  # the waiter found it whole

    # and with the whole cache there, a third process's warm-up does nothing: no lock, no
    # kernel loaded (each loads at its first call), so a node's start-up pays nothing
    third = _result(_python("""
        import json
        from tdct_model import TDCTModel, load_params
        from tdct_model.kernel_warmup import entry_points, warm_up_kernels
        info = warm_up_kernels(TDCTModel(load_params(None)))
        info["loaded"] = sum(len(d.signatures) for d in entry_points())
        print(json.dumps(info))
    """, env))
    assert third["missing"] == [] and not third["locked"] and third["loaded"] == 0, third
    assert not third["ran"], third

    markers = list((tmp_path / "numba-cache").rglob("tdct-kernels-warm-*"))
    assert len(markers) == 1, markers
    markers[0].unlink()
    fourth = _result(_python("""
        import json
        from tdct_model import TDCTModel, load_params
        from tdct_model.kernel_warmup import warm_up_kernels
        print(json.dumps(warm_up_kernels(TDCTModel(load_params(None)))))
    """, env))
    assert fourth["missing"] == [] and fourth["ran"] and fourth["compiled"] == [], fourth
    assert markers[0].exists()


def test_the_lock_is_held_by_one_process_at_a_time(tmp_path):
    path = tmp_path / "kernels.lock"
    holder = _python(f"""
        import sys
        from pathlib import Path
        from tdct_model.kernel_warmup import kernel_lock
        with kernel_lock(path=Path({str(path)!r})) as held:
            print("held" if held else "not held", flush=True)
            sys.stdin.readline()
        print("released", flush=True)
    """)
    assert not kernel_warmup.compiling(path)  # no file: nobody compiles
    try:
        assert holder.stdout.readline().strip() == "held", holder.stderr.read()[-3000:]
        assert kernel_warmup.compiling(path)  # what a wait for the solving nodes reads
        with kernel_lock(timeout=0.2, path=path) as held:
            assert not held  # the other process holds it
        stopped = []
        with kernel_lock(stop=lambda: stopped.append(1) or True, path=path) as held:
            assert not held and stopped  # a stop ends the wait
        holder.stdin.write("done\n")
        holder.stdin.flush()
        assert holder.stdout.readline().strip() == "released"
        assert not kernel_warmup.compiling(path)
        with kernel_lock(timeout=60, path=path) as held:
            assert held
            assert kernel_warmup.compiling(path)  # (another open file: held, even here)
        assert not kernel_warmup.compiling(path)
    finally:
        holder.kill()
        holder.communicate()


def test_the_marker_is_named_after_the_sources_and_numba(monkeypatch):
    """An edited kernels.py or another numba needs its own marker (numba recompiles then)."""
    first = kernel_warmup.warm_marker()
    assert first is not None and first.name.startswith("tdct-kernels-warm-")
    monkeypatch.setattr(numba, "__version__", numba.__version__ + ".other")
    assert kernel_warmup.warm_marker() != first


def test_a_lock_file_that_cannot_be_opened_compiles_without_the_lock(tmp_path):
    """A temp directory not writable, a file not this user's: no lock, no error (the
    warm-up then runs for itself)."""
    with kernel_lock(timeout=0.1, path=tmp_path / "missing-dir" / "kernels.lock") as held:
        assert not held
