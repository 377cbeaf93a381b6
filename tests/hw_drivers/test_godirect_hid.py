"""GDX-FOR driver against the simulated sensor behind a fake hid.device (real driver code)."""

from __future__ import annotations

import contextlib
import math
import struct
import sys
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hw_drivers.errors import (
    CommandRejected,
    ConfigError,
    DeviceDisconnected,
    DriverError,
    DriverTimeout,
    ProtocolError,
)
from hw_drivers.godirect_codec import (
    CMD_DEVICE_INFO,
    CMD_DISCONNECT,
    CMD_INIT,
    CMD_SENSOR_INFO,
    CMD_STATUS,
    Measurement,
    PacketAssembler,
    Reply,
    build_command,
    checksum,
    command_payload,
    packet_to_reports,
    parse_packet,
)
from hw_drivers.godirect_hid import GdxForceSensor
from hw_drivers.interfaces import ForceSensor
from hw_drivers.sim.gdx_sim import GdxSimulator, start_simulator

pytestmark = pytest.mark.timeout(60)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


@pytest.fixture
def sim() -> GdxSimulator:
    return GdxSimulator(force_source=lambda t: 3.0 + 2.0 * math.sin(7.0 * t))


@pytest.fixture
def drv(sim: GdxSimulator):
    d = GdxForceSensor(device_factory=sim.device_factory, timeout=1.0)
    d.connect()
    yield d
    d.close()


# ------------------------------------------------------------------ packet layer


def test_command_packet_layout_and_checksum() -> None:
    pkt = build_command(CMD_INIT, command_payload(CMD_INIT), 0xFE)
    assert pkt[0] == 0x58 and pkt[1] == len(pkt) == 25 and pkt[2] == 0xFE and pkt[4] == CMD_INIT
    # checksum = byte sum with byte 3 zeroed, & 0xFF (independent recomputation)
    zeroed = bytearray(pkt)
    zeroed[3] = 0
    assert pkt[3] == sum(zeroed) & 0xFF == checksum(pkt)
    period = build_command(0x1B, command_payload(0x1B, 10000), 0xFD)
    assert struct.unpack_from("<I", period, 7)[0] == 10000  # µs, little endian


def test_reports_carry_chunk_length_and_reassemble() -> None:
    packet = bytes([0x20, 158]) + bytes(range(156))
    reports = packet_to_reports(packet)
    assert [len(r) for r in reports] == [65, 65, 65]  # report id + 64
    assert [r[1] for r in reports] == [63, 63, 32] and all(r[0] == 0 for r in reports)
    asm = PacketAssembler()
    out = [asm.feed(r[1:]) for r in reports]  # input reports have no report id byte
    assert out[:2] == [None, None] and out[2] == packet


def test_measurement_roundtrip_values_float32() -> None:
    vals = [1.5, -2.25, 3.0e-3]
    body = b"".join(struct.pack("<f", v) for v in vals)
    pkt = bytearray([0x20, 9 + len(body), 0, 0, 0x06]) + struct.pack("<HbB", 0b10, 3, 0) + body
    pkt[3] = checksum(pkt)
    m = parse_packet(bytes(pkt), verify_checksum=True)
    assert isinstance(m, Measurement)
    assert m.sensors == (1,) and [r[0] for r in m.samples] == [f32(v) for v in vals]


def valid_measurement(mask: int, rows: list[list[float]]) -> bytes:
    body = b"".join(struct.pack("<f", v) for r in rows for v in r)
    pkt = bytearray([0x20, 9 + len(body), 0x33, 0, 0x06]) + struct.pack("<HbB", mask, len(rows), 0)
    pkt += body
    pkt[3] = checksum(pkt)
    return bytes(pkt)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.booleans())
