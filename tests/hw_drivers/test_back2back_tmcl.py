"""Trinamic's own client (pytrinamic, ``SerialTmclInterface`` + ``TMCM1140``) against the
TMCL simulator on its pty, back to back (python-can's back2back style: the vendor client on
one end, the simulator on the other, each check against the simulator's own state or the
TMCM-1140 manual's closed-form unit formulas)."""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator

import pytest
from pytrinamic.connections import SerialTmclInterface
from pytrinamic.modules import TMCM1140
from pytrinamic.tmcl import GetInfoRequestError, TMCLReplyStatusError

from hw_drivers.axes.tmcl import checksum
from hw_drivers.registry import create
from hw_drivers.sim.tmcl_sim import TmclSimulator

TIMEOUT = 2.0
F_CLK = 16e6


@pytest.fixture
def sim() -> Iterator[TmclSimulator]:
    with TmclSimulator(min_count=-100_000, max_count=400_000) as device:
        yield device


@pytest.fixture
def iface(sim) -> Iterator[SerialTmclInterface]:
    with SerialTmclInterface(sim.port, timeout_s=1) as connection:
        yield connection


def wait_reached(motor) -> list[int]:
    """Poll the module until position reached (bounded); returns the speeds seen."""
    speeds = []
    deadline = time.monotonic() + TIMEOUT
    while not motor.get_position_reached():
        speeds.append(motor.actual_velocity)
        assert time.monotonic() < deadline, "position not reached"
    return speeds


def test_version_string_and_binary_version(iface):
    assert iface.get_version_string() == "1140V148"
    reply = iface.send(136, 1, 0, 0)
    assert reply.value == 1140 << 16 | 1 << 8 | 48


def test_get_info_is_not_in_the_tmcm1140_command_set(iface):
    with pytest.raises(GetInfoRequestError):
        iface.get_info("FWVersion")


def test_module_features_read_the_axis_parameters(iface, sim):
    motor = TMCM1140(iface).motors[0]
    ds = motor.drive_settings
    assert (ds.max_current, ds.standby_current, ds.microstep_resolution) == (200, 8, 8)
    assert "max_current" in str(ds)
    assert motor.linear_ramp.max_velocity == sim._v_max
    assert "threshold" in str(motor.stallguard2)
    assert "slow_run_current" in str(motor.coolstep)


def test_move_in_internal_units_without_overshoot(iface, sim):
    motor = TMCM1140(iface).motors[0]
    motor.linear_ramp.max_velocity = 1000
    motor.linear_ramp.max_acceleration = 500
    # manual's formulas at the power-up divisors (pulse 3, ramp 7)
    assert sim.motor.max_velocity == pytest.approx(F_CLK * 1000 / (2**3 * 2048 * 32))
    assert sim.motor.acceleration == pytest.approx(F_CLK**2 * 500 / 2 ** (3 + 7 + 29))
    motor.move_to(20_000)
    speeds = wait_reached(motor)
    assert motor.actual_position == 20_000 == round(sim.position_counts)
    assert min(speeds) >= 0  # no reversal at the end of the move
    assert max(speeds) == 1000
    motor.move_by(-5_000)
    wait_reached(motor)
    assert motor.actual_position == 15_000 == round(sim.position_counts)


def test_rotate_and_stop(iface, sim):
    motor = TMCM1140(iface).motors[0]
    motor.rotate(300)
    deadline = time.monotonic() + TIMEOUT
    while motor.actual_velocity != 300:
        assert time.monotonic() < deadline
    motor.stop()
    while motor.actual_velocity != 0:
        assert time.monotonic() < deadline
    # the reported speed is rounded to the TMC429's units: it reads 0 in the last fraction
    # of a unit of the ramp, when the simulated motor is a step or two short of rest
    while sim.moving:
        assert time.monotonic() < deadline, "the motor never came to rest"
    assert sim.position_counts > 0


def test_reference_search_ends_at_zero(iface, sim):
    sim.motor.set_position(6_000)
    iface.set_axis_parameter(194, 0, 1000)  # reference search speed
    iface.reference_search(0, 0)
    deadline = time.monotonic() + TIMEOUT
    while iface.reference_search(2, 0):
        assert time.monotonic() < deadline
    assert iface.get_axis_parameter(1, 0) == 0 == round(sim.position_counts)


def test_global_parameters(iface):
    module = TMCM1140(iface)
    assert iface.get_global_parameter(module.GP0.SerialAddress, 0) == 1
    assert iface.get_global_parameter(module.GP0.SerialHostAddress, 0) == 2
    iface.set_global_parameter(0, 2, 1234)  # user variable 0 in bank 2
    assert iface.get_global_parameter(0, 2) == 1234


@pytest.mark.parametrize(("command", "type_", "value", "status"), [
    (99, 0, 0, 2),  # invalid command
    (6, 99, 0, 3),  # GAP of a parameter the module does not have
    (5, 4, 5000, 4),  # max positioning speed above 2047
    (5, 1 + 8, 0, 3),  # SAP of the read-only position-reached flag
])
def test_error_statuses(iface, command, type_, value, status):
    with pytest.raises(TMCLReplyStatusError) as err:
        iface.send(command, type_, 0, value)
    assert err.value.reply.status == status


def test_wrong_checksum_is_status_1(iface):
    frame = struct.pack(">BBBBi", 1, 6, 1, 0, 0)
    iface._serial.write(frame + bytes([(checksum(frame) + 1) & 0xFF]))
    reply = iface._serial.read(9)
    assert reply[2] == 1


def test_our_driver_and_pytrinamic_agree_on_units(sim, iface, axis_config):
    """After our driver's enable(), pytrinamic reads the divisors and internal values it
    wrote; the manual's formula turns them back into the configured SI profile."""
    cfg = {**axis_config, "min_position": -0.01, "max_position": 0.2, "port": sim.port}
    with create("axis", "tmcl", **cfg) as axis:
        axis.enable()
        pulse_div = iface.get_axis_parameter(154, 0)
        ramp_div = iface.get_axis_parameter(153, 0)
        motor = TMCM1140(iface).motors[0]
        counts_per_m = 3200 / 0.002
        speed = F_CLK * motor.linear_ramp.max_velocity / (2**pulse_div * 2048 * 32)
        accel = F_CLK**2 * motor.linear_ramp.max_acceleration / 2 ** (pulse_div + ramp_div + 29)
        assert speed / counts_per_m == pytest.approx(cfg["max_velocity"], rel=2e-3)
        assert accel / counts_per_m == pytest.approx(cfg["acceleration"], rel=2e-3)
        axis.move_to(0.005, wait=True)
        assert motor.actual_position == round(0.005 * counts_per_m)
