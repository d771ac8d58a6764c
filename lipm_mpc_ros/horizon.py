"""The MPC horizon: condensed prediction and the references sampled on it.

Samples are at ``t + k T`` for ``k = 1..N``. With the jerks ``U`` (N,) of one
axis held constant over each sample, the states are, exactly::

    X_k = state_matrix[k-1] @ X_0 + input_matrix[k-1] @ U
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import transition
from .timeline import Timeline


@dataclass(frozen=True)
class Horizon:
    """Condensed prediction over ``steps`` samples of ``period`` seconds.

    Attributes:
        state_matrix: (N, 3, 3), ``A^k``.
        input_matrix: (N, 3, N), the effect of each jerk on each state.
    """

    steps: int
    period: float
    state_matrix: np.ndarray
    input_matrix: np.ndarray

    def output(self, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Prediction of the output ``row @ X_k``: matrices (N, 3) and (N, N)."""
        return row @ self.state_matrix, np.einsum("i,kij->kj", row, self.input_matrix)

    def states(self, initial: np.ndarray, jerks: np.ndarray) -> np.ndarray:
        """Predicted states (N, 3, axes) from ``initial`` (3, axes) and ``jerks`` (N, axes)."""
        return self.state_matrix @ initial + self.input_matrix @ jerks

    def times(self, t: float) -> np.ndarray:
        """Sample times ``t + k T``, k = 1..N, in s."""
        return t + self.period * np.arange(1, self.steps + 1)


def condense(period: float, steps: int) -> Horizon:
    """Condensed prediction of the triple integrator over ``steps`` samples."""
    A, B = transition(period)
    state = np.empty((steps, 3, 3))
    inputs = np.zeros((steps, 3, steps))
    power, previous = np.eye(3), np.zeros((3, steps))
    for k in range(steps):
        power = A @ power
        state[k] = power
        previous = A @ previous
        previous[:, k] = B
        inputs[k] = previous
    return Horizon(steps, period, state, inputs)


@dataclass(frozen=True)
class References:
    """Timeline references at the horizon's samples (positions m, velocities m/s).

    Attributes:
        times: (N,) sample times.
        zmp: (N, 2) ZMP reference.
        com: (N, 2) CoM position reference.
        com_velocity: (N, 2) CoM velocity reference.
        dcm_final: (2,) DCM reference at the last sample.
    """

    times: np.ndarray
    zmp: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    dcm_final: np.ndarray


def sample_references(timeline: Timeline, times: np.ndarray) -> References:
    """Sample the timeline's references at ``times``."""
    com, velocity = timeline.com_reference(times)
    zmp = timeline.zmp_reference(times)
    dcm_final = com[-1] + velocity[-1] / timeline.omega
    return References(times, zmp, com, velocity, dcm_final)
