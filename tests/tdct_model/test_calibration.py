"""Calibration: parameter recovery from synthetic shapes (forward model + 0.2 mm noise),
standard errors, case files and the CLI functions."""

from __future__ import annotations

import argparse
import io
import json

import numpy as np
import pytest

from tdct_model import TDCTModel
from tdct_model.calibration import (
    calibrate,
    case_errors,
    load_cases,
    model_shape_at,
    save_cases,
    synthetic_cases,
)
from tdct_model.cli.calibrate import add_calibrate_parser

# the paper's Table 3 grid (single tendon, four depths) and a few 50 g tip loads
INPUTS = [([t, 0.0, 0.0, 0.0], d) for t in (0.0, 3.0, 6.0, 8.0, 10.0)
          for d in (0.0, 0.04, 0.08, 0.12)]
LOADED = [([t, 0.0, 0.0, 0.0], d, [0.0, -0.4905, 0.0]) for t in (0.0, 6.0) for d in (0.0, 0.08)]


@pytest.fixture(scope="module")
def e1_cases(params):
    true = params.replace(body_youngs_modulus=0.85e6 * 1.08)
    return true, synthetic_cases(TDCTModel(true), INPUTS, noise=0.2e-3, seed=1)


def test_hermite_resampling_is_accurate(params):
    coarse = TDCTModel(params)
    fine = TDCTModel(params.replace(steps=800))
    s = np.linspace(0.0, params.length, 73)
    rc = coarse.solve([8.0, 0.0, 0.0, 2.0], 0.07)
    rf = fine.solve([8.0, 0.0, 0.0, 2.0], 0.07)
    assert np.abs(model_shape_at(rc, rc.s) - rc.positions).max() < 1e-15
    assert np.abs(model_shape_at(rc, s) - model_shape_at(rf, s)).max() < 2e-6


def test_recovers_e1_within_half_percent(params, e1_cases):
    true, cases = e1_cases
    res = calibrate(params, cases)  # default fit: body_youngs_modulus, starts from 0.85 MPa
    assert res.converged, res.message
    e_true = true.body_youngs_modulus
    e_fit = res.fitted["body_youngs_modulus"]
    assert abs(e_fit / e_true - 1) < 0.005
    se = res.standard_errors["body_youngs_modulus"]
    assert 0 < se < 0.005 * e_true
    assert abs(e_fit - e_true) < 5 * se
    assert res.sigma == pytest.approx(0.2e-3, rel=0.1)  # noise level per coordinate
    assert res.rmse_after < res.rmse_before
    for c in res.cases:
        assert c["rmse_after"] < 0.5e-3 and c["tip_error_after"] < 1.5e-3
    assert len(res.cases) == len(INPUTS)


def test_recovers_offset_and_density_together(params):
    true = params.replace(tendon_offset=0.0075, body_linear_density=0.37)
    cases = synthetic_cases(TDCTModel(true), INPUTS + LOADED, noise=0.2e-3, seed=2)
    res = calibrate(params, cases, fit=["tendon_offset", "body_linear_density"])
    assert res.converged, res.message
    for name in ("tendon_offset", "body_linear_density"):
        fit, tv = res.fitted[name], getattr(true, name)
        assert abs(fit / tv - 1) < 0.005, (name, fit, tv)
        assert abs(fit - tv) < 5 * res.standard_errors[name]
    assert res.correlation.shape == (2, 2)
    assert res.correlation[0, 0] == pytest.approx(1.0)


def test_backbone_modulus_fit_with_insertion(params):
    true = params.replace(backbone_youngs_modulus=75e9)
    inputs = [([t, 0.0, 0.0, 0.0], d) for t in (3.0, 8.0) for d in (0.06, 0.12, 0.16)]
    cases = synthetic_cases(TDCTModel(true), inputs, noise=0.2e-3, seed=3)
    res = calibrate(params, cases, fit="backbone_youngs_modulus")
    assert res.converged
    assert abs(res.fitted["backbone_youngs_modulus"] / 75e9 - 1) < 0.03


def test_bad_fit_names(params, e1_cases):
    _, cases = e1_cases
    with pytest.raises(ValueError, match="cannot fit 'steps'"):
        calibrate(params, cases, fit=["steps"])
    with pytest.raises(ValueError, match="twice"):
        calibrate(params, cases, fit="tendon_offset,tendon_offset")


