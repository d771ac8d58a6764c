"""pytest setup shared by the tests: test/ on sys.path, the per-test ROS session fixture, serial tests.

``make test`` runs the suite on every core (pytest-xdist, ``-n``). The ROS tests keep apart by their
leased domains (:func:`ros_harness.allocate_domain`), and the topic-level tests that judge control run in
lockstep, so their verdict does not depend on the load. The few tests that run on the wall clock and whose
outcome a busy machine could change are **serial**: marked ``serial`` (explicitly, or listed in
:data:`SERIAL_TESTS`), each runs alone: it takes an exclusive lock that every other test of the run holds
shared while it runs (``fcntl.flock`` on one file per run, ``PYTEST_XDIST_TESTRUNUID``), so it starts once the
other workers' tests in progress have finished and none starts until it has. Without xdist nothing changes.
Under xdist the files whose tests take seconds each are handed out first (:func:`long_files_first`), and with
``--durations`` the summary adds the slowest files and each worker's seconds.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: Tests on the wall clock whose verdict a loaded machine could change (node ids without parameters;
#: a file name alone marks the whole file). Each runs alone under xdist.
SERIAL_TESTS = (
    "test/test_integration_wallclock.py",
    "test/test_realtime.py::test_a_short_run_gives_every_figure",
    "test/test_integration_bad_inputs.py::test_stale_state_goes_open_loop_then_resumes",
    "test/test_integration_bad_inputs.py::test_no_state_at_start_is_stale",
    "test/test_bag.py::test_recorder_bag_of_a_live_walk",
    "test/test_bag.py::test_demo_records_the_walk_as_a_bag",
)


def _is_listed_serial(nodeid: str) -> bool:
    base = nodeid.split("[", 1)[0]
    return any(base == entry or base.startswith(entry + "::") for entry in SERIAL_TESTS)


#: Test files scheduled first under xdist besides those with tests marked ``ros`` or ``slow`` or using the ``ros``
#: fixture: the body's MuJoCo walks (seconds a test, unmarked) and the benchmarks' command lines (test_bench: the
#: longest file, about 140 s of CPU).
LONG_FILE_PREFIXES = ("test/test_body_", "test/test_bench.py", "test/test_startup.py")


def long_files_first(items: list) -> None:
    """Order the files (whole, each keeping its tests' order) as xdist hands them out (``make test`` passes
    ``--no-loadscope-reorder``): the files whose tests take seconds each (node processes: ``ros``; ``slow``;
    :data:`LONG_FILE_PREFIXES`) first, then the others, each group by number of tests, most first (xdist's own
    order). The run then ends on files of quick tests and both workers finish together (by number of tests
    alone, the files of one to three topic-level walks came last, one worker walking them while the other had
    nothing left)."""
    files: dict[str, list] = {}
    for item in items:
        files.setdefault(item.nodeid.split("::", 1)[0], []).append(item)

    def long(path: str, tests: list) -> bool:
        return path.startswith(LONG_FILE_PREFIXES) or any(
            t.get_closest_marker("ros") is not None or t.get_closest_marker("slow") is not None
            or "ros" in getattr(t, "fixturenames", ()) for t in tests)

    order = sorted(files.items(), key=lambda entry: (not long(*entry), -len(entry[1])))
    items[:] = [item for _, tests in order for item in tests]


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _is_listed_serial(item.nodeid):
            item.add_marker(pytest.mark.serial)
    if os.environ.get("PYTEST_XDIST_WORKER"):
        long_files_first(items)


def serial_lock_paths() -> tuple[Path, Path] | None:
    """The lock files shared by the workers of this xdist run: the turnstile and the test lock (None without xdist)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not run or not os.environ.get("PYTEST_XDIST_WORKER"):
        return None
    base = Path(tempfile.gettempdir()) / f"lipm_mpc_ros-serial-{run}"
    return base.with_suffix(".turnstile"), base.with_suffix(".lock")


@contextlib.contextmanager
def serial_lock(exclusive: bool):
    """Held around one test: exclusive for a serial test, shared for the others (nothing without xdist).

    A serial test waiting for the lock holds the turnstile, which every test passes through before it takes
    the lock shared: so the other workers start no new test meanwhile, and the serial one cannot starve.
    """
    paths = serial_lock_paths()
    if paths is None:
        yield
        return
    with open(paths[0], "a+") as turnstile, open(paths[1], "a+") as lock:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        finally:
            if not exclusive:
                fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            fcntl.flock(turnstile, fcntl.LOCK_UN)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Setup, call and teardown of every test under the serial lock (its fixtures included)."""
    with serial_lock(item.get_closest_marker("serial") is not None):
        yield


#: Seconds of setup, call and teardown per test file, and per xdist worker (for the summary of ``--durations``).
_FILE_SECONDS: dict[str, float] = {}
_WORKER_SECONDS: dict[str, float] = {}


def pytest_runtest_logreport(report):
    path = report.nodeid.split("::", 1)[0]
    _FILE_SECONDS[path] = _FILE_SECONDS.get(path, 0.0) + report.duration
    worker = getattr(getattr(getattr(report, "node", None), "gateway", None), "id", None)
    if worker is not None:
        _WORKER_SECONDS[worker] = _WORKER_SECONDS.get(worker, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """With ``--durations``: the slowest test files (their tests' seconds summed) and each worker's seconds, to
    see where the suite's time goes and whether the workers finished together (``make test`` prints them)."""
    if config.getoption("durations", None) is None or not _FILE_SECONDS:
        return
    write = terminalreporter.write_line
    terminalreporter.section("slowest test files (setup + call + teardown of their tests)")
    for path, seconds in sorted(_FILE_SECONDS.items(), key=lambda item: -item[1])[:20]:
        write(f"{seconds:8.1f}s  {path}")
    write(f"{sum(_FILE_SECONDS.values()):8.1f}s  in all ({len(_FILE_SECONDS)} files)")
    if _WORKER_SECONDS:
        write("per worker: " + ", ".join(f"{w} {s:.1f}s" for w, s in sorted(_WORKER_SECONDS.items())))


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
