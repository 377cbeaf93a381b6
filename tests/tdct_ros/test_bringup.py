"""The whole suite as separate processes on simulated hardware (the README's main job)."""

from __future__ import annotations

import csv
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from tdct_ros.bag_io import BagReader
from tdct_ros.experiment_runner import STARVED


def read_rows(path: Path) -> list[dict]:
    """A summary CSV's rows (the file closed again)."""
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def exited_right_or_refused(code: int, out: Path, context: str = "") -> bool:
    """tdct-bringup's exit: 0 (every case ok), or 1 (a case not ok) where every case that is
    not ok is the runner's refusal of a starved FBGS stream (warned): right or refused, on a
    starved machine. Anything else fails (with ``context``: its output and logs). Returns
    whether every case was ok."""
    if code == 0:
        return True
    rows = [r for f in sorted(out.glob("summary*.csv")) for r in read_rows(f)]
    bad = [r for r in rows if r["ok"] != "True"]
    assert code == 1 and bad, f"exit {code}, rows {rows}\n{context}"
    for r in bad:
        assert is_starved(r["message"]), f"{r}\n{context}"
        _starved(r)
    return False


def is_starved(message: str) -> bool:
    """Whether a case's message is the runner's starved-stream refusal, alone or after the
    phase it refused in (the orientation experiment's "open loop: ", "while holding: ")."""
    return STARVED.fullmatch(message.rsplit(": ", 1)[-1]) is not None


def _starved(row: dict) -> None:
    """A case that is not ok must be the runner's refusal of a starved FBGS stream (right or
    refused: on a starved machine, CI beside a second suite with the host at half speed, the
    stream came at 8-15 frames/s); warned, so a run that refuses shows."""
    assert row["ok"] != "True"
    assert is_starved(row["message"]), row
    warnings.warn(f"{row['case_id']} refused on this machine: {row['message']}", stacklevel=2)


def test_bringup_runs_cases_records_a_bag_and_exits_cleanly(ros_env, ros_domain_id, tmp_path):
    exe = Path(sys.executable).parent / "tdct-bringup"
    out = tmp_path / "run"
    proc = subprocess.run(
        [str(exe), "--max-cases", "3", "--out", str(out), "--domain-id", str(ros_domain_id)],
        env=ros_env, capture_output=True, text=True, timeout=240, check=False)
    (tmp_path / "stderr.txt").write_text(proc.stderr)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in (out / "logs").glob("*"))
    exited_right_or_refused(proc.returncode, out, proc.stdout + proc.stderr + logs)
    rows = read_rows(out / "summary.csv")
    assert [r["case_id"] for r in rows] == ["d0_m0_t0", "d0_m0_t3", "d0_m0_t6"]
    ok = [r for r in rows if r["ok"] == "True"]
    # right or refused: on a starved machine (CI beside a second suite, the host at half
    # speed) the FBGS stream came at 8-15 frames/s and the runner refused the case after
    # its retries, as it must; only that refusal is accepted, and with a warning
    for r in rows:
        if r["ok"] != "True":
            _starved(r)
            assert r["rmse"] == "nan" and r["samples"] == "0", r
    assert ok, rows
    # shape vs model errors are real (perturbed simulated robot) but small
    for r in ok:
        assert 0.0 < float(r["rmse"]) < 0.01
    assert f"mean over {len(ok)} cases" in proc.stdout
    topics = BagReader(out / "bag").topics()
    for topic in ("/tdct/shape/measured", "/tdct/shape/predicted", "/tdct/shape/error",
                  "/tdct/tendons/joint_states", "/tdct/insertion/joint_states",
                  "/tdct/force/tendon_1", "/tdct/experiment/case", "/diagnostics"):
        assert topics.get(topic, 0) > 0, (topic, topics)
    assert "Traceback" not in logs, logs

    # tdct-analyze finds the same cases and errors in the bag as the runner measured live
    import io
    import json
    from contextlib import redirect_stdout

    from tdct_ros.analyze_cli import main as analyze

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert analyze([str(out / "bag"), "--json"]) == 0
    table = json.loads(buf.getvalue())["cases"]
    assert [r["case_id"] for r in table] == [r["case_id"] for r in rows]
    for live, recorded in zip(rows, table, strict=True):
        if live["ok"] == "True":
            assert recorded["rmse"] == pytest.approx(float(live["rmse"]), abs=3e-4)


