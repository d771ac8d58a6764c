"""WalkingController: settings changes are all-or-nothing, plans are checked."""

import dataclasses

import numpy as np
import pytest

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import PlanError, SettingsError
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, walking_plan
from lipm_mpc_ros.settings import ControllerSettings


def test_rejected_settings_change_nothing():
    controller = WalkingController()
    controller.set_plan(walking_plan())
    before = (controller.settings, controller.solver, controller.timeline)
    with pytest.raises(PlanError):  # steps 0.8 s apart cannot have 1 s double supports
        controller.update_settings(dataclasses.replace(controller.settings, double_support_duration=1.0))
    with pytest.raises(SettingsError):
        controller.update_settings(dataclasses.replace(controller.settings, horizon_steps=0))
    assert (controller.settings, controller.solver, controller.timeline) == before


def test_structural_change_rebuilds_and_cheap_change_does_not():
    controller = WalkingController()
    solver = controller.solver
    controller.update_settings(dataclasses.replace(controller.settings, state_timeout=0.5))
    assert controller.solver is solver
    controller.update_settings(dataclasses.replace(controller.settings, horizon_steps=32))
    assert controller.solver is not solver
    solution = controller.step(0.0, np.zeros(2), np.zeros(2))
    assert len(solution.times) == 32


def test_far_away_footsteps_are_a_plan_error():
    with pytest.raises(PlanError, match="farther"):
        FootstepPlan((Footstep("right", 1e300, 0.0, 0.0, 0.0), Footstep("left", 1e300, 0.2, 0.0, 1.0)))


def test_standing_without_plan_holds_the_com():
    controller = WalkingController(ControllerSettings())
    solution = controller.step(0.0, np.array([0.3, -0.2]), np.zeros(2))
    np.testing.assert_allclose(solution.zmp[-1], [0.3, -0.2], atol=1e-6)


def test_numpy_scalar_times_step_as_floats():
    """:meth:`WalkingController.step` takes the time as a float at once (the simulator's grid gives numpy scalars,
    which made every scalar operation after it dearer): the same commands, to the bit, as a walk whose every time
    is a Python float, and the estimate and the latency identification keep floats."""
    from lipm_mpc_ros.simulation import simulate_walk

    class Floats(WalkingController):
        def step(self, t, *args, **kwargs):
            return super().step(float(t), *args, **kwargs)

    plan = walking_plan()
    walks, controllers = [], (WalkingController(), Floats())
    for controller in controllers:
        controller.set_plan(plan)
        walks.append(simulate_walk(plan, controller.settings, duration=3.0, controller=controller).jerk)
    assert np.array_equal(walks[0], walks[1]) and len(walks[0]) > 100
    controller = controllers[0]  # given numpy scalars
    assert type(controller.time) is float and type(controller.estimator.predictor._times[-1]) is float
    assert all(type(value) is float for value in controller.latency._newest)


class _ArraysEverywhere(WalkingController):
    """:meth:`WalkingController.step` as it was before it read the velocity and the jerk once as floats: each part
    (the latency identification, the estimate, both commands) given the arrays themselves."""

    def step(self, t, com, velocity, zmp=None, measured_at=None):
        t = float(t)
        if self.estimator.latest > t:
            self.estimator.reset()
            self.latency.reset()
        at = self.latency.observe(t, velocity) if measured_at is None else min(float(measured_at), t)
        self.estimator.measure(at, com, velocity, zmp)
        solution = self.solve(t, self.estimator.predict(t))
        self.estimator.command(t, solution.jerk)
        self.latency.command(t, solution.jerk)
        return solution


