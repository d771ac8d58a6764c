"""The dead reckoning of the mpc node (ROS-free): exactness, memory, stamps, bad inputs, stopping plans."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.model import integrate
from lipm_mpc_ros.state_prediction import StatePredictor, stopping_plan
from lipm_mpc_ros.timeline import FootGeometry, Timeline

START = np.array([[0.1, -0.05], [0.3, 0.2], [0.5, -1.0]])  # position, velocity, acceleration × (x, y)


def reference(state: np.ndarray, t0: float, commands: list[tuple[float, np.ndarray]], t: float) -> np.ndarray:
    """``state`` at ``t0`` integrated to ``t`` under the held commands, one interval at a time (model.integrate)."""
    jerk, now = np.zeros(2), t0
    for t_k, jerk_k in commands:
        if t_k <= t0:
            jerk = jerk_k
            continue
        if t_k >= t:
            break
        state, now, jerk = integrate(state, jerk, t_k - now), t_k, jerk_k
    return integrate(state, jerk, t - now)


def measured(t: float = 1.0, state: np.ndarray = START, **kwargs) -> StatePredictor:
    predictor = StatePredictor(**kwargs)
    predictor.measure(t, state[0], state[1], state[2])
    return predictor


def test_without_commands_the_prediction_is_the_free_motion() -> None:
    predictor = measured(1.0)
    assert np.allclose(predictor.predict(1.25), integrate(START, np.zeros(2), 0.25), atol=1e-15)
    assert np.array_equal(predictor.predict(1.0), START)


jerks = st.lists(st.tuples(st.floats(0.0, 0.05), st.floats(-50.0, 50.0), st.floats(-50.0, 50.0)),
                 min_size=1, max_size=40)


@settings(max_examples=80, deadline=None)
@given(steps=jerks, ahead=st.floats(0.0, 0.1), offset=st.floats(-0.02, 0.02))
def test_prediction_equals_the_model_integrated_command_by_command(steps, ahead: float, offset: float) -> None:
    """Commands around the measurement (before and after), a prediction at any later time: exact."""
    predictor = StatePredictor()
    commands, t = [], 1.0 + offset
    for dt, jx, jy in steps:
        commands.append((t, np.array([jx, jy])))
        t += dt
    for t_k, jerk in commands:
        if t_k <= 1.0:
            predictor.command(t_k, jerk)
    predictor.measure(1.0, *START)
    for t_k, jerk in commands:
        if t_k > 1.0:
            predictor.command(t_k, jerk)
    target = max(t, 1.0) + ahead
    # model.integrate from the measurement, interval by interval, with the jerk in effect at 1.0 first.
    expected = reference(START, 1.0, commands, target)
    assert np.allclose(predictor.predict(target), expected, rtol=1e-12, atol=1e-12)
    middle = 1.0 + (target - 1.0) / 2
    assert np.allclose(predictor.predict(middle), reference(START, 1.0, commands, middle), rtol=1e-12, atol=1e-12)


def test_open_loop_prediction_matches_a_plant_fed_the_same_commands() -> None:
    """The node's use: a command per tick, no measurement for 1 s; the plant is integrated tick by tick."""
    predictor, plant = measured(0.0), START.copy()
    rng = np.random.default_rng(3)
    for k in range(500):  # 500 Hz, 1 s
        jerk = rng.normal(0.0, 20.0, 2)
        predictor.command(k * 0.002, jerk)
        plant = integrate(plant, jerk, 0.002)
        assert np.allclose(predictor.predict((k + 1) * 0.002), plant, rtol=1e-10, atol=1e-12)


def test_memory_is_bounded_and_folding_keeps_the_prediction_exact() -> None:
    predictor, plant = measured(0.0, capacity=16), START.copy()
    for k in range(2000):
        jerk = np.array([math.sin(k), math.cos(k)]) * 10.0
        predictor.command(k * 0.001, jerk)
        plant = integrate(plant, jerk, 0.001)
        assert len(predictor) <= 16
    assert np.allclose(predictor.predict(2.0), plant, rtol=1e-9, atol=1e-12)
    assert predictor.age(2.0) == pytest.approx(2.0)  # folding moved the anchor, not the measurement time


def test_old_commands_are_dropped_at_each_measurement() -> None:
    predictor = StatePredictor(lookback=0.05)
    for k in range(1000):
        predictor.command(k * 0.01, np.array([1.0, 0.0]))
        predictor.measure(k * 0.01 + 0.005, *START)
        assert len(predictor) <= 7  # 0.05 s of commands at 100 Hz, plus the one in effect


def test_a_measurement_older_than_the_latest_is_rejected_and_an_equal_one_replaces_it() -> None:
    predictor = measured(1.0)
    with pytest.raises(ValueError, match="older than the latest"):
        predictor.measure(0.999, *START)
    assert np.array_equal(predictor.predict(1.0), START)
    other = START + 1.0
    predictor.measure(1.0, *other)
    assert np.array_equal(predictor.predict(1.0), other)
    assert predictor.measured_at == 1.0