def test_all_experiments_on_the_simulated_rig(ros_env, ros_domain_id, tmp_path):
    """--experiment all, one case each: Table 3, pick_place (Fig. 12) and payload (Fig. 13:
    an unknown payload the model's stream is not told, estimated from the shape, the scheduler
    choosing the depth); the Done-when figures checked on the live summary and the bag."""
    import io
    import json
    from contextlib import redirect_stdout

    from tdct_ros.analyze_cli import main as analyze

    exe = Path(sys.executable).parent / "tdct-bringup"
    out = tmp_path / "run"
    proc = subprocess.run(
        [str(exe), "--experiment", "all", "--max-cases", "1", "--out", str(out),
         "--domain-id", str(ros_domain_id)],
        env=ros_env, capture_output=True, text=True, timeout=400, check=False)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in (out / "logs").glob("*"))
    exited_right_or_refused(proc.returncode, out, proc.stdout + proc.stderr + logs)
    for name in ("== table3", "== pick_place", "== payload"):
        assert name in proc.stdout
    # each experiment's one case is ok, or refused for a starved stream (then warned and
    # not checked further); at least one is ok
    pp = read_rows(out / "summary_pick_place.csv")
    assert [r["case_id"] for r in pp] == ["d0"]
    pl = read_rows(out / "summary_payload.csv")
    assert len(pl) == 1, pl
    t3 = read_rows(out / "summary.csv")
    assert len(t3) == 1, t3
    checked = {name: rows[0]["ok"] == "True" or _starved(rows[0])
               for name, rows in (("pick_place", pp), ("payload", pl), ("table3", t3))}
    assert any(checked.values()), (pp, pl, t3)
    if checked["pick_place"]:
        # the 50 g object hangs below where the unloaded robot would be: the payload is real
        assert float(pp[0]["measured_y"]) < 0.0
        assert float(pp[0]["error"]) < 0.005  # measured vs the model told the known object
    if checked["payload"]:
        row = {k: float(v) for k, v in pl[0].items() if k not in ("case_id", "ok", "message",
                                                                   "mass_ok", "height_ok")}
        assert abs(row["estimated_mass"] - row["true_mass"]) <= 0.003
        assert abs(row["predicted_tip_y"] - row["optimal_tip_y"]) <= 0.0005
    assert "Traceback" not in logs, logs

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert analyze([str(out / "bag"), "--json", "--plot", str(tmp_path / "plots")]) == 0
    report = json.loads(buf.getvalue())
    assert set(report) >= {"table3", "pick_place", "payload", "cases"}
    assert report["cases"] == report["table3"]["cases"]
    if checked["pick_place"]:
        step = report["pick_place"]["steps"][0]
        assert set(step) >= {"depth", "measured_tip", "predicted_tip", "error"}
        assert step["measured_tip"][1] == pytest.approx(float(pp[0]["measured_y"]), abs=1e-3)
    if checked["payload"]:
        case = report["payload"]["cases"][0]
        assert set(case) >= {"true_mass", "estimated_mass", "depth", "tip_y",
                             "predicted_tip_y", "optimal_depth", "optimal_tip_y"}
        assert case["estimated_mass"] == pytest.approx(row["estimated_mass"], abs=1e-3)
        assert case["depth"] == pytest.approx(row["depth"], abs=5e-4)
    for name in ("table3", "pick_place", "payload"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 1000


def test_bringup_refuses_a_domain_with_foreign_nodes(ros_context, ros_env, ros_domain_id,
                                                     tmp_path):
    """Another /tdct/model on the domain would answer this run's requests: refused, named."""
    from rclpy.node import Node

    from .ros_helpers import Spinner

    intruder = Node("model", namespace="/tdct", context=ros_context)
    exe = Path(sys.executable).parent / "tdct-bringup"
    try:
        with Spinner(ros_context, intruder):
            proc = subprocess.run(
                [str(exe), "--experiment", "none", "--duration", "1", "--out",
                 str(tmp_path / "run"), "--domain-id", str(ros_domain_id)],
                env=ros_env, capture_output=True, text=True, timeout=120, check=False)
    finally:
        intruder.destroy_node()
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "/tdct/model" in proc.stderr
    assert not (tmp_path / "run" / "bag").exists()  # nothing was started


@pytest.mark.parametrize("earlier", ["bag", "logs", "summary.csv"])
def test_bringup_refuses_an_out_directory_with_an_earlier_run(earlier, ros_env, ros_domain_id,
                                                              tmp_path):
    """Run again into the same --out: refused at once, exit 2, naming what is there; nothing
    started (no node log written) and the earlier run's files untouched."""
    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True) if earlier == "logs" else run.mkdir()
    kept = run / ("logs/model_node.log" if earlier == "logs" else
                  "bag/metadata.yaml" if earlier == "bag" else "summary.csv")
    kept.parent.mkdir(parents=True, exist_ok=True)
    kept.write_text("an earlier run\n")
    exe = Path(sys.executable).parent / "tdct-bringup"
    proc = subprocess.run(
        [str(exe), "--experiment", "none", "--duration", "1", "--out", str(run),
         "--domain-id", str(ros_domain_id)],
        env=ros_env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"{run} holds an earlier run ({earlier})" in proc.stderr, proc.stderr
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()) == [
        kept.relative_to(run).as_posix()]
    assert kept.read_text() == "an earlier run\n"


