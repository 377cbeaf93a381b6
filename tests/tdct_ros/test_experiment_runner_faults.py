"""A case during which a driver reported ERROR (a tripped tension cut-off) is failed.

The driver's ERROR arrives over DDS on /diagnostics while the case runs (the case's own
steps, which every experiment runs through ``runner.with_retries`` -> ``runner.checked``,
are replaced by one that publishes it), so what is tested is the runner's reading of the
real topic, not a flag set by hand."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from tdct_model import kernel_warmup  # noqa: E402
from tdct_ros.experiment_runner import STARVED, ExperimentRunner  # noqa: E402
from tdct_ros.experiments.table3 import CaseResult, table3_cases  # noqa: E402

from .ros_helpers import Collector, Spinner  # noqa: E402


def _value(status: DiagnosticStatus, key: str) -> str | None:
    return next((kv.value for kv in status.values if kv.key == key), None)


def test_driver_error_during_a_case_fails_it(ros_context):
    runner = ExperimentRunner(context=ros_context)  # waits for a recorder: runs no case
    driver = Node("tendon_driver", namespace="/tdct", context=ros_context)
    pub = driver.create_publisher(DiagnosticArray, "/diagnostics", 10)
    runner_diags = Collector()
    driver.create_subscription(DiagnosticArray, "/diagnostics", runner_diags, 50)
    idle = threading.Event()  # never set: bounded waits
    case = table3_cases()[0]

    def steps(c) -> CaseResult:  # the case's measurements went fine ...
        trip = DiagnosticStatus(name="tdct/tendon_driver/tendon_1",
                                level=DiagnosticStatus.ERROR,
                                message="tension 12.11 N >= cut-off 12 N; axis stopped")
        pub.publish(DiagnosticArray(status=[trip]))  # ... but the cut-off tripped
        # until the runner has it: its own status counts it (a value: within its 1 s period)
        assert runner_diags.holds_within(lambda m: any(
            _value(st, "driver_errors") not in (None, "0") for a in m for st in a.status
            if st.name == "tdct/experiment_runner"), 10.0), "the runner never counted it"
        return CaseResult(c.case_id, 10.0, c.depth, c.tip_mass, 1e-3, 1e-3, 2e-3, 5, True, "ok")

    try:
        with Spinner(ros_context, runner, driver):
            for _ in range(200):  # discovery: the runner's subscription matched (and ours)
                if pub.get_subscription_count() >= 2 or idle.wait(0.05):
                    break
            res = runner.checked(steps, case)
            clean = runner.checked(lambda c: CaseResult(c.case_id, 0.0, c.depth, c.tip_mass,
                                                        1e-3, 1e-3, 2e-3, 5, True, "ok"), case)
            # the next case, without an ERROR, is ok
    finally:
        runner.stop()
        driver.destroy_node()
        runner.destroy_node()
    assert not res.ok
    assert "tdct/tendon_driver/tendon_1" in res.message and "cut-off" in res.message
    assert clean.ok


@pytest.mark.parametrize("window", ["errors", "shapes"])
@pytest.mark.parametrize(("period", "jump", "off", "expect"), [
    (0.02, 0.0, 0.0, ""),
    (0.2, 0.0, 0.0, "FBGS frames at 5.0/s"),
    (0.02, 2e-3, 0.0, "shape not steady"),
    (0.02, 0.0, 0.5, "tension left the setpoint"),
])
def test_a_case_s_window_counts_only_if_its_data_are_sound(ros_context, period, jump, off,
                                                           expect, window):
    """wait_errors (Table 3) and wait_sound_shapes (pick_place, payload, orientation) over a
    window published over DDS with its stamps: a healthy 50 Hz window is taken; frames at
    5 Hz (a starved stream), a robot still moving (its error or tip moving 2 mm per 8
    frames) or a tension 0.5 N off its setpoint every other state are refused with the
    reason (the case is then retried, then FAILED; never ok)."""
    from geometry_msgs.msg import PoseStamped  # noqa: PLC0415
    from sensor_msgs.msg import JointState  # noqa: PLC0415
    from std_msgs.msg import Header  # noqa: PLC0415
    from tdct_msgs.msg import RobotShape, ShapeError  # noqa: PLC0415

    from tdct_ros.conversions import shape_from_arrays  # noqa: PLC0415

    runner = ExperimentRunner(context=ros_context)
    rig = Node("fake_rig", namespace="/tdct", context=ros_context)
    pub_tip = rig.create_publisher(PoseStamped, "shape/predicted_tip", 10)
    pub_err = rig.create_publisher(ShapeError, "shape/error", 50)
    pub_shape = rig.create_publisher(RobotShape, "shape/measured", 50)
    pub_js = rig.create_publisher(JointState, "tendons/joint_states", 10)
    idle = threading.Event()
    stop = threading.Event()
    result: list = []
    s = np.linspace(0.0, 0.15, 16)

    def feed() -> None:
        k = 0
        t0 = time.monotonic()
        while not stop.is_set():
            now = rig.get_clock().now()
            moved = jump * k / 8  # moving all along: every window sees it
            tip = PoseStamped()
            tip.header.stamp = now.to_msg()
            pub_tip.publish(tip)
            js = JointState(name=["tendon_1", "tendon_2", "tendon_3", "tendon_4"],
                            effort=[5.0 + off * (k % 2), 0.0, 0.0, 0.0])
            js.header.stamp = now.to_msg()
            pub_js.publish(js)
            err = ShapeError(rmse=1e-3 + moved, tip_error=1e-3, max_error=2e-3,
                             point_count=50)
            err.header.stamp = now.to_msg()
            pub_err.publish(err)
            pos = np.column_stack([np.zeros_like(s), moved * s / s[-1], s])
            pub_shape.publish(shape_from_arrays(Header(stamp=now.to_msg(), frame_id="tdct_base"),
                                                s, pos, None))
            k += 1
            # on a schedule (the stamps' rate is the test's figure, not the loop's)
            stop.wait(max(0.0, t0 + k * period - time.monotonic()))

    t = None
    try:
        with Spinner(ros_context, runner, rig):
            for _ in range(200):  # discovery
                if min(pub_err.get_subscription_count(), pub_js.get_subscription_count(),
                       pub_tip.get_subscription_count(),
                       pub_shape.get_subscription_count()) > 0 or idle.wait(0.05):
                    break
            t = threading.Thread(target=feed, daemon=True)
            t.start()
            if window == "errors":
                result.append(runner.wait_errors(8, 30.0, hold=[5.0, 0.0, 0.0, 0.0]))
            else:
                result.append(runner.wait_sound_shapes(8, 30.0,
                                                       hold=np.array([5.0, 0.0, 0.0, 0.0])))
    finally:
        stop.set()
        if t is not None:  # (its last publish done before the publishers go)
            t.join(timeout=5)
        runner.stop()
        rig.destroy_node()
        runner.destroy_node()
    errs, why = result[0]
    if not expect:
        assert errs is not None and len(errs) == 8 and why == "", why
    else:
        assert errs is None and why.startswith(expect), why
        # the starved stream's refusal is the one callers tell apart (test_bringup accepts it)
        assert bool(STARVED.fullmatch(why)) == expect.startswith("FBGS frames"), why


class _DiesDuringTheRetryWait(threading.Event):
    """The runner's stop event; the first wait (the retry wait) is where bringup tells it a
    node died, as it does when its poll sees the death after the case had already failed."""

    def __init__(self, runner: ExperimentRunner, reason: str) -> None:
        super().__init__()
        self.runner, self.reason = runner, reason

    def wait(self, timeout=None) -> bool:
        if self.reason:
            reason, self.reason = self.reason, ""
            self.runner.stop(reason)
        return super().wait(timeout)


def test_a_node_death_seen_during_the_retry_wait_names_the_case_s_failure(ros_context):
    """A case fails (an axis refused: the killed node's doing) and the node's death reaches
    the runner only in the retry wait: the recorded case names the death first, and keeps
    what it saw; no retry runs."""
    runner = ExperimentRunner(context=ros_context)
    runner._stop = _DiesDuringTheRetryWait(runner, "model_node died (exit code -9)")
    case = table3_cases()[0]
    runs: list[str] = []

    def steps(c) -> CaseResult:
        runs.append(c.case_id)
        return CaseResult(c.case_id, 10.0, c.depth, c.tip_mass, 0.0, 0.0, 0.0, 0, False,
                          "insertion: refused: axis not ready")

    try:
        res = runner.with_retries(steps, case)
    finally:
        runner.destroy_node()
    assert len(runs) == 1
    assert not res.ok
    assert res.message.startswith("model_node died (exit code -9)"), res.message
    assert "insertion: refused: axis not ready" in res.message


def _runner_status(msgs: list, text: str) -> bool:
    return any(st.name == "tdct/experiment_runner" and text in st.message
               for m in msgs for st in m.status)


def test_the_wait_for_the_rig_does_not_count_a_kernel_compile_and_names_what_is_missing(
        ros_context, tmp_path, monkeypatch):
    """A first start after an install compiles the kernels under the kernel lock for minutes
    on a loaded machine (beside a second suite: over 300 s, and the run was refused "rig not
    ready"). While the lock is held the runner says so and waits past ready_timeout; once it
    is released the rest of ready_timeout runs out and the refusal names what is missing."""
    lock = tmp_path / "kernels.lock"
    monkeypatch.setattr(kernel_warmup, "lock_path", lambda: lock)
    probe = Node("probe", context=ros_context)
    diags = Collector()
    probe.create_subscription(DiagnosticArray, "/diagnostics", diags, 50)
    compile_ = kernel_warmup.kernel_lock(path=lock)  # another process compiling, as it were
    assert compile_.__enter__()
    runner = ExperimentRunner(context=ros_context, parameter_overrides=[
        Parameter("wait_for_recorder", value=False), Parameter("ready_timeout", value=0.5)])
    try:
        with Spinner(ros_context, runner, probe):
            assert diags.holds_within(lambda m: _runner_status(m, "being compiled"), 20.0), \
                "the runner never said it waits for a compile"
            assert not runner.finished.wait(2.0), "refused during the compile"
            compile_.__exit__(None, None, None)
            compile_ = None
            assert runner.finished.wait(30.0)
            assert diags.holds_within(lambda m: _runner_status(
                m, "rig not ready: no finite tendon tensions; no insertion position"), 20.0), \
                [st.message for m in diags.messages[-5:] for st in m.status]
    finally:
        if compile_ is not None:
            compile_.__exit__(None, None, None)
        runner.stop()
        runner.destroy_node()
        probe.destroy_node()
