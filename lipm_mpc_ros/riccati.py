"""Unconstrained finite-horizon MPC by dynamic programming (backward Riccati recursion).

Same cost as :mod:`mpc` without constraints, written per stage: for
``k = 1..N`` the state cost ``Xᵀ Q_k X - 2 q_kᵀ X`` (ZMP, velocity and
position tracking; the terminal DCM term added at ``k = N``) and ``R u²`` per
jerk. The value function is ``V_k(X) = Xᵀ S_k X - 2 s_kᵀ X + const``::

    K_k = (R + Bᵀ S_{k+1} B)⁻¹ Bᵀ S_{k+1} A,   u_k = -K_k X_k + (R + Bᵀ S_{k+1} B)⁻¹ Bᵀ s_{k+1}
    S_k = Q_k + Aᵀ S_{k+1} (A - B K_k),        s_k = q_k + (A - B K_k)ᵀ s_{k+1}

The gains depend only on the settings and are computed once; each tick runs
the O(N) backward pass of ``s_k`` (the reference feed-forward) and a forward
roll-out.
"""

from __future__ import annotations

import time

import numpy as np

from .horizon import sample_references, walking_horizon
from .model import LipmModel, transition
from .settings import ControllerSettings
from .solution import Solution
from .timeline import Timeline


class RiccatiMpc:
    """Unconstrained receding-horizon LQ tracking of the timeline's references.

    Uses the same horizon grid as :class:`~lipm_mpc_ros.mpc.WalkingMpc`
    (:func:`~lipm_mpc_ros.horizon.walking_horizon`): tracking costs at the N
    samples, the jerk cost of each interval weighed by its share of ``T``.
    """

    def __init__(self, settings: ControllerSettings) -> None:
        s = self.settings = settings
        self.model = LipmModel(s.com_height, s.gravity)
        self.horizon = walking_horizon(s.sampling_period, s.horizon_steps, s.control_period)
        n = self.horizon.steps
        zmp, vel, pos, dcm = (self.model.zmp_row, np.array([0.0, 1.0, 0.0]),
                              np.array([1.0, 0.0, 0.0]), self.model.dcm_row)
        stage = (s.weight_zmp * np.outer(zmp, zmp) + s.weight_com_velocity * np.outer(vel, vel)
                 + s.weight_com_position * np.outer(pos, pos))
        self._rows = (zmp, vel, pos, dcm)
        self._is_sample = np.zeros(n + 1, dtype=bool)  # state j (after interval j-1) is a sample
        self._is_sample[self.horizon.samples + 1] = True
        transitions = [transition(d) for d in self.horizon.durations]
        self.A = np.array([a for a, _ in transitions])
        self.B = np.array([b for _, b in transitions])
        jerk_weights = s.weight_jerk * self.horizon.durations / s.sampling_period
        gains = np.empty((n, 3))        # K_k
        feedforward = np.empty((n, 3))  # (R + Bᵀ S B)⁻¹ Bᵀ, applied to s_{k+1}
        closed_loop = np.empty((n, 3, 3))
        S = stage + s.weight_terminal_dcm * np.outer(dcm, dcm)
        for k in range(n - 1, -1, -1):
            A, B = self.A[k], self.B[k]
            inverse = 1.0 / (jerk_weights[k] + B @ S @ B)
            gains[k] = inverse * (B @ S @ A)
            feedforward[k] = inverse * B
            closed_loop[k] = A - np.outer(B, gains[k])
            S = (stage if self._is_sample[k] else np.zeros((3, 3))) + A.T @ S @ closed_loop[k]
        self.gains, self.feedforward, self.closed_loop = gains, feedforward, closed_loop

    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> Solution:
        """Plan from ``state`` (3, 2) at time ``t`` (s): the optimal jerks, unconstrained."""
        start = time.perf_counter()
        s, n = self.settings, self.horizon.steps
        times = self.horizon.sample_times(t)
        refs = sample_references(timeline, times)
        zmp, vel, pos, dcm = self._rows
        # q_j at the states j = 1..n (zero between samples): (n + 1, 3, 2), row 0 unused.
        q = np.zeros((n + 1, 3, 2))
        q[self._is_sample] = (s.weight_zmp * zmp[None, :, None] * refs.zmp[:, None, :]
                              + s.weight_com_velocity * vel[None, :, None] * refs.com_velocity[:, None, :]
                              + s.weight_com_position * pos[None, :, None] * refs.com[:, None, :])
        q[n] += s.weight_terminal_dcm * dcm[:, None] * refs.dcm_final[None, :]
        linear = np.empty((n + 1, 3, 2))
        linear[n] = q[n]
        for k in range(n - 1, 0, -1):
            linear[k] = q[k] + self.closed_loop[k].T @ linear[k + 1]
        jerks = np.empty((n, 2))
        states = np.empty((n, 3, 2))
        x = state
        for k in range(n):
            jerks[k] = -self.gains[k] @ x + self.feedforward[k] @ linear[k + 1]
            x = self.A[k] @ x + np.outer(self.B[k], jerks[k])
            states[k] = x
        states = states[self.horizon.samples]
        return Solution(
            jerk=jerks[0].copy(), times=times, states=states,
            zmp=np.einsum("i,kij->kj", zmp, states), source="riccati",
            solve_time=time.perf_counter() - start, jerks=jerks,
        )

    def reset(self) -> None:
        """Nothing to forget: the recursion keeps no state between ticks."""
