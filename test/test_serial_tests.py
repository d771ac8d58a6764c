"""The serial tests of ``make test`` (pytest-xdist): each runs alone (``conftest.serial_lock``).

The lock is checked with non-blocking probes (what another worker would get at that moment), never with a
sleep: a serial test holds it exclusively, the others hold it shared, and a serial test waiting for it holds
the turnstile that every test passes first, so the other workers start nothing new meanwhile.
"""

from __future__ import annotations

import ast
import fcntl
import threading
import uuid
from pathlib import Path

import pytest
from conftest import SERIAL_TESTS, _is_listed_serial, long_files_first, serial_lock, serial_lock_paths

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def xdist_run(monkeypatch):
    """This process as a worker of a fresh xdist run (its own lock files)."""
    monkeypatch.setenv("PYTEST_XDIST_TESTRUNUID", f"selftest-{uuid.uuid4().hex}")
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw7")
    paths = serial_lock_paths()
    yield paths
    for path in paths:
        path.unlink(missing_ok=True)


def _can_take(path: Path, mode: int) -> bool:
    """Whether another worker could take ``path``'s lock in ``mode`` now (a separate open file)."""
    with open(path, "a+") as probe:
        try:
            fcntl.flock(probe, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        fcntl.flock(probe, fcntl.LOCK_UN)
        return True


def test_without_xdist_there_is_no_lock(monkeypatch) -> None:
    monkeypatch.delenv("PYTEST_XDIST_TESTRUNUID", raising=False)
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    assert serial_lock_paths() is None
    with serial_lock(True):
        pass


def test_a_serial_test_excludes_every_other_test(xdist_run) -> None:
    turnstile, lock = xdist_run
    with serial_lock(True):
        assert not _can_take(lock, fcntl.LOCK_SH)
        assert not _can_take(turnstile, fcntl.LOCK_EX)
    assert _can_take(lock, fcntl.LOCK_EX)


def test_other_tests_share_the_lock_and_keep_a_serial_one_out(xdist_run) -> None:
    turnstile, lock = xdist_run
    with serial_lock(False):
        assert _can_take(lock, fcntl.LOCK_SH)  # another worker's ordinary test runs beside it
        assert not _can_take(lock, fcntl.LOCK_EX)  # a serial one does not
        assert _can_take(turnstile, fcntl.LOCK_EX)  # and the turnstile is free


def test_a_waiting_serial_test_holds_the_turnstile_then_runs_alone(xdist_run) -> None:
    turnstile, lock = xdist_run
    entered, release = threading.Event(), threading.Event()

    def serial_test() -> None:
        with serial_lock(True):
            entered.set()
            release.wait(30)

    with serial_lock(False):
        waiter = threading.Thread(target=serial_test, daemon=True)
        waiter.start()
        for _ in range(3000):  # until the waiting serial test holds the turnstile (no new test may start)
            if not _can_take(turnstile, fcntl.LOCK_EX):
                break
            threading.Event().wait(0.01)
        assert not _can_take(turnstile, fcntl.LOCK_EX)
        assert not entered.is_set()  # it waits for this test to end
    assert entered.wait(30)
    assert not _can_take(lock, fcntl.LOCK_SH)
    release.set()
    waiter.join(30)
    assert _can_take(lock, fcntl.LOCK_EX) and _can_take(turnstile, fcntl.LOCK_EX)


def test_listed_serial_tests_are_marked_by_file_or_id() -> None:
    assert _is_listed_serial("test/test_integration_wallclock.py::test_stall_of_the_mpc_node_ends_standing")
    assert _is_listed_serial("test/test_realtime.py::test_a_short_run_gives_every_figure")
    assert not _is_listed_serial("test/test_realtime.py::test_deadline_misses_count_the_periods_without_a_command")
    assert not _is_listed_serial("test/test_integration_walk.py::test_walk")


@pytest.mark.parametrize("entry", SERIAL_TESTS)
def test_every_listed_serial_test_exists(entry: str) -> None:
    path, _, name = entry.partition("::")
    assert (REPO / path).is_file(), entry
    if name:
        functions = {n.name for n in ast.walk(ast.parse((REPO / path).read_text())) if isinstance(n, ast.FunctionDef)}
        assert name in functions, entry


def test_make_test_runs_the_suite_on_two_workers_by_file() -> None:
    import shutil
    import subprocess

    if shutil.which("make") is None:
        pytest.skip("no make")
    dry = subprocess.run(["make", "-n", "test"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    pytest_line = next(line for line in dry.stdout.splitlines() if " -m pytest " in line)
    assert " -n 2 --dist loadfile " in pytest_line and pytest_line.rstrip().endswith(" test"), pytest_line
    assert " --durations=25 " in pytest_line, pytest_line  # CI's log names the slowest tests and files
    assert " --no-loadscope-reorder " in pytest_line, pytest_line  # the files in conftest's order


class _Item:
    """What :func:`conftest.long_files_first` reads of a collected test: its id and markers."""

    def __init__(self, nodeid: str, *markers: str) -> None:
        self.nodeid, self.markers = nodeid, markers

    def get_closest_marker(self, name: str):
        return name if name in self.markers else None


def test_files_whose_tests_take_seconds_each_are_handed_out_first() -> None:
    """Node processes (``ros``), ``slow`` tests and the body's walks first, then the quick files; each group by
    number of tests, most first, every file whole with its tests in their order."""
    items = [_Item("test/test_a.py::x"), _Item("test/test_a.py::y"), _Item("test/test_a.py::z"),
             _Item("test/test_integration_b.py::x", "ros"), _Item("test/test_c.py::x"),
             _Item("test/test_body_d.py::x"), _Item("test/test_body_d.py::y"),
             _Item("test/test_e.py::x"), _Item("test/test_e.py::y", "slow")]
    long_files_first(items)
    assert [item.nodeid for item in items] == [
        "test/test_body_d.py::x", "test/test_body_d.py::y", "test/test_e.py::x", "test/test_e.py::y",
        "test/test_integration_b.py::x", "test/test_a.py::x", "test/test_a.py::y", "test/test_a.py::z",
        "test/test_c.py::x"]
