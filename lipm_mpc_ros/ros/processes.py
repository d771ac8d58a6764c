"""Node processes: environment, command line, start and stop of ``python -m <module> --ros-args ...`` children.

One home for what the demo (:mod:`.demo`), the topic-level benchmarks
(``bench realtime``, ``soak``, ``trajectory``) and the integration tests'
harness (``test/ros_harness.py``) do alike. The nodes run as children of the
caller (the deployment's own code paths). Facts this relies on
(``/work/shared/ros-on-pypi.md``): no fork after ``rclpy.init`` (plain
``subprocess``), a child needs ``HOME``/``ROS_LOG_DIR``, and SIGTERM then
SIGKILL stops a node reliably. Imports no ROS package.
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


#: Environment variable of a node process started by :func:`child_env`'s caller: that caller's pid.
PARENT_ENV: str = "LIPM_MPC_PARENT_PID"


def die_with_parent() -> bool:
    """In a child started with :func:`child_env`'s environment: ask Linux to send SIGTERM (a clean shutdown)
    when the parent that started it dies (``prctl(PR_SET_PDEATHSIG)``), so that a killed test run, demo or
    benchmark leaves no node behind on its (released) ROS domain; a parent already gone: SIGTERM now.
    Whether it was asked (False without the variable, or off Linux)."""
    parent = os.environ.get(PARENT_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return False
    import ctypes

    pr_set_pdeathsig = 1
    if ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0) != 0:
        return False
    if os.getppid() != int(parent):  # the parent died before the request: nobody would send it
        os.kill(os.getpid(), signal.SIGTERM)
    return True


def default_domain() -> int:
    """The ROS domain of a benchmark run without one: $ROS_DOMAIN_ID, else 150 + pid mod 50."""
    value = os.environ.get("ROS_DOMAIN_ID")
    return int(value) if value else 150 + os.getpid() % 50


def child_env(domain: int | None, log_dir: str | os.PathLike[str], *, force_localhost: bool = False,
              unbuffered: bool = False) -> dict[str, str]:
    """The environment of a node process on ROS domain ``domain``, logging under ``log_dir``.

    Args:
        domain: ``ROS_DOMAIN_ID`` of the child (None: the one of this process's environment, if any).
        log_dir: ``ROS_LOG_DIR`` of the child.
        force_localhost: discovery on loopback whatever the environment says (default: on loopback
            unless the environment sets ``ROS_AUTOMATIC_DISCOVERY_RANGE``).
        unbuffered: the child's output reaches its files at once (``PYTHONUNBUFFERED=1``,
            ``RCUTILS_LOGGING_BUFFERED_STREAM=0``), for logs read while it runs.
    """
    env = dict(os.environ)
    env.setdefault("HOME", str(Path.home()))
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    if force_localhost:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    else:
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_LOG_DIR"] = str(log_dir)
    env[PARENT_ENV] = str(os.getpid())  # the child ends with this process (:func:`die_with_parent`)
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
        env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    return env


def ros_parameter(value: Any) -> str:
    """``value`` as the text of ``-p name:=value`` (YAML as rcl parses it).

    Floats keep a decimal point (so ROS types them double), an empty string is
    ``''``, lists and tuples are YAML sequences.

    Raises:
        TypeError: for a value of another type (ROS has no such parameter type).
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return value if value else "''"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(ros_parameter(v) for v in value) + "]"
    raise TypeError(f"cannot pass {value!r} as a ROS parameter")


def ros_args(name: str | None, params: Mapping[str, Any] | None, extra_args: Sequence[str] = ()) -> list[str]:
    """``--ros-args [-r __node:=name] extra_args... -p k:=v ...``.

    The ``-p`` come last: rcl applies parameter sources in command-line order, so
    a ``--params-file`` in ``extra_args`` after a ``-p`` would override it (measured).
    """
    args = ["--ros-args"]
    if name:
        args += ["-r", f"__node:={name}"]
    args += list(extra_args)
    for key, value in (params or {}).items():
        args += ["-p", f"{key}:={ros_parameter(value)}"]
    return args


def node_command(module: str, params: Mapping[str, Any] | None = None, extra_args: Sequence[str] = (),
                 pre_args: Sequence[str] = (), name: str | None = None) -> list[str]:
    """``python -m module [pre_args...] [--ros-args ...]`` (:func:`ros_args`; left out when there are none)."""
    args = ros_args(name, params, extra_args)
    return [sys.executable, "-m", module, *pre_args, *(args if len(args) > 1 else [])]


def start_node(module: str, env: Mapping[str, str], log_path: Path,
               params: Mapping[str, Any] | None = None, extra_args: Sequence[str] = (),
               pre_args: Sequence[str] = ()) -> subprocess.Popen:
    """Start :func:`node_command` (``python -m module [pre_args...] [--ros-args -p k:=v ...]``);
    stdout and stderr go to ``log_path``."""
    command = node_command(module, params, extra_args, pre_args)
    with open(log_path, "wb") as log:  # the child keeps its own descriptor
        return subprocess.Popen(command, env=dict(env), stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT)


def terminate(process: subprocess.Popen, timeout: float = 5.0) -> bool:
    """SIGTERM, then SIGKILL after ``timeout`` s (nothing if it has exited); True if it had to be killed."""
    if process.poll() is not None:
        return False
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=5.0)
        return True
    return False


def stop(process: subprocess.Popen, timeout: float = 5.0) -> int | None:
    """:func:`terminate` ``process``; its exit code (negative: killed by that signal)."""
    terminate(process, timeout)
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
