"""The simulated rig's truth, in one place: the robot, its tendons, its payload, its sensors' noise.

Everything the simulated hardware measures comes from one :class:`SimRig`:

- the *true robot*: the ``tdct_model`` forward solution at perturbed parameters
  (``overrides``: the simulated robot differs from the model the nodes use, so shape-vs-model
  errors are real);
- the *tendons*: one linear spring per tendon between its axis and the body,
  ``tension = k * max(0, x - slack)`` with ``x`` the tendon axis position (m);
- the *payload*: a tip wrench (world frame) that only the simulator knows: the model is told
  its load separately (``model/tip_wrench``), so a test or an experiment can hang a load on
  the robot that the model is not told;
- the *actuator states*: the tendon axis positions and the insertion depth, as the axis
  simulators report them;
- the *sensor noise*: Gaussian noise of the force sensors (N) and of the shape sensor (m per
  coordinate of each fiber point).

The device simulators only encode this truth on their wire (``gdx_sim`` the tensions,
``fbgs_sim`` the shape); the driver nodes hold no physics. The world is thread-safe: inputs
arrive from ROS callbacks, the shape is read by the FBGS server thread. The true shape is
solved lazily, when it is read after an input changed, warm-started from the last solution;
a solve that fails keeps the last shape and is counted (``solve_failures``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tdct_model import ForwardResult, RobotParams, TDCTModel

__all__ = ["SimRig", "TendonSpring", "apply_overrides"]


def apply_overrides(params: RobotParams, items: Sequence[str]) -> RobotParams:
    """Perturb ``params`` by ``key=value`` (absolute), ``key*=factor`` or ``key+=delta``
    strings (keys as in the robot YAML).

    Raises:
        ValueError: malformed item or unknown key / bad value (named).
    """
    absolute: list[str] = []
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            msg = f"sim_param_overrides expects key=value, key*=f or key+=d, got {item!r}"
            raise ValueError(msg)
        if key[-1] in "*+":
            op, key = key[-1], key[:-1].strip()
            try:
                base, arg = float(getattr(params, key)), float(value)
            except (AttributeError, TypeError, ValueError):
                msg = f"sim_param_overrides: {item!r} needs a numeric robot parameter and value"
                raise ValueError(msg) from None
            absolute.append(f"{key}={base * arg if op == '*' else base + arg!r}")
        else:
            absolute.append(f"{key}={value.strip()}")
    return params.with_overrides(absolute) if absolute else params


@dataclass(frozen=True)
class TendonSpring:
    """A tendon as a linear spring: ``k * max(0, x - slack)`` N for axis position ``x`` m."""

    stiffness: float = 2000.0
    slack: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.stiffness) and self.stiffness >= 0):
            msg = f"spring stiffness must be finite and >= 0 N/m, got {self.stiffness!r}"
            raise ValueError(msg)
        if not math.isfinite(self.slack):
            msg = f"spring slack must be finite, got {self.slack!r}"
            raise ValueError(msg)

    def tension(self, position: float) -> float:
        return self.stiffness * max(0.0, position - self.slack)


def _vector3(name: str, value: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        msg = f"{name} must be 3 finite numbers, got {value!r}"
        raise ValueError(msg)
    return v


class SimRig:
    """The simulated robot and its sensors (see the module docstring).

    Args:
        params: the *nominal* robot (what the model nodes use); the true robot is
            ``apply_overrides(params, overrides)``.
        overrides: perturbation strings, ``key*=factor``, ``key+=delta`` or ``key=value``.
        spring: the tendons' spring (one for all tendons).
        shape_noise: standard deviation of each measured fiber coordinate, m.
        force_noise: standard deviation of each measured tension, N.
        payload_mass: kg hung on the tip at start (weight along the robot's gravity).
        seed: noise seed.

    Raises:
        ValueError: a bad argument (named), or a true robot that does not solve straight.
    """

    def __init__(
        self,
        params: RobotParams,
        *,
        overrides: Sequence[str] = (),
        spring: TendonSpring | None = None,
        shape_noise: float = 2e-4,
        force_noise: float = 0.005,
        payload_mass: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.nominal = params
        self.params = apply_overrides(params, list(overrides))
        self.model = TDCTModel(self.params)
        self.spring = spring or TendonSpring()
        self.shape_noise = self._noise("shape_noise", shape_noise)
        self.force_noise = self._noise("force_noise", force_noise)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()  # the inputs and the last result
        # one solve at a time, outside ``_lock``: the tendons' tension (the force sensors'
        # reading, a spring) never waits for the shape's solve, which under load took long
        # enough (0.7 s) for the tension loop to pull on a stale reading past its cut-off
        self._solve_lock = threading.Lock()
        n = self.params.n_tendons
        self._positions = np.zeros(n)
        self._depth = 0.0
        self._force = np.zeros(3)
        self._moment = np.zeros(3)
        self._dirty = True
        self._last: ForwardResult | None = None
        self.solves = 0
        self.solve_failures = 0
        self.last_failure = ""
        self.set_payload_mass(payload_mass)
        if self._solve() is None:
            msg = f"the simulated robot does not solve at rest: {self.last_failure}"
            raise ValueError(msg)

    @staticmethod
    def _noise(name: str, value: float) -> float:
        if not (math.isfinite(value) and value >= 0):
            msg = f"{name} must be finite and >= 0, got {value!r}"
            raise ValueError(msg)
        return float(value)

    # ------------------------------------------------------------------ inputs
    def set_tendon_position(self, index: int, position: float) -> None:
        """Tendon ``index`` (0-based) axis at ``position`` m (a NaN is ignored: not known)."""
        if not 0 <= index < len(self._positions):
            msg = f"tendon index {index} out of range 0..{len(self._positions) - 1}"
            raise ValueError(msg)
        if not math.isfinite(position):
            return
        with self._lock:
            if self._positions[index] != position:
                self._positions[index] = position
                self._dirty = True

    def set_depth(self, depth: float) -> None:
        """Insertion depth in m, clamped to the body [0, L] (the tube cannot leave it)."""
        if not math.isfinite(depth):
            return
        d = min(max(float(depth), 0.0), self.params.length)
        with self._lock:
            if d != self._depth:
                self._depth = d
                self._dirty = True

    def set_payload(self, force: ArrayLike, moment: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """The tip wrench the simulated robot carries, world frame (N, N m).

        Raises:
            ValueError: not 3 finite numbers each.
        """
        f, m = _vector3("payload force", force), _vector3("payload moment", moment)
        with self._lock:
            if not (np.array_equal(f, self._force) and np.array_equal(m, self._moment)):
                self._force, self._moment = f, m
                self._dirty = True

    def set_payload_mass(self, mass: float) -> None:
        """Hang ``mass`` kg on the tip: its weight along the robot's gravity, no moment.

        Raises:
            ValueError: negative or not finite.
        """
        if not (math.isfinite(mass) and mass >= 0):
            msg = f"payload_mass must be finite and >= 0 kg, got {mass!r}"
            raise ValueError(msg)
        self.set_payload(mass * np.asarray(self.params.gravity, dtype=float))

    def set_noise(self, *, shape: float | None = None, force: float | None = None) -> None:
        if shape is not None:
            self.shape_noise = self._noise("shape_noise", shape)
        if force is not None:
            self.force_noise = self._noise("force_noise", force)

    # ------------------------------------------------------------------ truth
    @property
    def depth(self) -> float:
        return self._depth

    @property
    def payload(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        with self._lock:
            return self._force.copy(), self._moment.copy()

    def tensions(self) -> NDArray[np.float64]:
        """True tendon tensions (N) from the springs at the axis positions."""
        with self._lock:
            return np.array([self.spring.tension(x) for x in self._positions])

    def measured_tensions(self) -> NDArray[np.float64]:
        """Tensions as the force sensors read them: truth plus Gaussian noise (N)."""
        t = self.tensions()
        if self.force_noise > 0:
            t = t + self._rng.normal(0.0, self.force_noise, t.shape)
        return t

    def result(self) -> ForwardResult:
        """The true robot's equilibrium for the current inputs (solved if they changed; if
        that solve fails, the last one)."""
        with self._solve_lock:
            res = self._solve()
        assert res is not None  # (solved at construction)
        return res

    def shape(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """True backbone: arc length (N,) and positions (N, 3) in ``tdct_base``, m."""
        res = self.result()
        return np.array(res.s, dtype=float), np.array(res.positions, dtype=float)

    def _solve(self) -> ForwardResult | None:
        """Solve for the inputs as they are now, if they changed since the last solve (the
        caller holds ``_solve_lock``; ``_lock`` is taken only to read the inputs and to
        store the result). If the solve fails, the last result (None before the first)."""
        with self._lock:
            if not self._dirty:
                return self._last
            self._dirty = False  # (an input set meanwhile makes it dirty again)
            tau = np.array([self.spring.tension(x) for x in self._positions])
            depth, force, moment, guess = self._depth, self._force, self._moment, self._last
            self.solves += 1
        try:
            res = self.model.solve(tau, depth, tip_force=force, tip_moment=moment, guess=guess)
        except ValueError as exc:
            why = str(exc)
        else:
            if res.converged:
                with self._lock:
                    self._last = res
                return res
            why = res.message
        with self._lock:
            self.solve_failures += 1
            self.last_failure = why
            return self._last
