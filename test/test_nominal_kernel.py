"""The nominal tick's compiled plan (:mod:`lipm_mpc_ros.nominal_kernel`, issue 20): the numpy path's answer to rounding.

With ``LIPM_MPC_NUMBA=1`` :meth:`WalkingMpc.solve <lipm_mpc_ros.mpc.WalkingMpc.solve>` evaluates the
references, the condensed law's product and the worst polygon excess of a tick without a phase change inside
an interval in one compiled call. Checked here against the numpy path, in one process
(:func:`~lipm_mpc_ros.nominal_kernel.using`): the same plan, ZMP and states to 1e-12 (relative to the values'
scale) on states off the walk and on several timelines and grids, the same excess (so the same ticks go to the
QP), the same sources over whole walks, pushed ones and a turn, and the robot's true trajectory the same to
1e-9 m; loaded only on request.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros import compiled, nominal_kernel
from lipm_mpc_ros.footsteps import load_plan, walking_plan
from lipm_mpc_ros.mpc import WalkingMpc
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.timeline import FootGeometry, Timeline

pytest.importorskip("numba")

REPO = Path(__file__).resolve().parents[1]
PLANS = REPO / "config" / "plans"


@pytest.fixture(scope="module", autouse=True)
def kernel():
    loaded = nominal_kernel.load()
    assert loaded is not None, nominal_kernel.status()
    return loaded


def _solve_both(mpcs: tuple[WalkingMpc, WalkingMpc], t: float, state: np.ndarray, timeline: Timeline):
    """The same tick by two MPCs with the same history, one on the numpy path and one compiled."""
    answers = []
    for use, mpc in zip((False, True), mpcs):
        with nominal_kernel.using(use):
            answers.append(mpc.solve(t, state, timeline))
    return answers


def _assert_close(a: np.ndarray, b: np.ndarray, what: str) -> None:
    scale = max(float(np.abs(a).max(initial=0.0)), 1.0)
    assert float(np.abs(a - b).max(initial=0.0)) <= 1e-12 * scale, what


@pytest.mark.parametrize("grid", [(0.1, 16), (0.05, 32), (0.01, 160)], ids=["S1", "S2", "S3"])
def test_a_tick_is_the_numpy_paths_to_rounding_on_states_off_the_walk(grid):
    """Ticks every 7 ms (off every grid) from before the plan to after it, on two timelines (other double
    supports) and from perturbed states: where no phase change falls inside an interval the kernel runs, and
    the plan, its ZMP, its states, its whitened objective and the source (unconstrained or not: the excess) are
    the numpy path's; the QP ticks (two MPCs with the same history) give the same answer to the QP's accuracy."""
    settings = ControllerSettings(sampling_period=grid[0], horizon_steps=grid[1], solver_time_budget=1.0)
    omega = WalkingMpc(settings).model.omega
    rng = np.random.default_rng(3)
    ran, sources = 0, set()
    for ds in (0.1, 0.13):
        timeline = Timeline.from_plan(walking_plan(), FootGeometry(double_support_duration=ds), omega)
        mpcs = WalkingMpc(settings), WalkingMpc(settings)
        for t in np.arange(-0.5, 13.0, 0.07):
            com, velocity = timeline.com_reference(np.array([t]))
            state = np.vstack([com, velocity, [[0.0, 0.0]]]) + rng.normal(size=(3, 2)) * [[3e-3], [2e-2], [0.3]]
            numpy_path, kernel_path = _solve_both(mpcs, float(t), state, timeline)
            assert kernel_path.source == numpy_path.source, t
            sources.add(numpy_path.source)
            if numpy_path.source == "unconstrained":
                for name in ("jerks", "states", "zmp", "times"):
                    _assert_close(getattr(numpy_path, name), getattr(kernel_path, name), f"{name} at t = {t}")
                assert kernel_path.objective == pytest.approx(numpy_path.objective, rel=1e-10, abs=1e-12)
            else:  # the QP from the same plan (its gradient) to rounding: the same answer to its accuracy
                np.testing.assert_allclose(kernel_path.jerks, numpy_path.jerks, rtol=0, atol=1e-6)
            ran += 1
    assert "unconstrained" in sources and len(sources) > 1, sources  # both kinds of tick were met
    assert ran > 300


def test_the_kernels_plan_and_excess_are_numpys(kernel):
    """The kernel on its own, at times before, inside and after a plan (in any order), from random states: the
    inputs it writes are the state and Timeline.reference_values, its plan the law's product, each to rounding;
    and with half-planes whose worst excess is at each point and edge in turn, its excess is that one."""
    mpc = WalkingMpc(ControllerSettings())
    n, law = mpc.n_samples, mpc._unconstrained_map
    edges = 6
    rng = np.random.default_rng(11)
    for plan in (walking_plan(), load_plan(PLANS / "turning.yaml")):
        timeline = Timeline.from_plan(plan, FootGeometry(), mpc.model.omega)
        for trial in range(2 * n * edges // 3):
            times = rng.uniform(-1.0, plan.last_touchdown + 2.0, len(mpc.horizon.samples))
            state = rng.normal(size=(3, 2))
            expected_inputs = np.vstack([state, timeline.reference_values(times).reshape(-1, 2)])
            zmp = (law @ expected_inputs)[2 * n:3 * n]
            normals = rng.normal(size=(n, edges, 2))
            excess = rng.uniform(-1.0, 0.0, (n, edges))
            excess[0, 0] = 0.5 - 1e-4  # first in the kernel's order: a close second (unless it is the worst)
            excess[trial % n, trial % edges] = 0.5  # the worst, at each point and each edge over the trials
            offsets = np.einsum("pej,pj->pe", normals, zmp) - excess
            inputs, out = np.empty((law.shape[1], 2)), np.empty((law.shape[0], 2))
            highest = nominal_kernel.plan(kernel, times, state, timeline.reference_tables, law, inputs, out,
                                          normals, offsets, 2 * n)
            _assert_close(expected_inputs, inputs, "inputs")
            _assert_close(law @ expected_inputs, out, "plan")
            assert highest == pytest.approx(0.5, abs=1e-9), trial


def test_the_kernel_runs_only_where_it_gives_the_same_answer(monkeypatch):
    """The kernel is called on the nominal ticks, not where a phase change falls inside an interval nor with a
    timeline of another ω (the numpy path's extra points and ξ*_N correction), and only where asked (loaded is
    not enabled): counted through a wrapper."""
    calls = []
    real = nominal_kernel.plan

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(nominal_kernel, "plan", counting)
    settings = ControllerSettings()
    mpc = WalkingMpc(settings)
    timeline = Timeline.from_plan(walking_plan(), FootGeometry(), mpc.model.omega)
    other_omega = Timeline.from_plan(walking_plan(), FootGeometry(), mpc.model.omega * 1.05)
    state = np.zeros((3, 2))
    with nominal_kernel.using(True):
        mpc.solve(0.5, state, timeline)
        assert len(calls) == 1
        inside = [t for t in np.arange(0.9, 3.0, 0.01) + 0.003
                  if len(mpc.constraint_points(float(t), timeline).times) > mpc.n_points]
        assert inside
        mpc.solve(float(inside[0]), state, timeline)
        mpc.solve(0.5, state, other_omega)
        assert len(calls) == 1
    with nominal_kernel.using(False):
        mpc.solve(0.5, state, timeline)
    mpc.solve(0.5, state, timeline)  # loaded but not enabled (no LIPM_MPC_NUMBA): numpy
    assert len(calls) == 1


@pytest.mark.parametrize("case", ["straight", "turning pushed", "lateral pushed"])
def test_whole_walks_are_the_numpy_paths(case):
    """Closed-loop walks with each path: the same source at every tick (the same ticks need the QP), the robot's
    true CoM and ZMP the same to 1e-9 m, and the walk completed inside the soles."""
    plan = walking_plan() if case == "straight" else load_plan(PLANS / f"{case.split()[0]}.yaml")
    pushes = (Push(4.05, 0.12, -0.1),) if "pushed" in case else ()
    results = []
    for use in (False, True):
        with nominal_kernel.using(use):
            results.append(simulate_walk(plan, ControllerSettings(solver_time_budget=1.0), RobotOptions(pushes=pushes)))
    numpy_walk, kernel_walk = results
    assert kernel_walk.sources == numpy_walk.sources
    assert float(np.abs(kernel_walk.com - numpy_walk.com).max()) <= 1e-9
    assert float(np.abs(kernel_walk.zmp - numpy_walk.zmp).max()) <= 1e-9
    assert numpy_walk.max_zmp_violation <= 1e-6 and kernel_walk.max_zmp_violation <= 1e-6
    assert sum(source == "unconstrained" for source in numpy_walk.sources) > 0.5 * len(numpy_walk.sources)
    if pushes:
        assert any(source != "unconstrained" for source in numpy_walk.sources)  # the push needed the QP


def _run_python(code: str, **environment: str) -> object:
    env = {k: v for k, v in os.environ.items() if k != compiled.ENVIRONMENT}
    env.update(environment)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_kernel_is_loaded_on_request_only():
    """Without LIPM_MPC_NUMBA an MPC built and solved imports no numba and runs numpy; with it set, building the
    MPC loads the kernel (before any tick) and its ticks run compiled."""
    code = ("import json, sys, numpy as np\n"
            "from lipm_mpc_ros import nominal_kernel\n"
            "from lipm_mpc_ros.mpc import WalkingMpc\n"
            "from lipm_mpc_ros.settings import ControllerSettings\n"
            "from lipm_mpc_ros.timeline import Timeline\n"
            "mpc = WalkingMpc(ControllerSettings())\n"
            "built = nominal_kernel.status()\n"
            "mpc.solve(0.0, np.zeros((3, 2)), Timeline.standing(np.zeros(2), mpc.model.omega))\n"
            "print(json.dumps([built, nominal_kernel.compiled() is not None, 'numba' in sys.modules]))\n")
    assert _run_python(code) == ["not loaded", False, False]
    status, ready, imported = _run_python(code, **{compiled.ENVIRONMENT: "1"})
    assert status.startswith("compiled") and ready and imported