def test_fuzz_parse_packet_random(data: bytes, verify: bool) -> None:
    try:
        out = parse_packet(data, verify_checksum=verify)
    except ProtocolError:
        return
    assert isinstance(out, Measurement | Reply)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 0xFFFF).flatmap(
        lambda mask: st.tuples(
            st.just(mask),
            st.lists(
                st.lists(
                    st.floats(width=32, allow_nan=False),
                    min_size=bin(mask).count("1"),
                    max_size=bin(mask).count("1"),
                ),
                min_size=1,
                max_size=3,
            ),
        )
    ),
    st.data(),
)
def test_fuzz_valid_and_truncated_measurements(case, data) -> None:
    mask, rows = case
    pkt = valid_measurement(mask, rows)
    if len(pkt) > 255:
        return
    m = parse_packet(pkt, verify_checksum=True)
    assert isinstance(m, Measurement) and [list(r) for r in m.samples] == rows
    cut = data.draw(st.integers(0, len(pkt) - 1))
    with pytest.raises(ProtocolError):
        parse_packet(pkt[:cut])


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(st.integers(0, 255), max_size=65), max_size=12))
def test_fuzz_assembler_reports(reports) -> None:
    asm = PacketAssembler()
    for r in reports:
        try:
            pkt = asm.feed(r)
        except ProtocolError:
            continue
        if pkt is not None:
            assert len(pkt) == pkt[1]
            with contextlib.suppress(ProtocolError):
                parse_packet(pkt)


class ScriptedHid:
    """A hid.device that answers reads from a script of arbitrary reports (for fuzzing)."""

    def __init__(self, reports) -> None:
        self.reports = list(reports)

    def open(self, *a) -> None: ...
    def close(self) -> None: ...
    def write(self, buff) -> int:
        return len(bytes(buff))

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        assert timeout_ms >= 1  # 0 would block forever on cython-hidapi
        return self.reports.pop(0) if self.reports else []


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(st.integers(0, 255), min_size=1, max_size=64), max_size=8))
def test_fuzz_driver_read_on_garbage_stream(reports) -> None:
    d = GdxForceSensor(device_factory=lambda: ScriptedHid(reports), timeout=0.01)
    d._dev = ScriptedHid(reports)  # skip the handshake: stream garbage straight into read()
    d._streaming = True
    for _ in range(len(reports) + 1):
        try:
            s = d.read(0.005)
        except (ProtocolError, DriverTimeout):
            continue
        assert math.isfinite(s.force)


# ------------------------------------------------------------------ against the simulator


def test_connect_handshake_and_info(sim: GdxSimulator, drv: GdxForceSensor) -> None:
    assert isinstance(drv, ForceSensor)
    assert sim.commands[:4] == [CMD_INIT, CMD_STATUS, CMD_DEVICE_INFO, CMD_SENSOR_INFO]
    assert drv.device_info is not None and drv.device_info.order_code == "GDX-FOR"
    assert drv.device_info.serial_number == sim.serial
    assert drv.sensor_info is not None
    assert (drv.sensor_info.unit, drv.sensor_info.number) == ("N", 1)
    assert drv.sensor_info.min_period == pytest.approx(sim.min_period)


def test_values_equal_source_within_float32(sim: GdxSimulator, drv: GdxForceSensor) -> None:
    period = 0.002
    drv.start(period)
    got = [drv.read().force for _ in range(120)]
    expect = [f32(3.0 + 2.0 * math.sin(7.0 * (k + 1) * period)) for k in range(120)]
    assert got == expect  # bit-exact float32 through the whole HID path
    assert got == list(sim.history)[:120]


def test_tare_zeroes_and_offset_survives(sim: GdxSimulator) -> None:
    load = {"f": 0.0}
    sim.force_source = lambda t: load["f"]
    sim.bias = 0.75
    with GdxForceSensor(device_factory=sim.device_factory) as d:
        off = d.tare(samples=10)  # not streaming: tare starts and stops by itself
        assert off == pytest.approx(f32(0.75), abs=1e-6)
        assert not d.streaming
        d.start(0.005)
        assert d.read().force == pytest.approx(0.0, abs=1e-6)
        load["f"] = 2.0
        d.read_latest()  # flush what was sampled before the load changed
        assert d.read().force == pytest.approx(2.0, abs=1e-6)


def test_sign_inverts(sim: GdxSimulator) -> None:
    sim.force_source = lambda t: 1.25
    with GdxForceSensor(device_factory=sim.device_factory, sign=-1) as d:
        d.start(0.01)
        assert d.read().force == pytest.approx(-1.25)


