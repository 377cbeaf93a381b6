"""Simulated rig node: runs the one simulated world (:class:`hw_drivers.sim.rig.SimRig`).

A thin adapter: actuator states in, sensor truth out, no physics of its own.

- in: ``tendons/joint_states`` (tendon axis positions, m) and ``insertion/joint_states``
  (depth, m), as the axis drivers read them from their simulated devices; ``sim/payload``
  (geometry_msgs/WrenchStamped, world frame ``tdct_base``, latched): the load the simulated
  robot carries, which the model is *not* told (``model/tip_wrench`` is the model's input,
  and nothing in simulation reads it); parameter ``payload_mass`` (kg) sets the same payload.
- out: ``sim/tendon_forces`` (sensor_msgs/JointState, effort = measured tension in N, with the
  force sensors' noise) on every tendon update, for the force sensor node's wire simulators;
  the FBGS Shape Sensing server (:mod:`hw_drivers.sim.fbgs_sim`, loopback TCP, port chosen by
  the OS) serving the true shape with the shape sensor's noise, its ``host:port`` announced
  on ``sim/fbgs_endpoint`` (std_msgs/String, latched) once the world is coupled to the
  actuation (first ``tendons/joint_states``; at most ``couple_timeout`` s after start); the
  true tip on ``sim/true_tip`` (PoseStamped: position and tip frame, z = the backbone
  tangent; for tests and experiments judging a measurement) and ``/diagnostics``.

``node.simulator`` is the FBGS server (fault injection in tests), ``node.rig`` the world.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hw_drivers.sim.fbgs_sim import FbgsSimulator
from hw_drivers.sim.rig import SimRig, TendonSpring
from tdct_model import DEFAULT_PARAMS_FILE, TDCTModel, load_params

from . import conversions as conv
from .diagnostics import OK, WARN, DiagnosticsUpdater
from .joint_states import joint_values, single_joint, tendon_joint_names
from .node_support import LATCHED_QOS, descriptor, run_node, warm_up_kernels
from .thread_served import InputThread

__all__ = ["DEFAULT_OVERRIDES", "SimRigNode", "main"]

INPUT_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
FORCE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
DEFAULT_OVERRIDES = ["body_youngs_modulus*=1.02", "tendon_offset+=-0.0001"]


class SimRigNode(Node):
    """Node ``sim_rig`` (namespace /tdct): the simulated robot, its tendons, payload, sensors."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", "/tdct")
        super().__init__("sim_rig", **kwargs)
        self._declare_parameters()
        p = self._param
        robot_file = str(p("robot_params_file")) or str(DEFAULT_PARAMS_FILE)
        params = load_params(Path(robot_file))
        # the kernels first (its first warm solve compiled them mid-stream on a fresh install,
        # and the FBGS frames stopped meanwhile)
        warm_up_kernels(self, TDCTModel(params))
        self.rig = SimRig(
            params, overrides=[str(x) for x in p("sim_param_overrides")],
            spring=TendonSpring(float(p("spring_stiffness")), float(p("spring_slack"))),
            shape_noise=float(p("shape_noise")), force_noise=float(p("force_noise")),
            payload_mass=float(p("payload_mass")), seed=int(p("seed")))
        n = self.rig.params.n_tendons
        self._tendon_joints = tendon_joint_names(p("tendon_joints"), n)
        self._insertion_joint = str(p("insertion_joint"))
        rpy = [float(x) for x in p("fbgs_rotation_rpy")]
        translation = [float(x) for x in p("fbgs_translation")]
        if len(rpy) != 3 or len(translation) != 3:
            msg = "fbgs_rotation_rpy and fbgs_translation take 3 numbers each"
            raise ValueError(msg)
        self.simulator = FbgsSimulator(
            self.rig.shape, rotation_rpy=rpy, translation=translation,
            arc_offset=float(p("fbgs_arc_offset")), rate_hz=float(p("fbgs_rate")),
            noise_std=self.rig.shape_noise, seed=int(p("seed")) + 1)
        self.simulator.start()
        self.coupled = threading.Event()
        self.rejected = 0
        self._last_rejection = ""  # shown on /diagnostics until a good payload comes

        group = MutuallyExclusiveCallbackGroup()
        self._pub_forces = self.create_publisher(JointState, "sim/tendon_forces", FORCE_QOS)
        self._pub_endpoint = self.create_publisher(String, "sim/fbgs_endpoint", LATCHED_QOS)
        self._pub_tip = self.create_publisher(PoseStamped, "sim/true_tip", 10)
        self._couple_lock = threading.Lock()  # (coupled from the inputs or the timeout)
        # the two 50 Hz actuation streams on a thread of their own (thread_served.InputThread):
        # in the executor they cost its main thread ~0.07 cores (rclpy's wait-set rebuild
        # and Task per message); the rig and its FBGS server take their own lock
        self._inputs = InputThread(self, "rig-inputs", error_label="actuation input",
                                   min_wake_interval=0.01)
        self._inputs.subscribe(JointState, "tendons/joint_states", self._on_tendons, INPUT_QOS)
        self._inputs.subscribe(JointState, "insertion/joint_states", self._on_insertion,
                               INPUT_QOS)
        self.create_subscription(WrenchStamped, "sim/payload", self._on_payload, LATCHED_QOS,
                                 callback_group=group)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._diag = DiagnosticsUpdater(self, "tdct/sim_rig", "simulated rig",
                                        float(p("diagnostics_period")),
                                        callback_group=MutuallyExclusiveCallbackGroup())
        self._diag.update(WARN, "waiting for tendons/joint_states", **self._values())
        self._couple_timer = self.create_timer(float(p("couple_timeout")), self._couple_timeout,
                                               callback_group=group)
        self._inputs.start()
        self.get_logger().info(
            f"simulated rig: {n} tendons, overrides {list(p('sim_param_overrides'))}, "
            f"payload {float(p('payload_mass')):g} kg, FBGS server on port {self.simulator.port}")

    def _declare_parameters(self) -> None:
        ro = {"read_only": True}
        d = self.declare_parameter
        d("robot_params_file", "", descriptor(
            "Nominal robot YAML ('' = the packaged config/tdct_paper.yaml)", **ro))
        d("sim_param_overrides", DEFAULT_OVERRIDES, descriptor(
            "How the simulated robot differs from the nominal: 'key=value', 'key*=factor' or "
            "'key+=delta' (robot YAML keys)", **ro))
        d("spring_stiffness", 2000.0, descriptor(
            "Tendon spring stiffness k [N/m]: tension = k max(0, x - slack)",
            fmin=0.0, fmax=1e7, **ro))
        d("spring_slack", 0.0, descriptor(
            "Tendon axis travel before the tendon is taut [m]", fmin=-1.0, fmax=1.0, **ro))
        d("payload_mass", 0.0, descriptor(
            "Mass hung on the tip [kg] (the model is not told); sim/payload overrides it",
            fmin=0.0, fmax=10.0))
        d("shape_noise", 0.0002, descriptor(
            "Shape sensor noise, standard deviation per fiber coordinate [m]",
            fmin=0.0, fmax=0.1))
        d("force_noise", 0.005, descriptor(
            "Force sensor noise, standard deviation [N]", fmin=0.0, fmax=10.0))
        d("seed", 0, descriptor("Noise seed", imin=0, imax=2**31 - 1, **ro))
        d("fbgs_stalled", False, descriptor(
            "Fault injection: the FBGS interrogator goes silent (connections stay open, no "
            "frames), as a stalled interrogator does"))
        d("tendon_joints", ["tendon_1", "tendon_2", "tendon_3", "tendon_4"], descriptor(
            "JointState names of the tendon axes, in tendon order", **ro))
        d("insertion_joint", "insertion", descriptor(
            "JointState name of the insertion axis (a single joint is taken whatever its "
            "name)", **ro))
        d("fbgs_rotation_rpy", [0.0, 0.0, 0.0], descriptor(
            "Fiber frame -> tdct_base rotation the FBGS driver is configured with [rad]", **ro))
        d("fbgs_translation", [0.0, 0.0, 0.0], descriptor(
            "Fiber frame origin in tdct_base the FBGS driver is configured with [m]", **ro))
        d("fbgs_arc_offset", 0.05, descriptor(
            "Fiber lead-in before the robot base the FBGS driver is configured with [m]",
            fmin=0.0, fmax=10.0, **ro))
        d("fbgs_rate", 50.0, descriptor("Shape frames per second", fmin=0.1, fmax=1000.0,
                                        **ro))
        d("couple_timeout", 10.0, descriptor(
            "Announce the FBGS endpoint at the first tendons/joint_states, or after this "
            "long without it [s] (under start-up load discovery took seconds; measuring the "
            "robot before the tendons pull compares a straight robot with a bent model)",
            fmin=0.0, fmax=600.0, **ro))
        d("diagnostics_period", 1.0, descriptor("Period of /diagnostics [s]",
                                                fmin=0.01, fmax=60.0, **ro))

    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ parameters
    def _validate_parameters(self, changes: list[Any]) -> SetParametersResult:
        for c in changes:
            if c.name in ("payload_mass", "shape_noise", "force_noise") and not (
                    isinstance(c.value, float) and math.isfinite(c.value) and c.value >= 0):
                return SetParametersResult(successful=False,
                                           reason=f"{c.name} must be a finite float >= 0")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, changes: list[Any]) -> None:
        for c in changes:
            if c.name == "payload_mass":
                self.rig.set_payload_mass(float(c.value))
                self._report_payload("payload_mass")
            elif c.name == "shape_noise":
                self.rig.set_noise(shape=float(c.value))
                self.simulator.noise_std = self.rig.shape_noise
            elif c.name == "force_noise":
                self.rig.set_noise(force=float(c.value))
            elif c.name == "fbgs_stalled":
                self.simulator.stall(bool(c.value))
                self.get_logger().warn(f"fault injection: FBGS {'stalled' if c.value else 'resumed'}")

    # ------------------------------------------------------------------ inputs
    def _on_tendons(self, msg: JointState) -> None:
        positions, _missing = joint_values(msg, self._tendon_joints, "position")
        for i, x in enumerate(positions):
            if x is not None:
                self.rig.set_tendon_position(i, x)
        forces = JointState()
        forces.header.stamp = self.get_clock().now().to_msg()
        forces.name = list(self._tendon_joints)
        forces.effort = [float(t) for t in self.rig.measured_tensions()]
        self._pub_forces.publish(forces)
        if not self.coupled.is_set():
            self._couple("coupled to tendons/joint_states")

    def _on_insertion(self, msg: JointState) -> None:
        d = single_joint(msg, self._insertion_joint, "position")
        if d is not None:
            self.rig.set_depth(d)

    def _on_payload(self, msg: WrenchStamped) -> None:
        f, m = msg.wrench.force, msg.wrench.torque
        try:
            self.rig.set_payload((f.x, f.y, f.z), (m.x, m.y, m.z))
        except ValueError as exc:
            self.rejected += 1
            self._last_rejection = f"sim/payload rejected, payload kept: {exc}"
            self.get_logger().error(self._last_rejection)
            self._diag.update(WARN, self._last_rejection, **self._values())
            self._diag.publish()
            return
        self._last_rejection = ""
        self._report_payload("sim/payload")

    def _report_payload(self, source: str) -> None:
        force, _ = self.rig.payload
        self.get_logger().info(f"payload from {source}: force {force.round(4).tolist()} N")

    # ------------------------------------------------------------------ outputs
    def _couple(self, why: str) -> None:
        with self._couple_lock:
            if self.coupled.is_set():
                return
            self.coupled.set()
        self._couple_timer.cancel()
        self._pub_endpoint.publish(String(data=f"{self.simulator.host}:{self.simulator.port}"))
        self._diag.update(OK, f"simulating ({why})", **self._values())
        self.create_timer(0.1, self._publish_truth)

    def _couple_timeout(self) -> None:
        if not self.coupled.is_set():
            self.get_logger().warn("no tendons/joint_states within couple_timeout: serving "
                                   "the uncoupled robot")
            self._couple("uncoupled: no tendons/joint_states")

    def _publish_truth(self) -> None:
        res = self.rig.result()
        tip = PoseStamped()
        tip.header.stamp = self.get_clock().now().to_msg()
        tip.header.frame_id = "tdct_base"
        # the tip frame too (z = the backbone tangent): the tip controller's tests judge
        # the tip angle against it
        tip.pose = conv.pose_from_matrix(np.asarray(res.tip_position), res.tip_rotation)
        self._pub_tip.publish(tip)
        self._diag.update(self._diag_level(), self._diag_message(), **self._values())

    def _diag_level(self) -> bytes:
        return WARN if self.rig.solve_failures or self._last_rejection else OK

    def _diag_message(self) -> str:
        if self._last_rejection:
            return self._last_rejection
        if self.rig.solve_failures:
            return f"true shape kept after failed solves: {self.rig.last_failure}"
        return "simulating"

    def _values(self) -> dict[str, object]:
        force, moment = self.rig.payload
        return {"payload_force": force.round(5).tolist(),
                "payload_moment": moment.round(5).tolist(),
                "tensions": self.rig.tensions().round(4).tolist(), "depth": self.rig.depth,
                "solves": self.rig.solves, "solve_failures": self.rig.solve_failures,
                "payloads_rejected": self.rejected,
                "fbgs_port": self.simulator.port}

    def destroy_node(self) -> None:
        inputs, self._inputs = getattr(self, "_inputs", None), None
        if inputs is not None:
            inputs.stop()
        self.simulator.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(SimRigNode, args, threads=1, name="sim_rig_node")


if __name__ == "__main__":
    main()
