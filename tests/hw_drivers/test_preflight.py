"""hw_drivers.preflight (tdct-rig check without ROS).

Simulated: every row OK with the identity each wire-level simulator sends (its own
constants: the driver read them over CAN, a pty or HID, not from the config). Nothing
attached: every device points at an absent local resource (a CAN interface that does not
exist, missing ttys, serials not on USB, a closed 127.0.0.1 port); every row fails with its
cause and fix. Nothing here talks to anything but loopback and in-process buses.
"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
import yaml

from hw_drivers import preflight
from hw_drivers.sim import canopen402_sim, tmcl_sim, zaber_sim

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "rig.yaml"


def _params(tmp_path: Path, sections: dict) -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({f"/tdct/{k}": {"ros__parameters": v}
                                    for k, v in sections.items()}))
    return path


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_rig_yaml_simulated_reads_identities_over_the_wire():
    nodes = preflight.load_node_params(RIG)
    rows = preflight.check(nodes, simulate=True)
    assert [r.role for r in rows] == ["tendon_1", "tendon_2", "tendon_3", "tendon_4",
                                      "insertion", "force_1", "force_2", "force_3", "force_4",
                                      "fbgs"]
    assert preflight.rows_ok(rows), [(r.role, r.cause) for r in rows if not r.ok]
    for r in rows[:5]:
        assert f"vendor 0x{canopen402_sim.VENDOR_ID:08X}" in r.identity, r.identity
        assert f"product 0x{canopen402_sim.PRODUCT_CODE:08X}" in r.identity
        assert "SWITCH ON DISABLED" in r.state  # the check does not enable the drive
        assert r.reading == "position 0.000 mm" and not r.moved
    serials = nodes["force_sensor"]["serials"]
    for r, serial in zip(rows[5:9], serials, strict=True):
        assert f"serial {serial}" in r.identity and "firmware" in r.identity, r.identity
        assert r.reading.startswith("tension ")
    fbgs = rows[9]
    assert fbgs.address.startswith("127.0.0.1:") and "channels" in fbgs.state
    assert "frames/s" in fbgs.reading


def test_serial_backends_simulated(tmp_path):
    path = _params(tmp_path, {
        "tendon_driver": {"backend": "tmcl", "tendon_count": 2,
                          "ports": ["/dev/null-a", "/dev/null-b"], "counts_per_rev": 51200},
        "insertion_driver": {"backend": "zaber", "port": "/dev/null-c",
                             "screw_lead": 0.0006096, "counts_per_rev": 12800}})
    rows = preflight.check(preflight.load_node_params(path), simulate=True)
    assert preflight.rows_ok(rows), [(r.role, r.cause) for r in rows]
    product, _, fw = tmcl_sim.FIRMWARE.decode().partition("V")
    assert f"TMCM-{product} firmware {fw[0]}.{fw[1:]}" in rows[0].identity
    assert f"device id {zaber_sim.DEVICE_ID} firmware {zaber_sim.FIRMWARE}" in rows[2].identity
    assert "homed" in rows[2].state


def test_move_jogs_each_axis_and_back(tmp_path):
    path = _params(tmp_path, {"tendon_driver": {"tendon_count": 1, "max_velocity": 0.01,
                                                "acceleration": 0.1},
                              "insertion_driver": {"backend": "zaber", "port": "x",
                                                   "max_velocity": 0.005}})
    rows = preflight.check(preflight.load_node_params(path), simulate=True, move=True)
    assert preflight.rows_ok(rows), [(r.role, r.cause, r.moved) for r in rows]
    for r in rows:
        assert r.moved.startswith(f"jog +{preflight.JOG * 1e3:.2f} mm and back"), r.moved
    without = preflight.check(preflight.load_node_params(path), simulate=True)
    assert all(not r.moved for r in without)


def test_nothing_attached_every_row_names_cause_and_fix(tmp_path):
    port = _closed_port()
    path = _params(tmp_path, {
        "tendon_driver": {"backend": "tmcl", "tendon_count": 2,
                          "ports": [str(tmp_path / "ttyACM0"), str(tmp_path / "ttyACM1")]},
        "insertion_driver": {"backend": "canopen402", "can_channel": "tdctnone0"},
        "force_sensor": {"tendon_count": 2, "serials": ["ABSENT-1", "ABSENT-2"]},
        "fbgs": {"host": "127.0.0.1", "port": port}})
    rows = preflight.check(preflight.load_node_params(path))
    assert [r.ok for r in rows] == [False] * 6
    for r in rows[:2]:
        assert r.cause.endswith("no such port: plug the USB cable in; ls -l /dev/serial/by-id/")
    # a kernel without SocketCAN (this CI) or with it but no such interface (a rig)
    assert "ip link set tdctnone0 up type can bitrate 500000" in rows[2].cause, rows[2].cause
    pytest.importorskip("hid")
    for r, serial in zip(rows[3:5], ["ABSENT-1", "ABSENT-2"], strict=True):
        assert f"GDX-FOR serial {serial} not found" in r.cause and "set serials" in r.cause
    assert rows[5].cause == (f"127.0.0.1:{port}: refused: start FBGS Shape Sensing and its TCP "
                             f"output on port {port} on the interrogator PC")


def test_unset_host_is_not_configured_and_opens_nothing():
    rows = preflight.check({"fbgs": {"host": ""}})
    assert not rows[0].ok and rows[0].cause.startswith("not configured: set host")


def test_permission_denied_says_dialout(tmp_path):
    tty = tmp_path / "ttyUSB0"
    tty.write_text("")
    tty.chmod(0)
    try:
        open(tty).close()  # noqa: SIM115, PTH123 - root reads anything: nothing to show
    except PermissionError:
        pass
    else:
        pytest.skip("running as root: permissions are not enforced")
    rows = preflight.check({"insertion_driver": {"backend": "zaber", "port": str(tty)}})
    assert "permission denied: add the user to dialout" in rows[0].cause
