"""Fixtures for the axis drivers: each backend's simulator with the real driver pointed at it."""

from __future__ import annotations

import types
from collections.abc import Iterator
from typing import Any

import pytest

from hw_drivers.errors import ConfigError, DeviceDisconnected, DriverTimeout, LimitError
from hw_drivers.interfaces import LinearAxis
from hw_drivers.registry import SimulatorHandle, create, start_simulator

# Fast profile so moves take tens of ms; 2 mm lead, 3200 counts/rev -> 0.625 um/count.
AXIS_CONFIG: dict[str, Any] = {
    "screw_lead": 0.002,
    "counts_per_rev": 3200,
    "min_position": 0.0,
    "max_position": 0.02,
    "max_velocity": 0.05,
    "acceleration": 1.0,
    "timeout": 0.25,
}


@pytest.fixture
def axis_config() -> dict[str, Any]:
    """A fresh copy of the fast test axis configuration."""
    return dict(AXIS_CONFIG)


class Rig:
    """A running simulator and a connected driver."""

    def __init__(self, backend: str, sim: SimulatorHandle, axis: Any) -> None:
        self.backend = backend
        self.sim = sim
        self.device = sim.device
        self.axis = axis

    def device_position(self) -> float:
        """Position in m from the simulator's own state (not from the driver)."""
        return self.device.position_counts / self.axis.config.counts_per_m


@pytest.fixture
def make_rig() -> Iterator[Any]:
    """Factory: ``make_rig(backend, **overrides)`` -> connected, enabled :class:`Rig`."""
    opened: list[tuple[SimulatorHandle, Any]] = []

    def factory(backend: str, *, sim_options: dict[str, Any] | None = None,
                enable: bool = True, **overrides: Any) -> Rig:
        cfg = {**AXIS_CONFIG, **overrides}
        sim = start_simulator("axis", backend, sim_options=sim_options, **cfg)
        axis = create("axis", backend, **sim.config)
        opened.append((sim, axis))
        axis.connect()
        if enable:
            axis.enable()
        return Rig(backend, sim, axis)

    yield factory
    for sim, axis in reversed(opened):
        axis.close()
        sim.close()


# -- the behaviour every axis backend must show against its simulator ----------------------
COUNT = 0.002 / 3200  # m per count in AXIS_CONFIG


def check_move_and_read(rig) -> None:
    axis = rig.axis
    assert isinstance(axis, LinearAxis)
    axis.move_to(0.004, wait=True)
    state = axis.read_state()
    assert state.position == pytest.approx(0.004, abs=COUNT)
    assert rig.device_position() == pytest.approx(0.004, abs=COUNT)
    assert not state.moving
    assert not state.fault
    axis.move_to(0.001, wait=True)
    assert axis.read_state().position == pytest.approx(0.001, abs=COUNT)


def check_limits_refused(rig, sent) -> None:
    """``sent()`` counts motion commands the device has received."""
    axis = rig.axis
    before = sent()
    for bad in (-0.0001, 0.0201, float("nan"), float("inf")):
        with pytest.raises(LimitError):
            axis.move_to(bad)
    assert sent() == before
    assert not rig.device.moving


def check_timeout_then_recovers(rig) -> None:
    rig.device.responsive = False
    with pytest.raises(DriverTimeout):
        rig.axis.read_state()
    rig.device.responsive = True
    assert rig.axis.read_state().position == pytest.approx(rig.device_position(), abs=COUNT)


def check_unplug_mid_motion(rig) -> None:
    axis = rig.axis
    axis.move_to(0.018)
    assert rig.device.moving
    rig.device.unplug()
    with pytest.raises(DeviceDisconnected):
        axis.read_state()
    assert not axis.connected
    with pytest.raises(DeviceDisconnected):
        axis.move_to(0.002)
    # the device decelerates to rest well short of the commanded target
    assert abs(rig.device.motor.target - 0.018 / COUNT) > 1000
    # reconnect with the same config
    rig.device.replug()
    axis.connect()
    axis.enable()
    axis.move_to(0.002, wait=True)
    assert rig.device_position() == pytest.approx(0.002, abs=COUNT)


def check_close_twice_and_context(rig) -> None:
    rig.axis.close()
    rig.axis.close()
    with pytest.raises(DeviceDisconnected):
        rig.axis.read_state()
    with rig.axis as axis:
        assert axis.read_state().position == pytest.approx(rig.device_position(), abs=COUNT)
    assert not rig.axis.connected


def check_config_errors(backend: str, base: dict) -> None:
    with pytest.raises(ConfigError, match="screw_lead"):
        create("axis", backend, **{**base, "screw_lead": -1.0})
    with pytest.raises(ConfigError, match="counts_per_rev"):
        create("axis", backend, **{**base, "counts_per_rev": 0})
    with pytest.raises(ConfigError, match="max_position"):
        create("axis", backend, **{**base, "max_position": -1.0})
    with pytest.raises(ConfigError, match="colour"):
        create("axis", backend, **{**base, "colour": "red"})
    missing = dict(base)
    del missing["min_position"]
    with pytest.raises(ConfigError, match="min_position"):
        create("axis", backend, **missing)


@pytest.fixture
def contract() -> types.SimpleNamespace:
    """The shared axis checks, for the per-backend test files."""
    return types.SimpleNamespace(
        check_move_and_read=check_move_and_read,
        check_limits_refused=check_limits_refused,
        check_timeout_then_recovers=check_timeout_then_recovers,
        check_unplug_mid_motion=check_unplug_mid_motion,
        check_close_twice_and_context=check_close_twice_and_context,
        check_config_errors=check_config_errors,
        COUNT=COUNT,
    )
