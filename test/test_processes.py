"""Node processes (:mod:`lipm_mpc_ros.ros.processes`): the one home of the demo's, the benchmarks' and the
harness's environment, command line and stop (SIGTERM, then SIGKILL).

No ROS: the children here are plain Python scripts.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lipm_mpc_ros.ros import processes
from lipm_mpc_ros.ros.demo import NodeProcess as DemoNodeProcess

#: A child that ignores SIGTERM once it has said so on stdout, then sleeps (longer than any test waits).
STUBBORN = ("import signal, sys, time\n"
            "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "print('ready', flush=True)\n"
            "time.sleep(120)\n")
#: A child that keeps the default SIGTERM (dies of it) once it has said it runs.
OBEDIENT = "import sys, time\nprint('ready', flush=True)\ntime.sleep(120)\n"


def started(code: str) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    assert process.stdout.readline().strip() == b"ready"
    return process


@pytest.mark.parametrize(("value", "text"), [
    (True, "true"), (False, "false"), (1.0, "1.0"), (0.01, "0.01"), (3, "3"), ("odom", "odom"), ("", "''"),
    ([1.0, 2.0], "[1.0, 2.0]"), (("a", True), "[a, true]"),
])
def test_ros_parameter_is_the_yaml_rcl_reads(value, text):
    assert processes.ros_parameter(value) == text


def test_ros_parameter_refuses_what_ros_cannot_type():
    with pytest.raises(TypeError):
        processes.ros_parameter({"a": 1})


def test_ros_args_put_the_parameters_last():
    args = processes.ros_args("lipm_mpc", {"control_period": 0.01}, ["--params-file", "p.yaml"])
    assert args == ["--ros-args", "-r", "__node:=lipm_mpc", "--params-file", "p.yaml", "-p", "control_period:=0.01"]


def test_node_command_leaves_out_empty_ros_args():
    assert processes.node_command("m", {}, pre_args=["listen"]) == [sys.executable, "-m", "m", "listen"]
    assert processes.node_command("m", {"x": 1}, pre_args=["source"]) == [
        sys.executable, "-m", "m", "source", "--ros-args", "-p", "x:=1"]


def test_child_env_extras(monkeypatch, tmp_path):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    monkeypatch.delenv("PYTHONUNBUFFERED", raising=False)
    plain = processes.child_env(None, tmp_path)
    assert plain["ROS_DOMAIN_ID"] == "7" and plain["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert plain["ROS_LOG_DIR"] == str(tmp_path) and "PYTHONUNBUFFERED" not in plain
    forced = processes.child_env(42, tmp_path, force_localhost=True, unbuffered=True)
    assert forced["ROS_DOMAIN_ID"] == "42" and forced["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert forced["PYTHONUNBUFFERED"] == "1" and forced["RCUTILS_LOGGING_BUFFERED_STREAM"] == "0"
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE")
    assert processes.child_env(1, tmp_path)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_terminate_says_whether_it_had_to_kill():
    obedient = started(OBEDIENT)
    assert processes.terminate(obedient, timeout=30.0) is False
    assert obedient.returncode == -15
    stubborn = started(STUBBORN)
    assert processes.terminate(stubborn, timeout=0.5) is True
    assert stubborn.returncode == -9
    assert processes.terminate(stubborn) is False  # exited already: nothing to do
    assert processes.stop(stubborn) == -9


def test_demo_node_process_reports_its_exit_code(tmp_path):
    """The demo's failure path reads ``returncode`` of a node that exited."""
    (tmp_path / "exits_three.py").write_text("import sys\nsys.exit(3)\n")
    env = processes.child_env(None, tmp_path / "ros_log", unbuffered=True)
    env["PYTHONPATH"] = str(tmp_path)
    proc = DemoNodeProcess("exits_three", {}, tmp_path / "exits_three.log", env)
    proc.process.wait(timeout=60.0)
    assert not proc.alive() and proc.returncode == 3
    assert proc.stop() == 3
    assert Path(proc.log).exists()


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and has not ended (a zombie has)."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_node_ends_with_the_process_that_started_it(tmp_path, request):
    """A node started with :func:`processes.child_env` gets SIGTERM when its parent dies (a test run, demo or
    benchmark killed), instead of running on as an orphan on a ROS domain the next run leases (found: an mpc
    node and a fake robot kept publishing for 50 min and failed another suite's test)."""
    import signal
    import time

    from ros_harness import allocate_domain

    lease = allocate_domain(request.node.nodeid)
    log = tmp_path / "node.log"
    parent_code = (
        "import time\n"
        "from pathlib import Path\n"
        "from lipm_mpc_ros.ros import processes\n"
        f"env = processes.child_env({lease.domain_id}, {str(tmp_path / 'ros')!r})\n"
        f"child = processes.start_node('lipm_mpc_ros.ros.footstep_plan_publisher', env, Path({str(log)!r}))\n"
        "print(child.pid, flush=True)\n"
        "time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    child = int(parent.stdout.readline())
    try:
        deadline = time.monotonic() + 60.0
        while not log.read_bytes().strip() and time.monotonic() < deadline:  # the node runs (it logged)
            time.sleep(0.1)
        parent.kill()
        parent.wait(10.0)
        deadline = time.monotonic() + 30.0
        while _running(child) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _running(child), f"the node outlived its parent: {log.read_text(errors='replace')[-2000:]}"
    finally:
        if _running(child):
            os.kill(child, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
        lease.release()
