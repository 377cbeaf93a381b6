"""FBGS Shape Sensing client against the loopback TCP simulator (real driver code)."""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hw_drivers.errors import ConfigError, DeviceDisconnected, DriverTimeout, ProtocolError
from hw_drivers.fbgs import (
    CURVATURE_LABEL,
    FbgsFrame,
    FbgsShapeSensor,
    FiberMapping,
    FrameReader,
    fiber_to_base,
    parse_frame,
    rotation_from_rpy,
    tangent_frames,
)
from hw_drivers.interfaces import ShapeSensor
from hw_drivers.sim.fbgs_sim import (
    FbgsSimulator,
    arc_shape,
    build_frame,
    fiber_points,
    start_simulator,
)

pytestmark = pytest.mark.timeout(60)

R = rotation_from_rpy(0.4, -0.3, 1.2)
T = (0.012, -0.031, 0.05)
OFFSET = 0.0525  # lead-in, not a multiple of the 1 mm point spacing
L = 0.16
KAPPA = 6.0
GRID = np.linspace(0.0, L, 41)


def true_on(
    grid: np.ndarray, length: float = L, kappa: float = KAPPA, phi: float = 0.7
) -> np.ndarray:
    """Closed-form constant-curvature arc (independent of the simulator's sampling)."""
    r = (1 - np.cos(kappa * grid)) / kappa
    return np.column_stack([r * math.cos(phi), r * math.sin(phi), np.sin(kappa * grid) / kappa])


@pytest.fixture
def sim():
    with FbgsSimulator(
        arc_shape(L, KAPPA, 0.7, n=1601), rotation=R, translation=T, arc_offset=OFFSET,
        rate_hz=200, noise_std=2e-4, seed=1,
    ) as s:  # fmt: skip
        yield s


@pytest.fixture
def drv(sim: FbgsSimulator):
    d = FbgsShapeSensor(port=sim.port, rotation=R, translation=T, arc_offset=OFFSET, grid=GRID)
    d.connect()
    yield d
    d.close()


def sample_body(n_points: int = 30, n_gratings: int = 5) -> bytes:
    pts = np.column_stack([np.zeros(n_points), np.zeros(n_points), np.arange(n_points) * 0.1])
    return build_frame(7, pts, n_gratings=n_gratings)


# ------------------------------------------------------------------ parser


def test_parse_frame_fields() -> None:
    f = parse_frame(sample_body())
    assert isinstance(f, FbgsFrame) and f.sample == 7
    assert len(f.channels) == 4 and all(len(c.wavelengths) == 5 for c in f.channels)
    assert f.channels[0].errors == (0, 0, 0, 0)
    (s,) = f.sensors
    assert s.curvature.shape == (5,) and s.angle.shape == (5,)
    assert s.points_cm.shape == (30, 3) and s.points_cm[-1, 2] == pytest.approx(2.9)


def _with_tokens(body: bytes, edit) -> bytes:
    toks = body.decode().rstrip("\r\n").split("\t")
    edit(toks)
    return "\t".join(toks).encode()


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.__setitem__(3, "x"), "channel count"),
        (lambda t: t.__setitem__(3, "300"), "channel count"),
        (lambda t: t.__setitem__(-1, "nan"), "decimal"),
        (lambda t: t.__setitem__(-1, "1_0"), "decimal"),
        (lambda t: t.__setitem__(-1, "1e999"), "range"),
        # the characters of a decimal number, but none: float() refuses them in the block
        (lambda t: t.__setitem__(-1, "1e"), "decimal"),
        (lambda t: t.__setitem__(-1, "-"), "decimal"),
        (lambda t: t.__setitem__(-1, "1.2.3"), "decimal"),
        (lambda t: t.__setitem__(-1, "+-1"), "decimal"),
        # what float() reads but the protocol does not send
        (lambda t: t.__setitem__(-1, "infinity"), "decimal"),
        (lambda t: t.__setitem__(-1, " 1"), "decimal"),
        (lambda t: t.__setitem__(-1, "0x1F"), "decimal"),
        (lambda t: t.pop(), "ended|fields left"),
        (lambda t: t.append("extra"), "end of frame"),
        (lambda t: t.__setitem__(t.index(CURVATURE_LABEL), "Curv"), "end of frame"),
        (lambda t: t.__setitem__(t.index("Shape y [cm]") + 1, "29"), "points"),
        (lambda t: t.__setitem__(t.index("Angle [rad]"), "1.0"), "label"),
        (lambda t: t.__setitem__(0, ""), "date"),
    ],
)
def test_parse_frame_strict(edit, match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        parse_frame(_with_tokens(sample_body(), edit))


def test_parse_frame_caps_and_encoding() -> None:
    with pytest.raises(ProtocolError, match="bytes"):
        parse_frame(b"")
    with pytest.raises(ProtocolError, match="bytes"):
        parse_frame(sample_body(), max_bytes=100)
    with pytest.raises(ProtocolError, match="ASCII"):
        parse_frame(sample_body().replace(b"Angle", b"\xc3\xa4ngle"))


def test_frame_reader_prefix_caps() -> None:
    r = FrameReader(max_bytes=1000)
    body = sample_body(3, 1)
    r.feed(struct.pack(">i", len(body)) + body + struct.pack(">i", len(body)))
    assert r.next_payload() == body
    assert r.next_payload() is None
    r.clear()
    for bad in (0, -1, 1001):
        r.feed(struct.pack(">i", bad))
        with pytest.raises(ProtocolError, match="prefix"):
            r.next_payload()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_fuzz_parse_random_bytes(data: bytes) -> None:
    with contextlib.suppress(ProtocolError):
        assert isinstance(parse_frame(data), FbgsFrame)


_TOKEN = st.one_of(
    st.sampled_from(["0", "1", "2", "4", "-1", "3.5", "nan", "", "Curvature [1/cm]", "lbl", "1e5"]),
    st.text(alphabet="0123456789.-+eE", max_size=6),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_TOKEN, max_size=60))
