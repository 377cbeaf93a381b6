"""The rig build: `colcon build` over tdct_model, hw_drivers, tdct_ros and msg_defs succeeds with
the bootstrapped venv as the underlay, and lands the node scripts where `ros2 run` looks.

colcon is installed, hash-checked from requirements/colcon.lock, into a separate venv
(.venv/.tdct-colcon, reused while the lock is unchanged): colcon-common-extensions needs
setuptools < 80 and does not belong in the project venv. The test is skipped only when colcon
cannot be downloaded (no network); any other failure fails it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import venv
import warnings
from pathlib import Path

import pytest
import yaml

from tdct_model import TDCTModel, load_params

from .package_files import console_scripts, data_files
from .test_bringup import exited_right_or_refused

pytestmark = [pytest.mark.ros, pytest.mark.timeout(600)]

ROOT = Path(__file__).resolve().parents[2]
LOCK = ROOT / "requirements" / "colcon.lock"
PACKAGES = ["tdct_model", "hw_drivers", "tdct_ros", "msg_defs"]
NETWORK_ERRORS = re.compile(
    r"NewConnectionError|Network is unreachable|Temporary failure in name resolution|"
    r"Name or service not known|Connection refused|ConnectTimeout|ReadTimeout|"
    r"No matching distribution found|Could not find a version that satisfies"
)


def _clean_env() -> dict[str, str]:
    env = dict(os.environ)
    # let the venv's ros-wheels-bootstrapper set LD_LIBRARY_PATH afresh in child pythons
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _pip(py: Path, *args: str) -> None:
    proc = subprocess.run(
        [str(py), "-m", "pip", "install", "--no-input", *args],
        check=False,
        capture_output=True,
        text=True,
        env=_clean_env(),
        timeout=300,
    )
    if proc.returncode != 0:
        out = proc.stdout + proc.stderr
        if NETWORK_ERRORS.search(out) and "DO NOT MATCH THE HASHES" not in out:
            pytest.skip(f"colcon cannot be installed (no network?): {out.strip()[-600:]}")
        pytest.fail(f"installing colcon from {LOCK.name} failed:\n{out[-3000:]}")


def _colcon_venv() -> Path:
    """A venv with colcon-common-extensions from the lock; reused while the lock is unchanged."""
    key = hashlib.sha256(LOCK.read_bytes()).hexdigest()[:16]
    home = Path(sys.prefix) / ".tdct-colcon"
    stamp = home / ".tdct-lock"
    colcon = home / "bin" / "colcon"
    if colcon.exists() and stamp.exists() and stamp.read_text().strip() == key:
        return home
    shutil.rmtree(home, ignore_errors=True)
    venv.EnvBuilder(with_pip=True, clear=True).create(home)
    py = home / "bin" / "python"
    # stage 1: the build backend, hash-checked (empy is an sdist, built without isolation)
    stage1 = home / "stage1.txt"
    blocks, keep = [], False
    for line in LOCK.read_text().splitlines():
        if line and line[0].isalnum():
            keep = line.split("==")[0] in {"setuptools", "wheel", "packaging"}
        if keep:
            blocks.append(line)
    stage1.write_text("\n".join(blocks) + "\n")
    _pip(py, "--require-hashes", "--no-deps", "-r", str(stage1))
    _pip(py, "--require-hashes", "--no-build-isolation", "-r", str(LOCK))
    stamp.write_text(key + "\n")
    return home


@pytest.fixture(scope="module")
def colcon_ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The four packages built by colcon (no --symlink-install) into a workspace of its own;
    its layout checked. Shared by the layout test and the run-from-the-install test."""
    tmp_path = tmp_path_factory.mktemp("colcon")
    _build_and_check_layout(tmp_path)
    return tmp_path / "ws"


def test_colcon_build_with_venv_underlay(colcon_ws: Path) -> None:
    assert (colcon_ws / "install" / "tdct_ros" / "lib" / "tdct_ros" / "model_node").is_file()


