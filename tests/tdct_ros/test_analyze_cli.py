"""tdct-analyze's arguments: a settled window of 0 samples is an error, not 'every sample'."""

from __future__ import annotations

import pytest

from tdct_ros.analyze_cli import CaseWindow, main


@pytest.mark.parametrize("value", ["0", "-3", "two"])
def test_samples_below_one_is_rejected_with_the_reason(value, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path), "--samples", value])
    assert exc.value.code == 2
    assert "--samples: must be a whole number >= 1" in capsys.readouterr().err


def test_settled_window_is_the_last_n_and_never_everything():
    items = list(range(10))
    assert CaseWindow.settled(items, 3) == [7, 8, 9]
    with pytest.raises(ValueError, match="samples must be >= 1"):
        CaseWindow.settled(items, 0)  # items[-0:] would be all ten


def test_unfinalized_bag_names_the_reindex_command(tmp_path, capsys):
    bag = tmp_path / "b"
    bag.mkdir()
    (bag / "b_0.mcap").write_bytes(b"\x89MCAP0\r\n")  # a writer that died right after opening
    assert main([str(bag)]) == 2
    assert f"tdct-bag reindex {bag}" in capsys.readouterr().err
