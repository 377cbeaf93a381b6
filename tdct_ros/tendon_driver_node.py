"""Tendon driver node: one lead-screw axis per tendon, tension closed-loop from the force topics.

Node ``tendon_driver`` (namespace /tdct), a lifecycle node (:mod:`tdct_ros.managed_driver`):
``configure`` opens every drive and reads its identity, ``activate`` enables the power stages,
``deactivate`` stops every axis, switches its stage off and refuses setpoints (the self-locking
lead screws hold the tendons where they are: docs/hardware.md), ``cleanup`` closes the drives;
``autostart`` (default true) goes to active on its own. Each axis runs in an
:class:`AxisWorker` thread of its own (transitions, state polling, fault latch, reconnect with
:class:`~tdct_ros.node_support.Backoff`), so a slow or unplugged drive never blocks the
executor or the other tendons.

* publishes ``tendons/joint_states`` (sensor_msgs/JointState; names ``tendon_1``...; position m
  and velocity m/s of the axis, NaN while it has no fresh state; effort = latest tension N read
  on ``force/tendon_<i>``, NaN when none is newer than ``force_timeout``) and one /diagnostics
  status per axis (``tdct/tendon_driver/tendon_<i>``);
* subscribes ``tendons/tension_setpoint`` (tdct_msgs/TensionSetpoint, N, streaming): each tendon
  is driven to its tension by a :class:`hw_drivers.tension_control.TensionLoop` reading
  ``force/tendon_<i>`` (geometry_msgs/WrenchStamped, tension = ``wrench.force.z``) through a
  :class:`TopicForceReader`. A setpoint outside [0, max_tension), NaN, of the wrong length or
  sent while the node is not active is refused whole (log + WARN). A stale force (watchdog),
  the tension cut-off, a drive fault or a lost link stops that axis, shows ERROR and drops its
  setpoint; the next setpoint message re-arms it;
* subscribes ``halt`` (std_msgs/Bool, latched; :mod:`tdct_ros.halt`): true stops every axis at
  once, drops the setpoint and refuses new ones (reason ``halted``); false re-arms;
* service ``~/enable`` (std_srvs/Trigger): clear latched drive faults and re-enable the axes,
  and acknowledge a tension cut-off: its ERROR becomes a WARN, the axis stays stopped, and
  the next setpoint re-arms it (first letting the tendon go below the cut-off if it is still
  above). A commander that refuses faulted drivers (the tip controller) can then command
  again; without it, only a setpoint from elsewhere ends the ERROR.

With ``simulate: true`` each tendon gets the simulator of its backend and the real driver is
pointed at it; the tension then comes from the force sensor node's spring simulation, which
reads the positions published here.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from tdct_msgs.msg import TensionSetpoint

from hw_drivers.errors import ConfigError
from hw_drivers.interfaces import AxisState, ForceSample, LinearAxis
from hw_drivers.registry import SimulatorHandle, create, start_simulator
from hw_drivers.tension_control import (
    ForceStale,
    LoopOutcome,
    PIGains,
    TensionController,
    TensionLoop,
)

from .axis_driver import check_axis_parameters, close_axes, declare_axis_parameters
from .axis_worker import UNCONFIGURED, AxisWorker
from .diagnostics import ERROR, WARN, DiagnosticsUpdater
from .halt import REASON, subscribe_halt
from .managed_driver import ManagedDriver
from .node_support import Backoff, descriptor, run_node
from .thread_served import InputThread

__all__ = [
    "BACKENDS",
    "ForceStale",
    "TendonDriverNode",
    "TopicForceReader",
    "main",
]

BACKENDS = ("canopen402", "tmcl")
GAIN_PARAMS = ("kp", "ki", "max_speed", "integral_band")


class TopicForceReader:
    """The latest tension from a force topic, read like a hw_drivers force sensor.

    ``push()`` is fed by the subscription; ``read(timeout)`` returns the next sample not read
    yet (waiting up to ``timeout``), or the last one again while it is younger than
    ``max_age``. Stamps are ``time.monotonic()`` at arrival.
    """

    def __init__(self, max_age: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.max_age = max_age
        self._clock = clock
        self._cond = threading.Condition()
        self._latest: ForceSample | None = None
        self._served: ForceSample | None = None

    def push(self, force: float, latency: float = 0.0) -> None:
        """A sample arrived now, measured ``latency`` s before (its header stamp)."""
        with self._cond:
            self._latest = ForceSample(force=float(force), stamp=self._clock(),
                                       latency=latency)
            self._cond.notify_all()

    def latest(self) -> float:
        """The newest tension (N), NaN when there is none younger than ``max_age``."""
        sample = self._latest
        if sample is None or self._clock() - sample.stamp > self.max_age:
            return math.nan
        return sample.force

    def read(self, timeout: float | None = None) -> ForceSample:
        """Raises: ForceStale when no sample is younger than ``max_age``."""
        with self._cond:
            self._cond.wait_for(lambda: self._latest is not self._served, timeout)
            sample = self._latest
            if sample is None:
                msg = "no force sample received yet"
                raise ForceStale(msg)
            age = self._clock() - sample.stamp
            if age > self.max_age:
                msg = f"last force sample {age:.2f} s old (force_timeout {self.max_age} s)"
                raise ForceStale(msg)
            self._served = sample
            return sample


class TendonDriverNode(ManagedDriver):
    """Node ``tendon_driver``: tendon axes, tension loops, joint states, diagnostics."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("tendon_driver", **kwargs)
        try:
            p = {q.name: q.value for q in self._declare_parameters()}
            self._declare_autostart()
        except ParameterException as exc:
            raise ValueError(str(exc)) from exc
        self.backend: str = p["backend"]
        self.count: int = p["tendon_count"]
        self.names = [f"tendon_{i + 1}" for i in range(self.count)]
        configs = self._axis_configs(p)
        gains = PIGains(**{k: p[k] for k in GAIN_PARAMS})
        if not (math.isfinite(p["max_tension"]) and p["max_tension"] > 0):
            msg = f"max_tension must be > 0, got {p['max_tension']}"
            raise ValueError(msg)
        self.max_tension = float(p["max_tension"])
        period = 1.0 / p["rate"]

        self.simulators: list[SimulatorHandle] = []
        self.axes: list[LinearAxis] = []
        self.workers: list[AxisWorker] = []
        self._closed = False
        try:
            for cfg in configs:
                if p["simulate"]:
                    sim = start_simulator("axis", self.backend, **cfg)
                    self.simulators.append(sim)
                    cfg = sim.config  # noqa: PLW2901 - the real driver, pointed at the sim
                self.axes.append(create("axis", self.backend, **cfg))
            self._setup(p, gains, period)
        except BaseException:  # e.g. SIGINT during start-up: stop what was started
            self.close()
            raise
        self.get_logger().info(
            f"{self.count} tendon axes, backend {self.backend}"
            + (" (simulated)" if p["simulate"] else "")
            + ("" if self.autostart else "; autostart off: waiting for configure"))
        self._start_lifecycle(Backoff(p["reconnect_delay"], p["reconnect_max_delay"]))

    def _setup(self, p: dict[str, Any], gains: PIGains, period: float) -> None:
        """Controllers, workers and ROS entities; starts the workers."""
        self.readers = [TopicForceReader(p["force_timeout"]) for _ in self.names]
        self.controllers = [
            TensionController(axis, reader, max_tension=self.max_tension, gains=gains,
                              read_timeout=period, delay_reference=p["delay_reference"])
            for axis, reader in zip(self.axes, self.readers, strict=True)
        ]
        self.loops = [TensionLoop(ctl, reader.latest)
                      for ctl, reader in zip(self.controllers, self.readers, strict=True)]
        self.halt = subscribe_halt(self, self._on_halt)

        for i, (name, axis) in enumerate(zip(self.names, self.axes, strict=True)):
            diag = DiagnosticsUpdater(self, f"tdct/tendon_driver/{name}",
                                      hardware_id=self._hardware_id(i, p),
                                      period=p["diagnostics_period"])
            if i == 0:  # its thread publishes the joint states: its status judges their rate
                self._state_rate = diag.watch_rate("tendons/joint_states",
                                                   p["min_state_rate"])
            self.workers.append(AxisWorker(
                axis=axis, name=name, diag=diag, logger=self.get_logger().get_child(name),
                period=period, state_timeout=p["state_timeout"],
                backoff=Backoff(p["reconnect_delay"], p["reconnect_max_delay"]),
                control=lambda ax, st, i=i: self._control(i, ax, st),
                on_failure=lambda reason, i=i: self.loops[i].disarm(),
                halt=self.halt, initial=UNCONFIGURED,
                # the first axis' thread publishes the joint states after each of its cycles
                # (a 50 Hz executor timer cost more: bench figures in the commit)
                after_cycle=self._publish_state if i == 0 else None))

        self._pub = self.create_publisher(JointState, "tendons/joint_states", 10)
        # setpoints and the force stream on a thread of their own (InputThread: through
        # the executor the 4 x 50 Hz force samples cost ~0.1 core); the callbacks only
        # store, under locks
        self._inputs = InputThread(self, "tendon-inputs")
        self._inputs.subscribe(TensionSetpoint, "tendons/tension_setpoint", self._on_setpoint,
                               10)
        for i in range(self.count):
            self._inputs.subscribe(WrenchStamped, f"force/tendon_{i + 1}",
                                   lambda msg, i=i: self._on_force(i, msg),
                                   qos_profile_sensor_data)
        self._inputs.start()
        group = ReentrantCallbackGroup()
        self.create_service(Trigger, "~/enable", self._on_enable, callback_group=group)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        for worker in self.workers:
            worker.start()

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> list[Any]:
        ro = {"read_only": True}
        declared: list[Any] = []

        def declare(name: str, default: Any, desc: Any) -> None:
            declared.append(self.declare_parameter(name, default, desc))

        declare("backend", "canopen402", descriptor(
            f"Axis backend: {' | '.join(BACKENDS)}", **ro))
        declare("simulate", False, descriptor(
            "Start one simulator per tendon and point the real driver at it", **ro))
        declare("tendon_count", 4, descriptor(
            "Number of tendons", imin=1, imax=8, **ro))
        declare("invert", False, descriptor(
            "Device counts run opposite to the pull direction", **ro))
        declare("min_position", 0.0, descriptor(
            "Soft limit, tendon released [m]", fmin=-1.0, fmax=1.0, **ro))
        declare("max_position", 0.02, descriptor(
            "Soft limit, tendon pulled [m]", fmin=-1.0, fmax=1.0, **ro))
        declare("max_velocity", 0.01, descriptor(
            "Axis profile velocity [m/s]", fmin=1e-6, fmax=1.0, **ro))
        declare("acceleration", 0.1, descriptor(
            "Axis profile acceleration [m/s^2]", fmin=1e-6, fmax=100.0, **ro))
        declare("node_ids", [1, 2, 3, 4], descriptor(
            "CANopen node ID per tendon (canopen402)", **ro))
        declare("ports", [f"/dev/ttyACM{i}" for i in range(4)], descriptor(
            "Serial port per tendon (tmcl; prefer /dev/serial/by-id/...)", **ro))
        declare("baudrate", 9600, descriptor(
            "Serial baud rate (tmcl)", imin=300, imax=4_000_000, **ro))
        declare("module_addresses", [1, 1, 1, 1], descriptor(
            "TMCL module address per tendon (tmcl)", **ro))
        declare("max_tension", 10.0, descriptor(
            "Tension cut-off tau_max [N]; setpoints must lie in [0, max_tension)",
            fmin=0.01, fmax=200.0))
        declare("rate", 50.0, descriptor(
            "State publish and control rate [Hz]", fmin=1.0, fmax=500.0, **ro))
        declare("min_state_rate", 10.0, descriptor(
            "tendons/joint_states slower than this is a WARN on tendon_1's status (the first "
            "axis' thread publishes them); at most rate; 0 = not judged [Hz]",
            fmin=0.0, fmax=500.0, **ro))
        declare("force_timeout", 0.3, descriptor(
            "Force watchdog: a tension sample older than this stops the axis [s]",
            fmin=0.01, fmax=10.0))
        declare("kp", 0.004, descriptor(
            "Tension PI proportional gain [m/s per N]", fmin=0.0, fmax=1.0))
        declare("ki", 0.0005, descriptor(
            "Tension PI integral gain [m/s per N s]", fmin=0.0, fmax=1.0))
        declare("max_speed", 0.01, descriptor(
            "Tension loop pull speed limit [m/s]", fmin=1e-6, fmax=1.0))
        declare("integral_band", 0.2, descriptor(
            "Integrate only while |tension error| is below this [N]", fmin=0.0, fmax=100.0))
        declare("delay_reference", 0.05, descriptor(
            "The tension PI gains hold in full up to this loop delay (a tension's age when "
            "it is acted on); beyond it they shrink in proportion, so a starved machine's "
            "longer delay slows the loop instead of making it oscillate [s]",
            fmin=0.001, fmax=10.0, read_only=True))
        declare_axis_parameters(declare)
        return declared

    def _axis_configs(self, p: dict[str, Any]) -> list[dict[str, Any]]:
        """Driver config per tendon. Raises: ValueError naming the bad parameter."""
        check_axis_parameters(p, BACKENDS)
        if not p["min_position"] < p["max_position"]:
            msg = f"min_position must be < max_position, got {p['min_position']}, " \
                  f"{p['max_position']}"
            raise ValueError(msg)
        common = {k: p[k] for k in ("screw_lead", "counts_per_rev", "gear_ratio", "invert",
                                     "min_position", "max_position", "max_velocity",
                                     "acceleration", "timeout")}
        n = self.count

        def per_axis(key: str) -> list[Any]:
            values = list(p[key])
            if len(values) < n:
                msg = f"{key} needs {n} entries (tendon_count), got {len(values)}"
                raise ValueError(msg)
            return values[:n]

        configs = []
        if p["backend"] == "canopen402":
            ids = per_axis("node_ids")
            if len(set(ids)) != n:
                msg = f"node_ids must be distinct, got {ids}"
                raise ValueError(msg)
            for i, node_id in enumerate(ids):
                configs.append({**common, "name": self.names[i], "interface": p["can_interface"],
                                "channel": p["can_channel"], "node_id": node_id,
                                "heartbeat_period": p["heartbeat_period"],
                                "tpdo_period": p["tpdo_period"]})
        else:
            ports = ["sim"] * n if p["simulate"] else per_axis("ports")
            addresses = per_axis("module_addresses")
            for i in range(n):
                configs.append({**common, "name": self.names[i], "port": ports[i],
                                "baudrate": p["baudrate"], "module_address": addresses[i]})
        return configs

    def _hardware_id(self, i: int, p: dict[str, Any]) -> str:
        if self.backend == "canopen402":
            return f"canopen402 {p['can_interface']}:{p['can_channel']} node {p['node_ids'][i]}"
        return f"tmcl {self.axes[i].config.port} address {p['module_addresses'][i]}"

    def _proposed(self, params: list[Any]) -> tuple[PIGains, dict[str, Any]]:
        """The gains and limits the node would run with after ``params``.

        Raises:
            ConfigError / ValueError: a bad value (the reason names it).
        """
        values = {k: self.get_parameter(k).value for k in (*GAIN_PARAMS, "max_tension",
                                                            "force_timeout")}
        values.update({q.name: q.value for q in params if q.name in values})
        gains = PIGains(**{k: float(values[k]) for k in GAIN_PARAMS})
        if not values["max_tension"] > 0 or not values["force_timeout"] > 0:
            msg = "max_tension and force_timeout must be > 0"
            raise ValueError(msg)
        return gains, values

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        """Validate only: a rejected change must never half-apply."""
        try:
            self._proposed(params)
        except (ConfigError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Any]) -> None:
        """Post-set: the change was accepted; apply it."""
        if not any(q.name in (*GAIN_PARAMS, "max_tension", "force_timeout") for q in params):
            return
        gains, values = self._proposed([])  # the parameters now hold the accepted values
        self.max_tension = float(values["max_tension"])
        for ctl, reader in zip(self.controllers, self.readers, strict=True):
            ctl.gains = gains
            ctl.max_tension = self.max_tension
            reader.max_age = float(values["force_timeout"])

    # -- ROS callbacks (executor threads; never touch a driver) ------------------------------
    def _on_force(self, i: int, msg: WrenchStamped) -> None:
        force = msg.wrench.force.z
        if math.isfinite(force):
            # how long ago it was measured (the header: the sensor node's measurement time;
            # a stamp from a clock ahead of this one counts 0, one far behind at most the
            # watchdog's age): the tension loop's delay includes it
            reader = self.readers[i]
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            now = self.get_clock().now().nanoseconds * 1e-9
            latency = min(max(0.0, now - stamp), reader.max_age) if stamp > 0 else 0.0
            reader.push(force, latency)
        else:
            self.get_logger().warning(f"force/tendon_{i + 1}: non-finite tension ignored",
                                      throttle_duration_sec=5.0)

    def _on_setpoint(self, msg: TensionSetpoint) -> None:
        tensions = [float(t) for t in msg.tensions]
        reason = None
        if self.halt.halted:
            reason = REASON
        elif not self.active:
            reason = (f"the node is {self.lifecycle_state} (lifecycle); setpoints are taken "
                      "only while active")
        elif len(tensions) != self.count:
            reason = f"expected {self.count} tensions, got {len(tensions)}"
        else:
            bad = [f"{self.names[i]} = {t!r} N" for i, t in enumerate(tensions)
                   if not (math.isfinite(t) and 0.0 <= t < self.max_tension)]
            if bad:
                reason = f"{', '.join(bad)} outside [0, {self.max_tension}) N"
        if reason is not None:
            self.get_logger().warning(f"refused tension setpoint: {reason}",
                                      throttle_duration_sec=2.0)
            for worker in self.workers:
                worker.set_condition("setpoint", WARN, f"refused tension setpoint: {reason}")
            return
        for loop, worker, t in zip(self.loops, self.workers, tensions, strict=True):
            loop.command(t)
            worker.clear_condition("setpoint")
            worker.set_values(setpoint=t)

    def _on_halt(self, halted: bool) -> None:
        """Halted: forget the setpoint (the workers stop the axes); a release waits for a new
        one."""
        if halted:
            for loop in self.loops:
                loop.drop()

    def _device_workers(self) -> list[AxisWorker]:
        return self.workers

    def _on_transition(self, transition: str) -> None:
        """Every transition forgets the setpoint: an activated node waits for a new one."""
        for loop in self.loops:
            loop.drop()

    def _on_enable(self, _request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        if not self.active:
            response.success = False
            response.message = f"the node is {self.lifecycle_state}; activate it first"
            return response
        futures = [w.request_enable() for w in self.workers]
        results = []
        for future in futures:
            try:
                results.append(future.result(timeout=5.0))
            except TimeoutError:
                results.append((False, "no answer from the axis worker within 5 s"))
        for name, loop in zip(self.names, self.loops, strict=True):
            if loop.clear_cut_off():  # (its axis thread turns the ERROR into a WARN)
                results.append((True, f"{name}: cut-off acknowledged; the axis stays stopped "
                                      "until the next tension setpoint"))
        response.success = all(ok for ok, _ in results)
        response.message = "; ".join(m for _, m in results)
        return response

    def _publish_state(self) -> None:
        """(Worker thread of the first axis.)"""
        if self._closed:
            return
        self._state_rate.expect(self.workers[0].mode != UNCONFIGURED)
        self._state_rate.tick()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.name = list(self.names)
        for worker, reader in zip(self.workers, self.readers, strict=True):
            state = worker.snapshot()
            msg.position.append(state.position if state is not None else math.nan)
            msg.velocity.append(state.velocity if state is not None else math.nan)
            msg.effort.append(reader.latest())
        self._pub.publish(msg)

    # -- worker threads --------------------------------------------------------------------
    def _control(self, i: int, axis: LinearAxis, state: AxisState) -> None:
        """One tension-loop step for tendon ``i`` (in its worker thread): the loop decides,
        this says it on the axis' diagnostics."""
        worker = self.workers[i]
        step = self.loops[i].step()
        if step.outcome is LoopOutcome.RUNNING:
            worker.clear_condition("tension")
            ctl = self.controllers[i]
            worker.set_values(tension=step.force, loop_delay_ms=round(1e3 * ctl.delay, 1),
                              gain_scale=round(ctl.gain_scale, 3))
        elif step.outcome is LoopOutcome.REFUSED:
            worker.set_condition("setpoint", WARN, f"refused tension setpoint: {step.message}")
        elif step.outcome is LoopOutcome.RECOVERED:
            # the cause is gone; the axis stays stopped until someone commands it (a latched
            # ERROR would make a commander that refuses faulted drivers, like the tip
            # controller, wait forever for a setpoint it will not send)
            worker.set_condition("tension", WARN, step.message)
        elif step.outcome is LoopOutcome.STALE:
            worker.set_condition("tension", ERROR, step.message)
            worker.log.error(step.message, throttle_duration_sec=2.0)
        elif step.outcome is LoopOutcome.ACKNOWLEDGED:  # (~/enable, reported by this thread)
            worker.set_condition("tension", WARN, f"{step.message} (~/enable)")
            worker.log.info(step.message)
        elif step.outcome is LoopOutcome.CUTOFF:
            message = f"{step.message} (~/enable acknowledges it)"
            worker.set_condition("tension", ERROR, message)
            worker.log.error(message, throttle_duration_sec=2.0)

    # -- shutdown --------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the loops and the axes, close the drivers and simulators. Safe twice."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        close_axes(self.workers, self.simulators, getattr(self, "_inputs", None))

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(TendonDriverNode, args, threads=1, name="tendon_driver_node")


if __name__ == "__main__":
    main()