@pytest.mark.parametrize("robot", ["30 ms late, noisy, pushed", "20 ms late, no ZMP", "stamped 30 ms late"])
def test_step_reads_each_input_once_with_the_same_commands_to_the_bit(robot):
    """Issue 20 (the nominal tick): the step's velocity and jerk are read once as floats for all its parts; the
    walks' commands, latency estimates and estimator counters are those of the parts given the arrays, to the bit
    (a latency the identification finds, noise, a push, the observer without ZMP, stamped measurements)."""
    from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk

    options = {"30 ms late, noisy, pushed": RobotOptions(delay=0.03, velocity_noise=1e-3, zmp_noise=1e-3, seed=3,
                                                         pushes=(Push(2.45, 0.0, -0.1),)),
               "20 ms late, no ZMP": RobotOptions(delay=0.02, measure_zmp=False),
               "stamped 30 ms late": RobotOptions(delay=0.03, stamped=True)}[robot]
    plan = walking_plan()
    # A generous solve budget: a loaded machine (CI at load 9) turned one QP solve of one walk into a fallback.
    settings = dataclasses.replace(ControllerSettings(), solver_time_budget=1.0)
    results, controllers = [], (WalkingController(settings), _ArraysEverywhere(settings))
    for controller in controllers:
        results.append(simulate_walk(plan, controller.settings, options, duration=3.5, controller=controller))
    assert np.array_equal(results[0].jerk, results[1].jerk) and len(results[0].jerk) > 300
    one, two = controllers
    assert (one.latency.delay, one.latency.updates) == (two.latency.delay, two.latency.updates)
    assert (one.estimator.velocity_steps, one.estimator.acceleration_source) == (
        two.estimator.velocity_steps, two.estimator.acceleration_source)
    if not options.stamped:
        assert one.latency.updates > 0  # the latency was identified (the fits moved the estimate)


def test_a_bad_velocity_is_refused_before_the_latency_identification_takes_it():
    """The step reads the velocity before any part takes it: a NaN is refused (ValueError) and the identification's
    window is unchanged (before, the NaN entered the window and only the estimate refused it)."""
    controller = WalkingController()
    controller.set_plan(walking_plan())
    for k in range(20):
        controller.step(k * 0.01, np.zeros(2), np.zeros(2), np.zeros(2))
    window = list(controller.latency._velocities)
    with pytest.raises(ValueError, match="velocity must be finite"):
        controller.step(0.2, np.zeros(2), np.array([np.nan, 0.0]), np.zeros(2))
    assert controller.latency._velocities == window and len(window) >= 8


def test_a_pair_of_floats_is_taken_as_it_is():
    """The readers of a (2,) input pass a pair of floats already read through (no array built again), and read
    anything else as before: integer pairs as floats, a NaN or a wrong length refused."""
    from lipm_mpc_ros.measurement_latency import _pair
    from lipm_mpc_ros.state_prediction import finite_pair

    pair = (0.25, -1.5)
    assert finite_pair(pair, "velocity") is pair and _pair(pair) is pair
    assert finite_pair(np.array(pair), "velocity") == pair == _pair(np.array(pair))
    assert finite_pair((1, 2), "velocity") == (1.0, 2.0) and all(type(v) is float for v in finite_pair((1, 2), "v"))
    assert _pair((1, 2)) == (1.0, 2.0) and all(type(v) is float for v in _pair((1, 2)))
    with pytest.raises(ValueError, match="velocity must be finite"):
        finite_pair((np.nan, 0.0), "velocity")
    with pytest.raises(ValueError, match="shape"):
        finite_pair((0.0, 1.0, 2.0), "velocity")


def test_the_steps_own_estimate_is_planned_from_without_a_copy_and_a_callers_state_is_copied():
    """:meth:`WalkingController.step` keeps the estimate it handed the MPC as :attr:`planned` (no caller holds that
    array: no copy a tick), bitwise the estimate; a state given to :meth:`solve` is copied (the caller's array may
    change) and so is the reference's (``reference_blend`` on)."""
    seen = []

    class Watched(WalkingController):
        def solve(self, t, state):
            seen.append(state)
            return super().solve(t, state)

    for blend in (0.0, 5.0):
        controller = Watched(ControllerSettings(reference_blend=blend))
        controller.set_plan(walking_plan())
        for k in range(3):
            controller.step(0.01 * k, np.array([0.0, 0.01 * k]), np.array([0.0, 0.1]), np.zeros(2))
        estimate = controller.estimator.predict(0.02)
        if blend == 0.0:
            assert controller.planned is seen[-1] and np.array_equal(controller.planned, estimate)
        else:
            assert controller.planned is not seen[-1]
        given = np.array(controller.planned)
        controller.solve(0.03, given)
        assert controller.planned is not given
        planned = controller.planned.copy()
        given += 1.0
        assert np.array_equal(controller.planned, planned)
