"""The CoM state estimate (ROS-free): the observer's time constant, deadbeat start, ZMP fusion, dropped inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.model import LipmModel, integrate
from lipm_mpc_ros.settings import ControllerSettings
from lipm_mpc_ros.simulation import Push, RobotOptions, simulate_walk
from lipm_mpc_ros.state_estimation import CoMEstimator
from lipm_mpc_ros.state_prediction import advance, as_array

MODEL = LipmModel()
DT = 0.01


class Trajectory:
    """A true CoM trajectory under random jerks held one period each (what the estimator is told it commanded)."""

    def __init__(self, seed: int = 0, start: np.ndarray | None = None) -> None:
        rng = np.random.default_rng(seed)
        self.jerks = rng.normal(0.0, 5.0, (400, 2))
        self.states = [np.array([[0.1, -0.05], [0.3, 0.2], [0.6, -0.9]]) if start is None else start]
        for jerk in self.jerks[:-1]:
            self.states.append(integrate(self.states[-1], jerk, DT))

    def time(self, k: int) -> float:
        return 10.0 + k * DT


def test_an_acceleration_error_decays_with_the_time_constant() -> None:
    """A jump e of the true acceleration the model does not know: n states later the error is e·exp(-n Δt/τ)."""
    tau = ControllerSettings().acceleration_time_constant
    estimator, jerks = CoMEstimator(), np.random.default_rng(0).normal(0.0, 5.0, (80, 2))
    true, jump, at = np.array([[0.1, -0.05], [0.3, 0.2], [0.6, -0.9]]), np.array([0.5, -0.3]), 20
    errors = []
    for k in range(80):
        t = 10.0 + k * DT
        estimator.measure_state(t, true[0], true[1])
        errors.append(estimator.predict(t)[2] - true[2])
        estimator.command(t, jerks[k])
        if k == at:
            true = true + np.array([[0.0, 0.0], [0.0, 0.0], jump])  # unobserved: not a commanded jerk
        true = integrate(true, jerks[k], DT)
    assert np.abs(errors[1:at + 1]).max() < 1e-9  # deadbeat from the second state on, then exact
    for n in range(1, 80 - at):
        assert errors[at + n] == pytest.approx(-jump * math.exp(-n * DT / tau), abs=1e-9), n
    assert np.abs(errors[at + 20]).max() < 0.02 * np.abs(jump).max()  # 4 τ: 2 % left
    assert estimator.acceleration_source == "observer"


def test_a_velocity_step_is_a_push_not_an_acceleration() -> None:
    """A push changes the velocity at once: taken as measured, the acceleration kept (read as an acceleration
    error it was 0.2 m/s / 0.01 s × l = 3.6 m/s²). A velocity error within ω² · foot_length still corrects it."""
    truth = Trajectory(seed=4)
    estimator, push = CoMEstimator(), np.array([0.2, -0.1])
    for k in range(40, 60):
        state = truth.states[k] + (np.array([[0.0, 0.0], push, [0.0, 0.0]]) if k >= 50 else 0.0)
        estimator.measure_state(truth.time(k), state[0], state[1])
        if k > 40:  # from the second state on (deadbeat), through the push
            np.testing.assert_allclose(estimator.predict(truth.time(k))[1:], state[1:], atol=1e-9)
        estimator.command(truth.time(k), truth.jerks[k])
    assert estimator.velocity_steps == 1 and estimator.acceleration_source == "observer"
    bound = MODEL.omega ** 2 * ControllerSettings().foot_length
    assert 2.4 < bound < 2.5  # m/s²: a model ZMP a sole away
    estimator.measure_state(truth.time(60), *(truth.states[60][:2] + [[0.0, 0.0], push + 0.9 * bound * DT]))
    assert estimator.velocity_steps == 1  # below the bound: an acceleration error, corrected


def test_without_zmp_a_push_is_caught() -> None:
    """A robot without force sensors, pushed 0.15 m/s sideways mid-walk: it fell (211 mm outside) when the
    observer read the push as an acceleration; now it walks on (as with the ZMP measured)."""
    settings_ = ControllerSettings(solver_time_budget=1.0)
    robot = RobotOptions(measure_zmp=False, pushes=(Push(5.45, 0.0, 0.15),))
    result = simulate_walk(walking_plan(), settings_, robot)
    assert result.completed and result.max_zmp_violation <= 1e-3, result.summary()


def test_the_first_acceleration_is_found_at_the_second_state() -> None:
    """After a reset mid-motion the acceleration starts at 0 (unknown); the second state gives it (deadbeat)."""
    truth = Trajectory(seed=2)
    estimator = CoMEstimator()
    k0 = 37
    estimator.measure_state(truth.time(k0), truth.states[k0][0], truth.states[k0][1])
    assert estimator.acceleration_source == "none"
    assert np.array_equal(estimator.predict(truth.time(k0))[2], np.zeros(2))
    estimator.command(truth.time(k0), truth.jerks[k0])
    estimator.measure_state(truth.time(k0 + 1), truth.states[k0 + 1][0], truth.states[k0 + 1][1])
    assert estimator.acceleration_source == "observer"
    assert np.allclose(estimator.predict(truth.time(k0 + 1)), truth.states[k0 + 1], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(offset=st.sampled_from([-0.04, -0.02, -0.005, 0.0, 0.005, 0.02, 0.04]), seed=st.integers(0, 5))
def test_a_zmp_stamped_at_its_own_time_gives_the_state_acceleration_exactly(offset: float, seed: int) -> None:
    """A ZMP measured ``offset`` s from the state (truthfully stamped): paired within the tolerance (same instant)
    or brought to the state's time through the commanded jerks (exact). The true ZMP of the instant is used."""
    truth = Trajectory(seed=seed)
    estimator = CoMEstimator()
    k = 50
    for m in range(k - 5, k + 5):  # the commands around (the jerk history the ZMP is carried through)
        estimator.command(truth.time(m), truth.jerks[m])
    estimator.measure_state(truth.time(k), truth.states[k][0], truth.states[k][1])
    t_zmp = truth.time(k) + offset
    m = math.floor(round((t_zmp - truth.time(0)) / DT, 9))
    true_at_zmp = integrate(truth.states[m], truth.jerks[m], t_zmp - truth.time(m))
    assert estimator.measure_zmp(t_zmp, MODEL.zmp(true_at_zmp))
    estimate = estimator.predict(truth.time(k))[2]
    if abs(offset) <= ControllerSettings().zmp_pairing_tolerance:
        # taken as the same instant: exact for offset 0, the model's c'' of the instant otherwise
        assert estimator.zmp_paired()
        expected = MODEL.acceleration_from_zmp(truth.states[k][0], MODEL.zmp(true_at_zmp))
        assert estimate == pytest.approx(expected, abs=1e-12)
    else:
        assert not estimator.zmp_paired()
        assert estimate == pytest.approx(truth.states[k][2], abs=1e-9)
    assert estimator.acceleration_source == "zmp"