def test_commands_must_not_go_back_and_an_equal_time_replaces() -> None:
    predictor = measured(0.0)
    predictor.command(0.1, np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="before the previous"):
        predictor.command(0.05, np.array([0.0, 0.0]))
    predictor.command(0.1, np.array([6.0, 0.0]))  # replaces
    expected = integrate(integrate(START, np.zeros(2), 0.1), np.array([6.0, 0.0]), 0.1)
    assert np.allclose(predictor.predict(0.2), expected, atol=1e-15)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_are_rejected_and_change_nothing(bad: float) -> None:
    predictor = measured(1.0)
    predictor.command(1.0, np.array([2.0, 0.0]))
    before = predictor.predict(1.5)
    for call in (lambda: predictor.measure(bad, *START),
                 lambda: predictor.measure(2.0, np.array([bad, 0.0]), START[1], START[2]),
                 lambda: predictor.measure(2.0, START[0], np.array([0.0, bad]), START[2]),
                 lambda: predictor.measure(2.0, START[0], START[1], np.array([bad, bad])),
                 lambda: predictor.command(bad, np.zeros(2)),
                 lambda: predictor.command(1.2, np.array([bad, 0.0])),
                 lambda: predictor.set_acceleration(1.0, np.array([bad, 0.0])),
                 lambda: predictor.predict(bad)):
        with pytest.raises(ValueError, match="finite"):
            call()
    assert np.array_equal(predictor.predict(1.5), before)
    with pytest.raises(ValueError, match="shape"):
        predictor.measure(2.0, np.zeros(3), START[1], START[2])


def test_nothing_is_predicted_without_a_measurement() -> None:
    predictor = StatePredictor()
    predictor.command(0.0, np.ones(2))
    with pytest.raises(ValueError, match="no measurement"):
        predictor.predict(1.0)
    assert predictor.age(1.0) == math.inf
    predictor.measure(0.5, *START)
    assert np.allclose(predictor.predict(0.6), integrate(START, np.ones(2), 0.1))  # the jerk held since 0.0
    predictor.reset()
    assert not predictor.has_measurement and len(predictor) == 0


def test_an_acceleration_estimate_at_another_time_is_carried_through_the_jerks() -> None:
    """A ZMP measured 10 ms before (or after) the state: its acceleration, integrated to the state's time."""
    predictor = StatePredictor()
    predictor.command(0.0, np.array([5.0, -2.0]))
    predictor.command(0.995, np.array([-3.0, 1.0]))
    predictor.measure(1.0, START[0], START[1], np.zeros(2))
    predictor.set_acceleration(0.99, np.array([0.2, 0.1]))
    # a(1.0) = a(0.99) + 5 ms of (5, -2) + 5 ms of (-3, 1)
    assert predictor.predict(1.0)[2] == pytest.approx([0.2 + 0.025 - 0.015, 0.1 - 0.01 + 0.005])
    predictor.set_acceleration(1.01, np.array([0.2, 0.1]))  # after it: minus 10 ms of (-3, 1)
    assert predictor.predict(1.0)[2] == pytest.approx([0.2 + 0.03, 0.1 - 0.01])
    assert predictor.predict(1.0)[:2].tolist() == START[:2].tolist()  # position and velocity stay measured


def test_backward_prediction_inverts_the_forward_one() -> None:
    predictor = StatePredictor()
    predictor.command(0.9, np.array([4.0, 1.0]))
    predictor.command(0.95, np.array([-4.0, 2.0]))
    predictor.measure(1.0, *START)
    past = predictor.predict(0.92)
    forward = integrate(integrate(past, np.array([4.0, 1.0]), 0.03), np.array([-4.0, 2.0]), 0.05)
    assert np.allclose(forward, START, atol=1e-14)


# -------------------------------------------------------------- stopping plans
PLAN = walking_plan(steps=6)  # t = 0, 0, 0.8, 1.6, ... (0.8 s a step)
DS = 0.1


def test_stopping_in_single_support_lands_the_swing_foot() -> None:
    t = PLAN.steps[3].t + 0.4  # single support on step 3, step 4 swinging
    stopped, resume_before = stopping_plan(PLAN, t, DS)
    assert stopped.steps == PLAN.steps[:5]
    assert resume_before == pytest.approx(PLAN.steps[4].t + DS)  # step 5 would lift off then


def test_stopping_in_double_support_stands_on_both_feet() -> None:
    t = PLAN.steps[3].t + 0.05
    stopped, resume_before = stopping_plan(PLAN, t, DS)
    assert stopped.steps == PLAN.steps[:4]
    assert resume_before == pytest.approx(PLAN.steps[3].t + DS)


def test_stopping_before_the_walk_keeps_the_initial_stance() -> None:
    plan = PLAN.shifted(10.0)
    stopped, resume_before = stopping_plan(plan, 2.0, DS)
    assert stopped.steps == plan.steps[:2] and resume_before == pytest.approx(plan.steps[1].t + DS)
    assert stopping_plan(plan, plan.steps[-1].t - 0.3, DS) is None  # the last step is swinging
    assert stopping_plan(plan, plan.steps[-1].t + 1.0, DS) is None  # done


def test_the_stopped_timeline_equals_the_plan_until_the_stop() -> None:
    """The stopped plan's support polygons are the plan's up to the stop; its ZMP reference up to its last touchdown.

    (After that touchdown the ZMP heads for the middle of the final stance instead of the next sole, inside
    the same double support.)
    """
    geometry, omega = FootGeometry(0.2, 0.1, DS), math.sqrt(9.81 / 0.8)
    full = Timeline.from_plan(PLAN, geometry, omega)
    for t in (0.5, PLAN.steps[3].t + 0.05, PLAN.steps[3].t + 0.4):
        plan = stopping_plan(PLAN, t, DS)[0]
        stopped = Timeline.from_plan(plan, geometry, omega)
        times = np.linspace(t - 0.5, t, 11)
        assert np.array_equal(stopped.phase_index(times), full.phase_index(times))
        assert all(np.allclose(stopped.support_polygon(x).vertices, full.support_polygon(x).vertices)
                   for x in times)
        same = times[times <= plan.last_touchdown]
        assert np.allclose(stopped.zmp_reference(same), full.zmp_reference(same), atol=1e-12)
        final = (plan.steps[-1].position + plan.steps[-2].position) / 2
        assert np.allclose(stopped.zmp_reference(np.array([plan.last_touchdown + DS + 1.0])), final)
