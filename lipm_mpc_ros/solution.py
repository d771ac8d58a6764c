"""What a controller returns for one tick."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(slots=True)
class Solution:
    """One tick's answer of a controller.

    Attributes:
        jerk: (2,) CoM jerk to apply now (x, y), in m/s³.
        times: (N,) times of the predicted samples, in s.
        states: (N, 3, 2) predicted states [c, c', c''] per axis.
        zmp: (N, 2) predicted ZMP, in m.
        source: Where ``jerk`` comes from: ``unconstrained`` (the unconstrained
            optimum satisfied every constraint), ``proxqp``/``daqp`` (the QP),
            ``riccati``, ``preview``, or ``fallback:<candidate>``.
        fallback: Whether the solver's answer was not used.
        iterations: QP iterations spent (0 where no QP ran).
        solve_time: Wall time of the whole tick's computation, in s.
        qp_time: Wall time spent inside the QP solver, in s.
        max_violation: Largest planned ZMP constraint violation (slack), in m.
        objective: Cost of the applied plan (the QP's objective, slack penalty included).
        message: Human-readable detail (solver status, reason of a fallback).
        jerks: (n, 2) the whole planned jerk sequence.
        margin: ZMP margin the plan keeps from the sole edges, in m (``zmp_margin``,
            or ``zmp_margin_min`` when keeping the full margin was infeasible).
    """

    jerk: np.ndarray
    times: np.ndarray
    states: np.ndarray
    zmp: np.ndarray
    source: str
    fallback: bool = False
    iterations: int = 0
    solve_time: float = 0.0
    qp_time: float = 0.0
    max_violation: float = 0.0
    objective: float = float("nan")
    message: str = ""
    jerks: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    margin: float = float("nan")