@pytest.mark.parametrize("period", [0.002, 0.01])
def test_every_sample_arrives_at_the_set_period(
    sim: GdxSimulator, drv: GdxForceSensor, period: float
) -> None:
    """Each simulated sample carries its own device time as its force, so consecutive
    readings differ by exactly the period: the device runs at the period the driver set,
    and no sample is lost, repeated or reordered, however the host schedules the reader
    (a wall-clock sample count failed under a VM stall)."""
    sim.force_source = lambda t: t
    drv.start(period)
    assert sim.period == pytest.approx(period)
    forces = np.array([drv.read().force for _ in range(150)])
    # float32 on the wire: ~1e-7 s at t < 2 s
    np.testing.assert_allclose(np.abs(np.diff(forces)), period, atol=1e-6)


def test_period_outside_range_refused(drv: GdxForceSensor) -> None:
    with pytest.raises(ConfigError, match="period"):
        drv.start(1e-4)


def test_read_before_start_and_bad_config(sim: GdxSimulator, drv: GdxForceSensor) -> None:
    with pytest.raises(DriverError, match="start"):
        drv.read(0.05)
    with pytest.raises(ConfigError, match="sign"):
        GdxForceSensor(sign=2)
    with pytest.raises(ConfigError, match="channel"):
        GdxForceSensor(channel=40)
    with pytest.raises(ConfigError, match="timeout"):
        GdxForceSensor(timeout=0)


def test_wrong_unit_and_missing_channel(sim: GdxSimulator) -> None:
    with pytest.raises(ConfigError, match="m/s"):
        GdxForceSensor(device_factory=sim.device_factory, channel=2).connect()
    with pytest.raises(CommandRejected, match="sensor 9"):
        GdxForceSensor(device_factory=sim.device_factory, channel=9).connect()


def test_no_device_and_wrong_serial(sim: GdxSimulator) -> None:
    with pytest.raises(DeviceDisconnected, match="serial"):
        GdxForceSensor(device_factory=sim.device_factory, serial="nope").connect()
    sim.unplug()
    with pytest.raises(DeviceDisconnected):
        GdxForceSensor(device_factory=sim.device_factory).connect()


def test_open_by_path(sim: GdxSimulator) -> None:
    with GdxForceSensor(device_factory=sim.device_factory, path=b"sim-gdx") as d:
        assert d.connected


def test_timeouts_when_stalled(sim: GdxSimulator, drv: GdxForceSensor) -> None:
    drv.start(0.01)
    drv.read()
    drv.read_latest()
    sim.stall()
    with pytest.raises(DriverTimeout):
        drv.read(0.1)
    drv.command_timeout = 0.1
    with pytest.raises(DriverTimeout, match="0x19"):
        drv.stop()
    sim.stall(False)
    drv.start(0.01)
    assert math.isfinite(drv.read().force)


def test_unplug_mid_stream_then_reconnect(sim: GdxSimulator, drv: GdxForceSensor) -> None:
    drv.start(0.005)
    sim.force_source = lambda t: 0.0
    sim.bias = 0.5
    drv.read_latest()
    drv.tare(5)
    sim.unplug()
    with pytest.raises(DeviceDisconnected):
        for _ in range(10000):  # samples already received may still be handed out first
            drv.read(0.5)
    assert not drv.connected
    with pytest.raises(DeviceDisconnected):
        drv.read(0.1)
    drv._backoff = (0.001, 0.002)
    with pytest.raises(DeviceDisconnected):
        drv.reconnect(attempts=2)  # still unplugged
    sim.replug()
    drv.reconnect()
    assert drv.streaming and drv.period == pytest.approx(0.005)
    assert sim.streaming and sim.period == pytest.approx(0.005)
    assert drv.read().force == pytest.approx(0.0, abs=1e-6)  # tare offset kept


@pytest.mark.parametrize("kind", ["length", "type", "nan", "chunk", "truncate", "random"])
def test_garbled_packets_typed_error_then_stream_continues(
    sim: GdxSimulator, drv: GdxForceSensor, kind: str
) -> None:
    drv.start(0.01)
    drv.read()
    sim.garble(2, kind)  # type: ignore[arg-type]
    errors, good = 0, 0
    for _ in range(40):
        try:
            s = drv.read()
        except ProtocolError:
            errors += 1
            continue
        assert math.isfinite(s.force)
        good += 1
        if good >= 20 and errors:
            break
    if kind != "random":  # "random" may pick checksum, which is not verified by default
        assert errors >= 1
    assert good >= 20