def test_a_zmp_older_than_zmp_timeout_is_not_used() -> None:
    estimator = CoMEstimator()
    estimator.measure_zmp(0.9, np.array([0.5, 0.5]))
    estimator.measure_state(1.0, np.zeros(2), np.zeros(2))
    assert estimator.acceleration_source == "none" and np.array_equal(estimator.predict(1.0)[2], np.zeros(2))


def test_the_zmp_pairs_with_the_nearest_state() -> None:
    """A ZMP half-way between the two newest states pairs with the newer; nearer the older, with none."""
    estimator = CoMEstimator()
    estimator.measure_state(1.0, np.zeros(2), np.zeros(2))
    estimator.measure_state(1.01, np.zeros(2), np.zeros(2))
    estimator.measure_zmp(1.004, np.zeros(2))
    assert not estimator.zmp_paired()  # the state at 1.0 is nearer: the ZMP is the previous state's
    estimator.measure_zmp(1.005, np.zeros(2))
    assert estimator.zmp_paired()


def test_the_next_samples_zmp_is_not_paired_with_this_state() -> None:
    """The state of a sample lost, its ZMP (one period after the newest state) came: it is the next sample's,
    not a second stamp of this one. With the tolerance at a full period (0.01 s, the earlier default) it was
    paired: the acceleration came out 0.2 m/s² wrong and the true ZMP left the sole by 3 mm at the next lift-off
    (test_node_inputs' interleaving property). Taken at its own time, the acceleration is exact."""
    truth = Trajectory(seed=3)
    estimator = CoMEstimator()
    for m in range(40, 52):
        estimator.command(truth.time(m), truth.jerks[m])
    for k in (48, 49):
        estimator.measure_state(truth.time(k), truth.states[k][0], truth.states[k][1])
    assert estimator.measure_zmp(truth.time(50), MODEL.zmp(truth.states[50]))  # the state of 50 is lost
    assert ControllerSettings().zmp_pairing_tolerance < DT and not estimator.zmp_paired()
    np.testing.assert_allclose(estimator.predict(truth.time(49))[2], truth.states[49][2], atol=1e-9)


