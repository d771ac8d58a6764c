"""Node processes of the topic-level benchmarks (``soak``, ``realtime``): environment, start, stop.

The nodes run as ``python -m <module> --ros-args ...`` children of the
benchmark (the deployment's own code paths). Facts this relies on
(``/work/shared/ros-on-pypi.md``): no fork after ``rclpy.init`` (plain
``subprocess``), a child needs ``HOME``/``ROS_LOG_DIR``, and SIGTERM then
SIGKILL stops a node reliably.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any


def child_env(domain: int, log_dir: str) -> dict[str, str]:
    """The environment of a node process on ROS domain ``domain``, logging under ``log_dir``.

    Discovery stays on loopback unless the environment says otherwise.
    """
    env = dict(os.environ)
    env.setdefault("HOME", str(Path.home()))
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_LOG_DIR"] = log_dir
    return env


def ros_parameter(value: Any) -> str:
    """``value`` as the text of ``-p name:=value`` (floats keep a decimal point, so ROS types them double)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def start_node(module: str, env: Mapping[str, str], log_path: Path,
               params: Mapping[str, Any] | None = None, extra_args: Sequence[str] = (),
               pre_args: Sequence[str] = ()) -> subprocess.Popen:
    """Start ``python -m module [pre_args...] [--ros-args -p k:=v ...]``; stdout and stderr go to ``log_path``."""
    command = [sys.executable, "-m", module, *pre_args]
    if params or extra_args:
        command += ["--ros-args", *extra_args]
        for key, value in (params or {}).items():
            command += ["-p", f"{key}:={ros_parameter(value)}"]
    with open(log_path, "wb") as log:  # the child keeps its own descriptor
        return subprocess.Popen(command, env=dict(env), stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT)


def stop(process: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """SIGTERM, then SIGKILL after ``timeout`` s; the exit code (negative: killed by that signal)."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5.0)
    return process.returncode


def check_alive(processes: Mapping[str, subprocess.Popen], log_dir: str) -> None:
    """Raise RuntimeError if one of the node ``processes`` has exited."""
    for name, process in processes.items():
        if process.poll() is not None:
            raise RuntimeError(f"{name} exited with {process.returncode} (logs in {log_dir})")


def spin_until(executor: Any, predicate: Callable[[], bool], timeout: float, what: str,
               processes: Mapping[str, subprocess.Popen], log_dir: str) -> None:
    """Spin ``executor`` until ``predicate()``; RuntimeError if a node exits or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while not predicate():
        check_alive(processes, log_dir)
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for {what} (logs in {log_dir})")
        executor.spin_once(timeout_sec=0.05)
