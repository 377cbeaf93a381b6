"""The tdct-model CLI contract (issue 2): JSON keys and units, CSV rows, exit codes, plots."""

from __future__ import annotations

import csv
import functools
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tdct_model import TDCTModel, compliance, load_params
from tdct_model.cli import main, parse_numbers
from tdct_model.forward_model import TDCTModel as _SolverModel
from tdct_model.paper_analyses import load_capacity, optimal_depth


@pytest.fixture(scope="module")
def robot() -> TDCTModel:
    return TDCTModel(load_params())


def run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def run_json(capsys, *argv: str):
    rc, out, err = run(capsys, *argv)
    assert rc == 0, err
    return json.loads(out)


# --------------------------------------------------------------------------- solve
def test_solve_json_contract(capsys, robot):
    d = run_json(capsys, "solve", "--tensions", "5,0,0,0", "--depth", "0.08",
                 "--tip-force", "0,-0.2,0", "--json")
    for key in ("converged", "message", "residual", "iterations", "tip_position",
                "tip_rotation", "s", "positions"):
        assert key in d
    assert d["converged"] is True and d["residual"] < 1e-8
    ref = robot.solve([5, 0, 0, 0], 0.08, tip_force=[0, -0.2, 0])
    np.testing.assert_allclose(d["tip_position"], ref.tip_position, atol=1e-12)  # metres
    R = np.array(d["tip_rotation"])
    assert R.shape == (3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    s, P = np.array(d["s"]), np.array(d["positions"])
    assert P.shape == (len(s), 3)
    assert s[0] == 0.0 and s[-1] == pytest.approx(robot.length)  # arc length in m
    np.testing.assert_allclose(P[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(P[-1], d["tip_position"])
    # a 160 mm robot: metres, not millimetres
    assert 0.1 < d["tip_position"][2] < robot.length


def test_solve_single_tendon_selection_and_negative_values(capsys, robot):
    d = run_json(capsys, "solve", "--tension", "4", "--tendon", "2", "--depth", "0",
                 "--tip-force", "-0.1,0,0", "--tip-moment", "-0.001,0,0", "--json")
    assert d["tensions"] == [0.0, 4.0, 0.0, 0.0]
    ref = robot.solve([0, 4, 0, 0], 0.0, tip_force=[-0.1, 0, 0], tip_moment=[-0.001, 0, 0])
    np.testing.assert_allclose(d["tip_position"], ref.tip_position, atol=1e-12)


def test_solve_tip_mass_and_set_override(capsys):
    d = run_json(capsys, "solve", "--tensions", "0,0,0,0", "--depth", "0.1",
                 "--tip-mass", "0.05", "--set", "gravity=0,0,0", "--set", "steps=60", "--json")
    assert d["tip_force"] == pytest.approx([0.0, -0.4905, 0.0])
    assert len(d["s"]) == 61
    ref = TDCTModel(load_params(overrides=["gravity=0,0,0", "steps=60"])).solve(
        [0, 0, 0, 0], 0.1, tip_force=[0, -0.4905, 0])
    np.testing.assert_allclose(d["tip_position"], ref.tip_position, atol=1e-12)


def test_solve_human_output(capsys):
    rc, out, _ = run(capsys, "solve", "--tensions", "5,0,0,0", "--depth", "0.08")
    assert rc == 0 and "converged" in out and "mm" in out


def test_params_file(capsys, tmp_path, robot):
    src = Path(__file__).resolve().parents[2] / "config" / "tdct_paper.yaml"
    text = src.read_text().replace("length: 0.160", "length: 0.120")
    f = tmp_path / "short.yaml"
    f.write_text(text)
    d = run_json(capsys, "solve", "--tensions", "0,0,0,0", "--depth", "0.1", "--params", str(f),
                 "--json")
    assert d["s"][-1] == pytest.approx(0.120)
    rc, _, err = run(capsys, "solve", "--tensions", "0,0,0,0", "--depth", "0.13",
                     "--params", str(f))
    assert rc == 2 and "depth" in err


def _never_converging(monkeypatch):
    orig = _SolverModel.solve
    monkeypatch.setattr(_SolverModel, "solve", functools.partialmethod(orig, max_iter=0))


def test_solve_not_converged_prints_json_and_exits_1(capsys, monkeypatch):
    _never_converging(monkeypatch)
    rc, out, _ = run(capsys, "solve", "--tensions", "5,0,0,0", "--depth", "0.08", "--json")
    assert rc == 1
    d = json.loads(out)  # strict JSON (no Infinity/NaN)
    assert d["converged"] is False and d["message"]
    rc, out, _ = run(capsys, "compliance", "--tensions", "5,0,0,0", "--depth", "0.08", "--json")
    assert rc == 1 and json.loads(out)["converged"] is False
    rc, out, _ = run(capsys, "sweep", "--tensions", "1", "--depths", "0", "--csv", "--quiet")
    assert rc == 1 and out.splitlines()[1].split(",")[10] == "0"


def test_solve_reports_stability_and_refuses_an_unstable_shape(capsys):
    """Issue 12's done-when: gravity off, a 1 N axial push is past the buckling load (about
    0.64 N): converged, "stable": false, exit 1 with why on stderr (the JSON still printed);
    --allow-unstable accepts it; 0.5 N is stable. 200 g at 10 N gives the hanging shape."""
    args = ("solve", "--tensions", "0,0,0,0", "--depth", "0", "--set", "gravity=0,0,0",
            "--json")
    rc, out, err = run(capsys, *args, "--tip-force", "0,0,-1")
    d = json.loads(out)
    assert rc == 1 and d["converged"] is True and d["stable"] is False
    assert "unstable" in err and "--allow-unstable" in err and err.count("\n") == 1
    rc, out, _ = run(capsys, *args, "--tip-force", "0,0,-1", "--allow-unstable")
    assert rc == 0 and json.loads(out)["stable"] is False
    d = run_json(capsys, *args, "--tip-force", "0,0,-0.5")
    assert d["stable"] is True and d["conjugate_point"] is None
    d = run_json(capsys, "solve", "--tensions", "10,0,0,0", "--depth", "0",
                 "--tip-force", "0,-1.962,0", "--json")
    assert d["stable"] is True and d["tip_position"][1] < 0
    rc, out, _ = run(capsys, "compliance", "--tensions", "0,0,0,0", "--depth", "0",
                     "--set", "gravity=0,0,0", "--tip-force", "0,0,-1", "--json")
    assert rc == 1 and json.loads(out)["stable"] is False


def test_failed_solve_prints_no_pose(capsys):
    """A solve with no equilibrium found says so and prints no (zero) pose."""
    rc, out, _ = run(capsys, "solve", "--tensions", "10,0,0,0", "--depth", "0",
                     "--tip-force", "0,0,30")
    assert rc == 1 and "converged   False" in out
    assert "tip         none" in out and "x 0.000" not in out
    rc, out, _ = run(capsys, "solve", "--tensions", "10,0,0,0", "--depth", "0",
                     "--tip-force", "0,0,30", "--json")
    d = json.loads(out)
    assert rc == 1 and d["converged"] is False
    assert d["tip_position"] is None and d["positions"] is None and d["tip_angle"] is None


def test_huge_load_gives_an_honest_failure_without_numpy_warnings(capsys):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a leaked RuntimeWarning fails the test
        rc, out, err = run(capsys, "solve", "--tensions", "0,0,0,0", "--depth", "0",
                           "--tip-force", "1e30,0,0", "--json")
    assert rc == 1 and json.loads(out)["converged"] is False
    assert "Warning" not in err


def test_plot_to_an_unwritable_path_is_a_clear_error(capsys, tmp_path):
    """--plot onto a path that cannot be written (here: a directory named like a picture):
    one line naming the path, exit 2 (bad input), not a traceback and not exit 1."""
    target = tmp_path / "shape.png"
    target.mkdir()
    rc, _, err = run(capsys, "solve", "--tensions", "5,0,0,0", "--depth", "0.08",
                     "--plot", str(target))
    assert rc == 2
    assert err.count("\n") == 1 and "--plot" in err and str(target) in err
    assert "Traceback" not in err


# --------------------------------------------------------------------------- compliance
@pytest.mark.parametrize("method", ["exact", "fd"])
def test_compliance_json_contract(capsys, robot, method):
    d = run_json(capsys, "compliance", "--tensions", "0,0,0,0", "--depth", "0.05",
                 "--method", method, "--json")
    M, ev, ax = np.array(d["matrix"]), np.array(d["eigenvalues"]), np.array(d["axes"])
    assert M.shape == (3, 3) and ev.shape == (3,) and ax.shape == (3, 3)
    assert np.all(np.diff(ev) >= 0)
    np.testing.assert_allclose(np.linalg.norm(ax, axis=1), 1.0, atol=1e-12)
    ref = compliance(robot, [0, 0, 0, 0], 0.05)
    np.testing.assert_allclose(M, ref.matrix, rtol=1e-4, atol=1e-9)  # m/N
    np.testing.assert_allclose(ev, ref.eigenvalues, rtol=1e-4)
    assert 0.05 < ev[-1] < 0.5  # ~0.1-0.2 m/N: metres per newton, not mm/N
    for k in range(3):  # axes are the CE principal directions: |CM^T a_k| = lambda_k
        assert np.linalg.norm(M.T @ ax[k]) == pytest.approx(ev[k], rel=1e-6, abs=1e-12)


# --------------------------------------------------------------------------- sweep / table3
def test_parse_numbers_ranges_include_stop():
    assert parse_numbers("0:10:1", "x") == [float(i) for i in range(11)]
    depths = parse_numbers("0:0.15:0.01", "x")
    assert len(depths) == 16 and depths[-1] == 0.15
    assert parse_numbers("0:0.16:0.04", "x")[-1] == 0.16
    assert parse_numbers("1,2.5,3", "x") == [1.0, 2.5, 3.0]
    assert parse_numbers("0:1:0.5,3", "x") == [0.0, 0.5, 1.0, 3.0]
    assert parse_numbers("0:1:0.3", "x") == [0.0, 0.3, 0.6, 0.9]


def test_sweep_csv(capsys, robot):
    rc, out, err = run(capsys, "sweep", "--tensions", "0:10:5", "--depths", "0:0.15:0.05",
                       "--tip-masses", "0,0.02", "--csv", "--quiet")
    assert rc == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    header = out.splitlines()[0].split(",")
    assert header[:6] == ["tension_1", "tension_2", "tension_3", "tension_4", "depth",
                          "tip_mass"]
    for col in ("tip_x", "tip_y", "tip_z", "converged", "residual"):
        assert col in header
    assert len(rows) == 3 * 4 * 2
    assert sorted({float(r["depth"]) for r in rows}) == [0.0, 0.05, 0.1, 0.15]
    assert sorted({float(r["tension_1"]) for r in rows}) == [0.0, 5.0, 10.0]
    assert all(r["converged"] == "1" and float(r["residual"]) < 1e-8 for r in rows)
    r = next(r for r in rows if r["tension_1"] == "10" and r["depth"] == "0.15"
             and r["tip_mass"] == "0.02")
    ref = robot.solve([10, 0, 0, 0], 0.15, tip_force=[0, -0.02 * 9.81, 0])
    np.testing.assert_allclose([float(r["tip_x"]), float(r["tip_y"]), float(r["tip_z"])],
                               ref.tip_position, atol=1e-9)


def test_sweep_json_and_tendon(capsys):
    d = run_json(capsys, "sweep", "--tensions", "3", "--depths", "0,0.16", "--tendon", "3",
                 "--json", "--quiet")
    assert len(d) == 2 and all(r["tensions"] == [0.0, 0.0, 3.0, 0.0] for r in d)
    assert all(r["tip_y"] < 0 for r in d)  # tendon 3 at -y bends down


def test_table3(capsys):
    rc, out, err = run(capsys, "table3", "--quiet")
    assert rc == 0, err
    assert "60/60 converged" in out
    rc, out, _ = run(capsys, "table3", "--csv", "--quiet")
    assert rc == 0 and len(out.strip().splitlines()) == 61
    d = run_json(capsys, "table3", "--json", "--quiet")
    assert len(d) == 60 and all(r["converged"] for r in d)


# --------------------------------------------------------------------------- capacity / optimum
def test_capacity_json_contract(capsys, robot):
    d = run_json(capsys, "capacity", "--tension", "6,10", "--depth", "0,0.08", "--json")
    assert isinstance(d, list) and len(d) == 4
    assert [(x["tension"], x["depth"]) for x in d] == [(6, 0), (6, 0.08), (10, 0), (10, 0.08)]
    for x in d:
        ref = load_capacity(robot, x["tension"], x["depth"])
        assert x["mass"] == pytest.approx(ref.mass, rel=1e-9)  # kg
        assert 0.005 < x["mass"] < 0.2
    d = run_json(capsys, "capacity", "--tension", "10", "--depth", "0.08", "--target-y",
                 "0.02", "--tendon", "1", "--json")
    assert d[0]["y_tip"] == pytest.approx(0.02, abs=1e-6)
    d = run_json(capsys, "capacity", "--tension", "1", "--depth", "0", "--json")
    assert d[0]["mass"] == 0.0 and d[0]["reached"] is False and d[0]["message"]


def test_optimal_depth_json_contract(capsys, robot):
    d = run_json(capsys, "optimal-depth", "--tension", "10", "--tip-mass", "0.05", "--json")
    assert isinstance(d, dict)
    ref = optimal_depth(robot, 10.0, 0.05)
    assert d["depth"] == pytest.approx(ref.depth, abs=1e-9)  # m
    assert d["delta_y_max"] == pytest.approx(ref.delta_y_max, abs=1e-12)  # m
    assert 0 < d["depth"] < robot.length
    many = run_json(capsys, "optimal-depth", "--tension", "5", "--tip-mass", "0.02,0.05",
                    "--json")
    assert [x["tip_mass"] for x in many] == [0.02, 0.05]


# --------------------------------------------------------------------------- bad input
BASE = ["solve", "--tensions", "1,0,0,0", "--depth", "0.05"]


@pytest.mark.parametrize("argv", [
    ["solve", "--tensions", "1,x,0,0", "--depth", "0"],  # bad number
    ["solve", "--tensions", "nan,0,0,0", "--depth", "0"],  # NaN
    ["solve", "--tensions", "1,0,0,0", "--depth", "inf"],  # inf
    ["solve", "--tensions", "1,0,0", "--depth", "0"],  # wrong tendon count
    ["solve", "--tensions", "1,0,0,0,0", "--depth", "0"],
    ["solve", "--tensions", "-1,0,0,0", "--depth", "0"],  # negative tension
    ["solve", "--tension", "-1", "--depth", "0"],
    ["solve", "--tensions", "1,0,0,0", "--depth", "0.2"],  # depth > L
    ["solve", "--tensions", "1,0,0,0", "--depth", "-0.01"],  # depth < 0
    ["solve", "--tensions", "1,0,0,0", "--depth", "abc"],
    ["solve", "--tensions", "1,0,0,0", "--depth", "0", "--tip-force", "1,2"],
    ["solve", "--tensions", "1,0,0,0", "--depth", "0", "--tip-moment", "0,nan,0"],
    ["solve", "--tension", "1", "--tendon", "5", "--depth", "0"],  # tendon index
    ["solve", "--tension", "1", "--tendon", "x", "--depth", "0"],
    ["solve", "--tension", "1", "--tensions", "1,0,0,0", "--depth", "0"],
    [*BASE, "--set", "no_such_key=1"],  # unknown --set key
    [*BASE, "--set", "length"],  # malformed --set
    [*BASE, "--set", "length=-1"],  # bad --set value
    [*BASE, "--set", "steps=many"],
    [*BASE, "--set", "gravity=0,0"],
    [*BASE, "--params", "/nonexistent/robot.yaml"],  # unreadable params file
    [*BASE, "--plot", "/nonexistent-dir/x.png"],
    [*BASE, "--plot", "shape.txt"],
    ["solve", "--tensions", "1,0,0,0"],  # missing --depth
    ["sweep", "--tensions", "0:10:0", "--depths", "0"],  # bad range
    ["sweep", "--tensions", "10:0:1", "--depths", "0"],
    ["sweep", "--tensions", "0:10", "--depths", "0"],
    ["sweep", "--tensions", "0:10:1", "--depths", "0:0.2:0.05"],  # depth outside
    ["sweep", "--tensions", "1", "--depths", "0", "--tip-masses", "-0.1"],
    ["sweep", "--tensions", "-1", "--depths", "0"],
    ["sweep", "--tensions", "1", "--depths", "0", "--tendon", "0"],
    ["capacity", "--tension", "5", "--depth", "0.5"],
    ["capacity", "--tension", "5", "--depth", "0", "--target-y", "nan"],
    ["optimal-depth", "--tension", "x", "--tip-mass", "0.05"],
    ["optimal-depth", "--tension", "5", "--tip-mass", "-0.05"],
    ["optimal-depth", "--tension", "5", "--tip-mass", "0.05", "--tendon", "9"],
    ["table3", "--set", "bogus=1"],
    ["no-such-command"],
    [],
])
def test_bad_input_exit_2_one_line(capsys, argv):
    rc, out, err = run(capsys, *argv)
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "error" in lines[0]


def test_bad_params_file_contents(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: [1, 2\n")
    rc, _, err = run(capsys, *BASE, "--params", str(bad))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "YAML" in err
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("robot:\n  length: 0.1\n  colour: red\n")
    rc, _, err = run(capsys, *BASE, "--params", str(unknown))
    assert rc == 2 and "colour" in err and len(err.strip().splitlines()) == 1


def test_error_messages_name_the_problem(capsys):
    _, _, err = run(capsys, "solve", "--tensions", "1,0,0", "--depth", "0")
    assert "--tensions" in err and "4" in err
    _, _, err = run(capsys, "solve", "--tensions", "1,0,0,0", "--depth", "0.2")
    assert "depth" in err and "0.2" in err
    _, _, err = run(capsys, *BASE, "--set", "no_such_key=1")
    assert "no_such_key" in err


def test_help_exits_0(capsys):
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "solve" in out
    rc, out, _ = run(capsys, "sweep", "--help")
    assert rc == 0 and "start:stop:step" in out


# --------------------------------------------------------------------------- plots
def _is_png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv", [
    ["solve", "--tensions", "5,0,3,0", "--depth", "0.06", "--tip-force", "0.1,-0.2,0"],
    ["compliance", "--tension", "4", "--depth", "0.05"],
    ["sweep", "--tensions", "0:10:5", "--depths", "0:0.15:0.05", "--tip-masses", "0,0.05",
     "--quiet", "--csv"],
    ["capacity", "--tension", "6,10", "--depth", "0:0.16:0.04"],
    ["optimal-depth", "--tension", "10", "--tip-mass", "0.02,0.05"],
])
def test_plots_are_png(capsys, tmp_path, argv):
    png = tmp_path / f"{argv[0]}.png"
    rc, _, err = run(capsys, *argv, "--plot", str(png))
    assert rc == 0, err
    assert _is_png(png)
    assert png.stat().st_size > 10_000


# --------------------------------------------------------------------------- real process
def _console_script() -> str | None:
    cand = Path(sys.executable).parent / "tdct-model"
    return str(cand) if cand.exists() else shutil.which("tdct-model")


def test_console_script_subprocess(tmp_path):
    exe = _console_script()
    if exe is None:
        pytest.skip("tdct-model console script not installed next to this interpreter")
    ok = subprocess.run([exe, "solve", "--tensions", "5,0,0,0", "--depth", "0.08", "--json"],
                        capture_output=True, text=True, timeout=120, check=False)
    assert ok.returncode == 0, ok.stderr
    d = json.loads(ok.stdout)
    assert d["converged"] and len(d["tip_position"]) == 3
    bad = subprocess.run([exe, "solve", "--tensions", "5,0,0", "--depth", "0.08"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert bad.returncode == 2 and bad.stdout == ""
    assert len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr
