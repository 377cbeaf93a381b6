"""The model node's tip-load estimate: ``shape/measured`` in, ``model/tip_wrench_estimate`` out.

A thin adapter over :func:`tdct_model.load_estimate.estimate_tip_load` (the estimator is
there): on each measured shape, with the actuation the model node last measured, it fits the
tip load and publishes it (geometry_msgs/WrenchStamped, world frame ``tdct_base``, tip force
in N, stamped with the shape's stamp), with its covariance, the fit residual and the rate it
keeps on ``/diagnostics`` (``tdct/model/tip_load_estimate``). It runs on its own thread with
its own callback group, so neither the prediction stream nor the executor waits for it; it
estimates the newest frame (``shapes_per_s`` vs the FBGS rate says whether it keeps up). An
estimate that did not converge (too few points, NaN, unidentifiable, ...) is not published:
the diagnostics say why, and consumers see no new estimate.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np
from geometry_msgs.msg import Vector3, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from tdct_msgs.msg import RobotShape

from tdct_model import TDCTModel
from tdct_model.load_estimate import LoadEstimate, estimate_tip_load
from tdct_model.tensions import clamp_slack_noise

from . import cdr
from .diagnostics import OK, WARN, DiagnosticsUpdater
from .node_support import descriptor
from .rate_watch import RateWatch
from .thread_served import ThreadServedGroup

__all__ = ["LOAD_MODES", "TipLoadEstimator"]

LOAD_MODES = ("mass", "force", "off")
# measured shapes: sensor data, best effort, newest only: when an estimate takes longer than
# the frame period (a loaded machine), the next one is of the newest frame, not a stale one
SHAPE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
ESTIMATE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class TipLoadEstimator:
    """Declares ``estimate_*`` parameters on ``node`` and runs the estimate thread.

    ``actuation()`` returns the latest measured (tensions, depth), either None when unknown.
    """

    def __init__(self, node: Node, model: TDCTModel,
                 actuation: Callable[[], tuple[np.ndarray | None, float | None]],
                 frame: Callable[[], str]) -> None:
        node.declare_parameter("estimate_load", "mass", descriptor(
            "Tip-load estimate from shape/measured: 'mass' (a payload, force along gravity), "
            "'force' (3 components) or 'off'", read_only=True))
        node.declare_parameter("estimate_noise", 2e-4, descriptor(
            "Shape sensor noise per coordinate [m] (the estimate's measurement weight)",
            fmin=1e-7, fmax=0.1, read_only=True))
        node.declare_parameter("estimate_moment", True, descriptor(
            "Fit a tendon-moment nuisance (absorbs a tendon-offset / stiffness model error)",
            read_only=True))
        node.declare_parameter("min_estimate_rate", 20.0, descriptor(
            "Estimates below this rate [Hz] while shape/measured arrives at least this fast "
            "are a WARN on /diagnostics (0 = not watched)", fmin=0.0, fmax=10000.0,
            read_only=True))
        self._mode = str(node.get_parameter("estimate_load").value)
        if self._mode not in LOAD_MODES:
            msg = f"estimate_load must be one of {LOAD_MODES}, got {self._mode!r}"
            raise ValueError(msg)
        self._noise = float(node.get_parameter("estimate_noise").value)
        self._moment = bool(node.get_parameter("estimate_moment").value)
        self._node = node
        self._model = model
        self._actuation = actuation
        self._frame = frame
        self._last: LoadEstimate | None = None
        self._stopping = False
        self._window = (time.monotonic(), 0, 0)  # start, shapes, estimates
        self._rates = (0.0, 0.0)
        self._failures = 0
        self._thread: threading.Thread | None = None
        if self._mode == "off":
            return
        self._group = ThreadServedGroup(node.context)
        self._pub = node.create_publisher(WrenchStamped, "model/tip_wrench_estimate",
                                          ESTIMATE_QOS)
        self._group.subscribe(node, RobotShape, "shape/measured", self._on_shape, SHAPE_QOS,
                              raw=True)  # (read straight from the CDR: cdr.py)
        self._diag = DiagnosticsUpdater(node, "tdct/model/tip_load_estimate", "tdct_model")
        self._diag.update(WARN, "waiting for shape/measured and the actuation", mode=self._mode)
        # estimates slower than the shapes they come from: WARN (judged while shapes arrive
        # at least that fast; 0 = not watched)
        min_rate = float(node.get_parameter("min_estimate_rate").value)
        self._shapes_in = RateWatch("shape/measured", 0.0, 1.0)
        self._estimates_out = self._diag.watch_rate("estimates", min_rate, 1.0)
        self._thread = threading.Thread(target=self._loop, name="model-estimate", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stopping:
            try:
                self._group.spin_once(0.2)
            except Exception as exc:  # keep estimating; say what happened
                if self._stopping or not self._node.context.ok():
                    return
                self._diag.update(WARN, f"estimate failed: {exc!r}")
                self._node.get_logger().error(f"estimate failed: {exc!r}",
                                              throttle_duration_sec=2.0)

    def _count(self, estimated: bool) -> None:
        self._shapes_in.tick()
        if estimated:
            self._estimates_out.tick()
        self._estimates_out.expect(self._shapes_in.rate() >= self._estimates_out.min_rate)
        start, shapes, estimates = self._window
        shapes += 1
        estimates += int(estimated)
        now = time.monotonic()
        if now - start >= 1.0:
            self._rates = (shapes / (now - start), estimates / (now - start))
            start, shapes, estimates = now, 0, 0
        self._window = (start, shapes, estimates)

    def _on_shape(self, data: bytes) -> None:
        try:
            sec, nsec, frame_id, s, pos, _ = cdr.robot_shape_from_bytes(data)
        except ValueError as exc:
            self._count(False)
            self._diag.update(WARN, f"shape/measured not readable: {exc}")
            return
        tensions, depth = self._actuation()
        if tensions is None or depth is None or not self._node.context.ok():
            self._count(False)
            self._diag.update(WARN, "shape/measured arrives but no actuation measured yet")
            return
        tensions = clamp_slack_noise(
            tensions, float(self._node.get_parameter("tension_noise_floor").value))
        est = estimate_tip_load(self._model, s, pos, tensions, depth, noise=self._noise,
                                load=self._mode, moment=self._moment, guess=self._last)
        self._count(est.converged)
        shapes_per_s, estimates_per_s = self._rates
        if not est.converged:
            self._failures += 1
            self._last = None  # do not warm start from a bad fit
            self._diag.update(WARN, f"no estimate: {est.message}", failures=self._failures,
                              points=est.points, shapes_per_s=round(shapes_per_s, 1),
                              estimates_per_s=round(estimates_per_s, 1))
            return
        self._last = est
        out = WrenchStamped()
        out.header.stamp.sec, out.header.stamp.nanosec = sec, nsec
        out.header.frame_id = frame_id or self._frame()
        f = est.tip_force
        out.wrench.force = Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2]))
        self._pub.publish(out)
        self._diag.update(
            OK, "estimating", tip_force=f.round(5).tolist(), tip_mass=round(est.tip_mass, 5),
            tip_mass_std=round(est.tip_mass_std, 6), model_error=est.model_error,
            force_std=est.force_std.round(5).tolist(),
            covariance=[float(f"{v:.4g}") for v in est.covariance.ravel()],
            rmse=float(f"{est.rmse:.4g}"), iterations=est.iterations, points=est.points,
            estimate_time=round(est.solve_time, 5), failures=self._failures,
            shapes_per_s=round(shapes_per_s, 1), estimates_per_s=round(estimates_per_s, 1),
            reused=est.reused, moment_nuisance=(est.tip_moment.round(6).tolist()
                             if np.all(np.isfinite(est.tip_moment)) else [math.nan] * 3))

    def stop(self) -> None:
        self._stopping = True
        if self._thread is not None:
            self._group.wake()
            self._thread.join(timeout=5.0)
            if not self._thread.is_alive():
                self._group.destroy()
