"""The simulated suite, idle, tells the truth on /diagnostics: every status OK.

Brought up as tdct-bringup brings it up (every node its own process, the installed
sim.yaml, nothing commanded). Every status name seen must be OK at one moment (each name's
latest status), within a generous start-up time: a WARN that never clears (the scheduler's
input WARN in mode off did) fails this with the names and messages still not OK.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

import rclpy
import rclpy.context
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node

from tdct_ros.bringup import DEFAULT_PARAMS, Suite

from .ros_helpers import Spinner, stopped_cleanly

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

# the statuses an idle simulated suite must have (more may come: they must be OK too)
EXPECTED = ("tdct/model", "tdct/model/tip_load_estimate", "tdct/tendon_driver/tendon_1",
            "tdct/tendon_driver/tendon_4", "tdct/insertion_driver/insertion", "tdct/fbgs",
            "tdct/stiffness_scheduler", "tdct/tip_controller", "tdct/recorder",
            "tdct/sim_rig")


class Watch(Node):
    def __init__(self, **kw) -> None:
        super().__init__("_idle_watch", **kw)
        self.cond = threading.Condition()
        self.latest: dict[str, tuple[bytes, str]] = {}
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on, 100)

    def _on(self, msg: DiagnosticArray) -> None:
        with self.cond:
            for st in msg.status:
                self.latest[st.name] = (st.level, st.message)
            self.cond.notify_all()

    def not_ok(self) -> dict[str, str]:
        missing = {n: "(no status yet)" for n in EXPECTED if n not in self.latest}
        bad = {n: m for n, (lvl, m) in self.latest.items() if lvl != DiagnosticStatus.OK}
        return {**missing, **bad}


def test_every_status_of_the_idle_suite_is_ok(tmp_path, ros_domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    suite = Suite(Path(DEFAULT_PARAMS), tmp_path, True, env)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    watch = Watch(context=ctx)
    spinner = Spinner(ctx, watch)
    suite.start(bag_name="bag")
    try:
        with watch.cond:
            all_ok = watch.cond.wait_for(lambda: not watch.not_ok(), 180.0)
            left = watch.not_ok()
        assert all_ok, f"not OK after 180 s: {left}"
        assert not suite.dead(), suite.dead()
    finally:
        spinner.close()
        watch.destroy_node()
        rclpy.try_shutdown(context=ctx)
        codes = suite.stop(timeout=30.0)
    assert all(stopped_cleanly(c, suite.log(n)) for n, c in codes.items()), codes
