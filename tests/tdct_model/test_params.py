"""The parameter object: YAML loading, overrides, validation messages."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import tdct_model
from tdct_model import DEFAULT_PARAMS_FILE, RobotParams, load_params


def test_paper_yaml_holds_table2(params):
    assert params.length == 0.160
    assert params.body_diameter == 0.020
    assert params.body_youngs_modulus == 0.85e6
    assert params.body_poisson_ratio == 0.5
    assert params.backbone_outer_diameter == pytest.approx(1.397e-3)
    assert params.backbone_inner_diameter == pytest.approx(1.118e-3)
    assert params.backbone_youngs_modulus == 83e9
    assert params.backbone_poisson_ratio == 0.33
    assert params.channel_diameter == 0.0015
    assert params.tendon_angles == pytest.approx((math.pi / 2, math.pi, 1.5 * math.pi, 0.0))
    assert params.gravity == (0.0, -9.81, 0.0)
    assert "ASSUMPTION" in DEFAULT_PARAMS_FILE.read_text()


def test_tendon_one_is_at_plus_y(params):
    r = params.tendon_positions
    assert r[0] == pytest.approx([0, params.tendon_offset, 0], abs=1e-15)


def test_overrides_use_yaml_names(params):
    p = params.with_overrides(["body_youngs_modulus=1e6", "gravity=0,0,0", "steps=80"])
    assert p.body_youngs_modulus == 1e6 and p.gravity == (0, 0, 0) and p.steps == 80


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("length=-1", "length must be > 0"),
        ("length=nan", "length must be finite"),
        ("body_poisson_ratio=0.7", r"body_poisson_ratio must be in \(-1, 0.5\]"),
        ("gravity=0,1", "gravity must have 3 entries"),
        ("steps=2", r"steps must be an integer in \[4, 100000\]"),
        ("steps=abc", "steps must be an integer"),
        ("tendon_offset=0.02", "tendon_offset .* must lie inside the body"),
        ("backbone_inner_diameter=0.002", "backbone_inner_diameter .* must be smaller"),
        ("colour=red", "unknown parameter 'colour'"),
        ("nonsense", "--set expects KEY=VALUE"),
    ],
)
def test_bad_values_name_the_field(params, override, match):
    with pytest.raises(ValueError, match=match):
        params.with_overrides([override])


def test_yaml_errors_are_value_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot:\n  length: 0.1\n  wheels: 4\n")
    with pytest.raises(ValueError, match="unknown parameter.*wheels"):
        load_params(bad)
    bad.write_text("robot: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_params(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_params(tmp_path / "missing.yaml")


def test_defaults_equal_the_paper_file(params):
    assert RobotParams() == params


def test_packaged_parameters_are_the_user_copy():
    """The package data (found from any install) and config/tdct_paper.yaml, the file a user
    copies and edits, are the same bytes; the default lives in the package, not the tree."""
    user_copy = Path(__file__).resolve().parents[2] / "config" / "tdct_paper.yaml"
    assert DEFAULT_PARAMS_FILE.read_bytes() == user_copy.read_bytes()
    assert DEFAULT_PARAMS_FILE.parent.parent == Path(tdct_model.__file__).resolve().parent
    assert load_params("") == load_params(user_copy) == load_params()


def test_transition_model_is_validated_and_paper_by_default(params):
    assert params.transition_model == "paper"
    assert params.with_overrides(["transition_model=tendon_kink"]).transition_model == \
        "tendon_kink"
    with pytest.raises(ValueError, match="transition_model must be one of paper, tendon_kink"):
        params.with_overrides(["transition_model=kinky"])
