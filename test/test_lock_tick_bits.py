"""The lock tick made cheaper (issue 20, session 13) answers as before, to the bit.

A stepping tick where a moved footstep locks builds a new timeline (:meth:`Timeline.moved
<lipm_mpc_ros.timeline.Timeline.moved>`: its references, :meth:`FootstepPlan.with_positions
<lipm_mpc_ros.footsteps.FootstepPlan.with_positions>`) and the locked footstep's sole and hulls
(:func:`~lipm_mpc_ros.support_polygon.convex_hull`, the areas compared at its phase changes). Those were made
cheaper: the references' exponentials and blocks computed once per knot times, the table gathered from its parts,
the moved phases' windows found as ranges, a hull's chains without a call per turn, the moved footsteps' values
written alone. Each is compared here with :mod:`~lipm_mpc_ros.timeline`, :mod:`~lipm_mpc_ros.support_polygon` and
:mod:`~lipm_mpc_ros.footsteps` as they were at :data:`BEFORE` (read from git) on varied inputs: random and turning
plans, yawed soles, chained and tiny moves, degenerate point sets (collinear, repeated, signed zeros, far from the
origin); and whole closed-loop stepping walks run with the package of :data:`BEFORE`'s three modules (a
subprocess) answer the same at every tick.

Once one of these modules changes its answers on purpose, the comparison with :data:`BEFORE` is to be dropped (or
:data:`BEFORE` moved on).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lipm_mpc_ros
from lipm_mpc_ros.exceptions import PlanError
from lipm_mpc_ros.footsteps import FootstepPlan, load_plan, walking_plan
from lipm_mpc_ros.support_polygon import convex_hull, double_support, sole
from lipm_mpc_ros.timeline import FootGeometry, Timeline

from git_history import source_at

#: The commit whose modules the comparison is with (HEAD before these changes).
BEFORE = "1550513"
ROOT = Path(lipm_mpc_ros.__file__).resolve().parents[1]
PLANS = ROOT / "config" / "plans"
MODULES = ("support_polygon", "footsteps", "timeline")


def _source(module: str) -> str:
    return source_at(BEFORE, f"lipm_mpc_ros/{module}.py")


@pytest.fixture(scope="module")
def old():
    """The three modules as they were at :data:`BEFORE`, the old timeline on the old polygons."""
    modules = {}
    for module in MODULES:
        name = f"lipm_mpc_ros._{module}_{BEFORE}"
        spec = importlib.util.spec_from_loader(name, loader=None)
        loaded = importlib.util.module_from_spec(spec)
        loaded.__package__ = "lipm_mpc_ros"
        sys.modules[name] = loaded  # (dataclasses look their module up)
        exec(compile(_source(module), f"{module}.py@{BEFORE}", "exec"), loaded.__dict__)
        modules[module] = loaded
    timeline = modules["timeline"]
    for name in ("sole", "double_support", "SupportPolygon", "MAX_EDGES"):
        setattr(timeline, name, getattr(modules["support_polygon"], name))
    return modules


def _bits(polygon) -> bytes:
    return polygon.vertices.tobytes()


def _hull_or_error(hull, points):
    try:
        return _bits(hull(points))
    except ValueError as error:
        return str(error)


def _point_sets(rng):
    """Varied point sets: two soles (yawed, touching, overlapping, one inside the other, far from the origin),
    random clouds, collinear, repeated and signed-zero points, near-collinear by 1e-13 m."""
    for _ in range(300):
        x, y = rng.uniform(-2, 2, 2) * 10.0 ** rng.integers(-1, 7)
        yaws = rng.uniform(-math.pi, math.pi, 2) * rng.choice([0.0, 1e-9, 1.0], 2)
        gap = rng.choice([0.0, 1e-13, 0.05, 0.2, rng.uniform(-0.3, 0.3)])
        a = sole(x, y, yaws[0], 0.2, 0.1)
        b = sole(x + gap * rng.choice([0.0, 1.0]), y + rng.choice([0.0, 0.2, gap]), yaws[1], 0.2, 0.1)
        yield np.concatenate([a.vertices, b.vertices])
    for n in (3, 4, 5, 8, 12):
        for _ in range(40):
            yield rng.normal(size=(n, 2)) * rng.choice([1e-6, 1.0, 1e5])
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    yield np.concatenate([square, square])                            # repeated
    yield np.concatenate([square, [[0.5, 0.0], [1.0, 0.5], [0.5, 0.5]]])  # on edges, inside
    yield np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])              # collinear: no area
    yield np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0 + 1e-13], [3.0, 3.0]])
    yield np.array([[-0.0, 0.0], [0.0, -0.0], [1.0, 0.0], [0.0, 1.0], [-0.0, 1.0]])  # signed zeros
    for offset in (1e-13, 4e-13, 7e-13, 9.9e-13, 1.01e-12, 2e-12):  # about the collinear tolerance (1e-12 m)
        for scale in (1.0, 3.0, 250.0):
            points = np.array([[0.0, 0.0], [scale, -offset * scale], [2.0 * scale, 0.0], [scale, scale]])
            yield points
            yield points[:, ::-1]  # tall: the extent is along y
    yield np.array([[0.0, np.nan], [1.0, 1.0], [2.0, 0.0]])          # not finite
    yield np.zeros((2, 2))
    yield np.zeros((0, 2))


def test_hulls_soles_and_areas_are_the_old_ones_to_the_bit(old):
    before = old["support_polygon"]
    rng = np.random.default_rng(20)
    count = 0
    for points in _point_sets(rng):
        now = _hull_or_error(convex_hull, points)
        assert now == _hull_or_error(before.convex_hull, points), points
        if isinstance(now, bytes):
            count += 1
            hull, old_hull = convex_hull(points), before.convex_hull(points)
            assert np.float64(hull.area).tobytes() == np.float64(old_hull.area).tobytes()
            for mine, theirs in zip(hull.padded_halfplanes(0.01), old_hull.padded_halfplanes(0.01)):
                assert mine.tobytes() == theirs.tobytes()
    assert count > 400
    for _ in range(300):
        x, y, yaw = rng.uniform(-1e3, 1e3), rng.uniform(-5, 5), rng.uniform(-7, 7) * rng.choice([0.0, 1e-12, 1.0])
        length, width = rng.uniform(0.05, 0.3, 2)
        a, b = sole(x, y, yaw, length, width), before.sole(x, y, yaw, length, width)
        assert _bits(a) == _bits(b)
        other = (x + rng.uniform(-0.3, 0.3), y + rng.choice([0.0, rng.uniform(-0.3, 0.3)]), yaw + rng.uniform(-0.5, 0.5))
        assert (_bits(double_support(a, sole(*other, length, width)))
                == _bits(before.double_support(b, before.sole(*other, length, width))))


def _plans(rng):
    """Plans of varied shapes: the example, turning, sideways, short, long, random yaws and timings."""
    yield walking_plan()
    yield load_plan(PLANS / "turning.yaml")
    yield walking_plan(steps=4, turn_per_step=0.3, lateral_step=0.05, start=(1.0, -2.0, 0.7))
    yield walking_plan(steps=2, single_support_duration=0.0)  # a single support of zero length
    yield walking_plan(steps=150, step_length=0.25, single_support_duration=0.5)  # several discount blocks
    for _ in range(6):
        plan = walking_plan(steps=int(rng.integers(2, 14)), step_length=rng.uniform(-0.3, 0.4),
                            turn_per_step=rng.uniform(-0.4, 0.4), lateral_step=rng.uniform(-0.1, 0.1),
                            single_support_duration=rng.uniform(0.2, 1.0), double_support_duration=0.1,
                            start=tuple(rng.uniform(-5, 5, 3)))
        positions = plan.values[:, :2] + rng.normal(scale=0.01, size=(len(plan), 2))
        yield plan.with_positions(positions)


def _state(timeline, times) -> list[bytes]:
    """What a timeline answers and keeps at ``times`` (s): references, support indices, half-planes, and then its
    caches (half-planes built, resolved windows, areas)."""
    out = [timeline.reference_values(times).tobytes(), timeline._reference_table.tobytes(),
           timeline._segment_terms.tobytes(), timeline._knot_zmp.tobytes(), np.asarray(timeline._xi).tobytes(),
           np.asarray(timeline._zeta).tobytes(), timeline._slopes.tobytes(), timeline.support_index(times).tobytes()]
    out += [array.tobytes() for array in timeline.halfplanes(times)]
    areas = np.array([np.nan if a is None else a for a in timeline._areas], dtype=float)
    out += [timeline._padded_normals.tobytes(), timeline._padded_offsets.tobytes(), timeline._built.tobytes(),
            timeline._support_rows.tobytes(), areas.tobytes()]
    return out


def _times(plan, rng) -> np.ndarray:
    """Times over the plan: random, at every phase change and a tolerance away from it (either side)."""
    t = plan.values[:, 3]
    changes = np.concatenate([t, t + 0.1])
    return np.concatenate([rng.uniform(t[0] - 1.0, t[-1] + 2.0, 200), changes, changes - 5e-8, changes + 5e-8,
                           changes - 2e-7, changes + 2e-7])


@pytest.mark.parametrize("omega", [math.sqrt(9.81 / 0.8), 1.7, 12.0])
def test_timelines_and_moved_timelines_are_the_old_ones_to_the_bit(old, omega):
    """from_plan, then chains of moves (one footstep, several, the first and last ones, tiny moves, moves back),
    each after looking at parts of the timeline (its caches are copied): the same answers and the same caches."""
    before = old["timeline"]
    rng = np.random.default_rng(13)
    geometry = FootGeometry()
    for plan in _plans(rng):
        times = _times(plan, rng)
        now = Timeline.from_plan(plan, geometry, omega)
        then = before.Timeline.from_plan(plan, before.FootGeometry(), omega)
        assert _state(now, times[:30]) == _state(then, times[:30])
        m = len(plan)
        for _ in range(6):
            positions = now.plan.values[:, :2].copy()
            kind = rng.integers(4)
            feet = ([int(rng.integers(m))] if kind == 0 else rng.choice(m, min(3, m), replace=False) if kind == 1
                    else [0, m - 1] if kind == 2 else [int(rng.integers(m))])
            step = (rng.normal(scale=0.05, size=(len(feet), 2)) if kind < 3
                    else np.full((1, 2), rng.choice([1e-15, -1e-12, 5e-17])))
            positions[feet] += step
            moved_plan = now.plan.with_positions(positions)
            now, then = now.moved(moved_plan), then.moved(moved_plan)
            window = rng.choice(times, 40)
            assert _state(now, window) == _state(then, window)
        fresh = before.Timeline.from_plan(now.plan, before.FootGeometry(), omega)
        assert _state(now, times)[:10] == _state(fresh, times)[:10]
    times = np.linspace(-1.0, 2.0, 50)
    standing, then = Timeline.standing(np.array([0.3, -0.1]), omega), before.Timeline.standing([0.3, -0.1], omega)
    assert standing.reference_values(times).tobytes() == then.reference_values(times).tobytes()
    assert standing._reference_table.tobytes() == then._reference_table.tobytes()


def test_moved_plans_are_the_old_ones_to_the_bit(old):
    """with_positions: the same footsteps (fields and types) and values, or the same error."""
    OldPlan = old["footsteps"].FootstepPlan
    rng = np.random.default_rng(7)

    def answer(with_positions, plan, positions):
        try:
            moved = with_positions(plan, positions)
        except PlanError as error:
            return str(error)
        steps = [(s.foot, type(s.x), type(s.y), np.array([s.x, s.y, s.yaw, s.t]).tobytes()) for s in moved.steps]
        return steps, moved.values.tobytes(), moved.values.flags.writeable, moved.steps[0] is plan.steps[0]

    plans = list(_plans(rng))[:8]
    plans.append(FootstepPlan(tuple(type(s)(s.foot, 0.0, -0.0, s.yaw, s.t) for s in walking_plan(steps=2).steps)))
    for plan in plans:
        m = len(plan)
        for _ in range(20):
            positions = plan.values[:, :2].copy()
            feet = rng.choice(m, int(rng.integers(0, m + 1)), replace=False)
            positions[feet] += rng.choice([1e-15, 0.01, -0.2], size=(len(feet), 1)) * rng.normal(size=(len(feet), 2))
            if rng.random() < 0.2:
                positions[feet[:1]] = rng.choice([np.nan, np.inf, 2e6, -0.0])
            if rng.random() < 0.1:
                positions = positions.tolist()  # not an array
            assert answer(FootstepPlan.with_positions, plan, positions) == answer(OldPlan.with_positions, plan,
                                                                                    positions)
        flipped = np.where(plan.values[:, :2] == 0.0, -plan.values[:, :2], plan.values[:, :2])  # signed zeros
        flipped[-1] += 0.05
        assert answer(FootstepPlan.with_positions, plan, flipped) == answer(OldPlan.with_positions, plan, flipped)


#: The closed-loop walks run with either package: (plan file or None for the example plan, pushes (t, vx, vy),
#: duration s, settings changed).
WALKS = {
    "inward": (None, [(5.45, 0.0, 0.3)], 8.0, {}),  # bench tick's stepping case: two lock ticks
    "turning": ("turning.yaml", [(4.0, 0.1, 0.3)], 7.0, {}),
    "diagonal": (None, [(5.2, 0.22, 0.22)], 8.0, {"com_acceleration_limit": 0.8}),
}

_WALK = r'''
import dataclasses, hashlib, itertools, json, sys
import numpy as np
import lipm_mpc_ros
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import load_plan, walking_plan
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
plan_file, pushes, duration, changes = json.loads(sys.argv[1])
settings = dataclasses.replace(ControllerSettings(), step_adjustment=True, solver_time_budget=30.0, **changes)
controller = WalkingController(settings)
mpc = controller.solver
for owner in (mpc, mpc.fixed, mpc._solver, getattr(mpc.fixed, "_solver", None)):
    if owner is not None and hasattr(owner, "clock"):
        ticks = itertools.count()
        owner.clock = lambda ticks=ticks: next(ticks) * 1e-6
answers, solve = [], mpc.solve
def recorded(t, state, timeline):
    s = solve(t, state, timeline)
    plan = s.adapted_plan
    answer = (s.jerks.tobytes(), s.states.tobytes(), s.zmp.tobytes(), s.source.encode(), bytes([s.fallback]),
              np.float64(s.objective).tobytes(), np.float64(s.margin).tobytes(), str(s.iterations).encode(),
              b"" if plan is None else plan.values.tobytes(), str(tuple(s.adjusted)).encode(), np.float64(t).tobytes())
    answers.append(hashlib.sha256(b"|".join(answer)).hexdigest()[:16] + " " + s.source
                   + (" PROXQP" if "PROXQP" in s.message else ""))
    return s
mpc.solve = recorded
plan = walking_plan() if plan_file is None else load_plan(lipm_mpc_ros.__file__.rsplit("/", 2)[0] + "/config/plans/" + plan_file)
simulate_walk(plan, robot=RobotOptions(pushes=tuple(Push(*p) for p in pushes)), duration=duration, controller=controller)
print(json.dumps({"package": lipm_mpc_ros.__file__, "answers": answers}))
'''


def _walk(root: Path, name: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root))
    run = subprocess.run([sys.executable, "-c", _WALK, json.dumps(WALKS[name])], cwd=root, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert Path(out["package"]).resolve().parents[1] == root.resolve()
    return out


@pytest.fixture(scope="module")
def old_package(tmp_path_factory):
    """A copy of the package with the three modules of :data:`BEFORE` (and the plans, which it reads)."""
    root = tmp_path_factory.mktemp("before")
    shutil.copytree(ROOT / "lipm_mpc_ros", root / "lipm_mpc_ros", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(PLANS, root / "config" / "plans")
    for module in MODULES:
        (root / "lipm_mpc_ros" / f"{module}.py").write_text(_source(module))
    return root


@pytest.mark.parametrize("name", list(WALKS))
def test_stepping_walks_answer_as_before_to_the_bit(old_package, name):
    now, then = _walk(ROOT, name), _walk(old_package, name)
    assert sum("stepping" in a for a in now["answers"]) >= 20, "the walk must run the stepping QP"
    assert not any(a.endswith(" PROXQP") for a in now["answers"]), "a ProxQP solve: not reproducible to the bit"
    assert len(now["answers"]) == len(then["answers"])
    for k, (a, b) in enumerate(zip(now["answers"], then["answers"])):
        assert a == b, f"tick {k} differs from {BEFORE}'s"
