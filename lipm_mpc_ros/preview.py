"""Kajita's 2003 preview control of the ZMP: the classic baseline.

Infinite-horizon LQ with preview (Katayama et al. 1985, as used by Kajita et
al., ICRA 2003): the cart-table model sampled at ``dt``, the cost
``Σ Q_e e_k² + R Δu_k²`` on the ZMP error ``e = z - z*`` of the system
augmented with the integrated error, and the law::

    u_k = -G_I Σ_{i<=k} e_i - G_x X_k - Σ_{j=1..N_L} G_p(j) z*_{k+j}

Published settings: dt = 5 ms, z_c = 0.814 m, 1.6 s of preview, Q_e = 1,
R = 1e-6. The package runs it at ``control_period`` with ``N T`` of preview.
Unconstrained: it never looks at the support polygon.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .model import LipmModel, transition
from .settings import ControllerSettings
from .solution import Solution
from .timeline import Timeline


@dataclass(frozen=True)
class PreviewGains:
    """Gains of a preview controller.

    Attributes:
        integral: ``G_I`` on the integrated ZMP error (0 without integral action).
        state: ``G_x`` (3,) on the state.
        preview: ``G_p(j)`` (N_L,) on the ZMP reference ``j`` samples ahead;
            with the sign convention ``u = ... - Σ G_p(j) z*_{k+j}``.
    """

    integral: float
    state: np.ndarray
    preview: np.ndarray


def kajita_gains(model: LipmModel, dt: float, n_preview: int, weight_error: float,
                 weight_input: float) -> PreviewGains:
    """Preview gains with integral action (Kajita 2003)."""
    from scipy.linalg import solve_discrete_are  # here: importing scipy.linalg costs a node's start 0.6-1.9 s

    A, B = transition(dt)
    C = model.zmp_row
    A_aug = np.zeros((4, 4))
    A_aug[0, 0] = 1.0
    A_aug[0, 1:] = C @ A
    A_aug[1:, 1:] = A
    B_aug = np.concatenate([[C @ B], B])[:, None]
    Q_aug = np.diag([weight_error, 0.0, 0.0, 0.0])
    P = solve_discrete_are(A_aug, B_aug, Q_aug, np.array([[weight_input]]))
    inverse = 1.0 / (weight_input + (B_aug.T @ P @ B_aug).item())
    I_aug = np.array([1.0, 0.0, 0.0, 0.0])
    F_aug = np.vstack([C @ A, A])
    G_I = inverse * (B_aug.T @ P @ I_aug).item()
    G_x = inverse * (B_aug.T @ P @ F_aug).ravel()
    A_c = A_aug - B_aug @ (inverse * (B_aug.T @ P @ A_aug))
    preview = np.empty(n_preview)
    preview[0] = -G_I
    X = -A_c.T @ P @ I_aug
    for j in range(1, n_preview):
        preview[j] = inverse * (B_aug.T @ X).item()
        X = A_c.T @ X
    return PreviewGains(G_I, G_x, preview)


def lq_preview_gains(model: LipmModel, dt: float, n_preview: int, weight_error: float,
                     weight_input: float) -> PreviewGains:
    """Preview gains without integral action: ``Σ Q_e (z_k - z*_k)² + R u_k²``.

    The limit of the finite-horizon Riccati recursion of :mod:`riccati` with
    the same ZMP-only cost as its horizon grows. Returned with the same sign
    convention: ``u = -G_x X - Σ G_p(j) z*_{k+j}``.
    """
    from scipy.linalg import solve_discrete_are  # here: see kajita_gains

    A, B = transition(dt)
    C = model.zmp_row
    P = solve_discrete_are(A, B[:, None], weight_error * np.outer(C, C), np.array([[weight_input]]))
    inverse = 1.0 / (weight_input + B @ P @ B)
    K = inverse * (B @ P @ A)
    A_c = A - np.outer(B, K)
    preview = np.empty(n_preview)
    v = weight_error * C
    for j in range(n_preview):
        preview[j] = -inverse * (B @ v)
        v = A_c.T @ v
    return PreviewGains(0.0, K, preview)


class PreviewController:
    """Kajita's preview controller applied every ``control_period``."""

    def __init__(self, settings: ControllerSettings) -> None:
        s = self.settings = settings
        self.model = LipmModel(s.com_height, s.gravity)
        self.dt = s.control_period
        self.n_preview = max(1, int(round(s.horizon_duration / self.dt)))
        self.gains = kajita_gains(self.model, self.dt, self.n_preview, s.preview_weight_error,
                                  s.preview_weight_input)
        self.A, self.B = transition(self.dt)
        self._error_sum = np.zeros(2)

    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> Solution:
        """Jerk for ``state`` (3, 2) at ``t``; the prediction is the next tick only."""
        start = time.perf_counter()
        g = self.gains
        times = t + self.dt * np.arange(0, self.n_preview + 1)
        refs = timeline.zmp_reference(times)
        self._error_sum += self.model.zmp(state) - refs[0]
        jerk = -g.integral * self._error_sum - g.state @ state - g.preview @ refs[1:]
        next_state = self.A @ state + np.outer(self.B, jerk)
        return Solution(
            jerk=jerk, times=times[1:2], states=next_state[None], zmp=self.model.zmp(next_state)[None],
            source="preview", solve_time=time.perf_counter() - start, jerks=jerk[None],
        )

    def reset(self) -> None:
        """Clear the integrated ZMP error."""
        self._error_sum[:] = 0.0
