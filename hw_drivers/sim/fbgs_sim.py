"""Simulated FBGS Shape Sensing server: a loopback asyncio TCP server emitting real frames.

The server runs in a background thread with its own event loop, binds ``port=0`` by default
and reports the port it got. Every connected client receives frames at ``rate_hz`` of the
"true" shape given by ``shape_fn() -> (s, positions)`` (arc length from the robot base and
(N, 3) points in ``tdct_base``, m). For each frame the simulator does what the real rig does
in reverse of :class:`hw_drivers.fbgs.FbgsShapeSensor`: it prepends the fiber's straight
lead-in of ``arc_offset`` m before the base, samples the fiber every 1 mm, maps the points
into the fiber frame with the inverse of the configured transform, converts to cm, adds
Gaussian noise and writes the length-prefixed tab-separated frame::

    with FbgsSimulator(shape_fn=arc_shape(0.16, 5.0), arc_offset=0.05) as sim:
        drv = FbgsShapeSensor(port=sim.port, arc_offset=0.05)

Faults on command: :meth:`drop_connections`, :meth:`stall`, :meth:`set_rate` and
:meth:`garble`.
The simulated rig's truth (:class:`hw_drivers.sim.rig.SimRig`) is one ``shape_fn``: this
module only encodes a shape on the wire; it computes none.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as _dt
import math
import random
import struct
import threading
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hw_drivers.fbgs_codec import CURVATURE_LABEL
from hw_drivers.fbgs_geometry import POINT_SPACING, FiberMapping, rotation_from_rpy

# bytes queued for a client beyond which it gets no new frame (it is not reading: ~20 frames)
MAX_BACKLOG = 256 * 1024

__all__ = [
    "FbgsSimulator",
    "FrameGarble",
    "arc_shape",
    "build_frame",
    "fiber_points",
    "start_simulator",
]

FrameGarble = Literal["length", "huge", "fields", "nan", "binary", "count", "truncate"]
ShapeFn = Callable[[], tuple[ArrayLike, ArrayLike]]


def arc_shape(
    length: float = 0.16, curvature: float = 5.0, phi: float = 0.0, n: int = 161
) -> ShapeFn:
    """Constant-curvature arc from the base along +z, bending in the plane at angle ``phi``
    from +x about z. ``curvature`` in 1/m (0 gives a straight line)."""
    s = np.linspace(0.0, length, n)
    if abs(curvature) < 1e-12:
        r_xy = np.zeros_like(s)
        z = s
    else:
        r_xy = (1.0 - np.cos(curvature * s)) / curvature
        z = np.sin(curvature * s) / curvature
    pos = np.column_stack([r_xy * math.cos(phi), r_xy * math.sin(phi), z])
    return lambda: (s, pos)


def fiber_points(
    s: ArrayLike, positions: ArrayLike, mapping: FiberMapping, *, spacing: float = POINT_SPACING
) -> NDArray[np.float64]:
    """Fiber-frame points (m), ``spacing`` apart from the fiber's start, of a base-frame shape.

    The lead-in (``mapping.arc_offset`` m before the base) is straight along the base tangent.
    """
    s = np.asarray(s, dtype=np.float64)
    p = np.asarray(positions, dtype=np.float64)
    if s.ndim != 1 or p.shape != (s.size, 3) or s.size < 2:
        msg = f"shape_fn must give s (N,) and positions (N, 3), N >= 2: {s.shape}, {p.shape}"
        raise ValueError(msg)
    off = mapping.arc_offset
    total = off + (s[-1] - s[0])
    n = math.ceil(total / spacing - 1e-9) + 1  # the fiber reaches (just) past the tip
    s_f = np.arange(n) * spacing
    t0 = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    t1 = (p[-1] - p[-2]) / np.linalg.norm(p[-1] - p[-2])
    out = np.empty((n, 3))
    q = s_f - off + s[0]
    for i in range(3):
        out[:, i] = np.interp(q, s, p[:, i])
    lead = q < s[0]
    out[lead] = p[0] - (s[0] - q[lead])[:, None] * t0
    tail = q > s[-1]
    out[tail] = p[-1] + (q[tail] - s[-1])[:, None] * t1
    return mapping.to_fiber(out)


def build_frame(
    sample: int,
    points_cm: NDArray[np.float64],
    *,
    n_gratings: int = 16,
    channels: int = 4,
    stamp: _dt.datetime | None = None,
    fmt: str = "%.6f",
) -> bytes:
    """One FBGS frame body (no length prefix) for a single sensor."""
    stamp = stamp or _dt.datetime.now()
    def nums(values) -> str:  # one % over the tuple: the frame's hot path (~1000 numbers)
        values = tuple(np.asarray(values, dtype=float).ravel().tolist())
        return "\t".join([fmt] * len(values)) % values

    f = [stamp.strftime("%d/%m/%Y"), stamp.strftime("%H:%M:%S.%f")[:-3], str(sample), str(channels)]
    g = np.arange(n_gratings)
    for c in range(channels):
        f += [str(c + 1), str(n_gratings), "0", "0", "0", "0"]
        if n_gratings:
            f += [nums(1530.0 + 2.5 * g + 0.1 * c), nums(-20.0 - 0.1 * g)]
    # curvature magnitude (1/cm) from the points, sampled at the grating positions
    n = len(points_cm)
    d2 = np.zeros(n)
    if n >= 3:
        h = POINT_SPACING * 100  # cm
        acc = (points_cm[2:] - 2 * points_cm[1:-1] + points_cm[:-2]) / h**2
        d2[1:-1] = np.linalg.norm(acc, axis=1)
    idx = np.linspace(0, n - 1, n_gratings).astype(int)
    f.append(CURVATURE_LABEL)
    if n_gratings:
        f.append(nums(d2[idx]))
    f.append("Angle [rad]")
    if n_gratings:
        f.append(nums(np.zeros(n_gratings)))
    for ax, label in enumerate(("Shape x [cm]", "Shape y [cm]", "Shape z [cm]")):
        f += [label, str(n)]
        if n:
            f.append(nums(points_cm[:, ax]))
    return ("\t".join(f) + "\r\n").encode("ascii")


class FbgsSimulator:
    """Loopback FBGS Shape Sensing server. Use as a context manager or call start()/stop().

    Args:
        shape_fn: ``() -> (s, positions)`` true shape in ``tdct_base`` (m); called per frame.
        rotation / rotation_rpy, translation, arc_offset: the fiber -> base mapping the
            *driver* is configured with; the simulator applies its inverse.
        rate_hz: frames per second per client.
        noise_std: Gaussian noise on each point coordinate, m.
        n_gratings, channels: FBG channel layout written in each frame.
        host, port: bind address (port 0: any free port, see :attr:`port`).
    """

    def __init__(
        self,
        shape_fn: ShapeFn | None = None,
        *,
        rotation: ArrayLike | None = None,
        rotation_rpy: Sequence[float] | None = None,
        translation: ArrayLike = (0.0, 0.0, 0.0),
        arc_offset: float = 0.0,
        rate_hz: float = 50.0,
        noise_std: float = 0.0,
        seed: int = 0,
        n_gratings: int = 16,
        channels: int = 4,
        host: str = "127.0.0.1",
        port: int = 0,
    ) -> None:
        if rotation_rpy is not None:
            rotation = rotation_from_rpy(*rotation_rpy)
        self.mapping = FiberMapping(
            rotation=np.eye(3) if rotation is None else np.asarray(rotation, float),
            translation=np.asarray(translation, float),
            arc_offset=arc_offset,
        )
        if not rate_hz > 0:
            msg = f"rate_hz must be > 0, got {rate_hz}"
            raise ValueError(msg)
        self.shape_fn: ShapeFn = shape_fn or arc_shape()
        self.rate_hz = float(rate_hz)
        self.noise_std = float(noise_std)
        self.n_gratings, self.channels = n_gratings, channels
        self.host = host
        self._req_port = port
        self.port = 0
        self._rng = np.random.default_rng(seed)
        self._prng = random.Random(seed)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._producer: asyncio.Future | None = None
        self._ready = threading.Event()
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self._stalled = False
        self._delay = 0.0  # s between a frame's measurement and its write
        self._delayed_until = 0.0  # loop time of the last delayed write scheduled
        self._delayed: deque[bytes] = deque()  # frames measured, not yet written (in order)
        self._garble: deque[FrameGarble] = deque()
        self.frames_sent = 0
        self.connections = 0  # clients accepted so far
        self.sample = 0
        self.last_true: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> FbgsSimulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> int:
        """Start the server thread; returns the bound port."""
        if self._thread is not None:
            return self.port
        self._ready.clear()
        self._thread = threading.Thread(target=self._run, name="sim-fbgs", daemon=True)
        self._thread.start()
        if not self._ready.wait(5.0) or self._error is not None:
            msg = f"FBGS simulator failed to start: {self._error}"
            raise RuntimeError(msg)
        return self.port

    def stop(self) -> None:
        """Close every client and the server, end the thread. Safe to call twice."""
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5.0)
        self._thread = None
        self._loop = None

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self._loop = loop
        try:
            self._server = loop.run_until_complete(
                asyncio.start_server(self._client, self.host, self._req_port)
            )
            self.port = self._server.sockets[0].getsockname()[1]
        except OSError as exc:
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            loop.run_forever()
        finally:
            for w in list(self._writers):
                w.transport.abort()
            self._server.close()
            tasks = asyncio.all_tasks(loop)
            for t in tasks:
                t.cancel()
            loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
            loop.run_until_complete(self._server.wait_closed())
            loop.close()

    # ------------------------------------------------------------------ faults
    def drop_connections(self) -> None:
        """Reset every client connection now (the server keeps listening)."""
        loop = self._loop
        if loop is None:
            return
        done = threading.Event()

        def _abort() -> None:
            for w in list(self._writers):
                w.transport.abort()
            self._writers.clear()
            done.set()

        loop.call_soon_threadsafe(_abort)
        done.wait(5.0)

    def stall(self, on: bool = True) -> None:
        """Stop (or resume) sending frames while keeping connections open."""
        with self._lock:
            self._stalled = on

    def delay(self, seconds: float = 0.0) -> None:
        """Send each frame ``seconds`` after it was measured (a congested link, a lagging
        interrogator PC): built and stamped when measured, as ever, written later, to the
        clients then connected that keep up; 0 = at once (after the frames still delayed).
        The frames keep their order; ``frames_sent`` counts them when measured."""
        if not (math.isfinite(seconds) and seconds >= 0):
            msg = f"delay must be a finite number of seconds >= 0, got {seconds!r}"
            raise ValueError(msg)
        with self._lock:
            self._delay = float(seconds)

    def _send_delayed(self) -> None:
        """Write the oldest delayed frame (one timer per frame, this FIFO keeps their order:
        asyncio runs timers due at one time in no set order) to every client that keeps up
        (its backlog at most :data:`MAX_BACKLOG`, as in :meth:`_produce`)."""
        chunk = self._delayed.popleft()
        for w in list(self._writers):
            if not w.is_closing() and w.transport.get_write_buffer_size() <= MAX_BACKLOG:
                with contextlib.suppress(ConnectionError, RuntimeError):
                    w.write(chunk)

    def set_rate(self, rate_hz: float) -> None:
        """Send frames at ``rate_hz`` from the next frame on (a throttled interrogator)."""
        if not rate_hz > 0:
            msg = f"rate_hz must be > 0, got {rate_hz}"
            raise ValueError(msg)
        with self._lock:
            self.rate_hz = float(rate_hz)

    def garble(self, count: int = 1, kind: FrameGarble = "fields") -> None:
        """Corrupt the next ``count`` frames sent (to any client)."""
        with self._lock:
            self._garble.extend([kind] * count)

    def wait_frames(self, n: int, timeout: float = 5.0) -> bool:
        """Block until ``n`` frames in total have been sent (event-driven)."""
        with self._cv:
            return self._cv.wait_for(lambda: self.frames_sent >= n, timeout)

    def wait_connections(self, n: int, timeout: float = 5.0) -> bool:
        """Block until ``n`` clients in total have been accepted."""
        with self._cv:
            return self._cv.wait_for(lambda: self.connections >= n, timeout)

    # ------------------------------------------------------------------ frames
    def make_frame(self) -> bytes:
        """The next frame body of the true shape (no prefix, not garbled)."""
        s, pos = self.shape_fn()
        s = np.asarray(s, float)
        pos = np.asarray(pos, float)
        self.last_true = (s, pos)
        pts = fiber_points(s, pos, self.mapping) * 100.0
        if self.noise_std > 0:
            pts = pts + self._rng.normal(0.0, self.noise_std * 100.0, pts.shape)
        self.sample += 1
        return build_frame(self.sample, pts, n_gratings=self.n_gratings, channels=self.channels)

    def _corrupt(self, body: bytes, kind: FrameGarble) -> bytes:
        prefix = struct.pack(">i", len(body))
        if kind == "length":
            return struct.pack(">i", -5) + body
        if kind == "huge":
            return struct.pack(">i", 50_000_000) + body
        if kind == "truncate":  # prefix claims the frame, half arrives, next frame follows
            return prefix + body[: len(body) // 2]
        toks = body.decode("ascii").split("\t")
        if kind == "fields":
            del toks[self._prng.randrange(4, len(toks) - 1)]
        elif kind == "nan":
            toks[-3] = "nan"
        elif kind == "count":
            toks[3] = "7"
        elif kind == "binary":
            raw = bytearray(body)
            raw[len(raw) // 2] = 0xFF
            return prefix + bytes(raw)
        new = "\t".join(toks).encode("ascii")
        return struct.pack(">i", len(new)) + new

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """One client: registered for the frames until it closes (what it sends is read and
        ignored). The frames come from one producer for every client."""
        self._writers.add(writer)
        with self._cv:
            self.connections += 1
            self._cv.notify_all()
        if self._producer is None or self._producer.done():
            self._producer = asyncio.ensure_future(self._produce())
        try:
            while not writer.is_closing() and await reader.read(4096):
                pass
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self._writers.discard(writer)
            writer.transport.abort()

    async def _produce(self) -> None:
        """One frame per period, the same to every client, as an interrogator samples once
        for all its clients: a client that does not read (its socket buffer full beyond
        :data:`MAX_BACKLOG`) loses frames, and never slows the others (50 idle connections
        cut a per-client stream from ~50 to ~14 frames/s)."""
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while self._writers:
            with self._lock:
                period = 1.0 / self.rate_hz
                stalled = self._stalled
                delay = self._delay
                late = delay > 0 or loop.time() < self._delayed_until  # (delayed frames wait)
                kind = (self._garble.popleft() if self._garble and not stalled and not late
                        else None)
            if not stalled and late:
                body = self.make_frame()  # measured now, written ``delay`` s later, in order
                with self._cv:
                    self.frames_sent += 1
                    self._cv.notify_all()
                self._delayed_until = max(self._delayed_until, loop.time() + delay)
                self._delayed.append(struct.pack(">i", len(body)) + body)
                loop.call_at(self._delayed_until, self._send_delayed)
            elif not stalled:
                ready = [w for w in self._writers if not w.is_closing()
                         and w.transport.get_write_buffer_size() <= MAX_BACKLOG]
                if ready:
                    body = self.make_frame()
                    data = (
                        self._corrupt(body, kind) if kind else struct.pack(">i", len(body)) + body
                    )
                    with self._cv:  # counted before the write, so a reader never outruns it
                        self.frames_sent += 1
                        self._cv.notify_all()
                    for w in ready:
                        with contextlib.suppress(ConnectionError, RuntimeError):
                            w.write(data)
            next_t = max(next_t + period, loop.time() - period)  # late: no catch-up burst
            await asyncio.sleep(max(0.0, next_t - loop.time()))


class _SimContext:
    """Context manager of :func:`start_simulator`; ``.simulator`` is the running server."""

    def __init__(self, sim: FbgsSimulator) -> None:
        self.simulator = sim

    def __enter__(self) -> dict[str, Any]:
        sim = self.simulator
        sim.start()
        return {
            "host": sim.host,
            "port": sim.port,
            "rotation": sim.mapping.rotation.tolist(),
            "translation": sim.mapping.translation.tolist(),
            "arc_offset": sim.mapping.arc_offset,
        }

    def __exit__(self, *exc: object) -> None:
        self.simulator.stop()


def start_simulator(**cfg: Any) -> _SimContext:
    """Start a simulated FBGS server; the context yields the driver's connection kwargs.

    ``cfg`` are :class:`FbgsSimulator` arguments. Use as
    ``with start_simulator(arc_offset=0.05) as conn: FbgsShapeSensor(**conn, grid=s)``.
    """
    return _SimContext(FbgsSimulator(**cfg))


def start_for_config(config: dict[str, Any], options: dict[str, Any]) -> Any:
    """Registry hook (``hw_drivers.registry.start_simulator("shape", "fbgs_tcp", ...)``).

    The simulator takes the fiber mapping (``rotation``/``rotation_rpy``, ``translation``,
    ``arc_offset``) from the driver ``config``; ``options`` go to :class:`FbgsSimulator`
    (``shape_fn`` the true shape). Returns a ``SimulatorHandle`` (``config`` with ``host``/``port`` of the
    running server, ``device`` the simulator); closing it stops the server.
    """
    from hw_drivers.registry import SimulatorHandle  # noqa: PLC0415  (registry imports us lazily)

    opts = dict(options)
    for key in ("rotation", "rotation_rpy", "translation", "arc_offset"):
        if config.get(key) is not None:
            opts.setdefault(key, config[key])
    sim = FbgsSimulator(**opts)
    sim.start()
    return SimulatorHandle(sim, {**config, "host": sim.host, "port": sim.port}, sim.stop)
