"""The LIPM discretization and the condensed prediction are exact."""

import numpy as np
import pytest
from scipy.linalg import expm

from lipm_mpc_ros.horizon import condense, walking_horizon
from lipm_mpc_ros.model import LipmModel, integrate, transition


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.01, 0.1, 0.37])
def test_transition_is_exact_integration_of_a_constant_jerk(dt):
    # Continuous triple integrator with the jerk as a fourth, constant state.
    F = np.zeros((4, 4))
    F[0, 1] = F[1, 2] = F[2, 3] = 1.0
    exact = expm(F * dt)
    A, B = transition(dt)
    np.testing.assert_allclose(A, exact[:3, :3], atol=1e-14)
    np.testing.assert_allclose(B, exact[:3, 3], atol=1e-14)
    # And the closed-form polynomial of a constant jerk.
    x0, u = np.array([0.3, -0.2, 1.5]), 4.0
    c = x0[0] + x0[1] * dt + x0[2] * dt**2 / 2 + u * dt**3 / 6
    np.testing.assert_allclose(integrate(x0, u, dt), [c, x0[1] + x0[2] * dt + u * dt**2 / 2, x0[2] + u * dt])


def test_zmp_and_dcm_rows():
    model = LipmModel(com_height=0.8, gravity=9.81)
    state = np.array([0.1, 0.35, 2.0])
    assert model.zmp(state) == pytest.approx(0.1 - 0.8 / 9.81 * 2.0)
    assert model.dcm(state) == pytest.approx(0.1 + 0.35 / np.sqrt(9.81 / 0.8))
    assert model.acceleration_from_zmp(0.1, model.zmp(state)) == pytest.approx(2.0)


@pytest.mark.parametrize("horizon", [
    condense(np.full(16, 0.1)),
    walking_horizon(0.1, 16, 0.01),
    walking_horizon(0.1, 16, 0.03),
    walking_horizon(0.005, 320, 0.005),
    walking_horizon(0.01, 160, 0.01),
], ids=["uniform", "split-head", "uneven-head", "T5ms-N320", "T10ms-N160"])
def test_condensed_prediction_matches_forward_simulation(horizon):
    rng = np.random.default_rng(7)
    x0 = rng.normal(size=(3, 2))
    jerks = rng.normal(scale=10.0, size=(horizon.steps, 2))
    predicted = horizon.states(x0, jerks)
    x = x0
    for k, duration in enumerate(horizon.durations):
        x = integrate(x, jerks[k], duration)
        np.testing.assert_allclose(predicted[k], x, rtol=0, atol=1e-10 * max(1.0, np.abs(x).max()))


def test_walking_horizon_keeps_the_samples_of_T():
    h = walking_horizon(0.1, 16, 0.01)
    assert h.steps == 9 + 16
    np.testing.assert_allclose(h.offsets[h.samples], 0.1 * np.arange(1, 17))
    np.testing.assert_allclose(h.durations[:9], 0.01)
    assert h.sample_times(2.0)[-1] == pytest.approx(3.6)
