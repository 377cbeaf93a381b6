"""CiA 402 driver (canopen over python-can) against the LocalNode drive on a virtual bus."""

from __future__ import annotations

import threading
import time

import pytest

from hw_drivers.axes.canopen402 import state_name
from hw_drivers.errors import ConfigError, DeviceDisconnected, DeviceFault, DriverTimeout
from hw_drivers.registry import create

COUNT = 0.002 / 3200


def test_state_names_follow_cia402():
    assert state_name(0x0027) == "OPERATION ENABLED"
    assert state_name(0x0637) == "OPERATION ENABLED"  # with voltage, remote, target reached
    assert state_name(0x0040) == "SWITCH ON DISABLED"
    assert state_name(0x0021) == "READY TO SWITCH ON"
    assert state_name(0x0023) == "SWITCHED ON"
    assert state_name(0x0008) == "FAULT"


def test_enable_reaches_operation_enabled_in_profile_position(make_rig):
    rig = make_rig("canopen402")
    sw = rig.axis.statusword()
    assert sw & 0x6F == 0x27
    assert rig.device.state == "OPERATION ENABLED"
    assert rig.axis._sdo(0x6061) == 1
    counts_per_m = 3200 / 0.002
    assert rig.device.motor.max_velocity == pytest.approx(0.05 * counts_per_m, abs=1)


def test_connect_enable_move_read(make_rig, contract):
    rig = make_rig("canopen402")
    contract.check_move_and_read(rig)
    assert rig.device.set_points == 2


def test_limits_refused_before_sending(make_rig, contract):
    rig = make_rig("canopen402")
    contract.check_limits_refused(rig, lambda: rig.device.set_points)


def test_move_requires_enable(make_rig):
    rig = make_rig("canopen402", enable=False)
    with pytest.raises(DeviceFault, match="not enabled"):
        rig.axis.move_to(0.001)


def test_fault_during_move_stops_and_raises_then_resets(make_rig):
    rig = make_rig("canopen402")
    rig.axis.move_to(0.018)
    rig.device.inject_fault(0x2310)
    with pytest.raises(DeviceFault):
        rig.axis.wait_until_reached(timeout=2.0)
    state = rig.axis.read_state()
    assert state.fault
    assert abs(rig.device.motor.target - 0.018 * 3200 / 0.002) > 1000
    with pytest.raises(DeviceFault, match="0x2310"):
        rig.axis.move_to(0.001)
    rig.axis.enable()  # fault reset (controlword bit 7 rising edge) and re-enable
    assert not rig.axis.read_state().fault
    rig.axis.move_to(0.001, wait=True)
    assert rig.device_position() == pytest.approx(0.001, abs=2 * 0.002 / 3200)


def test_halt_stops_motion(make_rig):
    rig = make_rig("canopen402")
    rig.axis.move_to(0.018)
    rig.axis.stop()
    assert abs(rig.device.motor.target - 0.018 * 3200 / 0.002) > 1000


def test_timeout_when_drive_hangs_but_heartbeats(make_rig, contract):
    # heartbeat 0.2 s: "alive" means a heartbeat within 0.6 s, a margin for a loaded machine
    contract.check_timeout_then_recovers(make_rig("canopen402", use_pdos=False,
                                                  heartbeat_period=0.2))


def _wait_until(t: float) -> None:
    """Until time.monotonic() reaches ``t`` (the drive's TPDO stamps are on that clock)."""
    threading.Event().wait(max(0.0, t - time.monotonic()))


def test_hung_drive_pdo_values_serve_for_pdo_max_age_then_expire(make_rig):
    """A hung drive stops its TPDOs: their last values serve while younger than
    ``pdo_max_age`` (no SDO read), then the SDO fallback times out (heartbeats still arrive:
    DriverTimeout, not disconnected). The age is counted from the drive's own stamp of its
    last TPDO (the driver receives it at or after that instant)."""
    max_age = 0.5
    rig = make_rig("canopen402", heartbeat_period=0.2, pdo_max_age=max_age)
    axis, drive = rig.axis, rig.device
    # At 60 % of pdo_max_age the values must still serve. A read descheduled past
    # pdo_max_age (a loaded machine) is refused rightly: up to three hangs, each after fresh
    # TPDOs; a driver that refuses young values refuses all three.
    for _ in range(3):
        resumed = time.monotonic()
        drive.responsive = True
        deadline = resumed + 5.0
        while drive.last_tpdo_sent <= resumed:  # a fresh TPDO (every tpdo_period)
            assert time.monotonic() < deadline, "the drive sends no TPDOs"
            threading.Event().wait(0.005)
        drive.responsive = False
        _wait_until(drive.last_tpdo_sent + 0.6 * max_age)
        before = axis.sdo_reads
        age = time.monotonic() - drive.last_tpdo_sent
        try:
            state = axis.read_state()
            break
        except DriverTimeout:
            state = None
    assert state is not None, f"TPDO values {age:.2f} s old refused (pdo_max_age {max_age})"
    assert axis.sdo_reads == before  # served from the last TPDOs, not by SDO
    assert state.position == pytest.approx(rig.device_position(), abs=COUNT)
    # older than pdo_max_age (+ 0.1 s for the receipt after the send): refused, SDO asked
    _wait_until(drive.last_tpdo_sent + max_age + 0.1)
    with pytest.raises(DriverTimeout):
        axis.read_state()
    assert axis.sdo_reads > before
    drive.responsive = True
    assert axis.read_state().position == pytest.approx(rig.device_position(), abs=COUNT)


