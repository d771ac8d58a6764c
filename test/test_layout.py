"""The ROS-free core stays ROS-free (issue 9).

Every core module is imported in a fresh interpreter in which an import hook
refuses ``rclpy``, every ``*_msgs`` / ``*_interfaces`` package and the other
ROS Python packages; ``simulate --json`` runs in such an interpreter too. The
adapters in ``lipm_mpc_ros.ros`` are the only place allowed to import ROS.
"""
from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import lipm_mpc_ros

REPO = Path(__file__).resolve().parents[1]
PLAN = REPO / "config" / "plans" / "straight.yaml"

# Prepended to the child's code: a meta-path finder that refuses ROS packages.
NO_ROS_HOOK = r'''
import sys
ROS_ROOTS = {"rclpy", "rosidl_runtime_py", "rosidl_parser", "rpyutils", "rcl_interfaces", "builtin_interfaces",
             "ament_index_python", "launch", "launch_ros", "rosgraph_msgs", "unique_identifier_msgs"}
class RefuseRos:
    def find_spec(self, name, path=None, target=None):
        root = name.split(".")[0]
        if root in ROS_ROOTS or root.endswith("_msgs") or root.endswith("_interfaces") or root.endswith("_srvs"):
            raise ImportError(f"ROS package {name!r} imported by the ROS-free core")
        return None
sys.meta_path.insert(0, RefuseRos())
'''


def core_modules() -> list[str]:
    """Every module of the package outside ``lipm_mpc_ros.ros`` and ``lipm_mpc_ros.benchmarks``.

    ``benchmarks`` runs the nodes (realtime, soak) and so may import rclpy
    inside its functions; it is not part of the core. ``cli`` is included:
    ``simulate`` and ``bench``'s argument parsing must work without ROS.
    """
    names = []
    for info in pkgutil.walk_packages(lipm_mpc_ros.__path__, prefix="lipm_mpc_ros."):
        if info.name.startswith(("lipm_mpc_ros.ros", "lipm_mpc_ros.benchmarks")):
            continue
        names.append(info.name)
    return sorted(names)


def run_without_ros(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_ROS_HOOK + code, *args], capture_output=True, text=True,
                          timeout=120, cwd=REPO)


def test_the_hook_refuses_rclpy():
    """The guard itself works: importing rclpy under the hook fails."""
    result = run_without_ros("import rclpy")
    assert result.returncode != 0
    assert "ROS package 'rclpy' imported by the ROS-free core" in result.stderr
    result = run_without_ros("import geometry_msgs.msg")
    assert result.returncode != 0 and "geometry_msgs" in result.stderr


def test_the_adapters_are_outside_the_core():
    modules = core_modules()
    assert "lipm_mpc_ros.mpc" in modules and "lipm_mpc_ros.simulation" in modules
    assert not any(name.startswith("lipm_mpc_ros.ros") for name in modules)
    ros_modules = {info.name for info in pkgutil.iter_modules([str(REPO / "lipm_mpc_ros" / "ros")])}
    assert {"mpc_node", "fake_robot_node", "footstep_plan_publisher", "demo", "messages", "parameters",
            "diagnostics", "runtime"} <= ros_modules


@pytest.mark.parametrize("module", core_modules())
def test_core_module_imports_without_ros(module):
    result = run_without_ros(f"import importlib; importlib.import_module({module!r})")
    assert result.returncode == 0, result.stderr[-2000:]


def test_simulate_runs_without_ros():
    code = "import sys; from lipm_mpc_ros.cli.simulate import main; sys.exit(main(sys.argv[1:]))"
    result = run_without_ros(code, "--plan", str(PLAN), "--json")
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads(result.stdout)
    assert summary["completed"] is True


#: The body's modules that drive MuJoCo (issue 21: its model, IK, walk, command line, video); every other core
#: module must import without it (simulate imports the body only for --robot).
MUJOCO_MODULES = {"lipm_mpc_ros.body.model", "lipm_mpc_ros.body.whole_body", "lipm_mpc_ros.body.walk",
                  "lipm_mpc_ros.body.cli", "lipm_mpc_ros.body.video"}
NO_MUJOCO_HOOK = r'''
class RefuseMujoco:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("mujoco", "mink", "example_robot_data"):
            raise ImportError(f"MuJoCo package {name!r} imported outside lipm_mpc_ros.body's simulation")
        return None
sys.meta_path.insert(0, RefuseMujoco())
'''


def test_the_controller_imports_no_mujoco():
    """The controller, its CLI and the body's stabilizer and presets import neither ROS nor MuJoCo: only the
    body's model, whole-body IK and offline walk do (the core runs on robots that have no MuJoCo)."""
    modules = [m for m in core_modules() if m not in MUJOCO_MODULES]
    assert "lipm_mpc_ros.body.stabilizer" in modules and "lipm_mpc_ros.controller" in modules
    result = run_without_ros(NO_MUJOCO_HOOK + f"import importlib\nfor m in {modules!r}: importlib.import_module(m)")
    assert result.returncode == 0, result.stderr[-2000:]
    result = run_without_ros(NO_MUJOCO_HOOK + "import lipm_mpc_ros.body.model")
    assert result.returncode != 0 and "MuJoCo package" in result.stderr  # the hook works