def test_checksum_verified_when_enabled(sim: GdxSimulator) -> None:
    with GdxForceSensor(device_factory=sim.device_factory, verify_checksum=True) as d:
        d.start(0.01)
        d.read()
        sim.garble(1, "checksum")
        with pytest.raises(ProtocolError, match="checksum"):
            for _ in range(50):
                d.read()
        assert math.isfinite(d.read().force)


def test_close_twice_sends_disconnect(sim: GdxSimulator) -> None:
    d = GdxForceSensor(device_factory=sim.device_factory)
    with d:
        d.start(0.01)
        d.read()
    assert sim.commands[-1] == CMD_DISCONNECT and not sim.streaming
    d.close()
    with pytest.raises(DeviceDisconnected):
        d.read(0.01)


def test_start_simulator_gives_driver_config() -> None:
    ctx = start_simulator(force_source=lambda t: 4.0)
    with ctx as conn, GdxForceSensor(**conn) as d:
        d.start(0.01)
        assert d.read().force == pytest.approx(4.0)
        ctx.simulator.unplug()
        with pytest.raises(DeviceDisconnected):
            for _ in range(1000):
                d.read()


def test_tension_loop_can_feed_true_tension(sim: GdxSimulator, drv: GdxForceSensor) -> None:
    # A spring tendon: tension = k * stretch; the "axis" moves and the sensor reads it back.
    state = {"x": 0.0}
    sim.force_source = lambda t: 800.0 * state["x"]
    drv.start(0.005)
    for x in np.linspace(0.0, 0.01, 5):
        state["x"] = float(x)
        drv.read_latest()
        assert drv.read().force == pytest.approx(800.0 * x, rel=1e-6, abs=1e-6)


# ------------------------------------------------------------------ vendor backend


def test_vendor_backend_without_godirect(monkeypatch: pytest.MonkeyPatch) -> None:
    from hw_drivers.godirect_vendor import GodirectForceSensor  # noqa: PLC0415

    monkeypatch.setitem(sys.modules, "godirect", None)  # makes the import fail
    with pytest.raises(ConfigError, match="GPL"):
        GodirectForceSensor().connect()


def test_vendor_backend_against_fake_godirect(monkeypatch: pytest.MonkeyPatch) -> None:
    from hw_drivers.godirect_vendor import GodirectForceSensor  # noqa: PLC0415

    class Sensor:
        sensor_units = "N"

        def __init__(self) -> None:
            self.values: list[float] = []

        def clear(self) -> None:
            self.values.clear()

    class Device:
        serial_number = "0X1"

        def __init__(self) -> None:
            self.sensor = Sensor()
            self.n = 0

        def open(self, auto_start=False) -> bool:
            return True

        def enable_sensors(self, s) -> None:
            assert s == [1]

        def get_sensor(self, i):
            return self.sensor

        def start(self, period=None) -> bool:
            assert period == 10
            return True

        def read(self, timeout=5000) -> bool:
            self.n += 1
            self.sensor.values += [self.n, self.n + 0.5]
            return True

        def stop(self) -> bool:
            return True

        def close(self) -> None: ...

    class GoDirect:
        def __init__(self, use_ble=True, use_usb=True) -> None: ...
        def list_devices(self):
            return [Device()]

        def quit(self) -> None: ...

    monkeypatch.setitem(sys.modules, "godirect", types.SimpleNamespace(GoDirect=GoDirect))
    with GodirectForceSensor() as d:
        assert isinstance(d, ForceSensor)
        d.start(0.01)
        assert [d.read().force for _ in range(3)] == [1.0, 1.5, 2.0]
        assert d.tare(2) == pytest.approx(2.75)


