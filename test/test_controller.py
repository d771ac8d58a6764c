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
