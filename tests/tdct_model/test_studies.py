"""Design studies (issue 23): --vary over robot parameters, serially and on Dask."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from tdct_model import TDCTModel, load_params, paper_analyses
from tdct_model.cli import main
from tdct_model.studies import (
    count_designs,
    designs,
    local_cluster,
    parse_vary,
    resolve_scheduler,
    run_study,
)

SPEC = {"tensions": [0.0, 6.0, 10.0], "depths": [0.0, 0.08], "tip_masses": [0.0, 0.02],
        "tendon": 1}
VARY = ["body_youngs_modulus=0.8e6:0.9e6:2", "backbone_outer_diameter=1.3e-3:1.6e-3:3"]


def _key(row: dict) -> tuple:
    return (row["design"], row["tip_mass"], row["tension_1"], row["depth"])


def test_parse_vary_is_linspace_with_both_ends():
    v = parse_vary("backbone_outer_diameter=1.2e-3:2.0e-3:5")
    assert v.key == "backbone_outer_diameter"
    assert v.values == pytest.approx((1.2e-3, 1.4e-3, 1.6e-3, 1.8e-3, 2.0e-3), abs=1e-18)
    assert parse_vary("steps=40:80:3").values == (40.0, 60.0, 80.0)
    assert parse_vary("length=0.1:0.2:1").values == (0.1,)


@pytest.mark.parametrize(("text", "match"), [
    ("length=0.1:0.2", "KEY=START:STOP:N"),
    ("length", "KEY=START:STOP:N"),
    ("lenght=0.1:0.2:3", "not a numeric robot parameter"),
    ("gravity=0:1:2", "not a numeric robot parameter"),
    ("length=0.1:0.2:0", "N >= 1"),
    ("length=0.1:0.2:2.5", "N an integer"),
    ("length=0.1:nan:2", "finite"),
])
def test_parse_vary_rejects(text, match):
    with pytest.raises(ValueError, match=match):
        parse_vary(text)


def test_designs_are_the_cartesian_product_last_key_fastest(params):
    varies = [parse_vary(v) for v in VARY]
    items = list(designs(params, varies))
    assert count_designs(varies) == len(items) == 6
    assert [i for i, _, _ in items] == list(range(6))
    got = [(p.body_youngs_modulus, p.backbone_outer_diameter) for _, _, p in items]
    want = [(e, d) for e in (0.8e6, 0.9e6) for d in np.linspace(1.3e-3, 1.6e-3, 3)]
    assert got == want
    assert items[4][1] == {"body_youngs_modulus": 0.9e6, "backbone_outer_diameter": want[4][1]}


def test_a_bad_design_is_named_before_anything_is_solved(params):
    varies = [parse_vary("backbone_outer_diameter=1.0e-3:1.5e-3:2")]
    with pytest.raises(ValueError, match=r"design backbone_outer_diameter=0.001: "
                                         r"backbone_inner_diameter .* must be smaller"):
        run_study("sweep", SPEC, params, varies, scheduler="none")
    with pytest.raises(ValueError, match=r"design length=0.06: depth 0.08 m is beyond"):
        run_study("sweep", SPEC, params, [parse_vary("length=0.06:0.16:2")], scheduler="none")
    with pytest.raises(ValueError, match="names a key twice"):
        run_study("sweep", SPEC, params, [parse_vary("length=0.15:0.16:2")] * 2)


def test_scheduler_choice():
    assert resolve_scheduler(None, 1) == "none"
    assert resolve_scheduler(None, 2) == "local"
    assert resolve_scheduler("tcp://127.0.0.1:8786", 5) == "tcp://127.0.0.1:8786"
    with pytest.raises(ValueError, match="--scheduler must be none, local or an address"):
        resolve_scheduler("threads", 3)


def test_serial_study_rows_are_each_designs_own_sweep(params):
    """Row for row, a design's rows are the sweep of that robot built by hand."""
    varies = [parse_vary(v) for v in VARY]
    rows = list(run_study("sweep", SPEC, params, varies, scheduler="none"))
    assert len(rows) == 6 * 12
    e = 0.9e6
    d = float(np.linspace(1.3e-3, 1.6e-3, 3)[2])
    model = TDCTModel(params.replace(body_youngs_modulus=e, backbone_outer_diameter=d))
    ref = paper_analyses.Sweep(model, SPEC["tensions"], SPEC["depths"], SPEC["tip_masses"]).rows()
    mine = [r for r in rows if r["design"] == 5]
    assert [(r["body_youngs_modulus"], r["backbone_outer_diameter"]) for r in mine] == [(e, d)] * 12
    assert [(r["tip_x"], r["tip_y"], r["tip_z"]) for r in mine] == \
        [(r.tip_x, r.tip_y, r.tip_z) for r in ref]
    # slack tendons, d = 80 mm, 20 g: a thicker (stiffer) backbone sags less
    def y(design: int) -> float:
        return next(r["tip_y"] for r in rows if r["design"] == design and r["tension_1"] == 0.0
                    and r["depth"] == 0.08 and r["tip_mass"] == 0.02)
    assert y(3) < y(4) < y(5)