def test_out_of_order_and_duplicate_measurements_are_dropped_and_counted() -> None:
    estimator = CoMEstimator()
    assert estimator.measure_state(1.0, np.array([0.1, 0.0]), np.zeros(2))
    before = estimator.predict(1.0)
    assert not estimator.measure_state(1.0, np.array([5.0, 5.0]), np.zeros(2))  # duplicate stamp
    assert not estimator.measure_state(0.99, np.array([5.0, 5.0]), np.zeros(2))  # older
    assert estimator.measure_zmp(1.0, np.array([0.1, 0.0]))
    assert not estimator.measure_zmp(0.98, np.array([3.0, 3.0]))
    assert (estimator.dropped_states, estimator.dropped_zmps) == (2, 1)
    assert estimator.measured_at == 1.0 and np.array_equal(estimator.predict(1.0)[:2], before[:2])
    with pytest.raises(ValueError, match="position"):
        estimator.measure_state(2.0, np.array([math.nan, 0.0]), np.zeros(2))
    assert estimator.measured_at == 1.0


def test_without_zmp_the_controller_loop_walks_through_its_estimator() -> None:
    """simulate's robot without force sensors: WalkingController.step's estimator gives the acceleration."""
    plan = walking_plan(steps=4)
    settings_ = ControllerSettings(solver_time_budget=1.0)
    with_zmp = simulate_walk(plan, settings_, RobotOptions())
    without = simulate_walk(plan, settings_, RobotOptions(measure_zmp=False))
    assert without.completed and without.max_zmp_violation <= 1e-3
    assert np.abs(without.jerk - with_zmp.jerk).max() < 1e-6 * max(1.0, np.abs(with_zmp.jerk).max())


def test_the_controller_takes_the_full_state() -> None:
    """solve(t, [c, c', c'']) and step(t, c, c', z) with z = c - (h/g) c'' give the same command."""
    state = np.array([[0.0, 0.02], [0.1, -0.05], [0.4, -0.6]])
    exact = ControllerSettings(solver_time_budget=1.0)  # no fallback on a busy machine
    a, b = WalkingController(exact), WalkingController(exact)
    plan = walking_plan(steps=3)
    a.set_plan(plan)
    b.set_plan(plan)
    t = plan.steps[1].t
    assert np.allclose(a.solve(t, state).jerk, b.step(t, state[0], state[1], MODEL.zmp(state)).jerk, atol=1e-9)
    assert np.allclose(b.estimator.predict(t), state, atol=1e-12)
    assert not hasattr(a, "predicted_acceleration")


# ------------------------------------------------------------------ the cheap tick (issue 20)
@settings(max_examples=200, deadline=None)
@given(state=st.lists(st.floats(-50.0, 50.0), min_size=6, max_size=6), jerk=st.tuples(st.floats(-500.0, 500.0),
       st.floats(-500.0, 500.0)), dt=st.floats(-0.3, 0.3))
def test_the_float_integration_is_the_models_to_rounding(state, jerk, dt: float) -> None:
    """advance (six floats, what the estimator and predictor run every tick) is model.integrate written out:
    equal to a few ulp of the terms (integrate's matrix product may fuse multiply-adds)."""
    array = np.array(state).reshape(3, 2)
    expected = integrate(array, np.array(jerk), dt)
    got = as_array(advance(tuple(state), jerk[0], jerk[1], dt))
    scale = np.abs(array).max() + abs(dt) * max(map(abs, jerk)) + 1.0
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=8 * np.finfo(float).eps * scale)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**31), offsets=st.lists(st.floats(-0.05, 0.3), min_size=1, max_size=8))
def test_the_predicted_velocity_is_the_predictions_to_the_bit(seed: int, offsets: list[float]) -> None:
    """StatePredictor.predict_velocity (the estimator's check of every state: the velocity alone after the latest
    command) is predict_six's velocity, to the bit, before, at and after the measurement and the commands."""
    rng = np.random.default_rng(seed)
    predictor = CoMEstimator().predictor
    predictor.take_six(1.0, tuple(rng.normal(0.0, 1.0, 6).tolist()))
    for k in range(int(rng.integers(0, 4))):
        predictor.command(1.0 + 0.01 * k, tuple(rng.normal(0.0, 20.0, 2).tolist()))
    for offset in offsets:
        t = 1.0 + offset
        assert predictor.predict_velocity(t) == predictor.predict_six(t)[2:4]


