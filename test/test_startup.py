"""A node starts in about a second: what the package controls of it, without timing anything (issue 19).

* importing the node modules, building an mpc node and walking the core
  controller with its feet imports neither ``scipy`` nor ``numba`` (1.6 s and
  2.9 s of a node's start before), checked in a fresh interpreter;
* the support polygon's own convex hull equals scipy's (the one it replaces)
  on random pairs of soles, parallel and overlapping ones included; its
  half-planes are computed once (the fake robot checks them every 1 ms);
* the feet's numpy sampling gives the bits of numba's compiled kernel, which
  is loaded only on request (``LIPM_MPC_NUMBA=1``), before a node's loop.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros import compiled, feet_kernel
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.support_polygon import convex_hull, double_support, sole
from lipm_mpc_ros.swing_foot import _NO_ROTATIONS, FeetTrajectory

REPO = Path(__file__).resolve().parents[1]
#: Packages a node must not import at start (what they cost it before, measured with -X importtime).
HEAVY = ("scipy", "numba", "llvmlite", "matplotlib")


def run_python(code: str, tmp_path: Path, **env: str) -> dict:
    """Run ``code`` in a fresh interpreter (LIPM_MPC_NUMBA unset unless given); the JSON it prints last."""
    environment = {k: v for k, v in os.environ.items() if k != compiled.ENVIRONMENT}
    environment.update(ROS_LOG_DIR=str(tmp_path / "ros"), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **env)
    process = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=environment, stdin=subprocess.DEVNULL,
                             capture_output=True, text=True, timeout=300)
    assert process.returncode == 0, process.stderr[-3000:]
    return json.loads(process.stdout.strip().splitlines()[-1])


HEAVY_LOADED = f"sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))"


def test_node_modules_import_nothing_heavy(tmp_path):
    result = run_python(
        "import json, sys\n"
        "import lipm_mpc_ros.ros.mpc_node, lipm_mpc_ros.ros.fake_robot_node, lipm_mpc_ros.ros.footstep_plan_publisher\n"
        f"print(json.dumps({HEAVY_LOADED}))\n", tmp_path)
    assert result == [], f"importing the node modules imported {result}"


def test_mpc_node_built_and_walking_imports_nothing_heavy(request, tmp_path):
    """The mpc node configured (its controller and QP built), then the core walking with its feet sampled."""
    from ros_harness import allocate_domain

    lease = allocate_domain(request.node.nodeid)
    try:
        result = run_python(
            "import json, sys\n"
            "import numpy as np, rclpy\n"
            "from lipm_mpc_ros.ros.mpc_node import MpcNode\n"
            "rclpy.init()\n"
            "node = MpcNode()\n"
            "assert node.lifecycle_state == 'active', node.lifecycle_state\n"
            "node.destroy_node()\n"
            "rclpy.shutdown()\n"
            "from lipm_mpc_ros.footsteps import walking_plan\n"
            "from lipm_mpc_ros.settings import ControllerSettings\n"
            "from lipm_mpc_ros.controller import WalkingController\n"
            "from lipm_mpc_ros.swing_foot import FeetTrajectory\n"
            "settings = ControllerSettings(step_adjustment=True)\n"
            "plan = walking_plan(steps=6, turn_per_step=0.2)\n"
            "controller = WalkingController(settings)\n"
            "controller.set_plan(plan)\n"
            "feet = FeetTrajectory.from_settings(settings)\n"
            "state = np.zeros((3, 2))\n"
            "for t in np.arange(0.0, 2.0, 0.1):\n"
            "    feet.update(t, controller.adapted_plan)\n"
            "    feet.sample(t + np.arange(17) * 0.1)\n"
            "    state = controller.solve(t, state).states[0]\n"
            f"print(json.dumps({HEAVY_LOADED}))\n", tmp_path, ROS_DOMAIN_ID=str(lease.domain_id))
    finally:
        lease.release()
    assert result == [], f"building the node and walking imported {result}"


def _same_cycle(ours: np.ndarray, theirs: np.ndarray) -> bool:
    """The same polygon: the same vertices in the same (counter-clockwise) order, from any start."""
    if len(ours) != len(theirs):
        return False
    start = int(np.argmin(np.linalg.norm(theirs - ours[0], axis=1)))
    return np.allclose(np.roll(theirs, -start, axis=0), ours, rtol=0.0, atol=1e-12)


def test_convex_hull_equals_scipys_on_random_soles():
    spatial = pytest.importorskip("scipy.spatial")
    rng = np.random.default_rng(19)
    for trial in range(4000):
        length, width = rng.uniform(0.05, 0.4), rng.uniform(0.03, 0.2)
        x, y, yaw = rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0), rng.uniform(-np.pi, np.pi)
        kind = trial % 4
        if kind == 0:  # anywhere near, any yaw
            other = (x + rng.uniform(-0.5, 0.5), y + rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi))
        elif kind == 1:  # side by side, same yaw: collinear corners on the front and back edges
            d = rng.uniform(0.0, 0.4)
            other = (x - d * np.sin(yaw), y + d * np.cos(yaw), yaw)
        elif kind == 2:  # one ahead of the other, same yaw
            d = rng.uniform(0.0, 0.6)
            other = (x + d * np.cos(yaw), y + d * np.sin(yaw), yaw)
        else:  # on the same spot, turned by a multiple of 90°: (nearly) repeated corners
            other = (x, y, yaw + rng.integers(0, 4) * np.pi / 2)
        points = np.vstack([sole(x, y, yaw, length, width).vertices, sole(*other, length, width).vertices])
        ours = convex_hull(points).vertices
        theirs = points[spatial.ConvexHull(points).vertices]
        assert _same_cycle(ours, theirs), (trial, ours, theirs)


def test_convex_hull_keeps_the_corners_only():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    inside_and_on_edges = np.array([[0.5, 0.5], [0.5, 0.0], [1.0, 0.5], [0.0, 0.0], [0.5, 1.0 + 1e-15]])
    hull = convex_hull(np.vstack([inside_and_on_edges, square[::-1]]))
    np.testing.assert_array_equal(hull.vertices, square)  # counter-clockwise from the smallest (x, y)
    feet = double_support(sole(0.0, 0.1, 0.0, 0.2, 0.1), sole(0.0, -0.1, 0.0, 0.2, 0.1))
    assert len(feet.vertices) == 4 and feet.area == pytest.approx(0.2 * 0.3)
    with pytest.raises(ValueError, match="no area"):
        convex_hull(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))
    with pytest.raises(ValueError):
        convex_hull(np.array([[0.0, np.nan], [1.0, 1.0], [2.0, 0.0]]))


def test_support_polygon_half_planes_are_computed_once():
    """A robot checks its ZMP against the same polygon at every integration step: its half-planes are kept, and
    read-only (a caller cannot change them for the next one)."""
    polygon = double_support(sole(0.0, 0.1, 0.1, 0.2, 0.1), sole(0.2, -0.1, -0.2, 0.2, 0.1))
    for name in ("normals", "offsets", "centroid"):
        value = getattr(polygon, name)
        assert getattr(polygon, name) is value, name
        with pytest.raises(ValueError):
            value[0] = 0.0
    np.testing.assert_allclose(np.linalg.norm(polygon.normals, axis=1), 1.0)
    assert polygon.contains(polygon.centroid) and not polygon.contains(polygon.centroid + [1.0, 0.0])


def _random_sampling(rng: np.random.Generator):
    """A random walk's feet and where a message would want them at random times: the kernel's arguments."""
    plan = walking_plan(steps=int(rng.integers(2, 15)), turn_per_step=float(rng.uniform(-0.6, 0.6)))
    feet = FeetTrajectory(float(rng.uniform(0.0, 0.3)), float(rng.uniform(0.0, 0.1)))
    feet.update(0.0, plan)
    grid = feet._grid
    n = int(rng.integers(0, 40))
    times = np.sort(rng.uniform(-1.0, plan.last_touchdown + 1.0, n))
    slots = rng.permutation(28 * n)
    return grid, times, slots[:24 * n].reshape(2, n, 3, 4), slots[24 * n:].reshape(2, 2, n)


def test_numpy_sampling_gives_the_compiled_kernels_bits():
    pytest.importorskip("numba")
    compiled = feet_kernel.load()
    assert compiled is not None, feet_kernel.status()
    rng = np.random.default_rng(7)
    for _ in range(200):
        grid, times, slots, rotations = _random_sampling(rng)
        for rotation_slots in (rotations, _NO_ROTATIONS):
            results = []
            for kernel in (compiled, feet_kernel.evaluate_numpy):
                out = np.full(28 * len(times), np.nan)
                total = kernel(out, slots, rotation_slots, times, grid.starts, grid.origins, grid.derivatives)
                results.append((out.tobytes(), np.float64(total).tobytes()))
            assert results[0] == results[1]


def test_numba_only_on_request(tmp_path):
    """Sampling feet loads numba only with LIPM_MPC_NUMBA=1; a node's start loads it then (before its loop)."""
    code = ("import json, sys\n"
            "import numpy as np\n"
            "from lipm_mpc_ros import feet_kernel\n"
            "from lipm_mpc_ros.footsteps import walking_plan\n"
            "from lipm_mpc_ros.ros.runtime import load_compiled_kernels\n"
            "from lipm_mpc_ros.swing_foot import FeetTrajectory\n"
            "at_start = load_compiled_kernels()\n"
            "feet = FeetTrajectory(0.1)\n"
            "feet.update(0.0, walking_plan(steps=4))\n"
            "feet.sample(np.linspace(0.0, 3.0, 17))\n"
            "print(json.dumps([at_start, feet_kernel.status(), 'numba' in sys.modules]))\n")
    assert run_python(code, tmp_path) == [None, "not loaded", False]
    pytest.importorskip("numba")
    at_start, status, imported = run_python(code, tmp_path, **{compiled.ENVIRONMENT: "1"})
    assert at_start.startswith("compiled") and status == at_start and imported