def test_local_cluster_rows_equal_serial(params):
    """A real LocalCluster (2 worker processes, loopback only, no dashboard) gives the
    serial rows bit for bit, whichever order they finish in."""
    varies = [parse_vary(v) for v in VARY]
    serial = sorted(run_study("sweep", SPEC, params, varies, scheduler="none"), key=_key)
    with local_cluster(2) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert len(cluster.workers) == 2
        # no dashboard; the scheduler's health/metrics HTTP server is on the loopback too
        assert cluster.scheduler.http_server.address == "127.0.0.1"
        assert all(a.startswith("tcp://127.0.0.1:") for a in cluster.scheduler.workers)
        # the address path: the same study on an existing cluster, one design per task
        got = list(run_study("sweep", SPEC, params, varies,
                             scheduler=cluster.scheduler_address, batch_size=1))
    assert sorted(got, key=_key) == serial


def test_cli_scheduler_local_equals_none(tmp_path, capsys):
    """``tdct-model capacity --vary ... --scheduler local`` (its own LocalCluster, 2
    workers) writes the rows ``--scheduler none`` prints."""
    argv = ["capacity", "--tension", "10", "--depth", "0.04,0.12", "--quiet",
            "--vary", "backbone_outer_diameter=1.2e-3:2.0e-3:3"]
    assert main([*argv, "--scheduler", "none"]) == 0
    serial = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    out = tmp_path / "capacity.json"
    assert main([*argv, "--scheduler", "local", "--workers", "2", "--out", str(out)]) == 0
    local = json.loads(out.read_text())
    assert len(serial) == len(local) == 6
    by = {(r["design"], r["depth"]): r for r in local}
    for r in serial:
        other = by[(int(r["design"]), float(r["depth"]))]
        assert float(r["mass"]) == other["mass"]
        assert float(r["backbone_outer_diameter"]) == other["backbone_outer_diameter"]
    # Fig. 14's trend: a thicker backbone lifts more at the deep insertion
    deep = sorted((r for r in local if r["depth"] == 0.12), key=lambda r: r["design"])
    assert deep[0]["mass"] < deep[1]["mass"] < deep[2]["mass"]


def test_cli_json_stream_and_errors(capsys, tmp_path):
    rc = main(["optimal-depth", "--tension", "8", "--tip-mass", "0.02", "--json",
               "--vary", "length=0.15:0.16:2", "--scheduler", "none"])
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["length"] for r in rows] == [0.15, 0.16]
    assert all(0.0 <= r["depth"] <= r["length"] for r in rows)
    rc = main(["sweep", "--tensions", "0", "--depths", "0", "--vary", "length=0.15:0.16:2",
               "--out", str(tmp_path / "x.parquet")])
    assert rc == 2
    assert "--out must end in .csv or .json" in capsys.readouterr().err
    rc = main(["sweep", "--tensions", "0", "--depths", "0", "--vary", "nope=1:2:2"])
    assert rc == 2
    assert "not a numeric robot parameter" in capsys.readouterr().err


def test_study_of_other_robots(tmp_path, capsys):
    """--vary on a robot given by its section: EI over a factor 4, one tendon at 1 N, no
    gravity: the tip is the arc of curvature tau r / EI for each design."""
    f = tmp_path / "wire.yaml"
    f.write_text("robot:\n  length: 0.4\n  body_bending_stiffness: 0.01\n"
                 "  body_torsional_stiffness: 0.008\n  body_axial_stiffness: 80000\n"
                 "  body_shear_stiffness: 30000\n  tendon_offset: 0.01\n"
                 "  tendon_angles_deg: [90, 210, 330]\n  max_depth: 0\n"
                 "  gravity: [0, 0, 0]\n  body_linear_density: 0\n  steps: 400\n")
    rc = main(["sweep", "--params", str(f), "--tensions", "1", "--depths", "0", "--json",
               "--vary", "body_bending_stiffness=0.005:0.02:3", "--scheduler", "none"])
    assert rc == 0
    for r in json.loads(capsys.readouterr().out):
        k = 1.0 * 0.01 / r["body_bending_stiffness"]
        stretch = 1 - 1.0 / 80000
        assert r["tip_y"] == pytest.approx(stretch * (1 - math.cos(k * 0.4)) / k, abs=1e-9)
    assert load_params(f).depth_limit == 0.0