@pytest.mark.parametrize("suffix", [".json", ".csv"])
def test_case_files_round_trip(tmp_path, e1_cases, suffix, model):
    _, cases = e1_cases
    path = tmp_path / f"cases{suffix}"
    save_cases(path, cases[:3])
    back = load_cases(path)
    assert [c.name for c in back] == [c.name for c in cases[:3]]
    for a, b in zip(back, cases[:3], strict=True):
        assert np.array_equal(a.s, b.s) and np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.tensions, b.tensions) and a.depth == b.depth
    rmse, tip, fr = case_errors(model, back[0])
    assert fr.converged and rmse > 0 and tip > 0


def test_case_file_errors(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("case,tension_1,depth,s,x,y\n")
    with pytest.raises(ValueError, match="lacks z"):
        load_cases(p)
    p.write_text("case,tension_1,tension_2,tension_3,tension_4,depth,s,x,y,z\n"
                 "a,1,0,0,0,0.0,0.0,0,0,0\na,2,0,0,0,0.0,0.01,0,0,0.01\n")
    with pytest.raises(ValueError, match=r"c.csv:3: inputs of case 'a' differ"):
        load_cases(p)
    p.write_text("case,tension_1,tension_2,tension_3,tension_4,depth,s,x,y,z\n"
                 "a,1,0,0,0,0.0,0.0,0,zero,0\n")
    with pytest.raises(ValueError, match=r"c.csv:2: y must be a number, got 'zero'"):
        load_cases(p)
    j = tmp_path / "c.json"
    j.write_text('{"cases": [{"tensions": [1,0,0,0], "depth": 0, "s": [0, 0.1]}]}')
    with pytest.raises(ValueError, match="missing 'positions'"):
        load_cases(j)
    with pytest.raises(ValueError, match=r"\.csv or \.json"):
        load_cases(tmp_path / "c.txt")


def _cli(argv):
    ap = argparse.ArgumentParser(prog="tdct-model")
    sub = ap.add_subparsers(dest="command")
    add_calibrate_parser(sub)
    args = ap.parse_args(argv)
    out = io.StringIO()
    return args.func(args, out), out.getvalue()


def test_cli_calibrate_json(tmp_path, e1_cases):
    _, cases = e1_cases
    path = tmp_path / "cases.json"
    save_cases(path, cases[::2])
    yml = tmp_path / "fitted.yaml"
    code, text = _cli(["calibrate", str(path), "--fit", "body_youngs_modulus", "--json",
                       "--write-params", str(yml)])
    assert code == 0
    out = json.loads(text)
    for key in ("fitted", "standard_errors", "rmse_before", "rmse_after", "cases"):
        assert key in out
    assert abs(out["fitted"]["body_youngs_modulus"] / (0.85e6 * 1.08) - 1) < 0.01
    assert out["rmse_after"] < out["rmse_before"]
    from tdct_model import load_params

    assert load_params(yml).body_youngs_modulus == pytest.approx(
        out["fitted"]["body_youngs_modulus"])


@pytest.mark.parametrize("argv, what", [
    (["calibrate"], "cases file"),
    (["calibrate", "/nonexistent/cases.json"], "cannot read"),
    (["calibrate", "x.json", "--fit", "nope"], "cannot fit 'nope'"),
])
def test_cli_calibrate_bad_input(capsys, argv, what):
    code, text = _cli(argv)
    err = capsys.readouterr().err
    assert code == 2 and text == ""
    assert err.count("\n") == 1 and what in err


def test_one_point_at_the_base_is_not_identifiable(params):
    """The base (s = 0) is clamped: its position does not depend on any parameter. A fit
    from it alone is 'not identifiable', not 'converged' with an infinite error bar."""
    from tdct_model.calibration_cases import make_case

    case = make_case("base only", {"name": "a", "tensions": [5, 0, 0, 0], "depth": 0.05,
                                   "s": [0.0], "positions": [[0.0, 0.0, 0.0]]}, 4)
    res = calibrate(params, [case], "body_youngs_modulus")
    assert not res.converged
    assert "not identifiable" in res.message and "body_youngs_modulus" in res.message


def test_csv_with_a_utf8_bom_is_read(tmp_path, e1_cases):
    """A spreadsheet's CSV starts with a UTF-8 BOM; its first column is still 'case'."""
    _, cases = e1_cases
    plain = tmp_path / "plain.csv"
    save_cases(plain, cases[:2])
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = load_cases(plain), load_cases(bom)
    assert [c.name for c in a] == [c.name for c in b]
    np.testing.assert_array_equal(a[0].positions, b[0].positions)
    code, text = _cli(["calibrate", str(bom), "--fit", "body_youngs_modulus", "--json"])
    assert code == 0 and json.loads(text)["converged"] is True
