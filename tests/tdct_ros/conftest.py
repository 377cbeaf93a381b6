"""Shared setup of the ROS tests (everything under tests/tdct_ros).

- DDS discovery stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and every test
  gets its own ROS_DOMAIN_ID, reserved through domain_coordinator so that test sessions running
  at the same time on this machine (other developers, CI) do not see each other's nodes. The
  variables are set in os.environ, so subprocesses a test starts (console scripts) inherit them.
- Where rclpy is absent, the tests here are skipped with the reason; nowhere else.
- Fixtures: ``ros_domain_id`` (the test's domain id), ``ros_context`` (an initialised rclpy
  Context of the test's own, shut down afterwards), ``ros_env`` (environment for subprocesses).
"""

from __future__ import annotations

import contextlib
import os
import random
from collections.abc import Iterator
from pathlib import Path

import pytest

try:
    import rclpy
    import rclpy.context
except ImportError as exc:  # pragma: no cover - depends on the environment
    rclpy = None
    RCLPY_MISSING = f"rclpy is not importable ({exc}); run scripts/bootstrap, use .venv/bin/python"
else:
    RCLPY_MISSING = ""

HERE = Path(__file__).resolve().parent
_FALLBACK_DOMAINS = iter(random.Random(os.getpid()).sample(range(1, 101), 100))


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: needs the real ROS 2 Jazzy (rclpy over DDS)")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not RCLPY_MISSING:
        return
    skip = pytest.mark.skip(reason=RCLPY_MISSING)
    for item in items:
        if HERE in Path(str(item.fspath)).resolve().parents:
            item.add_marker(skip)


@contextlib.contextmanager
def _reserve_domain() -> Iterator[int]:
    try:
        from domain_coordinator import domain_id  # noqa: PLC0415 - optional
    except ImportError:  # pragma: no cover - domain_coordinator ships with the build set
        yield next(_FALLBACK_DOMAINS)
        return
    start = random.randrange(100)
    counter = iter(range(start, start + 100))
    with domain_id(lambda: next(counter) % 100 + 1) as did:
        yield did


@pytest.fixture(autouse=True)
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A ROS_DOMAIN_ID reserved for this test (1..100), set in os.environ for its duration."""
    with _reserve_domain() as did:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(did))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield did


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for a subprocess that must join this test's ROS graph (and only it)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(ros_domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def ros_context(ros_domain_id: int) -> Iterator[rclpy.context.Context]:
    """An rclpy Context of this test's own, on its domain; shut down after the test."""
    if rclpy is None:
        pytest.skip(RCLPY_MISSING)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