def _child_pid(parent: int, name: str) -> int | None:
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and any(Path(a.decode()).name == name for a in argv[:2] if a):
            return int(entry.name)
    return None


@pytest.mark.parametrize("victim", ["fbgs_node", "model_node", "tendon_driver_node",
                                    "insertion_driver_node", "force_sensor_node"])
def test_a_node_killed_mid_table3_keeps_the_finished_cases_and_is_named(
        ros_env, ros_context, tmp_path, victim):
    """kill -9 of a node during Table 3: every finished case is in summary.csv (written as
    each case ends) and in the printed table, the running case FAILED naming the node,
    bringup's exit non-zero naming it and its status on /diagnostics ERROR, the bag
    readable."""
    import os  # noqa: PLC0415
    import signal  # noqa: PLC0415
    import threading  # noqa: PLC0415

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: PLC0415
    from rclpy.node import Node  # noqa: PLC0415

    from .ros_helpers import Collector, Spinner  # noqa: PLC0415

    ros_domain_id = int(ros_env["ROS_DOMAIN_ID"])
    watcher = Node("_kill_watcher", context=ros_context)  # hidden: bringup ignores it
    diags = Collector()
    watcher.create_subscription(DiagnosticArray, "/diagnostics", diags, 100)
    spinner = Spinner(ros_context, watcher)

    exe = Path(sys.executable).parent / "tdct-bringup"
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [str(exe), "--max-cases", "8", "--out", str(out), "--domain-id", str(ros_domain_id)],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    summary = out / "summary.csv"
    tick = threading.Event()
    try:
        for _ in range(2400):  # until a case is on disk (a file has no event to wait on)
            if summary.exists() and len(summary.read_text().splitlines()) >= 2:
                break
            assert proc.poll() is None, proc.communicate()
            tick.wait(0.1)
        else:
            pytest.fail("no case within 240 s")
        pid = _child_pid(proc.pid, victim)
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        spinner.close()
        watcher.destroy_node()
    said = [st for m in diags.messages for st in m.status
            if st.name == f"tdct/bringup/{victim}"]
    assert any(st.level == DiagnosticStatus.OK and st.message == "running" for st in said)
    assert any(st.level == DiagnosticStatus.ERROR and st.message == "exited early (exit code -9)"
               for st in said), [st.message for st in said]
    assert proc.returncode != 0
    assert f"{victim} died (exit code -9)" in stderr, stderr
    rows = read_rows(summary)
    assert rows and f"{victim} died" in rows[-1]["message"], rows  # the running case
    # the cases that finished before the kill: each ok or (right or refused, warned) refused
    # for a starved FBGS stream on a starved machine
    done = rows[:-1]
    assert len(done) >= 1, rows
    for r in done:
        if r["ok"] != "True":
            _starved(r)
    for r in done:
        assert r["case_id"] in stdout
    assert BagReader(out / "bag").topics().get("/tdct/shape/measured", 0) > 0


def test_two_bringups_started_together_on_one_domain_never_share_devices(ros_env,
                                                                        ros_domain_id,
                                                                        tmp_path):
    """Two suites started at once on one domain (each sees it empty before it starts): at
    least one refuses, naming the nodes it found twice; each simulated world's topics are
    private to its run (sim_<run id>/...), so neither FBGS driver reads the other's rig."""
    import re  # noqa: PLC0415

    exe = Path(sys.executable).parent / "tdct-bringup"
    runs = [tmp_path / "a", tmp_path / "b"]
    procs = [subprocess.Popen([str(exe), "--experiment", "none", "--duration", "45", "--out",
                               str(out), "--domain-id", str(ros_domain_id)], env=ros_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for out in runs]
    results = [p.communicate(timeout=180) for p in procs]
    codes = [p.returncode for p in procs]
    refused = [i for i, (_, err) in enumerate(results) if "another suite runs on" in err]
    assert refused, results
    from tdct_ros.bringup import NODE_NAMES  # noqa: PLC0415

    for i in refused:
        assert codes[i] == 2
        named = re.search(r"two of each of ([^)]*)\)", results[i][1]).group(1).split(", ")
        assert named and set(named) <= set(NODE_NAMES), results[i][1]
    for out, (stdout, _) in zip(runs, results, strict=True):
        run_id = re.search(r"run ([0-9a-f]{8})", stdout).group(1)
        fbgs = (out / "logs" / "fbgs_node.log").read_text()
        sim = (out / "logs" / "sim_rig_node.log").read_text()
        served = re.findall(r"FBGS server on port (\d+)", sim)
        used = re.findall(r"FBGS server at [\d.]+:(\d+)", fbgs)
        assert set(used) <= set(served), (run_id, used, served)
