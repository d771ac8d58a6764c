"""pytest setup shared by the tests: test/ on sys.path, the per-test ROS session fixture."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)


@pytest.fixture
def ros(request, tmp_path):
    """A private ROS domain, a test node spun in the background, and node processes.

    The domain id is 100 + crc32(test id) mod 100 (the next free one if another
    test, worker or session holds it), set in os.environ with
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST before rclpy.init. Node processes
    are stopped (SIGTERM, then SIGKILL after 5 s) at the end; their output tails
    are printed when the test failed.
    """
    from ros_harness import RosSession, allocate_domain

    lease = allocate_domain(request.node.nodeid)
    session = None
    try:
        session = RosSession(lease.domain_id, tmp_path / "logs")
        yield session
    finally:
        if session is not None:
            report = getattr(request.node, "rep_call", None)
            failed = report is None or report.failed
            errors = session.node.errors
            session.close()
            if errors:
                print(f"\nerrors in the test node's executor: {errors!r}")
            if failed:
                print(f"\nROS_DOMAIN_ID={lease.domain_id}, logs in {tmp_path / 'logs'}")
                print(session.tails())
        lease.release()
