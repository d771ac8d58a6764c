"""The MPC horizon: its time grid, condensed prediction and sampled references.

The horizon covers ``N`` samples of ``T`` (``t + k T``, k = 1..N). Its first
sample is split into intervals of one control period: the first jerk is the
one applied until the next tick, and the ZMP can be shaped tick by tick where
it matters most (a lift-off or touchdown in the next ``T``). With one jerk
held constant over each interval, the states at the ends of the intervals
are, exactly::

    X_j = state_matrix[j] @ X_0 + input_matrix[j] @ U
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import transition
from .timeline import Timeline


@dataclass(frozen=True)
class Horizon:
    """Condensed prediction over intervals of ``durations`` seconds.

    Attributes:
        durations: (n,) length of each interval (one jerk each), in s.
        samples: (N,) indices of the intervals that end on a sample ``k T``.
        state_matrix: (n, 3, 3), the effect of ``X_0`` on each state.
        input_matrix: (n, 3, n), the effect of each jerk on each state.
    """

    durations: np.ndarray
    samples: np.ndarray
    state_matrix: np.ndarray
    input_matrix: np.ndarray

    @property
    def steps(self) -> int:
        """Number of jerks (intervals)."""
        return len(self.durations)

    @property
    def offsets(self) -> np.ndarray:
        """Time from now to the end of each interval, in s."""
        return np.cumsum(self.durations)

    @property
    def starts(self) -> np.ndarray:
        """Time from now to the start of each interval, in s."""
        return self.offsets - self.durations

    def output(self, row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Prediction of ``row @ X_j`` at every interval end: (n, 3) and (n, n)."""
        return row @ self.state_matrix, np.einsum("i,kij->kj", row, self.input_matrix)

    def states(self, initial: np.ndarray, jerks: np.ndarray) -> np.ndarray:
        """Predicted states (n, 3, axes) from ``initial`` (3, axes) and ``jerks`` (n, axes)."""
        return self.state_matrix @ initial + self.input_matrix @ jerks

    def sample_times(self, t: float) -> np.ndarray:
        """Times of the N samples ``t + k T``, in s."""
        return t + self.offsets[self.samples]


def condense(durations: np.ndarray, samples: np.ndarray | None = None) -> Horizon:
    """Condensed prediction of the triple integrator over intervals of ``durations``."""
    durations = np.asarray(durations, dtype=float)
    n = len(durations)
    state = np.empty((n, 3, 3))
    inputs = np.zeros((n, 3, n))
    power, previous = np.eye(3), np.zeros((3, n))
    for k, duration in enumerate(durations):
        A, B = transition(duration)
        power = A @ power
        state[k] = power
        previous = A @ previous
        previous[:, k] = B
        inputs[k] = previous
    samples = np.arange(n) if samples is None else np.asarray(samples)
    return Horizon(durations, samples, state, inputs)


def walking_horizon(sampling_period: float, steps: int, control_period: float) -> Horizon:
    """N samples of T, the first one split into control periods (see module doc)."""
    ticks = int(np.floor(sampling_period / control_period + 1e-9))
    if ticks < 2:
        return condense(np.full(steps, sampling_period))
    head = [control_period] * (ticks - 1) + [sampling_period - (ticks - 1) * control_period]
    durations = np.array(head + [sampling_period] * (steps - 1))
    return condense(durations, np.arange(steps) + ticks - 1)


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
    zmp, com, velocity = timeline.references(times)
    dcm_final = com[-1] + velocity[-1] / timeline.omega
    return References(times, zmp, com, velocity, dcm_final)
