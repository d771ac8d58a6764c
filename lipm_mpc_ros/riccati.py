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

from .horizon import sample_references
from .model import LipmModel, transition
from .settings import ControllerSettings
from .solution import Solution
from .timeline import Timeline


class RiccatiMpc:
    """Unconstrained receding-horizon LQ tracking of the timeline's references."""

    def __init__(self, settings: ControllerSettings) -> None:
        s = self.settings = settings
        self.model = LipmModel(s.com_height, s.gravity)
        N = self.n_samples = s.horizon_steps
        A, B = self.A, self.B = transition(s.sampling_period)
        zmp, vel, pos, dcm = (self.model.zmp_row, np.array([0.0, 1.0, 0.0]),
                              np.array([1.0, 0.0, 0.0]), self.model.dcm_row)
        stage = (s.weight_zmp * np.outer(zmp, zmp) + s.weight_com_velocity * np.outer(vel, vel)
                 + s.weight_com_position * np.outer(pos, pos))
        terminal = stage + s.weight_terminal_dcm * np.outer(dcm, dcm)
        self._rows = (zmp, vel, pos, dcm)
        gains = np.empty((N, 3))        # K_k
        feedforward = np.empty((N, 3))  # (R + Bᵀ S B)⁻¹ Bᵀ, applied to s_{k+1}
        closed_loop = np.empty((N, 3, 3))
        S = terminal
        for k in range(N - 1, -1, -1):
            inverse = 1.0 / (s.weight_jerk + B @ S @ B)
            gains[k] = inverse * (B @ S @ A)
            feedforward[k] = inverse * B
            closed_loop[k] = A - np.outer(B, gains[k])
            S = (stage if k > 0 else np.zeros((3, 3))) + A.T @ S @ closed_loop[k]
        self.gains, self.feedforward, self.closed_loop = gains, feedforward, closed_loop

    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> Solution:
        """Plan from ``state`` (3, 2) at time ``t`` (s): the optimal jerks, unconstrained."""
        start = time.perf_counter()
        s, N = self.settings, self.n_samples
        times = t + s.sampling_period * np.arange(1, N + 1)
        refs = sample_references(timeline, times)
        zmp, vel, pos, dcm = self._rows
        # q_k per sample, k = 1..N: (N, 3, 2).
        q = (s.weight_zmp * zmp[None, :, None] * refs.zmp[:, None, :]
             + s.weight_com_velocity * vel[None, :, None] * refs.com_velocity[:, None, :]
             + s.weight_com_position * pos[None, :, None] * refs.com[:, None, :])
        q[-1] += s.weight_terminal_dcm * dcm[:, None] * refs.dcm_final[None, :]
        linear = np.empty((N + 1, 3, 2))  # s_k, k = 1..N stored at [k]
        linear[N] = q[N - 1]
        for k in range(N - 1, 0, -1):
            linear[k] = q[k - 1] + self.closed_loop[k].T @ linear[k + 1]
        jerks = np.empty((N, 2))
        states = np.empty((N, 3, 2))
        x = state
        for k in range(N):
            jerks[k] = -self.gains[k] @ x + self.feedforward[k] @ linear[k + 1]
            x = self.A @ x + np.outer(self.B, jerks[k])
            states[k] = x
        return Solution(
            jerk=jerks[0].copy(), times=times, states=states,
            zmp=np.einsum("i,kij->kj", zmp, states), source="riccati",
            solve_time=time.perf_counter() - start, jerks=jerks,
        )

    def reset(self) -> None:
        """Nothing to forget: the recursion keeps no state between ticks."""
