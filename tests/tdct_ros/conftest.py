"""Shared setup of the ROS tests (everything under tests/tdct_ros).

- DDS discovery stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) and every test
  gets its own ROS_DOMAIN_ID, reserved through domain_coordinator so that test sessions running
  at the same time on this machine (other developers, CI) do not see each other's nodes. The
  variables are set in os.environ, so subprocesses a test starts (console scripts) inherit them.
- Where rclpy is absent, the tests here are skipped with the reason; nowhere else.
- Fixtures: ``ros_domain_id`` (the test's domain id), ``ros_context`` (an initialised rclpy
  Context of the test's own, shut down afterwards), ``ros_env`` (environment for subprocesses).
- A process a test started (or its children) that still runs after the test is killed and
  named in a warning: left running, it kept its nodes on the domain, and the next test given
  that domain was refused by bringup ("in use by nodes this run did not start: /tdct/fbgs").
  Each test's processes carry a token in their environment (``TDCT_TEST_TOKEN``).
- A domain is handed out only if no participant on this machine is on it (while another is
  free), and handed back once its participants are gone, or with a warning naming them:
  this process's own destroyed nodes had kept theirs until the garbage collector ran.
"""

from __future__ import annotations

import contextlib
import gc
import os
import random
import signal
import time
import uuid
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

from tdct_ros.graph_check import _bound_udp_ports, _udp_sockets, block_bound, domain_block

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


def _domains_in_order(start: int) -> list[int]:
    """Domains 1..100 from ``start`` on, those whose RTPS port block someone on this machine
    still binds moved last.

    Why: a domain handed back to domain_coordinator is not yet empty. A participant of the
    test that had it may still be on its way out (a process exiting, a context not yet
    finalised), or a process that never reserved it may be there; given to the next test, its
    nodes were seen there ("ROS_DOMAIN_ID 45 is in use by nodes this run did not start:
    /tdct/force_sensor"). Domains 1..100 lie below the ephemeral ports, so a bound port in a
    block is a participant (tdct_ros.graph_check.domain_unused_here)."""
    order = [(start + i) % 100 + 1 for i in range(100)]
    bound = _bound_udp_ports()
    if bound is None:
        return order
    free = [d for d in order if not _held(d, bound)]
    return free + [d for d in order if d not in free]


def _held(domain: int, bound: set[int] | None = None) -> bool:
    """Whether a UDP port of ``domain``'s RTPS block is bound on this machine (whatever a
    test set its discovery variables to); False where /proc cannot tell."""
    if bound is None and (bound := _bound_udp_ports()) is None:
        return False
    return block_bound(domain, bound)


@contextlib.contextmanager
def _reserve_domain(start: int | None = None) -> Iterator[int]:
    """A domain no other test session holds (domain_coordinator) and, where there is one,
    that no participant on this machine is on (:func:`_domains_in_order`)."""
    try:
        from domain_coordinator import domain_id  # noqa: PLC0415 - optional
    except ImportError:  # pragma: no cover - domain_coordinator ships with the build set
        yield next(_FALLBACK_DOMAINS)
        return
    order = iter(_domains_in_order(random.randrange(100) if start is None else start))
    with domain_id(lambda: next(order)) as did:
        try:
            yield did
        finally:
            _left_on(did)


def _left_on(domain: int, grace: float = 5.0) -> None:
    """Before ``domain`` is handed back: wait (up to ``grace`` s) until no participant on this
    machine is on it, collecting this process's garbage first (a node whose state machine or
    action client outlived ``destroy_node`` kept its participant until the collector
    finalised it, test_node_teardown.py); warn naming the processes still on it after that
    (the next reservation passes it over)."""
    if not _held(domain):
        return
    gc.collect()
    deadline = time.monotonic() + grace
    while _held(domain) and time.monotonic() < deadline:
        time.sleep(0.1)
    if _held(domain):
        warnings.warn(f"ROS_DOMAIN_ID {domain} is still used after its test: "
                      f"{_participants_on(domain)}", stacklevel=1)


def _participants_on(domain: int) -> list[str]:
    """'pid command line' of the processes holding a UDP port of ``domain``'s RTPS block."""
    block = domain_block(domain)
    inodes = {f"socket:[{inode}]" for port, inode in _udp_sockets() or [] if port in block}
    found = []
    for entry in Path("/proc").iterdir():
        with contextlib.suppress(OSError):
            if entry.name.isdigit() and inodes & _links((entry / "fd").iterdir()):
                found.append(f"{entry.name} " + (entry / "cmdline").read_bytes().replace(
                    b"\0", b" ").decode(errors="replace").strip())
    return found


def _links(fds: Iterator[Path]) -> set[str]:
    """What the file descriptors point at (one closed meanwhile is left out)."""
    links = set()
    for fd in fds:
        with contextlib.suppress(OSError):
            links.add(os.readlink(fd))
    return links


def _processes_with(token: str) -> dict[int, str]:
    """pid -> command line of the processes whose environment holds ``token``."""
    mark = f"TDCT_TEST_TOKEN={token}".encode()
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if mark in (entry / "environ").read_bytes().split(b"\0"):
                found[int(entry.name)] = (entry / "cmdline").read_bytes().replace(
                    b"\0", b" ").decode(errors="replace").strip()
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return found


def _kill_leftovers(token: str, test: str, grace: float = 5.0) -> None:
    deadline = time.monotonic() + grace  # (a process may still be on its way out)
    while (left := _processes_with(token)) and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in left:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    if left:
        warnings.warn(f"{test} left {len(left)} process(es) running, killed: "
                      f"{sorted(left.values())}", stacklevel=1)


@pytest.fixture(autouse=True)
def ros_domain_id(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest
                  ) -> Iterator[int]:
    """A ROS_DOMAIN_ID reserved for this test (1..100), set in os.environ for its duration;
    whatever the test started that is still running afterwards is killed (and named)."""
    token = uuid.uuid4().hex
    with _reserve_domain() as did:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(did))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        monkeypatch.setenv("TDCT_TEST_TOKEN", token)
        try:
            yield did
        finally:
            if Path("/proc").is_dir():
                _kill_leftovers(token, request.node.nodeid)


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
