"""The experiment and analysis registries: names, 'all', unknown names refused."""

from __future__ import annotations

from pathlib import Path

import pytest

from tdct_ros import experiment_reports, experiments


def test_all_expands_to_every_registered_experiment_in_order():
    assert experiments.expand("all") == list(experiments.EXPERIMENTS)
    assert experiments.expand("table3") == ["table3"]
    assert "table3" in experiments.names()


def test_unknown_experiment_is_refused_with_the_choices():
    with pytest.raises(ValueError, match=r"unknown 'sideways'.*table3"):
        experiments.expand("table3,sideways")
    with pytest.raises(ValueError, match="empty"):
        experiments.expand(" , ")


def test_every_experiment_module_has_the_interface_and_an_analysis_section():
    for name in experiments.names():
        mod = experiments.load(name)
        for attr in ("run", "planned", "format_table"):
            assert callable(getattr(mod, attr)), (name, attr)
        sec = experiment_reports.load(name)
        assert sec is not None, f"no tdct-analyze section for {name}"
        assert callable(sec.section) and callable(sec.print_text)
    assert experiment_reports.load("no_such_experiment") is None


def test_output_files_per_experiment():
    assert experiments.output_path("out/summary.csv", "table3") == Path("out/summary.csv")
    assert experiments.output_path("out/summary.csv", "payload") == Path("out/summary_payload.csv")


def test_case_windows_split_by_experiment_keep_a_retried_case_once_and_drop_the_end_marker(
        tmp_path):
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message  # noqa: PLC0415
    from tdct_msgs.msg import ExperimentCase, ShapeError  # noqa: PLC0415

    from tdct_ros.analyze_cli import by_experiment, case_windows  # noqa: PLC0415
    from tdct_ros.bag_io import BagWriter  # noqa: PLC0415

    def case(cid, t):
        m = ExperimentCase(case_id=cid, tendon_tensions=[1.0, 0, 0, 0], insertion_depth=0.0)
        m.header.stamp.sec = t
        return m

    def err(rmse, t):
        m = ShapeError(rmse=rmse, tip_error=2 * rmse)
        m.header.stamp.sec = t
        return m

    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        w.add_topic("/tdct/experiment/case", ExperimentCase)
        w.add_topic("/tdct/shape/error", ShapeError)
        msgs = [("/tdct/experiment/case", case("old_style", 1)),   # no prefix: table3
                ("/tdct/shape/error", err(0.1, 2)),
                ("/tdct/experiment/case", case("payload/a", 3)),  # failed attempt
                ("/tdct/shape/error", err(9.0, 4)),
                ("/tdct/experiment/case", case("payload/a", 5)),  # its retry
                ("/tdct/shape/error", err(0.3, 6)),
                ("/tdct/experiment/case", case("payload/_end", 7)),
                ("/tdct/shape/error", err(5.0, 8))]               # after the end: no case
        for topic, m in msgs:
            w.write(topic, m.header.stamp.sec * 1_000_000_000, serialize_message(m))
    windows = case_windows(bag)
    groups = by_experiment(windows)
    assert list(groups) == ["table3", "payload"]
    assert [c.case_id for c in groups["payload"]] == ["a"]
    assert [e[1] for e in groups["payload"][0].errors] == [0.3]
    assert [e[1] for e in groups["table3"][0].errors] == [pytest.approx(0.1)]


def test_every_experiment_guards_its_own_error_in_its_own_unit():
    """pick_place (tip error, m), payload (mass error, kg shown in g) and orientation
    (closed-loop error, deg) flag the outlier among ok cases, with the reason in its unit;
    a failed case is neither judged nor judges."""
    from dataclasses import dataclass

    from tdct_ros.experiments import flag_suspects, orientation, payload

    @dataclass
    class R:
        ok: bool
        message: str
        err: float

    def run(errors, **guard):
        rs = [R(True, "ok", e) for e in errors] + [R(False, "tension did not settle", 99.0)]
        return [r.message for r in flag_suspects(rs, lambda r: r.err, **guard)]

    out = run([0.5e-3, 0.6e-3, 0.4e-3, 9e-3], label="tip error")
    assert out[:3] == ["ok"] * 3 and out[4] == "tension did not settle"
    assert out[3].startswith("suspect: tip error 9.00 mm, above 3 x")
    out = run([0.3e-3, 0.2e-3, 0.4e-3, 4e-3], margin=payload.SUSPECT_MARGIN, label="mass error",
              unit="g", scale=1e3)
    assert out[3].startswith("suspect: mass error 4.00 g") and out[:3] == ["ok"] * 3
    out = run([0.05, 0.08, 0.06, 0.4], margin=orientation.SUSPECT_MARGIN_DEG,
              label="closed-loop error", unit="deg", scale=1.0)
    assert out == ["ok"] * 4 + ["tension did not settle"]  # 0.4 deg: within the budget
    out = run([0.05, 0.08, 0.06, 2.0], margin=orientation.SUSPECT_MARGIN_DEG,
              label="closed-loop error", unit="deg", scale=1.0)
    assert out[3].startswith("suspect: closed-loop error 2.00 deg")
