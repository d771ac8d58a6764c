"""package.xml's dependencies are rosdep keys that resolve for Jazzy on Ubuntu 24.04 (issue 15).

``rosdep install --from-paths src -y --ignore-src`` (the README's colcon
path) stops at the first key it cannot resolve. Each key of package.xml must
be one of :data:`CHECKED_KEYS`, each checked by hand against ros/rosdistro
(snapshot commit 8468e88ccd523427f9131e39d2af0938f1c298b2 of 2026-08-22):

* a ROS package: released for Jazzy in ``jazzy/distribution.yaml`` (the
  repository named, with a ``release`` version; a repository of several
  packages lists it under ``release: packages``), which rosdep maps to
  ``ros-jazzy-<name>``;
* a system package: a key of ``rosdep/python.yaml`` with an ``ubuntu`` entry
  valid for every release (so noble, 24.04).

Keys with no rule (checked the same way, nothing found): ``python3-threadpoolctl``,
``python3-mcap``/``mcap``, ``python3-rosbags``/``rosbags`` — they are pip
installs (README, colcon section), never package.xml keys. A new dependency is
checked the same way, then added here and to package.xml together.
"""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ElementTree
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Key → where ros/rosdistro (commit 8468e88, 2026-08-22) resolves it for Jazzy / Ubuntu noble.
CHECKED_KEYS: dict[str, str] = {
    "rclpy": "jazzy/distribution.yaml: repository rclpy, release 7.1.11-1",
    "ament_index_python": "jazzy/distribution.yaml: repository ament_index (release packages), 1.8.4-1",
    "builtin_interfaces": "jazzy/distribution.yaml: repository rcl_interfaces (release packages), 2.0.4-1",
    "rcl_interfaces": "jazzy/distribution.yaml: repository rcl_interfaces (release packages), 2.0.4-1",
    "rosgraph_msgs": "jazzy/distribution.yaml: repository rcl_interfaces (release packages), 2.0.4-1",
    "lifecycle_msgs": "jazzy/distribution.yaml: repository rcl_interfaces (release packages), 2.0.4-1",
    "std_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "geometry_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "nav_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "diagnostic_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "trajectory_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "visualization_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "sensor_msgs": "jazzy/distribution.yaml: repository common_interfaces (release packages), 5.3.8-1",
    "proxsuite": "jazzy/distribution.yaml: repository proxsuite, release 0.7.3-1",
    "python3-numpy": "rosdep/python.yaml: ubuntu: [python3-numpy]",
    "python3-numba": "rosdep/python.yaml: ubuntu: [python3-numba]",
    "python3-scipy": "rosdep/python.yaml: ubuntu: [python3-scipy]",
    "python3-yaml": "rosdep/python.yaml: ubuntu: [python3-yaml]",
    "python3-matplotlib": "rosdep/python.yaml: ubuntu: [python3-matplotlib]",
    "python3-pytest": "rosdep/python.yaml: ubuntu: [python3-pytest]",
    "python3-hypothesis": "rosdep/python.yaml: ubuntu: [python3-hypothesis]",
}
#: Checked and not in ros/rosdistro: pip installs only.
NO_ROSDEP_KEY = frozenset({"python3-threadpoolctl", "threadpoolctl", "python3-mcap", "mcap", "python3-rosbags",
                           "rosbags"})

EXEC_DEPENDS = {"rclpy", "ament_index_python", "builtin_interfaces", "rcl_interfaces", "rosgraph_msgs", "std_msgs",
                "geometry_msgs", "nav_msgs", "diagnostic_msgs", "trajectory_msgs", "visualization_msgs", "sensor_msgs",
                "lifecycle_msgs", "python3-numpy", "python3-numba", "python3-scipy", "python3-yaml", "python3-matplotlib",
                "proxsuite"}
TEST_DEPENDS = {"python3-pytest", "python3-hypothesis"}

#: Python import root → the package.xml key that provides it (ROS Python packages of the code).
ROS_IMPORTS = ("rclpy", "ament_index_python", "builtin_interfaces", "rcl_interfaces", "lifecycle_msgs")


def dependencies() -> dict[str, set[str]]:
    root = ElementTree.parse(REPO / "package.xml").getroot()
    kinds: dict[str, set[str]] = {}
    for element in root:
        if element.tag.endswith("depend"):
            kinds.setdefault(element.tag, set()).add(element.text.strip())
    return kinds


def test_package_xml_keys_are_the_checked_list():
    kinds = dependencies()
    assert set(kinds) <= {"exec_depend", "test_depend"}, kinds
    assert kinds["exec_depend"] == EXEC_DEPENDS
    assert kinds["test_depend"] == TEST_DEPENDS


def test_every_key_resolves_for_jazzy_on_noble():
    keys = set().union(*dependencies().values())
    assert keys <= set(CHECKED_KEYS), sorted(keys - set(CHECKED_KEYS))
    assert not keys & NO_ROSDEP_KEY


def test_every_ros_package_the_code_imports_is_a_dependency():
    """The message and ROS Python packages imported by lipm_mpc_ros are exec_depends (rosdep installs them)."""
    imported: dict[str, str] = {}
    for path in sorted((REPO / "lipm_mpc_ros").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = [alias.name for alias in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module and not node.level else []
            for name in names:
                root = name.split(".")[0]
                if root.endswith(("_msgs", "_interfaces", "_srvs")) or root in ROS_IMPORTS:
                    imported.setdefault(root, str(path.relative_to(REPO)))
    missing = {root: where for root, where in imported.items() if root not in dependencies()["exec_depend"]}
    assert not missing, f"imported but not in package.xml: {missing}"