def test_fuzz_parse_token_soup(tokens: list[str]) -> None:
    with contextlib.suppress(ProtocolError):
        assert isinstance(
            parse_frame("\t".join(["01/01/2024", "10:00:00", *tokens]).encode()), FbgsFrame
        )


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 3), st.integers(2, 12), st.data())
def test_fuzz_truncated_valid_frames(n_gratings: int, n_points: int, data) -> None:
    body = sample_body(n_points, n_gratings)
    cut = data.draw(st.integers(0, len(body)))
    try:
        f = parse_frame(body[:cut])
    except ProtocolError:
        return
    # a cut before the first sensor or inside the very last number leaves a valid frame
    assert not f.sensors or f.sensors[0].points_cm.shape == (n_points, 3)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=64), max_size=10), st.data())
def test_fuzz_frame_reader_chunks(payloads: list[bytes], data) -> None:
    """However the stream is cut into reads, the reader gives back exactly the framed
    payloads, in order, and nothing more."""
    stream = b"".join(struct.pack(">i", len(p)) + p for p in payloads)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=12)))
    chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True)]
    r = FrameReader(max_bytes=64)
    got = []
    for c in chunks:
        r.feed(c)
        while (p := r.next_payload()) is not None:
            got.append(p)
    assert got == payloads
    r.feed(struct.pack(">i", 65))  # one byte over the cap: framing lost, buffer cleared
    with pytest.raises(ProtocolError, match="prefix"):
        r.next_payload()
    assert r.next_payload() is None


# ------------------------------------------------------------------ geometry


@settings(max_examples=100, deadline=None)
@given(
    st.tuples(*[st.floats(-math.pi, math.pi)] * 3),
    st.tuples(*[st.floats(-1, 1)] * 3),
)
def test_mapping_inverse_roundtrip(rpy, t) -> None:
    m = FiberMapping(rotation=rotation_from_rpy(*rpy), translation=np.array(t))
    p = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    assert np.allclose(m.to_base(m.to_fiber(p)), p, atol=1e-12)


def test_tangent_frames_of_an_arc_are_its_exact_tangents():
    kappa = 8.0
    s = np.linspace(0.0, 0.16, 81)
    pts = np.column_stack([np.zeros_like(s), (1 - np.cos(kappa * s)) / kappa,
                           np.sin(kappa * s) / kappa])
    rot = tangent_frames(pts, half_window=3)
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(rot), 1.0)
    tangent = np.column_stack([np.zeros_like(s), np.sin(kappa * s), np.cos(kappa * s)])
    assert np.allclose(rot[3:-3, :, 2], tangent[3:-3], atol=1e-12)  # symmetric chords: exact
    assert np.allclose(rot[:, 0, :], [[1.0, 0.0, 0.0]] * len(s), atol=1e-12)  # no twist
    assert np.allclose(tangent_frames(-pts)[5], np.diag([1.0, -1.0, -1.0]), atol=0.2)