def test_registry_hook_points_real_driver_at_sim() -> None:
    from hw_drivers.sim.gdx_sim import start_for_config  # noqa: PLC0415

    registry = pytest.importorskip("hw_drivers.registry")
    with start_for_config({"channel": 1, "serial": "0XABC"}, {"bias": 0.25}) as handle:
        with GdxForceSensor(**handle.config) as d:
            d.start(0.01)
            assert d.read().force == pytest.approx(0.25)
            assert d.device_info is not None and d.device_info.serial_number == "0XABC"
        if "hid" in registry.BACKENDS["force"]:
            with (
                registry.start_simulator("force", "hid") as h2,
                registry.create("force", "hid", **h2.config) as d2,
            ):
                assert isinstance(d2, GdxForceSensor) and d2.connected
    assert not handle.device.plugged


def test_read_latest_keeps_the_good_sample_when_a_garbled_packet_follows():
    """A garbled packet met while draining is skipped, not raised over a good sample.

    The firmware's clock is the test's, so the queue is exactly: three good samples, then a
    garbled one; every sample's force is distinct (100 N/s ramp), so the value read says
    which sample it was, and the protocol error count says the garbled one was reached."""
    from hw_drivers.godirect_hid import GdxForceSensor  # noqa: PLC0415
    from hw_drivers.sim.gdx_sim import GdxSimulator  # noqa: PLC0415

    now = [0.0]
    sim = GdxSimulator(force_source=lambda t: 100.0 * t, clock=lambda: now[0])
    with GdxForceSensor(device_factory=sim.device_factory) as drv:
        drv.start(0.01)
        now[0] += 0.01
        assert drv.read().force == pytest.approx(1.0, abs=1e-5)  # the sample at 10 ms
        now[0] += 0.03
        sim.generate()  # 20, 30, 40 ms: good
        sim.garble(1, "nan")
        now[0] += 0.01
        sim.generate()  # 50 ms: garbled, last in the queue
        errors = drv.protocol_errors
        assert drv.read_latest(timeout=1.0).force == pytest.approx(4.0, abs=1e-5)
        assert drv.protocol_errors == errors + 1


def test_read_latest_takes_what_is_waiting_without_waiting_for_more():
    """The drain after the first sample reads in hidapi's non-blocking mode (returns at once
    when nothing more is queued) and leaves the device blocking again: a timed poll there
    held every sample for its timeout and cost the reader a wake per sample.

    The simulated firmware's clock is the test's: exactly three samples are queued, none
    comes while the driver drains, so every read after them finds nothing."""
    now = [0.0]
    sim = GdxSimulator(force_source=lambda t: 100.0 * t, clock=lambda: now[0])
    reads: list[tuple[int, bool]] = []  # (timeout_ms, non-blocking) of each read

    def recording_device():
        dev = sim.device_factory()
        real_read = dev.read

        def read(max_length: int, timeout_ms: int = 0) -> list[int]:
            reads.append((timeout_ms, dev._nonblocking))
            return real_read(max_length, timeout_ms)

        dev.read = read
        return dev

    with GdxForceSensor(device_factory=recording_device) as drv:
        drv.start(0.01)
        now[0] += 0.03
        sim.generate()  # 10, 20, 30 ms
        reads.clear()
        assert drv.read_latest(timeout=1.0).force == pytest.approx(3.0, abs=1e-5)
        first_timed = reads.pop(0)
        assert first_timed[1] is False and first_timed[0] >= 1  # the wait for a first sample
        assert reads and all(r == (0, True) for r in reads), reads
        assert len(reads) == 3  # the two samples behind it, then one read finding nothing
        assert drv._dev._nonblocking is False  # blocking again for the next read()


def test_a_device_unplugged_while_draining_is_reported_as_disconnected():
    now = [0.0]
    sim = GdxSimulator(force_source=lambda t: 1.0, clock=lambda: now[0])
    with GdxForceSensor(device_factory=sim.device_factory) as drv:
        drv.start(0.01)
        now[0] += 0.02
        sim.generate()
        dev = drv._dev

        def unplugged(v: int) -> int:
            raise OSError("device disconnected")

        dev.set_nonblocking = unplugged
        with pytest.raises(DeviceDisconnected, match="unplugged"):
            drv.read_latest(timeout=1.0)
        assert drv._dev is None and not drv.connected