def _build_and_check_layout(tmp_path: Path) -> None:
    underlay = Path(sys.prefix)
    if not (underlay / "share" / "ament_cmake" / "cmake").is_dir():
        pytest.fail(f"{underlay} has no ament_cmake: run scripts/bootstrap first")
    colcon_home = _colcon_venv()

    env = _clean_env()
    env["AMENT_PREFIX_PATH"] = str(underlay)
    env["CMAKE_PREFIX_PATH"] = str(underlay)
    env["COLCON_HOME"] = str(tmp_path / "colcon_home")  # no user defaults/mixins
    env["PATH"] = os.pathsep.join([str(underlay / "bin"), env.get("PATH", "")])
    ws = tmp_path / "ws"
    cmd = [
        str(colcon_home / "bin" / "colcon"),
        "--log-base",
        str(ws / "log"),
        "build",
        "--base-paths",
        *[str(ROOT / p) for p in PACKAGES],
        "--build-base",
        str(ws / "build"),
        "--install-base",
        str(ws / "install"),
        "--parallel-workers",
        str(max(1, min(2, os.cpu_count() or 1))),
        "--event-handlers",
        "console_cohesion+",
        "status-",
        "--cmake-args",
        f"-DPython3_EXECUTABLE={underlay / 'bin' / 'python'}",
        "-DBUILD_TESTING=OFF",
    ]
    before = _untracked()
    proc = subprocess.run(
        cmd, cwd=ws.parent, capture_output=True, text=True, env=env, timeout=480, check=False
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"colcon build failed:\n{out[-6000:]}"
    assert "Summary: 4 packages finished" in out, out[-3000:]

    install = ws / "install"
    # `ros2 run tdct_ros model_node` looks in <prefix>/lib/<package>/: every console script
    # of setup.py is there, and nothing else
    lib = install / "tdct_ros" / "lib" / "tdct_ros"
    for exe in console_scripts():
        script = lib / exe
        assert script.is_file(), f"{exe} missing from {script.parent}"
        assert os.access(script, os.X_OK), f"{script} is not executable"
    # the venv (scripts/bootstrap) is laid out exactly like this install
    venv_lib = underlay / "lib" / "tdct_ros"
    assert sorted(p.name for p in lib.iterdir()) == sorted(p.name for p in venv_lib.iterdir())
    # (colcon adds its environment hooks to share/tdct_ros: package.sh, hook/, ...)
    share_files = _files(install / "tdct_ros" / "share" / "tdct_ros")
    venv_share = _files(underlay / "share" / "tdct_ros")
    assert venv_share <= share_files, f"only in the venv: {venv_share - share_files}"
    for rel in data_files():
        assert (install / "tdct_ros" / rel).is_file(), f"{rel} not installed by colcon"
    site = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
    # (the scripts' shebang is the interpreter colcon ran with: here the throwaway colcon venv,
    # on a rig /usr/bin/python3)
    entry_points = next((install / "tdct_ros" / site).glob("tdct_ros-*/entry_points.txt"))
    assert "model_node = tdct_ros.model_node:main" in entry_points.read_text()
    assert "tdct-bringup = tdct_ros.bringup:main" in entry_points.read_text()
    for pkg in ["tdct_ros", "tdct_model", "hw_drivers", "tdct_msgs"]:
        marker = install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg
        assert marker.exists(), f"ament index marker of {pkg} missing"
        assert (install / pkg / "share" / pkg / "package.xml").is_file()
    # the packages' setup.py (package mapped onto its own directory) is not installed as a module
    for pkg in ["tdct_ros", "tdct_model", "hw_drivers"]:
        modules = {p.name for p in (ROOT / pkg).glob("*.py")} - {"setup.py"}
        for module in modules:
            assert (install / pkg / site / pkg / module).is_file(), f"{pkg}/{module} not installed"
        assert not (install / pkg / site / pkg / "setup.py").exists()
    assert (install / "tdct_model" / site / "tdct_model" / "__init__.py").is_file()
    # the robot parameters are package data, not a file of the source tree
    packaged = install / "tdct_model" / site / "tdct_model" / "data" / "tdct_paper.yaml"
    assert packaged.read_bytes() == (ROOT / "config" / "tdct_paper.yaml").read_bytes()
    # the launch file, the node parameter files it uses and the RViz config
    share = install / "tdct_ros" / "share" / "tdct_ros"
    for rel in ("launch/tdct.launch.py", "config/rig.yaml", "config/sim.yaml", "rviz/tdct.rviz"):
        assert (share / rel).is_file(), rel

    # the colcon-built interfaces import from the overlay with the venv python
    env_run = _clean_env()
    env_run["PYTHONPATH"] = str(install / "tdct_msgs" / site)
    env_run["LD_LIBRARY_PATH"] = os.pathsep.join(
        [str(install / "tdct_msgs" / "lib"), env_run.get("LD_LIBRARY_PATH", "")]
    )
    code = (
        "import tdct_msgs.msg as m, tdct_msgs.srv as s; "
        f"assert m.__file__.startswith({str(install)!r}), m.__file__; "
        "from rclpy.serialization import serialize_message as ser; "
        "print(len(ser(m.RobotShape())), s.SolveForward.Request())"
    )
    run = subprocess.run(
        [str(underlay / "bin" / "python"), "-c", code],
        capture_output=True,
        text=True,
        env=env_run,
        timeout=60,
        check=False,
    )
    assert run.returncode == 0, run.stdout + run.stderr

    # the build leaves nothing behind in the source tree
    assert _untracked() == before, "colcon build wrote into the source tree"


def _files(tree: Path) -> set[str]:
    """Every file under tree (links followed), relative to it."""
    return {str(Path(root, f).relative_to(tree)) for root, _d, files in os.walk(tree)
            for f in files}


def _untracked() -> set[str]:
    """Build leftovers colcon/setuptools could write into the package sources."""
    found: set[str] = set()
    for pkg in PACKAGES:
        for pattern in ("*.egg-info", "build", "install", "log", "dist"):
            found.update(str(p.relative_to(ROOT)) for p in (ROOT / pkg).glob(pattern))
    return found


# -- running from the install ----------------------------------------------------------------

INSTALLED_PACKAGES = ("tdct_ros", "tdct_model", "hw_drivers", "tdct_msgs")
# Put first on PYTHONPATH of every process started from the install (nodes, tdct-bringup and
# the nodes it starts): takes the source tree off sys.path (the venv's editable installs put
# it there: path entries and setuptools' __editable__ finders), and at exit writes which
# file every imported tdct module came from, with the process' argv. Also as a node's rclpy
# teardown starts (when tdct_ros.teardown_watchdog arms faulthandler): a teardown the watchdog
# cuts (Fast-DDS#6513, seen in a quiet CI: the stiffness scheduler's) ends the process from C,
# and no atexit handler runs.
SITECUSTOMIZE = '''\
import atexit, faulthandler, json, os, sys
_root = os.environ["TDCT_SOURCE_TREE"]
_tree = {_root} | {os.path.join(_root, p) for p in os.environ["TDCT_SOURCE_DIRS"].split(":")}
sys.path[:] = [p for p in sys.path if os.path.realpath(p or os.getcwd()) not in _tree]
def _editable(obj):
    return "__editable__" in (getattr(obj, "__module__", "") or "")
sys.meta_path[:] = [f for f in sys.meta_path if not _editable(f)]
sys.path_hooks[:] = [h for h in sys.path_hooks if not _editable(h)]
sys.path_importer_cache.clear()
def _report():
    mods = {n: os.path.realpath(getattr(m, "__file__", None) or "")
            for n, m in list(sys.modules.items())
            if n.split(".")[0] in {"tdct_ros", "tdct_model", "hw_drivers", "tdct_msgs"}}
    path = os.path.join(os.environ["TDCT_MODULE_REPORT"], f"{os.getpid()}.json")
    with open(path, "w") as f:
        json.dump({"argv": sys.argv, "modules": mods, "sys_path": sys.path}, f)
atexit.register(_report)
_arm = faulthandler.dump_traceback_later
def _report_then_arm(*args, **kwargs):
    _report()
    _arm(*args, **kwargs)
faulthandler.dump_traceback_later = _report_then_arm
'''


def _install_env(ws: Path, base: dict[str, str], report: Path) -> dict[str, str]:
    """What sourcing install/setup.bash over the venv gives, plus the harness above."""
    install = ws / "install"
    site = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"
    harness = ws / "harness"
    harness.mkdir(exist_ok=True)
    (harness / "sitecustomize.py").write_text(SITECUSTOMIZE)
    report.mkdir(parents=True, exist_ok=True)
    env = dict(base)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(harness)] + [str(install / p / site) for p in INSTALLED_PACKAGES])
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [str(install / p) for p in INSTALLED_PACKAGES] + [sys.prefix])
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        [str(install / "tdct_msgs" / "lib"), env.get("LD_LIBRARY_PATH", "")])
    env["TDCT_SOURCE_TREE"] = str(ROOT)
    env["TDCT_SOURCE_DIRS"] = ":".join([*PACKAGES, "tests", "config"])
    env["TDCT_MODULE_REPORT"] = str(report)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _reports(report: Path, install: Path) -> dict[str, dict]:
    """Every process' report, keyed by its program name; each tdct module it imported must
    be a file under the install."""
    out = {}
    for f in sorted(report.glob("*.json")):
        data = json.loads(f.read_text())
        prog = Path(data["argv"][0]).name
        assert data["modules"], f"{prog} imported no tdct module?"
        for name, path in data["modules"].items():
            assert path.startswith(str(install) + os.sep), f"{prog}: {name} from {path}"
        assert not any(p and os.path.realpath(p) == str(ROOT) for p in data["sys_path"])
        out[prog] = data
    return out


