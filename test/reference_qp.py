"""Exact reference solutions of the MPC's QP (test-only: quadprog's dual active set)."""

from __future__ import annotations

import numpy as np
import quadprog

from lipm_mpc_ros.mpc import INFINITY, CondensedQp


def solve_exact(qp: CondensedQp) -> np.ndarray:
    """Exact minimizer of ``qp`` (Goldfarb-Idnani), infinite bounds dropped."""
    n = len(qp.gradient)
    rows, rhs = [], []
    finite_upper = qp.upper < INFINITY / 2
    finite_lower = qp.lower > -INFINITY / 2
    rows += [-qp.constraints[finite_upper]]
    rhs += [-qp.upper[finite_upper]]
    rows += [qp.constraints[finite_lower]]
    rhs += [qp.lower[finite_lower]]
    eye = np.eye(n)
    box_low = qp.box_lower > -INFINITY / 2
    box_up = qp.box_upper < INFINITY / 2
    rows += [eye[box_low], -eye[box_up]]
    rhs += [qp.box_lower[box_low], -qp.box_upper[box_up]]
    C = np.vstack(rows)
    b = np.concatenate(rhs)
    keep = np.abs(C).sum(axis=1) > 0  # padding rows constrain nothing
    return quadprog.solve_qp(qp.hessian, -qp.gradient, C[keep].T, b[keep])[0]


def violation(qp: CondensedQp, x: np.ndarray) -> float:
    """Largest violation of the QP's constraints by ``x``."""
    cx = qp.constraints @ x
    return float(max(0.0, np.max(cx - qp.upper), np.max(qp.lower - cx),
                     np.max(x - qp.box_upper), np.max(qp.box_lower - x)))
