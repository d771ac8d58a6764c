"""Exact reference solutions of the MPC's QP (test-only: quadprog's dual active set, daqp's where it fails)."""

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
    try:
        return quadprog.solve_qp(qp.hessian, -qp.gradient, C[keep].T, b[keep])[0]
    except ValueError:
        # quadprog calls the rows inconsistent on some ill-conditioned QPs (many active jerk bounds:
        # dense rows in the whitened variables); daqp's dual active set, independent of ours, solves them.
        return _daqp(qp)


def _daqp(qp: CondensedQp) -> np.ndarray:
    """daqp's exact minimizer of ``qp`` (box and rows as two-sided bounds)."""
    from ctypes import c_int

    import daqp

    rows = (qp.upper < INFINITY / 2) | (qp.lower > -INFINITY / 2)
    # Bounds beyond the rows' count are daqp's simple bounds on x: the box first.
    upper = np.minimum(np.concatenate([qp.box_upper, qp.upper[rows]]), 1e30)
    lower = np.maximum(np.concatenate([qp.box_lower, qp.lower[rows]]), -1e30)
    x, _, flag, _ = daqp.solve(qp.hessian, qp.gradient, np.ascontiguousarray(qp.constraints[rows]), upper, lower,
                               np.zeros(len(upper), dtype=c_int), primal_tol=1e-10)
    assert flag == 1, f"daqp exit flag {flag}"
    return np.asarray(x, dtype=float)


def violation(qp: CondensedQp, x: np.ndarray) -> float:
    """Largest violation of the QP's constraints by ``x``."""
    cx = qp.constraints @ x
    return float(max(0.0, np.max(cx - qp.upper), np.max(qp.lower - cx),
                     np.max(x - qp.box_upper), np.max(qp.box_lower - x)))