def _two_calls(estimator: CoMEstimator, t: float, com, velocity, zmp) -> bool:
    taken = estimator.measure_state(t, com, velocity)
    if zmp is not None:
        estimator.measure_zmp(t, zmp)
    return taken


def _measurement_stream(seed: int, latency: bool = False):
    """300 ticks of measurements of a :class:`Trajectory`: (k, measured at, tick time t, state (3, 2), ZMP or None,
    whether a ZMP ahead of the state comes first, the tick's jerk). A repeated stamp now and then (the state is
    dropped), a push at tick 150, ZMPs missing at random and from tick 60 to 90; with ``latency``, from tick 100
    on the state measured 0, 10 or 25 ms before the tick."""
    rng = np.random.default_rng(seed)
    truth = Trajectory(seed=seed)
    t = truth.time(0)
    for k in range(300):
        t += DT if rng.random() > 0.1 else 0.0
        at = t - (0.0 if not latency or k < 100 else float(rng.choice([0.0, 0.01, 0.025])))
        state = truth.states[k] + (np.array([[0.0, 0.0], [0.3, -0.2], [0.0, 0.0]]) if k > 150 else 0.0)
        zmp = None if 60 <= k < 90 or rng.random() < 0.1 else MODEL.zmp(state) + rng.normal(0.0, 1e-3, 2)
        yield k, at, t, state, zmp, zmp is not None and rng.random() < 0.1, truth.jerks[k]


@pytest.mark.parametrize("seed", range(4))
def test_measure_is_measure_state_then_measure_zmp_to_the_bit(seed: int) -> None:
    """The controller's one pass (the older ZMP's acceleration, which the new one replaces, not computed) gives
    the estimate, counters and source of the two calls: ZMPs with and without a state, repeated and older stamps,
    pushes, ZMPs that stop and come back."""
    one, two = CoMEstimator(), CoMEstimator()
    for k, _, t, state, zmp, ahead, jerk in _measurement_stream(seed):
        if ahead:
            two.measure_zmp(t + 0.003, zmp)  # a ZMP ahead of the state: the next one is older, dropped
            one.measure_zmp(t + 0.003, zmp)
        assert one.measure(t, state[0], state[1], zmp) == _two_calls(two, t, state[0], state[1], zmp)
        assert np.array_equal(one.predict(t), two.predict(t)), k
        assert (one.acceleration_source, one.velocity_steps, one.dropped_states, one.dropped_zmps,
                one.measured_at, one.zmp_measured_at, one.zmp_paired()) == (
            two.acceleration_source, two.velocity_steps, two.dropped_states, two.dropped_zmps,
            two.measured_at, two.zmp_measured_at, two.zmp_paired()), k
        one.command(t, jerk)
        two.command(t, jerk)
    assert one.dropped_states > 0 and one.dropped_zmps > 0 and one.velocity_steps > 0


@pytest.mark.parametrize("seed", range(4))
def test_estimate_is_measure_then_predict_to_the_bit(seed: int) -> None:
    """The controller's tick in one call (:meth:`CoMEstimator.estimate`: the velocity read once, no second reading
    of the pairs, the prediction without its layers) and its command read once
    (:meth:`StatePredictor.command_pair`) give the states, counters and source of ``measure``, ``predict`` and
    ``command``: measurements as old as a latency or at the tick, ZMPs with and without a state, repeated and older
    stamps, pushes, ZMPs that stop and come back."""
    from lipm_mpc_ros.state_prediction import finite_pair

    one, two = CoMEstimator(), CoMEstimator()
    for k, at, t, state, zmp, ahead, jerk in _measurement_stream(seed, latency=True):
        if ahead:
            two.measure_zmp(at + 0.003, zmp)  # a ZMP ahead of the state: the next one is older, dropped
            one.measure_zmp(at + 0.003, zmp)
        got = one.estimate(at, t, state[0], finite_pair(state[1], "velocity"), zmp)
        two.measure(at, state[0], state[1], zmp)
        assert np.array_equal(got, two.predict(t)) and got.shape == (3, 2) and got.dtype == float, k
        assert (one.acceleration_source, one.velocity_steps, one.dropped_states, one.dropped_zmps,
                one.measured_at, one.zmp_measured_at, one.zmp_paired(), one.latest) == (
            two.acceleration_source, two.velocity_steps, two.dropped_states, two.dropped_zmps,
            two.measured_at, two.zmp_measured_at, two.zmp_paired(), two.latest), k
        one.predictor.command_pair(t, finite_pair(jerk, "jerk"))
        two.command(t, jerk)
    assert one.dropped_states > 0 and one.dropped_zmps > 0 and one.velocity_steps > 0


