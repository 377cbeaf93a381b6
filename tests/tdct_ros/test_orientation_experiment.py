"""Experiment ``orientation``: its tdct-analyze section on windows whose truth is known, and
the experiment itself on the simulated rig (tdct-bringup)."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from tdct_model import TDCTModel, load_params
from tdct_ros.analyze_cli import CaseWindow
from tdct_ros.experiment_reports import orientation as section_mod

GRID = np.append(np.arange(0.0, 0.16, 0.002), 0.16)


def _window(case_id, start_s, truth, tau, depth, rng, n=20):
    fr = truth.solve(tau, depth)
    pts = np.column_stack([np.interp(GRID, fr.s, fr.positions[:, i]) for i in range(3)])
    w = CaseWindow(case_id, int(start_s * 1e9), np.asarray(tau, float), depth, np.zeros(3),
                   experiment="orientation")
    for k in range(n):
        t = int((start_s + 0.02 * k) * 1e9)
        w.shapes.append((t, GRID, pts + rng.normal(0, 2e-4, pts.shape)))
        w.tensions_measured.append((t, np.asarray(tau, float)))
        w.depths_measured.append((t, depth))
    return w, fr.tip_angle


def test_section_reports_the_true_open_and_closed_loop_errors():
    params = load_params()
    model = TDCTModel(params)
    truth = TDCTModel(params.with_overrides(["body_youngs_modulus=892500.0",
                                             "tendon_offset=0.0067"]))
    rng = np.random.default_rng(5)
    windows, open_true = [], []
    for i, (t, d) in enumerate([(4.0, 0.0), (7.0, 0.05)]):
        want = model.solve([t, 0, 0, 0], d).tip_angle
        deg = math.degrees(want)
        w, a_open = _window(f"t{i:02d}_open@{deg:.3f}", 10.0 * i, truth, [t, 0, 0, 0], d, rng)
        open_true.append(abs(math.degrees(a_open) - deg))
        # the tension at which the *truth* reaches the wanted angle: a perfect closed loop
        t_ok = brentq(lambda x, d=d, want=want: truth.solve([x, 0, 0, 0], d).tip_angle - want,
                      0.5 * t, 1.5 * t)
        closed = CaseWindow(f"t{i:02d}_closed@{deg:.3f}", int((10.0 * i + 1) * 1e9),
                            np.array([t, 0, 0, 0.0]), d, np.zeros(3), experiment="orientation")
        hold, _ = _window(f"t{i:02d}_hold@{deg:.3f}", 10.0 * i + 2.5, truth,
                          [t_ok, 0, 0, 0], d, rng)
        windows += [w, closed, hold]
    sec = section_mod.section(windows, samples=20)
    o, c = sec["open_loop"], sec["closed_loop"]
    assert len(o["targets"]) == len(c["targets"]) == 2
    for row, err in zip(o["targets"], open_true, strict=True):
        # (the estimate fits the residual to the model: a 4 deg model error leaves ~0.2 deg)
        assert row["error_deg"] == pytest.approx(err, abs=0.3)
    assert min(open_true) > 0.8  # the model is really off here
    assert c["mean_deg"] < 0.15
    assert c["settle_time_s"] == pytest.approx(1.5)
    assert o["mean_deg"] == pytest.approx(np.mean([r["error_deg"] for r in o["targets"]]))


def test_orientation_experiment_on_the_simulated_rig(ros_env, ros_domain_id, tmp_path):
    pytest.importorskip("rclpy")
    from .test_bringup import exited_right_or_refused, read_rows  # noqa: PLC0415 (rclpy)

    exe = Path(sys.executable).parent / "tdct-bringup"
    out = tmp_path / "run"
    proc = subprocess.run(
        [str(exe), "--experiment", "orientation", "--max-cases", "2", "--out", str(out),
         "--domain-id", str(ros_domain_id)],
        env=ros_env, capture_output=True, text=True, timeout=300, check=False)
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in (out / "logs").glob("*"))
    # right or refused: on a starved machine a case may be refused for a starved FBGS stream
    # (warned); every other outcome fails. Both refused (the host at a quarter of its speed
    # beside a second suite: the recorder's own bag held 6-25 frames/s) leaves nothing to
    # check but the refusals: a skip that says so, not a pass
    exited_right_or_refused(proc.returncode, out, proc.stdout + proc.stderr + logs)
    rows = read_rows(out / "summary_orientation.csv")
    assert [r["case_id"] for r in rows] == ["t00", "t01"]
    ok = {r["case_id"]: r for r in rows if r["ok"] == "True"}
    if not ok:
        pytest.skip("every case refused for a starved FBGS stream: "
                    + "; ".join(r["message"] for r in rows))
    for r in ok.values():
        assert float(r["closed_error_deg"]) < 0.3
        assert float(r["settle_time"]) > 0
    # t01 (5 N on the straight robot, ~29 deg) is where the model's own error shows
    if "t01" in ok:
        assert float(ok["t01"]["open_error_deg"]) > 3 * float(ok["t01"]["closed_error_deg"])
    buf = io.StringIO()
    from tdct_ros.analyze_cli import main as analyze  # noqa: PLC0415

    with redirect_stdout(buf):
        assert analyze([str(out / "bag"), "--json", "--plot", str(tmp_path / "plots")]) == 0
    sec = json.loads(buf.getvalue())["orientation"]
    targets = {r["target"]: r for r in sec["closed_loop"]["targets"]}
    assert set(ok) <= set(targets) <= {"t00", "t01"}, targets
    for case_id in ok:  # the bag's closed-loop error of each case the runner measured
        assert targets[case_id]["error_deg"] < 0.3, targets[case_id]
    assert (tmp_path / "plots" / "orientation.png").stat().st_size > 0