def test_unplug_mid_motion_then_reconnect(make_rig, contract):
    contract.check_unplug_mid_motion(make_rig("canopen402", use_pdos=False))


def test_unplug_with_pdos_then_reconnect(make_rig):
    rig = make_rig("canopen402")
    rig.axis.move_to(0.018)
    rig.device.unplug()
    # the last TPDO values age out (+ 0.1 s for the receipt after the send)
    _wait_until(rig.device.last_tpdo_sent + rig.axis.config.pdo_max_age + 0.1)
    with pytest.raises(DeviceDisconnected):
        rig.axis.read_state()
    rig.device.replug()
    rig.axis.connect()
    rig.axis.enable()
    rig.axis.move_to(0.002, wait=True)
    assert rig.device_position() == pytest.approx(0.002, abs=COUNT)


def test_no_heartbeat_supervision_reports_timeout(make_rig):
    rig = make_rig("canopen402", heartbeat_period=0, use_pdos=False)
    rig.device.unplug()
    with pytest.raises(DriverTimeout):
        rig.axis.read_state()


def test_absent_node(make_rig):
    rig = make_rig("canopen402")
    other = create("axis", "canopen402", **{**rig.sim.config, "node_id": 9})
    with pytest.raises((DeviceDisconnected, DriverTimeout)):
        other.connect()
    other.close()


def test_close_leaves_the_power_stage_off(make_rig):
    rig = make_rig("canopen402")
    assert rig.device.state == "OPERATION ENABLED"
    rig.axis.close()
    assert rig.device.state == "READY TO SWITCH ON"
    rig.axis.connect()  # and a new session enables it again
    rig.axis.enable()
    assert rig.device.state == "OPERATION ENABLED"


def test_close_twice_and_context_manager(make_rig, contract):
    contract.check_close_twice_and_context(make_rig("canopen402"))


def test_config_errors(contract, axis_config):
    contract.check_config_errors("canopen402", dict(axis_config))
    with pytest.raises(ConfigError, match="node_id"):
        create("axis", "canopen402", **axis_config, node_id=200)


def test_state_and_position_come_from_tpdos(make_rig):
    rig = make_rig("canopen402")
    assert {0x6041, 0x6064, 0x606C} <= rig.axis._pdo_indices
    assert rig.device.nmt_state == "OPERATIONAL"
    before = rig.axis.sdo_reads
    rig.axis.move_to(0.004, wait=True)
    state = rig.axis.read_state()
    assert state.position == pytest.approx(0.004, abs=COUNT)
    assert rig.device_position() == pytest.approx(0.004, abs=COUNT)
    assert rig.axis.sdo_reads == before  # no statusword/position read by SDO


def test_without_pdo_mapping_reads_fall_back_to_sdo(make_rig, contract):
    rig = make_rig("canopen402", use_pdos=False)
    contract.check_move_and_read(rig)
    assert rig.axis.sdo_reads > 0


def test_fault_error_names_the_emcy(make_rig):
    rig = make_rig("canopen402")
    rig.axis.move_to(0.018)
    rig.device.inject_fault(0x2310)
    with pytest.raises(DeviceFault):
        rig.axis.wait_until_reached(timeout=2.0)
    assert rig.device.emcy_sent == [0x2310]
    with pytest.raises(DeviceFault, match="EMCY 0x2310"):
        rig.axis.move_to(0.001)
    rig.axis.enable()
    assert rig.axis.last_emcy is None  # the error-reset EMCY after the fault reset
    assert rig.device.emcy_sent == [0x2310, 0]


def test_drive_reset_is_seen_and_reconnect_configures_it_again(make_rig):
    rig = make_rig("canopen402")
    rig.device._on_nmt(0, bytearray([129, rig.device.node_id]), 0.0)  # reset node (another master)
    assert rig.device.state == "SWITCH ON DISABLED"
    # Until the boot-up frame reaches the driver's notifier a read still answers (each read
    # blocks on the bus: TPDO wait, then SDO); then it refuses with the reason.
    deadline = time.monotonic() + 5.0
    while True:
        try:
            rig.axis.read_state()
        except DeviceDisconnected as exc:
            assert "boot-up" in str(exc)
            break
        assert time.monotonic() < deadline, "the boot-up frame was never seen"
    rig.axis.connect()
    rig.axis.enable()
    assert rig.device.nmt_state == "OPERATIONAL"
    rig.axis.move_to(0.003, wait=True)
    assert rig.device_position() == pytest.approx(0.003, abs=COUNT)