def test_estimate_refuses_what_measure_and_predict_refuse() -> None:
    """A bad ZMP or position is refused before anything is taken, a time that is not finite as before."""
    estimator = CoMEstimator()
    first = estimator.estimate(1.0, 1.0, np.zeros(2), (0.0, 0.0), np.zeros(2))
    with pytest.raises(ValueError, match="ZMP must be finite"):
        estimator.estimate(1.01, 1.01, np.ones(2), (1.0, 1.0), np.array([math.nan, 0.0]))
    with pytest.raises(ValueError, match="position must be finite"):
        estimator.estimate(1.01, 1.01, np.array([math.inf, 0.0]), (1.0, 1.0), np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        estimator.estimate(1.01, 1.01, np.zeros(3), (1.0, 1.0))
    assert estimator.measured_at == 1.0 and np.array_equal(estimator.predict(1.0), first)
    with pytest.raises(ValueError, match="measurement time must be finite"):
        estimator.estimate(math.nan, 1.02, np.zeros(2), (0.0, 0.0), np.zeros(2))
    with pytest.raises(ValueError, match="prediction time must be finite"):
        estimator.estimate(1.02, math.nan, np.zeros(2), (0.0, 0.0), np.zeros(2))


def test_measure_with_a_bad_zmp_takes_nothing() -> None:
    estimator = CoMEstimator()
    estimator.measure(1.0, np.zeros(2), np.zeros(2), np.zeros(2))
    before = estimator.predict(1.0)
    with pytest.raises(ValueError, match="ZMP"):
        estimator.measure(1.01, np.ones(2), np.ones(2), np.array([math.nan, 0.0]))
    assert estimator.measured_at == 1.0 and np.array_equal(estimator.predict(1.0), before)


def test_measurements_of_any_real_dtype_are_taken_and_bad_ones_refused() -> None:
    """Lists, integer and float32 arrays read as float64 did; a wrong shape or a NaN is refused as before."""
    a, b = CoMEstimator(), CoMEstimator()
    a.measure_state(1.0, [1, 2], np.array([0.5, -0.25], dtype=np.float32))
    b.measure_state(1.0, np.array([1.0, 2.0]), np.array([0.5, -0.25]))
    assert np.array_equal(a.predict(1.0), b.predict(1.0))
    with pytest.raises(ValueError, match="shape"):
        a.measure_state(2.0, np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="velocity must be finite"):
        a.measure_state(2.0, np.zeros(2), np.array([0.0, math.inf]))
    with pytest.raises(ValueError, match="jerk"):
        a.command(2.0, np.array([math.nan, 0.0]))


@pytest.mark.parametrize("seed", range(3))
def test_the_predictors_latest_input_is_kept_as_the_max_of_its_inputs(seed: int) -> None:
    """:attr:`StatePredictor.latest`, kept as each input comes (the controller reads it every tick), is what it was
    as a property: the latest command's or measurement's time, whichever is later (-inf without any), through
    commands after and before measurements, replaced commands, dropped ones (lookback, capacity) and resets."""
    from lipm_mpc_ros.state_prediction import StatePredictor

    def formula(predictor: StatePredictor) -> float:  # the property it was
        latest = predictor._times[-1] if predictor._times else -math.inf
        measured = predictor.measured_at
        return latest if measured is None or measured <= latest else measured

    rng = np.random.default_rng(seed)
    predictor = StatePredictor(capacity=8)
    t_command = t_measure = 0.0
    assert predictor.latest == -math.inf
    for k in range(400):
        move = rng.random()
        if move < 0.45:
            t_command += float(rng.choice([0.0, 0.01, 0.3]))  # repeated (replaced), next, or after a gap
            predictor.command(t_command, rng.normal(size=2))
        elif move < 0.9:
            t_measure = max(t_measure, t_command + float(rng.choice([-0.05, -0.01, 0.0, 0.02])))
            predictor.measure(t_measure, rng.normal(size=2), rng.normal(size=2), rng.normal(size=2))
        elif move < 0.95:
            predictor.set_acceleration(t_measure, rng.normal(size=2))
        else:
            predictor.reset()
        assert predictor.latest == formula(predictor), k
