"""The halt latch: state, change count, listeners told once per change."""

from __future__ import annotations

from hw_drivers.halt import REASON, HaltLatch


def test_latch_changes_and_tells_listeners_once():
    latch = HaltLatch()
    heard: list[bool] = []
    latch.add_listener(heard.append)
    assert not latch.halted and latch.halts == 0
    assert latch.set(True) and latch.halted
    assert not latch.set(True)  # the same value again is no change
    assert latch.set(False) and not latch.halted
    assert latch.set(1) and latch.halts == 2
    assert heard == [True, False, True]
    assert REASON == "halted"