def test_a_process_the_teardown_watchdog_cuts_still_reports_its_modules(colcon_ws: Path,
                                                                        ros_env, tmp_path):
    """The harness's own check: a teardown cut by the watchdog (exit 1 from C, no atexit)
    leaves its report all the same, written as the watchdog was armed."""
    install = colcon_ws / "install"
    report = tmp_path / "report"
    env = _install_env(colcon_ws, ros_env, report)
    py = str(Path(sys.prefix) / "bin" / "python")
    cut = subprocess.run(
        [py, "-c", "import time\nfrom tdct_ros import teardown_watchdog\n"
         "with teardown_watchdog.armed(0.2):\n    time.sleep(30)"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60, check=False)
    assert cut.returncode == 1 and cut.stderr.startswith("Timeout ("), cut.stderr
    (data,) = _reports(report, install).values()
    assert "tdct_ros.teardown_watchdog" in data["modules"], data["modules"]


def test_installed_suite_runs_without_the_source_tree(colcon_ws: Path, ros_env, tmp_path):
    """From the colcon install alone (source tree off sys.path, every tdct module imported
    from the install): tdct-bringup runs table3 (2 cases) with the installed sim.yaml, every
    node's main topic is in its bag; the model node started with the installed rig.yaml
    answers a SolveForward with the packaged robot parameters."""
    install = colcon_ws / "install"
    lib = install / "tdct_ros" / "lib" / "tdct_ros"
    share = install / "tdct_ros" / "share" / "tdct_ros"
    report = tmp_path / "report"
    env = _install_env(colcon_ws, ros_env, report)
    py = str(Path(sys.prefix) / "bin" / "python")  # (the scripts' shebang is colcon's venv)
    # the install's own kernels (its own numba cache) compiled first, as the nodes would at
    # their start: beside a second suite that compile outlasted the runner's ready_timeout
    # (300 s, "rig not ready"), which is not what this test is about
    warm = subprocess.run(
        [py, "-c", "from tdct_model import TDCTModel, load_params\n"
         "from tdct_model.kernel_warmup import describe, warm_up_kernels\n"
         "print(describe(warm_up_kernels(TDCTModel(load_params()))))"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=400, check=False)
    assert warm.returncode == 0, warm.stdout + warm.stderr

    out = tmp_path / "run"
    run = subprocess.run(
        [py, str(lib / "tdct-bringup"), "--experiment", "table3", "--max-cases", "2",
         "--out", str(out), "--domain-id", env["ROS_DOMAIN_ID"]],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=400, check=False)
    logs = "\n".join(f"--- {f.name}\n{f.read_text(errors='replace')[-1500:]}"
                     for f in sorted((out / "logs").glob("*.log")))
    # right or refused: a case refused for a starved FBGS stream (CI beside a second suite
    # on a host at a third of its speed: 5-15 frames/s after the install's compile) is warned
    exited_right_or_refused(run.returncode, out,
                            run.stdout[-3000:] + run.stderr[-3000:] + logs)
    assert "== table3" in run.stdout, run.stdout
    reports = _reports(report, install)
    node_exes = ["model_node", "tendon_driver_node", "insertion_driver_node",
                 "force_sensor_node", "fbgs_node", "stiffness_scheduler_node",
                 "tip_controller_node", "recorder_node", "sim_rig_node"]
    assert set(node_exes) | {"tdct-bringup"} <= set(reports), sorted(reports)
    for exe in node_exes:  # each started from lib/tdct_ros with the installed sim.yaml
        argv = reports[exe]["argv"]
        assert argv[0] == str(lib / exe), argv
        assert argv[argv.index("--params-file") + 1] == str(share / "config" / "sim.yaml")
    meta = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())
    meta = meta["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    for topic in ["/tdct/tendons/joint_states", "/tdct/insertion/joint_states",
                  *[f"/tdct/force/tendon_{i}" for i in range(1, 5)], "/tdct/shape/measured",
                  "/tdct/shape/predicted", "/tdct/shape/error", "/tdct/experiment/case"]:
        assert counts.get(topic, 0) > 0, f"{topic} not recorded: {counts}"

    # the model node alone, with the installed rig.yaml (robot_params_file: "")
    for f in report.glob("*.json"):
        f.unlink()
    model = subprocess.Popen(
        [py, str(lib / "model_node"), "--ros-args", "--params-file",
         str(share / "config" / "rig.yaml")],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        resp = _solve_forward(int(env["ROS_DOMAIN_ID"]))
    finally:
        model.send_signal(signal.SIGINT)
        text = model.communicate(timeout=60)[0]
    assert model.returncode == 0, text
    assert resp is not None, f"no SolveForward answer from the installed model node:\n{text}"
    assert resp.success, resp.message
    expected = TDCTModel(load_params(ROOT / "config" / "tdct_paper.yaml")).solve(
        [3.0, 0.0, 0.0, 0.0], 0.05)
    assert resp.tip_pose.position.y == pytest.approx(expected.tip_position[1], abs=1e-9)
    assert resp.tip_pose.position.z == pytest.approx(expected.tip_position[2], abs=1e-9)
    assert set(_reports(report, install)) == {"model_node"}

    # the first-day tools from the install: the preflight (installed rig.yaml, simulated
    # devices) and the halt (nothing listens on this domain now: it says so, exit 1)
    for f in report.glob("*.json"):
        f.unlink()
    rig = subprocess.run([py, str(lib / "tdct-rig"), "check", "--simulate"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=120, check=False)
    assert rig.returncode == 0, rig.stdout + rig.stderr
    assert str(share / "config" / "rig.yaml") in rig.stdout, rig.stdout
    assert rig.stdout.rstrip().endswith("10/10 devices OK"), rig.stdout
    halt = subprocess.run([py, str(lib / "tdct-halt"), "--wait", "1"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120, check=False)
    assert halt.returncode == 1 and "nothing was halted" in halt.stderr, halt.stderr
    assert set(_reports(report, install)) == {"tdct-rig", "tdct-halt"}


def _solve_forward(domain_id: int):
    """One SolveForward (3 N on tendon 1, d = 50 mm) from a node of this test; None if the
    service does not come up within 120 s or no request is answered.

    A request unanswered for 20 s is sent again (at most 3 in all; the solve is idempotent),
    with a warning: rmw_fastrtps sends a response only once the server has matched the new
    client's response reader and waits for that at most the response writer's
    max_blocking_time (100 ms by default; ros2/rmw_fastrtps#390, #704), else the response is
    dropped ("client will not receive response"). CI beside a second suite at load ~27 lost
    the one response this test used to wait 60 s for."""
    import rclpy  # noqa: PLC0415
    import rclpy.context  # noqa: PLC0415
    from tdct_msgs.srv import SolveForward  # noqa: PLC0415

    from .ros_helpers import Spinner  # noqa: PLC0415

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = None
    try:
        node = rclpy.create_node("colcon_probe", context=ctx)
        with Spinner(ctx, node):
            cli = node.create_client(SolveForward, "/tdct/model/solve_forward")
            if not cli.wait_for_service(timeout_sec=120.0):
                return None
            req = SolveForward.Request(tendon_tensions=[3.0, 0.0, 0.0, 0.0],
                                       insertion_depth=0.05)
            for attempt in range(1, 4):
                done = threading.Event()
                future = cli.call_async(req)
                future.add_done_callback(lambda _f, done=done: done.set())
                if done.wait(20.0):
                    if attempt > 1:
                        warnings.warn(f"SolveForward answered on request {attempt}: the "
                                      "earlier ones' responses were lost", stacklevel=2)
                    return future.result()
                cli.remove_pending_request(future)
            return None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
