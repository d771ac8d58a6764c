"""Two robots on one ROS graph (issue 19, item 7): nodes in namespaces ``/r1`` and ``/r2``.

Each node's diagnostics status is named by its full name (``/r1/lipm_mpc:
controller``, hardware_id ``/r1/lipm_mpc``), so that the two controllers on
``/diagnostics`` can be told apart, and the shipped parameter files apply in a
namespace (they are keyed ``/**/<node>:``; a key ``lipm_mpc:`` applies to
``/lipm_mpc`` only). Nothing here walks: the nodes are started, their statuses
read and their parameters asked for over the parameter services.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from ros_harness import FAKE_ROBOT_MODULE, FAKE_ROBOT_NAME, MPC_MODULE, MPC_NAME, PLAN_PUBLISHER_MODULE, REPO, NodeProcess

from lipm_mpc_ros.settings import ControllerSettings, parameters_from_file

pytestmark = pytest.mark.ros

NAMESPACES = ("/r1", "/r2")


def start_in(ros, module: str, name: str, namespace: str, params_file: Path | None = None) -> NodeProcess:
    """``module`` as node ``name`` in ``namespace`` with ``--params-file params_file`` (its logs apart)."""
    args = ["-r", f"__ns:={namespace}"] + ([] if params_file is None else ["--params-file", str(params_file)])
    proc = NodeProcess(module, name, None, args, ros.domain_id, ros.log_dir / namespace.strip("/"))
    ros.processes.append(proc)
    return proc


def shipped_with(tmp_path: Path, config: str, name: str, old: str, new: str) -> Path:
    """The shipped ``config`` as it is but for one line ``old`` → ``new`` (a non-default value)."""
    text = (REPO / "config" / config).read_text()
    assert text.count(f"    {old}\n") == 1, f"{config} has no line {old!r}"
    path = tmp_path / config
    path.write_text(text.replace(f"    {old}\n", f"    {new}\n"))
    key, value = new.split(": ")
    assert parameters_from_file(path, name)[key] == yaml.safe_load(value)  # as simulate --params reads it
    return path


def test_two_robots_in_namespaces_are_told_apart_and_take_the_shipped_file(ros, tmp_path) -> None:
    assert ControllerSettings().horizon_steps != 21
    params = shipped_with(tmp_path, "lipm_mpc.yaml", MPC_NAME, "horizon_steps: 16", "horizon_steps: 21")
    diagnostics = ros.node.record_diagnostics()
    for namespace in NAMESPACES:
        start_in(ros, MPC_MODULE, MPC_NAME, namespace, params)
    start_in(ros, FAKE_ROBOT_MODULE, FAKE_ROBOT_NAME, "/r1")  # every node's status, by the same code
    names = {f"{ns}/{MPC_NAME}: controller": f"{ns}/{MPC_NAME}" for ns in NAMESPACES}
    names[f"/r1/{FAKE_ROBOT_NAME}: balance"] = f"/r1/{FAKE_ROBOT_NAME}"
    ros.wait_for(lambda: all(diagnostics.of(name) for name in names), 30.0, f"statuses {sorted(names)}")
    for name, full_name in names.items():
        assert {s.hardware_id for s in diagnostics.of(name)} == {full_name}
    assert {s.name for s in diagnostics.statuses} == set(names), "a status not named by its node's full name"
    for namespace in NAMESPACES:
        client = ros.node.parameter_client(f"{namespace}/{MPC_NAME}")
        assert client.get(["horizon_steps"]) == {"horizon_steps": 21}, namespace


def test_the_plan_publisher_takes_its_shipped_file_in_a_namespace(ros, tmp_path) -> None:
    params = shipped_with(tmp_path, "footstep_plan_publisher.yaml", "footstep_plan_publisher", "steps: 10",
                          "steps: 7")
    start_in(ros, PLAN_PUBLISHER_MODULE, "footstep_plan_publisher", "/r1", params)
    client = ros.node.parameter_client("/r1/footstep_plan_publisher")
    assert client.get(["steps"]) == {"steps": 7}


@pytest.mark.parametrize("config, node", [("lipm_mpc.yaml", MPC_NAME),
                                          ("footstep_plan_publisher.yaml", "footstep_plan_publisher")])
def test_shipped_files_are_keyed_for_any_namespace(config: str, node: str) -> None:
    """``/**/<node>:`` (any namespace); the offline loader reads it for the node at the root as well."""
    data = yaml.safe_load((REPO / "config" / config).read_text())
    assert list(data) == [f"/**/{node}"]
    assert parameters_from_file(REPO / "config" / config, node) == data[f"/**/{node}"]["ros__parameters"]


@pytest.mark.parametrize("key, node, applies", [
    ("lipm_mpc", "/lipm_mpc", True), ("/lipm_mpc", "lipm_mpc", True), ("lipm_mpc", "/r1/lipm_mpc", False),
    ("/**/lipm_mpc", "/lipm_mpc", True), ("/**/lipm_mpc", "/r1/lipm_mpc", True),
    ("/**/lipm_mpc", "/a/b/lipm_mpc", True),
    ("/*/lipm_mpc", "/lipm_mpc", False), ("/*/lipm_mpc", "/r1/lipm_mpc", True), ("/*/lipm_mpc", "/a/b/lipm_mpc", False),
    ("/**", "/r1/fake_robot", True), ("/**/lipm_mpc", "/r1/fake_robot", False), ("/r1/lipm_mpc", "/r2/lipm_mpc", False),
])
def test_node_keys_apply_as_rcl_matches_them(key: str, node: str, applies: bool) -> None:
    """The offline loader's matching (measured with rclpy: the same table)."""
    from lipm_mpc_ros.settings import applies_to

    assert applies_to(key, node) is applies


def test_later_keys_win_as_rclpy_applies_one_file(tmp_path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("lipm_mpc:\n  ros__parameters:\n    horizon_steps: 22\n    com_height: 0.7\n"
                    "/**:\n  ros__parameters:\n    horizon_steps: 21\n"
                    "/**/fake_robot:\n  ros__parameters:\n    horizon_steps: 5\n")
    assert parameters_from_file(path, "lipm_mpc") == {"horizon_steps": 21, "com_height": 0.7}