def test_mapping_validation() -> None:
    with pytest.raises(ConfigError, match="orthonormal"):
        FiberMapping(rotation=np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(ConfigError, match="orthonormal"):
        FiberMapping(rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ConfigError, match="arc_offset"):
        FiberMapping(arc_offset=-0.01)
    with pytest.raises(ConfigError, match="translation"):
        FiberMapping(translation=np.array([0.0, 1.0]))
    with pytest.raises(ConfigError, match="grid"):
        FbgsShapeSensor(grid=[0.0, 0.02, 0.01])
    with pytest.raises(ConfigError, match="not both"):
        FbgsShapeSensor(rotation=np.eye(3), rotation_rpy=(0, 0, 0))


def test_fiber_to_base_offset_and_resampling_analytic() -> None:
    # Fiber frame = base frame rotated/translated; fiber points written directly (no sim).
    m = FiberMapping(rotation=R, translation=np.array(T), arc_offset=OFFSET)
    s_f = np.arange(0, OFFSET + L + 1e-3, 1e-3)
    sb = s_f - OFFSET
    base = np.where(sb[:, None] >= 0, true_on(np.clip(sb, 0, None)), 0.0)
    base[sb < 0] = np.column_stack([0 * sb, 0 * sb, sb])[sb < 0]  # straight lead-in along z
    pts_cm = m.to_fiber(base) * 100
    s, pos = fiber_to_base(pts_cm, m, GRID)
    assert np.array_equal(s, GRID)
    # linear interpolation of a 1 mm chord polygon: error <= kappa h^2 / 8
    assert np.abs(pos - true_on(GRID)).max() < KAPPA * 1e-6 / 8 + 1e-12
    s_raw, pos_raw = fiber_to_base(pts_cm, m)
    # the base point is interpolated across the lead-in/arc joint: error <= kappa h^2 / 8
    assert s_raw[0] == 0.0 and np.allclose(pos_raw[0], 0.0, atol=KAPPA * 1e-6 / 8)
    assert np.allclose(np.diff(s_raw[1:]), 1e-3)
    with pytest.raises(ConfigError, match="grid reaches"):
        fiber_to_base(pts_cm, m, np.array([0.0, L + 0.01]))
    with pytest.raises(ConfigError, match="does not reach"):
        fiber_to_base(pts_cm[:10], m)


def test_sim_fiber_points_match_mapping() -> None:
    m = FiberMapping(rotation=R, translation=np.array(T), arc_offset=OFFSET)
    s, p = arc_shape(L, KAPPA, 0.7, n=1601)()
    fp = fiber_points(s, p, m)
    assert fp.shape[0] >= round((OFFSET + L) / 1e-3) + 1
    back = m.to_base(fp)
    # lead-in straight back along the base tangent (estimated from the first 0.1 mm chord)
    assert np.allclose(back[0], [0.0, 0.0, -OFFSET], atol=KAPPA * 1e-4 / 2 * OFFSET)


# ------------------------------------------------------------------ against the simulator


def test_measured_shape_matches_truth_at_noise_level(
    sim: FbgsSimulator, drv: FbgsShapeSensor
) -> None:
    assert isinstance(drv, ShapeSensor)
    errs = []
    for _ in range(10):
        f = drv.read()
        assert np.array_equal(f.arc_length, GRID) and f.positions.shape == (GRID.size, 3)
        errs.append(f.positions - true_on(GRID))
    e = np.stack(errs)
    noise = sim.noise_std
    assert np.abs(e).max() < 5 * noise
    # OFFSET puts every grid point halfway between two fiber points, so interpolation
    # averages two independent noisy points: rms = noise * sqrt(0.5^2 + 0.5^2)
    assert np.sqrt(np.mean(e**2)) == pytest.approx(noise * math.sqrt(0.5), rel=0.2)
    assert abs(e.mean()) < 0.2 * noise  # no bias left: transform and offset are right


def test_raw_points_from_base(sim: FbgsSimulator) -> None:
    with FbgsShapeSensor(port=sim.port, rotation=R, translation=T, arc_offset=OFFSET) as d:
        f = d.read()
    assert f.arc_length[0] == 0.0 and f.arc_length[-1] >= L - 1e-3
    assert np.abs(f.positions[0]).max() < 5 * sim.noise_std
    assert np.abs(f.positions - true_on(f.arc_length)).max() < 5 * sim.noise_std + 1e-4


def test_wrong_offset_is_visible(sim: FbgsSimulator) -> None:
    with FbgsShapeSensor(
        port=sim.port, rotation=R, translation=T, arc_offset=OFFSET - 0.01, grid=GRID
    ) as d:
        err = np.abs(d.read().positions - true_on(GRID)).max()
    assert err > 20 * sim.noise_std  # the check above would catch a mapping mistake


def test_read_latest_skips_queued_frames(sim: FbgsSimulator, drv: FbgsShapeSensor) -> None:
    first = drv.read().sample
    assert sim.wait_frames(sim.frames_sent + 6)
    latest = drv.read_latest().sample
    assert latest >= first + 5
    assert drv.read().sample > latest


def test_idle_clients_do_not_thin_the_stream(sim: FbgsSimulator, drv: FbgsShapeSensor) -> None:
    """50 clients that connect and never read: the driver still gets every frame the
    interrogator samples (one sample per period for all clients: consecutive numbers), and
    the idle ones are not sent more than their backlog (per-client frames cut the stream
    from ~50 to ~14 frames/s on the simulated rig)."""
    idle = [socket.create_connection(("127.0.0.1", sim.port)) for _ in range(50)]
    try:
        assert sim.wait_connections(51)
        drv.read_latest()
        samples = [drv.read().sample for _ in range(150)]
        assert np.all(np.diff(samples) == 1), np.diff(samples)
    finally:
        for s in idle:
            s.close()


def test_timeout_when_stalled(sim: FbgsSimulator, drv: FbgsShapeSensor) -> None:
    drv.read()
    sim.stall()
    with pytest.raises(DriverTimeout):
        for _ in range(1000):  # frames sent before the stall may still be handed out first
            drv.read(0.1)
    sim.stall(False)
    assert drv.read().positions.shape == (GRID.size, 3)


def test_dropped_socket_then_reconnect(sim: FbgsSimulator, drv: FbgsShapeSensor) -> None:
    drv.read()
    sim.drop_connections()
    with pytest.raises(DeviceDisconnected):
        for _ in range(1000):  # frames already buffered may still be handed out first
            drv.read()
    assert not drv.connected
    with pytest.raises(DeviceDisconnected, match="not connected"):
        drv.read(0.05)
    drv.reconnect()
    assert sim.wait_connections(2)
    assert drv.read().positions.shape == (GRID.size, 3)


def test_no_server_and_backoff_gives_up() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens here once closed
    d = FbgsShapeSensor(port=port, reconnect_backoff=(0.001, 0.004))
    with pytest.raises(DeviceDisconnected, match="cannot connect"):
        d.connect()
    with pytest.raises(DeviceDisconnected):
        d.reconnect(attempts=3)
    d.close()
    d.close()


@pytest.mark.parametrize("kind", ["length", "huge", "fields", "nan", "binary", "count", "truncate"])
def test_garbled_frames_typed_error_then_recovery(
    sim: FbgsSimulator, drv: FbgsShapeSensor, kind: str
) -> None:
    drv.read()
    sim.garble(1, kind)  # type: ignore[arg-type]
    errors, good = 0, 0
    for _ in range(30):
        try:
            drv.read()
            good += 1
        except ProtocolError:
            errors += 1
        except DeviceDisconnected:
            drv.reconnect()  # framing lost (bad prefix): the driver dropped the stream
        if errors and good >= 3:
            break
    assert errors >= 1 and good >= 3
    assert drv.protocol_errors >= 1


def test_missing_sensor_index(sim: FbgsSimulator) -> None:
    with (
        FbgsShapeSensor(port=sim.port, sensor_index=1) as d,
        pytest.raises(ProtocolError, match="sensors"),
    ):
        d.read()


def test_start_simulator_gives_driver_config() -> None:
    ctx = start_simulator(
        shape_fn=arc_shape(0.1, 0.0), arc_offset=0.02, rotation_rpy=(0.0, 0.5, 0.0)
    )
    with ctx as conn, FbgsShapeSensor(**conn, grid=[0.0, 0.05, 0.1]) as d:
        f = d.read()
        assert np.allclose(f.positions, [[0, 0, 0], [0, 0, 0.05], [0, 0, 0.1]], atol=1e-6)
        ctx.simulator.drop_connections()
        with pytest.raises(DeviceDisconnected):
            for _ in range(1000):
                d.read()


# the project's hang guard (300 s), not this module's 60 s: in a fresh clone the first model
# solves of the test run are here, and compile the kernels (45-50 s on a quiet 2-core
# machine, twice that beside another suite; the last CI timed out in the compile)
@pytest.mark.timeout(300)
def test_the_simulated_rigs_true_shape_drives_the_simulator() -> None:
    """The FBGS server encodes the one simulated truth (hw_drivers.sim.rig.SimRig)."""
    from hw_drivers.sim.rig import SimRig  # noqa: PLC0415
    from tdct_model import load_params  # noqa: PLC0415

    rig = SimRig(load_params())
    rig.set_tendon_position(0, 0.001)
    rig.set_depth(0.08)
    s, p = rig.shape()
    grid = np.linspace(0.0, s[-1], 17)
    with (
        FbgsSimulator(rig.shape, arc_offset=0.03, noise_std=1e-4, rate_hz=100) as sim,
        FbgsShapeSensor(port=sim.port, arc_offset=0.03, grid=grid) as d,
    ):
        f = d.read()
    truth = np.column_stack([np.interp(grid, s, p[:, i]) for i in range(3)])
    assert np.abs(f.positions - truth).max() < 5e-4 + 1e-5


def test_registry_hook_points_real_driver_at_sim() -> None:
    from hw_drivers.sim.fbgs_sim import start_for_config  # noqa: PLC0415

    registry = pytest.importorskip("hw_drivers.registry")
    cfg = {"arc_offset": 0.02, "rotation_rpy": [0.1, 0.2, 0.3], "translation": [0.0, 0.01, 0.0]}
    opts = {"shape_fn": arc_shape(0.1, 4.0), "rate_hz": 100}
    with (
        start_for_config(cfg, opts) as handle,
        FbgsShapeSensor(**handle.config, grid=[0.0, 0.1]) as d,
    ):
        assert np.allclose(d.read().positions, arc_shape(0.1, 4.0)()[1][[0, -1]], atol=1e-6)
        assert handle.device.frames_sent >= 1
    if "fbgs_tcp" in registry.BACKENDS["shape"]:
        with (
            registry.start_simulator("shape", "fbgs_tcp", **cfg) as h2,
            registry.create("shape", "fbgs_tcp", **h2.config) as d2,
        ):
            assert isinstance(d2, FbgsShapeSensor) and d2.read().sample >= 1


# ------------------------------------------------------------------ stamps


@pytest.mark.parametrize("source", ["device", "receipt"])
def test_a_frame_late_on_the_wire_keeps_its_measurement_stamp(
    sim: FbgsSimulator, source: str
) -> None:
    """Frames on time, then each sent 0.3 s after the interrogator measured it (a congested
    link): with device stamps each frame keeps the time it was measured, 0.3 s before this
    driver read it; receipt stamps say "now" (what a closed loop judging 'shapes measured
    after the actuators arrived' must not be told)."""
    with FbgsShapeSensor(port=sim.port, rotation=R, translation=T, arc_offset=OFFSET,
                         grid=GRID, stamp_source=source) as d:
        for _ in range(40):  # 0.2 s of frames on time: the clock's offset
            d.read()
        sim.delay(0.3)
        # frames after the next one are measured with the delay on (the producer may have
        # read the old delay for the frame it is building now)
        late_from = sim.sample + 1
        lags = []
        while len(lags) < 20:
            f = d.read()
            if f.sample > late_from:
                lags.append(time.monotonic() - f.stamp)
        sim.delay(0.0)  # the frames still delayed go first, then the new ones, in order
        samples = [d.read().sample for _ in range(40)]
    assert np.all(np.diff(samples) > 0), samples
    assert d.clock.resets == 0  # (frames out of order would look like a clock set back)
    if source == "receipt":
        assert max(lags) < 0.1  # the test can tell the two apart
        return
    assert min(lags) > 0.25, lags
    assert d.device_time_errors == 0 and d.stamp_problem is None
    assert d.clock.latency > 0.25


def test_a_device_time_the_format_cannot_read_is_stamped_at_receipt_and_said(
    sim: FbgsSimulator,
) -> None:
    with FbgsShapeSensor(port=sim.port, grid=[0.0, 0.05],
                         device_time_format="%Y-%m-%dT%H:%M:%S") as d:
        before = time.monotonic()
        f = d.read()
    assert f.stamp >= before
    assert d.device_time_errors == 1
    assert "unreadable" in d.stamp_problem and "stamped at receipt" in d.stamp_problem


@pytest.mark.parametrize(("field", "value"), [("stamp_source", "gps"),
                                              ("device_time_format", "dd/mm/yyyy"),
                                              ("clock_window", 0.0)])
def test_bad_stamp_settings_are_refused_by_name(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        FbgsShapeSensor(**{field: value})
