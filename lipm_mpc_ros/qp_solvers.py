"""QP solvers behind the walking MPC: ProxQP (default, warm-started) and daqp (optional).

Both solve ``min ½ xᵀ H x + gᵀ x`` s.t. ``l <= C x <= u``, ``lb <= x <= ub``
with H and the bounds on x fixed at construction; per call only g, l, u (and
C, when the polygons' edge directions changed) are passed. Neither is trusted:
the MPC checks what they return.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import proxsuite
from threadpoolctl import threadpool_limits

#: What the solvers take as an infinite bound.
INFINITY: float = 1e20
#: Outer (proximal) and inner (Newton) ProxQP iterations per call: the budgets
#: are checked between calls, so one call is the granularity of the time bound.
OUTER_CHUNK: int = 5
INNER_CHUNK: int = 10
#: The same for the very first (cold) call.
COLD_OUTER: int = 10
COLD_INNER: int = 20


@dataclass(frozen=True)
class QpResult:
    """What a solver returned: its point, whether it claims optimality, and the effort."""

    x: np.ndarray
    solved: bool
    status: str
    iterations: int


class ProxQpSolver:
    """Dense ProxQP, warm-started from its previous result, under iteration and time budgets.

    Args:
        hessian: (n, n) constant Hessian.
        box: ``(lb, ub)`` constant bounds on x.
        n_constraints: Rows of C.
        eps_abs: Absolute accuracy (residuals and duality gap).
        max_iterations: Iteration budget of one solve.
        time_budget: Wall-time budget of one solve, in s.
    """

    name = "proxqp"

    def __init__(self, hessian: np.ndarray, box: tuple[np.ndarray, np.ndarray], n_constraints: int,
                 eps_abs: float, max_iterations: int, time_budget: float) -> None:
        # proxsuite parallelizes with OpenMP; on these problem sizes its threads
        # only spin against each other (measured 4x slower per iteration with 2
        # threads on a loaded 2-core machine), so the solver runs on one thread.
        threadpool_limits(limits=1, user_api="openmp")
        self.hessian, self.box = hessian, box
        self.max_iterations, self.time_budget = max_iterations, time_budget
        # PrimalDualLDLT explicitly: the automatic choice (PrimalLDLT here) was measured
        # slower and stopped short of the optimum on these problems.
        self._qp = proxsuite.proxqp.dense.QP(len(hessian), 0, n_constraints, True,
                                             dense_backend=proxsuite.proxqp.dense.DenseBackend.PrimalDualLDLT)
        settings = self._qp.settings
        settings.eps_abs = eps_abs
        settings.eps_rel = 0.0
        # Residuals alone let ProxQP stop on a worse-than-optimal point: also
        # require a small duality gap.
        settings.check_duality_gap = True
        settings.eps_duality_gap_abs = eps_abs
        settings.eps_duality_gap_rel = 0.0
        settings.verbose = False
        self._initialized = False
        self._warm_start_ready = False

    def solve(self, gradient: np.ndarray, constraints: np.ndarray | None, lower: np.ndarray,
              upper: np.ndarray) -> QpResult:
        """Solve with a new g, l, u; ``constraints`` is the new C, or None if unchanged."""
        start = time.perf_counter()
        qp = self._qp
        if not self._initialized:
            # Our whitening replaces ProxQP's preconditioner: with it, proxsuite 0.8.0
            # diverged to NaN (1 s, 38k iterations) on a warm-started solve after update(g, u).
            qp.init(self.hessian, gradient, None, None, constraints, lower, upper, self.box[0], self.box[1],
                    compute_preconditioner=False)
            self._initialized = True
        elif constraints is not None:
            qp.update(g=gradient, C=constraints, l=lower, u=upper)
        else:
            qp.update(g=gradient, l=lower, u=upper)
        return self._run(start)

    def _run(self, start: float) -> QpResult:
        """Call ProxQP in chunks until it converges or a budget runs out.

        ProxQP has no time limit, so each call runs a few iterations and the
        next one resumes from its result. Resuming needs
        ``WARM_START_WITH_PREVIOUS_RESULT``, which is set only once a first
        ``solve()`` has returned a finite iterate (proxsuite 0.8.0 crashed when
        it was set before the first solve).
        """
        qp, done = self._qp, proxsuite.proxqp.QPSolverOutput
        iterations = 0
        while True:
            remaining = self.max_iterations - iterations
            warm = self._warm_start_ready
            inner = max(1, min(remaining, INNER_CHUNK if warm else COLD_INNER))
            qp.settings.max_iter_in = inner
            qp.settings.max_iter = max(1, min(OUTER_CHUNK if warm else COLD_OUTER, remaining // inner))
            qp.solve()
            status = qp.results.info.status
            iterations += int(qp.results.info.iter)
            finite = bool(np.all(np.isfinite(qp.results.x)))
            if not warm and finite:
                qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                self._warm_start_ready = True
            if status == done.PROXQP_SOLVED:
                break
            if (not self._warm_start_ready or iterations >= self.max_iterations
                    or time.perf_counter() - start > self.time_budget or status != done.PROXQP_MAX_ITER_REACHED):
                break
        return QpResult(qp.results.x.copy(), status == done.PROXQP_SOLVED and finite, status.name, iterations)


class DaqpSolver:
    """daqp's exact dual active-set method (optional dependency ``daqp``), cold each tick.

    Rows with infinite bounds (polygon padding) are dropped before the call.
    Same arguments as :class:`ProxQpSolver`.
    """

    name = "daqp"

    def __init__(self, hessian: np.ndarray, box: tuple[np.ndarray, np.ndarray], n_constraints: int,
                 eps_abs: float, max_iterations: int, time_budget: float) -> None:
        import daqp  # noqa: F401  (checked here so a missing install fails at configuration)

        self.hessian, self.max_iterations, self.time_budget = hessian, max_iterations, time_budget
        self.eps_abs = eps_abs
        n = len(hessian)
        self._box_upper = np.where(box[1] < INFINITY / 2, box[1], 1e30)
        self._box_lower = np.where(box[0] > -INFINITY / 2, box[0], -1e30)
        self._constraints: np.ndarray | None = None
        self._n = n

    def solve(self, gradient: np.ndarray, constraints: np.ndarray | None, lower: np.ndarray,
              upper: np.ndarray) -> QpResult:
        import daqp
        from ctypes import c_int

        if constraints is not None:
            self._constraints = constraints
        rows = (upper < INFINITY / 2) | (lower > -INFINITY / 2)
        C = np.ascontiguousarray(self._constraints[rows])
        bu = np.concatenate([self._box_upper, np.where(upper[rows] < INFINITY / 2, upper[rows], 1e30)])
        bl = np.concatenate([self._box_lower, np.where(lower[rows] > -INFINITY / 2, lower[rows], -1e30)])
        sense = np.zeros(len(bu), dtype=c_int)
        x, _, flag, info = daqp.solve(self.hessian, gradient, C, bu, bl, sense, iter_limit=self.max_iterations,
                                      time_limit=self.time_budget, primal_tol=max(self.eps_abs, 1e-12))
        x = np.asarray(x, dtype=float)
        iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        return QpResult(x, flag == 1 and bool(np.all(np.isfinite(x))), f"DAQP_EXITFLAG_{flag}", iterations)


def daqp_available() -> bool:
    """Whether the optional daqp solver can be used."""
    try:
        import daqp  # noqa: F401
    except ImportError:
        return False
    return True


SOLVERS = {"proxqp": ProxQpSolver, "daqp": DaqpSolver}
