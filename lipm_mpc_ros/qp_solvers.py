"""QP solvers behind the walking MPC: ProxQP on working sets (default) and daqp (optional).

Both solve the MPC's whitened, soft-constrained QP ``min ½‖w‖² + gᵀw + ½ W ‖s‖²``
s.t. ``C w - s <= b``, ``s >= 0``: :class:`WorkingSetProxQp` by constraint
generation on working sets, warm-started from the previous tick's active rows
and multipliers; :class:`DaqpSolver` on the whole primal QP. Each working set
is first solved by exact active-set steps on its small dual from the warm start
(:meth:`WorkingSetProxQp._active_set`: one LU solve per step, settled in one
or two steps on most ticks); with jerk bounds in it, the jerks at a bound are
fixed instead and the others solved for (:meth:`WorkingSetProxQp._box_active_set`:
their dual is ill-posed). Only where those do not settle does ProxQP solve the
dual, polished to the exact multipliers of the rows it found active
(:meth:`WorkingSetProxQp._polish`), or the primal with the jerk bounds as ProxQP
box constraints. Neither solver is trusted: the MPC checks what they return.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import proxsuite
from threadpoolctl import threadpool_limits

#: What the solvers take as an infinite bound.
INFINITY: float = 1e20
#: Inner (Newton) ProxQP iterations per outer one in a call; the deadline is checked between calls.
INNER_CHUNK: int = 10
#: Outer iterations of the first call of a dual solve (before its time per iteration is known).
FIRST_OUTER: int = 1
#: Share of the time budget one call may take (its measured time per iteration sizes it): the
#: deadline is overshot by at most this much.
CHUNK_SHARE: float = 0.2
#: Proximal parameter of the dual solves.
PROXIMAL_RHO: float = 1e-10
#: Regularization of the hard rows in the (Jacobi-scaled, unit-diagonal) dual: it keeps the dual
#: positive definite when hard rows are dependent (a bound's + and - rows, many active jerk
#: bounds). It is a penalty ``1/(2 ε)`` on each hard row's violation, in the scaled units: at the
#: dual's optimum a hard row is violated by ``ε λ``, far below the tolerances.
HARD_ROW_REGULARIZATION: float = 1e-9
#: Share of the iterations left that a dual solve gets when its working set holds hard rows (it may
#: be ill-posed then); the primal fallback (:meth:`WorkingSetProxQp._primal`) gets the rest.
DUAL_SHARE_WITH_HARD_ROWS: float = 0.25
#: Active-set steps tried from the warm start before ProxQP is called on a working set
#: (:meth:`WorkingSetProxQp._active_set`; one row joins or leaves per step).
ACTIVE_SET_ROUNDS: int = 8
#: Updates of the jerks fixed at their bounds in :meth:`WorkingSetProxQp._box_active_set` (each changes
#: every jerk that needs it at once, or one jerk where that would lead back to a set already tried).
BOX_ACTIVE_SET_ROUNDS: int = 12
#: The same in a probing solve (``probe``: a bounded effort; most that settle do within 3 updates).
BOX_PROBE_ROUNDS: int = 3
#: Rounds of adding rows in a probing solve.
PROBE_ROUNDS: int = 2
#: Inverse Cholesky factors of free-jerk blocks kept by :meth:`JerkBox.free_block_inverse`.
FREE_BLOCK_CACHE: int = 256
#: Iterations of the primal fallback's first (warm) attempt before a cold restart.
PRIMAL_ATTEMPT_ITERATIONS: int = 500
#: ProxQP's primal and dual infeasibility tolerances in the primal fallback (its default is 1e-4).
PRIMAL_INFEASIBILITY_TOLERANCE: float = 1e-12
#: A hard row left violated by more than this share of its bound (or of 1) at a converged
#: reduced problem: the hard rows are infeasible.
INFEASIBILITY_RATIO: float = 1e-6


def _perf_counter() -> float:
    """:func:`time.perf_counter`, looked up at each call."""
    return time.perf_counter()


def single_threaded_linear_algebra() -> None:
    """Run BLAS and OpenMP (numpy's and proxsuite's) on one thread in this process.

    The MPC's products and QPs are a few hundred rows at most: with two
    threads on this 2-core machine, shared with the nodes and other jobs,
    OpenBLAS and proxsuite's OpenMP threads spun against each other (a
    70-row dual solve 7-11 ms with two threads, 0.3-0.5 ms with one; ProxQP
    iterations 4× slower). This is a process-wide setting, applied when an
    MPC is built.
    """
    threadpool_limits(limits=1)


@dataclass(frozen=True)
class QpResult:
    """What a solver returned: its point, whether it claims optimality, and the effort."""

    x: np.ndarray
    solved: bool
    status: str
    iterations: int


@dataclass(frozen=True)
class JerkBox:
    """Where the jerk bounds are among the hard rows of a :class:`SoftRows`: boxes on the jerks.

    The MPC's whitened variables are ``w = M U`` per axis (``M = unwhiten``,
    (n, n)), so its jerk bounds ``|U_k| <= limit`` are dense rows ``±M⁻¹`` in
    ``w`` but plain boxes in ``U`` (``basis = M⁻¹``: ``U = basis w``). Rows ``first .. first + 4n`` are, in this
    order, ``+U_x``, ``-U_x``, ``+U_y``, ``-U_y`` (n each); their bounds are the
    limits. :meth:`WorkingSetProxQp.solve` falls back to the primal in ``U``
    with these rows as ProxQP box constraints when the dual is ill-posed.
    """

    first: int
    unwhiten: np.ndarray
    basis: np.ndarray
    _free_blocks: dict = field(default_factory=dict, compare=False, repr=False)

    @cached_property
    def hessian(self) -> np.ndarray:
        """The jerks' Hessian per axis, ``Mᵀ M`` (n, n)."""
        return self.unwhiten.T @ self.unwhiten

    def free_block_inverse(self, free: np.ndarray) -> np.ndarray | None:
        """``L_F⁻¹`` with ``hessian[F, F] = L_F L_Fᵀ`` (Cholesky) for the free jerks ``F``, or None where that
        fails; the last :data:`FREE_BLOCK_CACHE` are kept (the jerks at their bounds repeat from tick to tick)."""
        key = free.tobytes()
        cache = self._free_blocks
        inverse = cache.pop(key, None)
        if inverse is None:
            try:
                inverse = np.linalg.inv(np.linalg.cholesky(self.hessian[np.ix_(free, free)]))
            except np.linalg.LinAlgError:
                return None
            if len(cache) >= FREE_BLOCK_CACHE:
                cache.pop(next(iter(cache)))  # the least recently used
        cache[key] = inverse
        return inverse

    def rows(self, rows: SoftRows) -> tuple[int, int]:
        """The range ``[first, end)`` of the jerk-bound rows among all the rows of ``rows``."""
        first = rows.n_polygon_rows + self.first
        return first, first + 4 * len(self.basis)

    def holds(self, rows: SoftRows, index: np.ndarray) -> bool:
        """Whether the working set ``index`` (sorted) holds a jerk-bound row."""
        first, end = self.rows(rows)
        k = index.searchsorted(first)
        return k < len(index) and index[k] < end


class SoftRows:
    """The constraints of the whitened MPC QP, one-sided: ``C w - s[slack] <= b``.

    The problem is ``min ½‖w‖² + gᵀw + ½ Σ W_p s_p²`` over ``w = [w_x, w_y]``
    (2n,) and ``s >= 0``: the Hessian of ``w`` is the identity (the MPC whitens
    its jerks), and row ``r`` is softened by the slack ``s[slack[r]]``
    (``slack[r] < 0``: a hard row, such as a jerk bound).

    The first rows are the support-polygon edges, ``E`` per constraint point
    ``p`` (row ``p E + j``, slack ``p``): ``normals[p, j] · (Φ_p w_x, Φ_p w_y)``
    with ``Φ`` (P, n) the ZMP at the points per whitened jerk. They are never
    formed as a matrix: :meth:`product` evaluates all of them in O(P n) and
    :meth:`take` forms only the rows asked for. Then come the ``extra`` rows
    (velocity/acceleration/jerk bounds), dense.

    Args:
        normals: (P, E, 2) edge normals per point (padding rows have zero normals).
        point_basis: (P, n) ``Φ``.
        extra: (m_e, 2n) the other rows, or None.
        extra_slack: (m_e,) their slack indices (-1: hard).
        slack_weight: ``W``, one per slack (S,), or one for all (then S = P).
        point_slack: (P,) the slack of each point's rows (default: point p, slack p).
        jerk_box: Which extra rows are jerk bounds (boxes on the jerks), if any.
    """

    def __init__(self, normals: np.ndarray, point_basis: np.ndarray, extra: np.ndarray | None,
                 extra_slack: np.ndarray | None, slack_weight: np.ndarray | float,
                 point_slack: np.ndarray | None = None, jerk_box: JerkBox | None = None) -> None:
        self.normals, self.point_basis, self.extra, self.jerk_box = normals, point_basis, extra, jerk_box
        P, E, _ = normals.shape
        self.n_polygon_rows, self.edges = P * E, E
        weight = np.asarray(slack_weight, dtype=float)
        self.n_slacks = P if weight.ndim == 0 else len(weight)
        self.slack_weight = np.broadcast_to(weight, (self.n_slacks,))
        polygon_slack = np.repeat(np.arange(P) if point_slack is None else np.asarray(point_slack), E)
        self.slack = polygon_slack if extra is None else np.concatenate([polygon_slack, extra_slack])
        #: The soft rows (a slack each) and their slacks; whether any row is hard.
        self.soft = np.flatnonzero(self.slack >= 0)
        self.soft_slack = self.slack[self.soft]
        self.has_hard = len(self.soft) < len(self.slack)

    @property
    def n_rows(self) -> int:
        return len(self.slack)

    def replaced(self, **fields) -> SoftRows:
        """A copy with ``fields`` (``normals``, ``extra``: the same shapes and layout) replaced: the layout's index
        arrays are shared, not rebuilt (a tick's rows differ from the last one's in their normals or dense rows)."""
        rows = object.__new__(SoftRows)
        rows.__dict__.update(self.__dict__)
        rows.__dict__.update(fields)
        return rows

    def product(self, w: np.ndarray) -> np.ndarray:
        """``C w`` for every row, (m,)."""
        n = self.point_basis.shape[1]
        zmp = self.point_basis @ w.reshape(2, n).T  # (P, 2)
        polygon = np.matmul(self.normals, zmp[:, :, None]).reshape(-1)
        return polygon if self.extra is None else np.concatenate([polygon, self.extra @ w])

    def take(self, index: np.ndarray) -> np.ndarray:
        """Rows ``C[index]`` (k, 2n); ``index`` sorted ascending."""
        n = self.point_basis.shape[1]
        polygon = index[index < self.n_polygon_rows]
        point, edge = np.divmod(polygon, self.edges)
        rows = np.empty((len(index), 2 * n))
        basis = self.point_basis[point]
        rows[:len(polygon), :n] = self.normals[point, edge, 0, None] * basis
        rows[:len(polygon), n:] = self.normals[point, edge, 1, None] * basis
        if len(polygon) < len(index):
            rows[len(polygon):] = self.extra[index[len(polygon):] - self.n_polygon_rows]
        return rows

    def dense(self) -> np.ndarray:
        """Every row as a matrix (m, 2n) (reference solvers, daqp)."""
        return self.take(np.arange(self.n_rows))


class WorkingSetProxQp:
    """Exact solution of the soft-constrained whitened QP by constraint generation.

    Only the rows that are violated or were active are put in a reduced
    problem; its dual, a small bound-constrained QP in the multipliers
    ``λ >= 0`` of those rows,

        min ½ λᵀ (C_R C_Rᵀ + E_R W⁻¹ E_Rᵀ) λ + λᵀ (C_R g + b_R),

    goes to dense ProxQP (with ``w = -(g + C_Rᵀ λ)``, ``s = W⁻¹ E_Rᵀ λ``). Every
    row is then checked at the primal point; violated rows join the reduced
    set and it is solved again, until none is violated (then the point is the
    optimum of the whole problem: KKT holds with zero multipliers elsewhere)
    or a budget runs out. The reduced problems are a few tens of rows where
    the whole one has hundreds, which is what makes ProxQP fast here (its
    dense KKT factorization grows with all rows). The multipliers and the
    rows of the previous call seed the next one.

    Args:
        eps_abs: ProxQP's absolute accuracy (residuals and duality gap).
        max_iterations: ProxQP iterations per call, over all rounds.
        time_budget: Wall time per call, in s, checked between rounds.
        feasibility_tolerance: Row violation accepted at the end, in the rows' units.
        max_rounds: Rounds of adding rows per call.
        clock: The clock of the deadlines (s; default :func:`time.perf_counter`, looked up at each reading).
        active_set_steps: Whether each reduced problem is first tried by exact active-set steps from the warm
            start (one LU solve of the reduced KKT system a step: cheap on the fixed MPC's few tens of rows; the
            stepping QP's larger ones spent a 5 ms budget on them and left ProxQP no iteration) before ProxQP.
    """

    name = "proxqp"

    def __init__(self, eps_abs: float, max_iterations: int, time_budget: float,
                 feasibility_tolerance: float = 1e-8, max_rounds: int = 12,
                 clock: Callable[[], float] | None = None, active_set_steps: bool = True) -> None:
        single_threaded_linear_algebra()
        self.active_set_steps = active_set_steps
        #: The clock the deadlines are read on, in s (default :func:`time.perf_counter`; tests inject one).
        self.clock = clock or _perf_counter
        self.eps_abs, self.max_iterations, self.time_budget = eps_abs, max_iterations, time_budget
        self.tolerance, self.max_rounds = feasibility_tolerance, max_rounds
        #: Rows with a positive multiplier at the last call (solved or not), and those multipliers.
        self.active: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=int), np.zeros(0))
        #: Whether the last call was solved in the primal (its dual was ill-posed): the next one starts there.
        self.prefer_primal = False
        self._seconds_per_iteration: dict[str, float] = {}  # of the last ProxQP run, per kind
        self._last_w: np.ndarray | None = None  # the last call's answer (a guess for the next primal)

    @property
    def warm_state(self) -> tuple:
        """What the next call starts from (:attr:`active`, the last answer, :attr:`prefer_primal`): to keep one
        per kind of problem (:meth:`restore`)."""
        return self.active, self._last_w, self.prefer_primal

    def restore(self, state: tuple | None) -> None:
        """Start the next call from ``state`` (:attr:`warm_state`; None: cold)."""
        if state is None:
            state = ((np.zeros(0, dtype=int), np.zeros(0)), None, False)
        self.active, self._last_w, self.prefer_primal = state

    def adopt(self, w: np.ndarray, multipliers: np.ndarray) -> None:
        """Start the next call from an exact answer found by another solver (:class:`HotDaqp`): whitened
        ``w`` (n,) and the rows' multipliers (m,)."""
        keep = multipliers > 0.0
        self.active = (np.flatnonzero(keep), multipliers[keep])
        self._last_w, self.prefer_primal = w, False

    def solve(self, rows: SoftRows, gradient: np.ndarray, bound: np.ndarray, initial_rows: np.ndarray,
              deadline: float | None = None,
              warm_start: tuple[np.ndarray, np.ndarray] | None = None, probe: bool = False) -> QpResult:
        """Minimize with linear term ``gradient`` (n,) under ``C w - s <= bound`` (m,).

        Args:
            initial_rows: Rows to start the reduced set with (e.g. every row
                the unconstrained optimum violates).
            deadline: :func:`time.perf_counter` time past which no round and no
                ProxQP call starts (default: ``time_budget`` from now).
            warm_start: Rows and their multipliers to start from (e.g. the
                previous tick's :attr:`active`, mapped onto this tick's rows).
            probe: Only the active-set methods (:meth:`_active_set`,
                :meth:`_box_active_set` with :data:`BOX_PROBE_ROUNDS`) and
                :data:`PROBE_ROUNDS` rounds of adding rows, no ProxQP: a bounded
                effort whose answer is exact or reported unsolved (status
                ``PROXQP_ACTIVE_SET_UNSETTLED``, or ``PROXQP_ROWS_ADDED`` when rows
                were still violated after the last round).

        With hard rows in the working set the dual may be ill-posed (40
        active jerk rows: condition number 1e17, ProxQP stalled and its answer
        missed the rows): the dual then gets :data:`DUAL_SHARE_WITH_HARD_ROWS`
        of the iterations, and if it does not converge or its answer misses a
        hard row, this round and the next ones solve the reduced problem in the
        primal (:meth:`_primal`, jerk bounds as boxes), as does the next call
        while hard rows stay in its working set (:attr:`prefer_primal`).

        Returns ``x = [w, s]``. Status ``PROXQP_SOLVED_PRIMAL``: solved in the
        primal. ``PROXQP_HARD_ROWS_UNMET`` (not solved): converged on every
        row, but a hard row is still violated by more than
        :data:`INFEASIBILITY_RATIO` of its bound: the hard rows cannot all be met.
        """
        if deadline is None:
            deadline = self.clock() + self.time_budget
        W = rows.slack_weight
        finite = bound < INFINITY / 2
        active = np.zeros(len(bound), dtype=bool)
        active[initial_rows] = True
        multipliers = np.zeros(len(bound))
        if warm_start is not None and len(warm_start[0]):
            active[warm_start[0]] = True
            multipliers[warm_start[0]] = warm_start[1]
        active &= finite
        iterations, status, solved = 0, "NO_ROUND", False
        w = -gradient
        slacks = np.zeros(rows.n_slacks)
        hard = rows.slack < 0
        # Once the dual failed on hard rows the rounds go on in the primal; the next call starts
        # there if the hard rows are in its working set again (they usually stay for many ticks).
        primal = self.prefer_primal and bool(hard[active].any())
        primal_guess: tuple[np.ndarray, np.ndarray] | None = None  # (w, slacks)
        for _ in range(PROBE_ROUNDS if probe else self.max_rounds):
            index = np.flatnonzero(active)
            budget = self.max_iterations - iterations
            if budget <= 0 or len(index) == 0:
                break
            if self.clock() >= deadline:
                status, solved = "TIME_BUDGET", False
                break
            with_hard = bool(hard[index].any())
            boxed = None
            if (self.active_set_steps and rows.jerk_box is not None and with_hard
                    and rows.jerk_box.holds(rows, index)):
                # Jerk bounds in the working set: their dual is ill-posed, the jerks at their bounds are
                # fixed instead (:meth:`_box_active_set`); ProxQP only where that fails.
                guess = self._last_w if iterations == 0 and status == "NO_ROUND" and self._last_w is not None \
                    and len(self._last_w) == len(gradient) else w
                rounds = (BOX_PROBE_ROUNDS, 1) if probe else (BOX_ACTIVE_SET_ROUNDS, 3)
                boxed = self._box_active_set(rows, index, gradient, bound, multipliers, guess, deadline,
                                             min(budget, rounds[0]), rounds[1])
                if boxed is None and probe:
                    status = "TIME_BUDGET" if self.clock() >= deadline else "ACTIVE_SET_UNSETTLED"
                    solved = False
                    break
            if boxed is not None:
                w, slacks, multipliers = boxed
                active |= multipliers > 0.0  # jerk bounds active outside the set join it
                excess = self._excess(rows, w, slacks, bound)
                status, solved, primal = "PROXQP_SOLVED_BOX_ACTIVE_SET", True, False
            elif not primal:
                reduced = rows.take(index)
                # First active-set steps from the warm start (the last round's or tick's multipliers and the
                # rows now violated): exact in a few steps where the working set changed little, without
                # ProxQP.
                # (its steps count against the iteration budget: solver_max_iterations caps every solve)
                lam = None if not self.active_set_steps else self._active_set(
                    reduced, rows.slack[index], W, gradient, bound[index], multipliers[index], deadline,
                    min(budget, ACTIVE_SET_ROUNDS + len(index)))
                if lam is not None:
                    rounds_iterations, status, solved = 0, "PROXQP_SOLVED_ACTIVE_SET", True
                elif probe:
                    status = "TIME_BUDGET" if self.clock() >= deadline else "ACTIVE_SET_UNSETTLED"
                    solved = False
                    break
                else:
                    # With hard rows the dual may be ill-posed: it gets a share of the iterations, the
                    # primal (its fallback) the rest.
                    lam, rounds_iterations, status, solved = self._dual(
                        reduced, rows.slack[index], W, gradient, bound[index], multipliers[index],
                        max(1, int(budget * DUAL_SHARE_WITH_HARD_ROWS)) if with_hard else budget, deadline)
                iterations += rounds_iterations
                finite_dual = bool(np.all(np.isfinite(lam)))
                if finite_dual and status != "PROXQP_SOLVED_ACTIVE_SET":
                    lam = np.maximum(lam, 0.0)
                    # An unconverged dual with hard rows goes to the primal without a polish (its
                    # active-set steps on an ill-posed dual cost 1-3 ms and rarely end exact).
                    skip = with_hard and not solved and status != "PROXQP_TIME_BUDGET"
                    polished = lam if skip else self._polish(reduced, rows.slack[index], W, gradient,
                                                             bound[index], lam, deadline)
                    if polished is not lam:
                        lam, solved = polished, True
                        status = "PROXQP_SOLVED" if status == "PROXQP_SOLVED" else f"{status}_POLISHED"
                if finite_dual:
                    multipliers[:] = 0.0
                    multipliers[index] = lam
                    w = -(gradient + reduced.T @ lam)
                    slack_of = rows.slack[index]
                    soft = slack_of >= 0
                    slacks = np.bincount(slack_of[soft], lam[soft] / W[slack_of[soft]], minlength=rows.n_slacks)
                    excess = self._excess(rows, w, slacks, bound)
                    unmet = self._hard_rows_unmet(excess[index], bound[index], hard[index])
                # The dual did not converge (but for the deadline), or too ill-conditioned for its
                # answer to meet the hard rows: the reduced problem as it is (primal), if there is
                # time left.
                out_of_time = status == "PROXQP_TIME_BUDGET"
                primal = with_hard and not out_of_time and (not finite_dual or not solved or unmet)
                if not finite_dual and not primal:
                    solved = False
                    break
            if primal and boxed is None:
                if probe:
                    status, solved = "ACTIVE_SET_UNSETTLED", False
                    break
                if self.max_iterations <= iterations or self.clock() >= deadline:
                    status, solved = "MAX_ITER_REACHED" if self.max_iterations <= iterations else "TIME_BUDGET", False
                    break
                if primal_guess is None and self._last_w is not None and len(self._last_w) == len(gradient):
                    primal_guess = (self._last_w, np.zeros(rows.n_slacks))
                w_p, slacks_p, multipliers_p, primal_iterations, status, solved = self._primal(
                    rows, index, gradient, bound, self.max_iterations - iterations, deadline, primal_guess)
                iterations += primal_iterations
                if solved:
                    w, slacks, multipliers = w_p, slacks_p, multipliers_p
                    primal_guess = (w, slacks)
                    active |= multipliers > 0.0  # jerk boxes active outside the set join it
                    excess = self._excess(rows, w, slacks, bound)
                    status = "PROXQP_SOLVED_PRIMAL"
            if not solved:
                break
            violated = (excess > self.tolerance) & finite & ~active
            if not violated.any():
                # Converged on every row it holds; a hard row still violated means the hard
                # rows cannot all be met.
                if self._hard_rows_unmet(excess[index], bound[index], hard[index]):
                    status, solved = "HARD_ROWS_UNMET", False
                break
            solved = False
            active |= violated
            status = "ROWS_ADDED"
        self.prefer_primal = primal and solved
        self._last_w = w if np.all(np.isfinite(w)) else None
        if np.all(np.isfinite(multipliers)):
            # Also after a budget ran out: the next tick resumes from this iterate
            # (a starved solver keeps converging across ticks).
            keep = multipliers > 0
            self.active = (np.flatnonzero(keep), multipliers[keep])
        return QpResult(np.concatenate([w, slacks]), solved, f"PROXQP_{status}" if not status.startswith("PROXQP")
                        else status, iterations)

    def _run(self, qp, guess: tuple[np.ndarray, np.ndarray | None] | None, budget: int, deadline: float,
             kind: str) -> tuple[np.ndarray, int, str, bool]:
        """Run an initialized ProxQP problem in calls sized to the deadline (see :meth:`_dual`).

        ``kind`` (``dual``, ``primal``) names the problem: the time per
        iteration of the last run of that kind sizes this run's first call too
        (without one, the first call is :data:`FIRST_OUTER` outer iteration).

        Returns (x, iterations, status, solved).
        """
        settings = qp.settings
        done = proxsuite.proxqp.QPSolverOutput
        iterations, first = 0, True
        warm = guess is not None
        if warm:
            settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
        # s: the mean time of an iteration so far (or of the last run of this kind), and of the calls
        per_iteration, spent = self._seconds_per_iteration.get(kind, 0.0), 0.0
        chunk_time = CHUNK_SHARE * self.time_budget
        status, solved, x = "NO_CALL", False, np.zeros(qp.model.dim)
        while True:
            now = self.clock()
            left = budget - iterations
            if now >= deadline or left <= 0:
                status = "PROXQP_TIME_BUDGET" if now >= deadline else "PROXQP_MAX_ITER_REACHED"
                break
            if first and per_iteration == 0.0:
                outer, inner = FIRST_OUTER, INNER_CHUNK
            else:
                fits = int(min(chunk_time, deadline - now) / per_iteration) if per_iteration > 0 else INNER_CHUNK
                if fits < 1:
                    status = "PROXQP_TIME_BUDGET"
                    break
                inner = min(INNER_CHUNK, fits)
                outer = max(1, fits // inner)
            inner = max(1, min(inner, left))
            settings.max_iter_in = inner
            settings.max_iter = max(1, min(outer, left // inner))
            if first and warm:
                qp.solve(guess[0], None, guess[1])
            else:
                qp.solve()
            elapsed = self.clock() - now
            info = qp.results.info
            iterations += int(info.iter)
            spent += elapsed
            per_iteration = spent / max(iterations, 1)
            self._seconds_per_iteration[kind] = per_iteration
            x = qp.results.x
            finite = bool(np.all(np.isfinite(x)))
            status = info.status.name
            solved = info.status == done.PROXQP_SOLVED and finite
            if solved or not finite or info.status != done.PROXQP_MAX_ITER_REACHED:
                break
            if first:
                # proxsuite 0.8.0 crashed when this was set before a first solve.
                settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
                first = False
        return x.copy(), iterations, status, solved

    def _box_active_set(self, rows: SoftRows, index: np.ndarray, gradient: np.ndarray, bound: np.ndarray,
                        multipliers: np.ndarray, guess: np.ndarray, deadline: float,
                        rounds: int = 40, steps_per_row: int = 3,
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The reduced problem on rows ``index`` with every jerk bound as a box on the jerks, exactly, or None.

        A primal-dual active set on the boxes (``rounds`` updates at most, each
        reduced problem :data:`ACTIVE_SET_ROUNDS` plus ``steps_per_row`` steps
        per row at most): the jerks guessed at a bound (from ``guess``, whitened ``w``: the
        jerks past or on a bound) are fixed there; the others, ``U_F`` per
        axis, see the Hessian ``H_FF = L_F L_Fᵀ`` (a principal block of the
        jerks' Hessian: as well posed as the jerks are, unlike the dual of the
        jerk rows, whose block of ``H⁻¹`` reached condition numbers of 1e17),
        and in ``v = L_Fᵀ U_F`` the reduced problem is again a whitened soft QP
        over the other rows of ``index``, solved by :meth:`_active_set`. Then a
        free jerk past its bound joins the fixed ones, and a fixed one whose box
        multiplier ``∓(H U + q + Aᵀ λ)_k`` is negative is freed, until no set
        changes: then the point meets the KKT conditions of the reduced problem
        with all jerk boxes (as :meth:`_primal` with ProxQP).

        Returns (w, slacks (S,), multipliers of every row (m,)), or None when
        it does not settle (or an inner solve fails, or ``deadline`` passes).
        """
        box = rows.jerk_box
        n = len(box.basis)
        first, end = box.rows(rows)
        general = index[(index < first) | (index >= end)]
        M, H = box.unwhiten, box.hessian
        C = rows.take(general)
        A = (C[:, :n] @ M, C[:, n:] @ M)  # the rows in the jerks, per axis
        q = (M.T @ gradient[:n], M.T @ gradient[n:])
        limits = bound[first:end].reshape(4, n)
        upper, lower = (limits[0], limits[2]), (-limits[1], -limits[3])
        slack, b, W = rows.slack[general], bound[general], rows.slack_weight
        start = (box.basis @ guess[:n], box.basis @ guess[n:])
        tolerance = tuple(self.tolerance * np.maximum(np.abs(limit), 1.0) for limit in upper)
        at_upper = [start[a] >= upper[a] - tolerance[a] for a in range(2)]
        at_lower = [start[a] <= lower[a] + tolerance[a] for a in range(2)]
        lam = multipliers[general]
        seen = {b"".join(u.tobytes() + l.tobytes() for u, l in zip(at_upper, at_lower))}
        for _ in range(rounds):
            if self.clock() >= deadline:
                return None
            # The reduced problem in v = L_Fᵀ U_F per axis: rows A_F L_F⁻ᵀ, gradient L_F⁻¹ (q_F + H_FB U_B).
            U, free, back = [], [], []
            rows_v, gradient_v, shift = [], [], b.copy()
            for a in range(2):
                fixed_value = np.where(at_upper[a], upper[a], np.where(at_lower[a], lower[a], 0.0))
                F = np.flatnonzero(~(at_upper[a] | at_lower[a]))
                shift -= A[a] @ fixed_value
                if len(F):
                    inverse = box.free_block_inverse(F)  # L_F⁻¹
                    if inverse is None:
                        return None
                    rows_v.append(A[a][:, F] @ inverse.T)
                    gradient_v.append(inverse @ (q[a][F] + H[F] @ fixed_value))
                else:
                    inverse = np.zeros((0, 0))
                U.append(fixed_value)
                free.append(F)
                back.append(inverse)
            if gradient_v:
                reduced = np.hstack(rows_v)
                reduced_gradient = np.concatenate(gradient_v)
                if len(general):
                    lam = self._active_set(reduced, slack, W, reduced_gradient, shift, lam, deadline,
                                           ACTIVE_SET_ROUNDS + steps_per_row * len(general))
                    if lam is None:
                        return None
                    v = -(reduced_gradient + reduced.T @ lam)
                else:
                    v = -reduced_gradient
                offset = 0
                for a in range(2):
                    k = len(free[a])
                    U[a][free[a]] = back[a].T @ v[offset:offset + k]  # U_F = L_F⁻ᵀ v
                    offset += k
            elif len(general):
                return None  # every jerk fixed: nothing left to meet the other rows with
            # Box multipliers (stationarity: H U + q + Aᵀ λ + ν⁺ - ν⁻ = 0) and the sets' update: all at once
            # for the first rounds, then (it may cycle) one jerk at a time: the one furthest past its bound
            # joins, else the one with the most negative multiplier leaves.
            updates, worst = [], (0.0, None)
            for a in range(2):
                grad = H @ U[a] + q[a] + A[a].T @ lam
                free_now = ~(at_upper[a] | at_lower[a])
                over, under = (U[a] - upper[a]) - tolerance[a], (lower[a] - U[a]) - tolerance[a]
                new_upper = (free_now & (over > 0.0)) | (at_upper[a] & (grad <= 0.0))
                new_lower = (free_now & (under > 0.0)) | (at_lower[a] & (grad >= 0.0))
                updates.append((new_upper, new_lower))
                past = np.where(free_now, np.maximum(over, under), -np.inf)
                k = int(np.argmax(past))
                if past[k] > 0.0 and (worst[1] is None or worst[1][0] != "join" or past[k] > worst[0]):
                    worst = (float(past[k]), ("join", a, k, over[k] > 0.0))
                if worst[1] is None or worst[1][0] != "join":
                    wrong = np.where(at_upper[a], grad, np.where(at_lower[a], -grad, -np.inf))  # > 0: wrong sign
                    k = int(np.argmax(wrong))
                    if wrong[k] > 0.0 and wrong[k] > worst[0]:
                        worst = (float(wrong[k]), ("leave", a, k, None))
            if worst[1] is None:
                break
            key = b"".join(u.tobytes() + l.tobytes() for u, l in updates)
            if key not in seen:  # all at once, unless that leads back to a set already tried (a cycle)
                seen.add(key)
                for a in range(2):
                    at_upper[a], at_lower[a] = updates[a]
            else:
                kind, a, k, up = worst[1]
                at_upper[a], at_lower[a] = at_upper[a].copy(), at_lower[a].copy()
                if kind == "join":
                    (at_upper if up else at_lower)[a][k] = True
                else:
                    at_upper[a][k] = at_lower[a][k] = False
                seen.add(b"".join(u.tobytes() + l.tobytes() for u, l in zip(at_upper, at_lower)))
        else:
            return None
        w = np.concatenate([M @ U[0], M @ U[1]])
        soft = slack >= 0
        slacks = np.bincount(slack[soft], lam[soft] / W[slack[soft]], minlength=rows.n_slacks)
        out = np.zeros(rows.n_rows)
        out[general] = lam
        for a in range(2):  # rows +U_x, -U_x, +U_y, -U_y: ν⁺ = -grad at the upper bound, ν⁻ = grad at the lower
            grad = H @ U[a] + q[a] + A[a].T @ lam
            out[first + 2 * a * n:first + (2 * a + 1) * n] = np.where(at_upper[a], np.maximum(-grad, 0.0), 0.0)
            out[first + (2 * a + 1) * n:first + (2 * a + 2) * n] = np.where(at_lower[a], np.maximum(grad, 0.0), 0.0)
        return w, slacks, out

    def _primal(self, rows: SoftRows, index: np.ndarray, gradient: np.ndarray, bound: np.ndarray, budget: int,
                deadline: float, guess: tuple[np.ndarray, np.ndarray] | None = None,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, str, bool]:
        """The reduced problem on rows ``index`` solved as it is (primal) by ProxQP.

        For the working sets whose dual is ill-posed (many active jerk rows:
        ``C_R C_Rᵀ`` is then a block of ``H⁻¹``, condition numbers up to 1e17).
        With a :class:`JerkBox` the variables are the jerks ``U`` (Hessian
        ``Mᵀ M`` per axis) and every jerk bound is a ProxQP box constraint (the
        reduced set's jerk rows and all the others: a box costs nothing);
        without, the whitened ``w`` (Hessian the identity) with the rows as
        they are. Slacks are variables with Hessian ``W`` and a box ``s >= 0``.
        ``guess``: ``(w, slacks (S,))`` to warm-start
        ProxQP from (the previous round's or call's answer).

        Returns (w, slacks (S,), multipliers of every row (m,), iterations, status, solved).
        """
        W, slack_of = rows.slack_weight, rows.slack
        n2 = len(gradient)
        box = rows.jerk_box
        multipliers = np.zeros(rows.n_rows)
        if box is not None:
            n = n2 // 2
            first = rows.n_polygon_rows + box.first
            jerk_rows = first + np.arange(4 * n)
            general = index[(index < first) | (index >= first + 4 * n)]
            C = rows.take(general)
            M = box.unwhiten
            C = np.hstack([C[:, :n] @ M, C[:, n:] @ M])
            block = M.T @ M
            hessian_u = np.zeros((n2, n2))
            hessian_u[:n, :n] = hessian_u[n:, n:] = block
            gradient_u = np.concatenate([M.T @ gradient[:n], M.T @ gradient[n:]])
            limits = bound[jerk_rows].reshape(4, n)
            upper_u, lower_u = np.concatenate([limits[0], limits[2]]), -np.concatenate([limits[1], limits[3]])
        else:
            general = index
            C = rows.take(general)
            hessian_u, gradient_u = np.eye(n2), gradient
            upper_u, lower_u = np.full(n2, INFINITY), np.full(n2, -INFINITY)
        slack = slack_of[general]
        m = len(general)
        used = np.unique(slack[slack >= 0])
        column = np.full(len(W), -1)
        column[used] = n2 + np.arange(len(used))
        dim = n2 + len(used)
        hessian = np.zeros((dim, dim))
        hessian[:n2, :n2] = hessian_u
        hessian[column[used], column[used]] = W[used]
        matrix = np.zeros((m, dim))
        matrix[:, :n2] = C
        soft = np.flatnonzero(slack >= 0)
        matrix[soft, column[slack[soft]]] = -1.0
        linear = np.concatenate([gradient_u, np.zeros(len(used))])
        lower_x = np.concatenate([lower_u, np.zeros(len(used))])
        upper_x = np.concatenate([upper_u, np.full(len(used), INFINITY)])

        def attempt(rho: float | None, start, iterations_allowed: int):
            qp = proxsuite.proxqp.dense.QP(dim, 0, m, True)
            qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = self.eps_abs, 0.0, False
            # The soft rows are always feasible: ProxQP's infeasibility test (1e-4 by default) stopped
            # it with PRIMAL_INFEASIBLE on a feasible, badly scaled one (slack weights 1e8). Hard rows
            # that cannot be met are seen by the row check instead.
            qp.settings.eps_primal_inf = qp.settings.eps_dual_inf = PRIMAL_INFEASIBILITY_TOLERANCE
            options = {} if rho is None else {"rho": rho}
            qp.init(hessian, linear, None, None, matrix, np.full(m, -INFINITY), bound[general], lower_x, upper_x,
                    **options)
            return qp, self._run(qp, start, iterations_allowed, deadline, "primal")

        start = None
        if guess is not None:
            w0, slacks0 = guess
            x0 = np.concatenate([np.concatenate([box.basis @ w0[:n], box.basis @ w0[n:]]) if box is not None else w0,
                                 slacks0[used]])
            # x only: proxsuite 0.8.0 with box constraints went wrong when given the rows'
            # multipliers (it takes no box multipliers; status PRIMAL_INFEASIBLE on a 3-variable QP).
            start = (x0, None)
        # First warm, with ProxQP's default proximal step; a working set it stalls on (seen: 58 variables,
        # 8 rows, 20,000 iterations unsolved, about once in 6 walks of `jerk_limit: 5`) gets a cold start
        # with the dual's small rho, with what is left of the iterations.
        qp, (x, iterations, status, solved) = attempt(None, start, min(budget, PRIMAL_ATTEMPT_ITERATIONS))
        if not solved and status == "PROXQP_MAX_ITER_REACHED" and budget > iterations:
            qp, (x, more, status, solved) = attempt(PROXIMAL_RHO, None, budget - iterations)
            iterations += more
        slacks = np.zeros(len(W))
        slacks[used] = np.maximum(x[n2:], 0.0)
        z = qp.results.z
        multipliers[general] = np.maximum(z[:m], 0.0)
        if box is not None:
            z_box = z[m:m + n2].reshape(2, n)  # > 0: the upper bound is active, < 0: the lower one
            jerk = np.stack([np.maximum(z_box, 0.0), np.maximum(-z_box, 0.0)], axis=1)  # (axis, sign, n)
            multipliers[jerk_rows] = jerk.reshape(-1)
            u = x[:n2]
            w = np.concatenate([M @ u[:n], M @ u[n:]])
        else:
            w = x[:n2]
        return w, slacks, multipliers, iterations, status, solved

    def _polish(self, C: np.ndarray, slack: np.ndarray, W: np.ndarray, gradient: np.ndarray, bound: np.ndarray,
                lam: np.ndarray, deadline: float, rounds: int = 12) -> np.ndarray:
        """The reduced problem's exact multipliers from ProxQP's, by a few active-set steps.

        ProxQP's dual tolerance bounds the dual residual, not the rows: on
        nearly dependent rows (neighbouring points, tiny jerk weight) an
        answer within ``eps_abs`` left a row 2.5 mm outside, and the hard rows'
        regularization leaves them violated by ``ε λ``. From ProxQP's answer,
        :meth:`_active_set` finds the exact multipliers; ``lam`` itself is
        returned unless the result is exact (λ >= 0, every row met to its
        tolerance). No step starts past ``deadline``.
        """
        exact = self._active_set(C, slack, W, gradient, bound, lam, deadline, rounds)
        return lam if exact is None else exact

    def _active_set(self, C: np.ndarray, slack: np.ndarray, W: np.ndarray, gradient: np.ndarray, bound: np.ndarray,
                    lam: np.ndarray, deadline: float, rounds: int = 12) -> np.ndarray | None:
        """The reduced dual's exact multipliers by active-set steps from ``lam``, or None if not found.

        The rows guessed active ``A = {i: μ_i + e_i > 0}`` (Jacobi-scaled
        multiplier ``μ`` and row excess ``e``: from a warm start, the rows that
        were active and those now violated) get the exact multipliers of
        ``H_AA λ_A = -(C_A g + b_A)``, the others zero; repeated with one row
        leaving (the most negative multiplier) or joining (the most violated)
        at a time, at most ``rounds`` times. Each step is one LU solve
        (:func:`numpy.linalg.solve`, 10-20 µs on 10-40 rows); where that is
        singular or inaccurate (dependent active rows, such as a jerk bound and
        the ZMP one tick ahead that only that jerk moves: singular but
        consistent), least squares (5-15 times as costly). The answer is exact
        when λ >= 0 and every row is met to its tolerance: the reduced problem's
        KKT conditions. No step starts past ``deadline``.
        """
        inverse_weight = np.where(slack < 0, 0.0, 1.0 / W[np.maximum(slack, 0)])
        hessian = C @ C.T + (slack[:, None] == slack[None, :]) * inverse_weight[:, None]
        scale = 1.0 / np.sqrt(np.maximum(np.diag(hessian), 1e-300))
        scaled = hessian * scale[:, None] * scale[None, :]
        linear = scale * (C @ gradient + bound)
        tolerance = scale * self._row_tolerance(C, slack)
        mu = lam / scale
        support = mu - (scaled @ mu + linear) > 0.0
        for _ in range(rounds):
            if self.clock() >= deadline:
                break
            index = np.flatnonzero(support)
            candidate = np.zeros_like(mu)
            if len(index):
                candidate[index] = _solve_consistent(scaled[index[:, None], index], -linear[index])
            excess = -(scaled @ candidate + linear)
            low = candidate.min(initial=0.0)
            if low >= -1e-12 * max(float(candidate.max(initial=0.0)), 1.0) and np.all(excess <= tolerance):
                return scale * np.maximum(candidate, 0.0)
            # One row at a time (a whole-set update cycled on ill-conditioned duals):
            # the most negative multiplier's row leaves, else the most violated row joins.
            if low < 0.0:
                support[int(np.argmin(candidate))] = False
            else:
                support[int(np.argmax(excess - tolerance))] = True
        return None

    @staticmethod
    def _excess(rows: SoftRows, w: np.ndarray, slacks: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Each row's violation at ``(w, slacks)``, in the rows' units (≤ 0: met)."""
        excess = rows.product(w) - bound
        if rows.has_hard:
            excess[rows.soft] -= slacks[rows.soft_slack]
        else:
            excess -= slacks[rows.slack]
        return excess

    @staticmethod
    def _hard_rows_unmet(excess: np.ndarray, bound: np.ndarray, hard: np.ndarray) -> bool:
        """Whether a hard row is violated by more than :data:`INFEASIBILITY_RATIO` of its bound (or of 1)."""
        if not hard.any():
            return False
        return bool(np.any(excess[hard] > INFEASIBILITY_RATIO * np.maximum(np.abs(bound[hard]), 1.0)))

    def _row_tolerance(self, C: np.ndarray, slack: np.ndarray) -> np.ndarray:
        """Violation accepted per row: :attr:`tolerance` in m for the polygon rows, relative to the row's
        norm in the whitened variables for the hard (bound) rows (their units and scales differ)."""
        hard = slack < 0
        if not hard.any():
            return np.full(len(slack), self.tolerance)
        return np.where(hard, self.tolerance * np.maximum(np.sqrt(np.einsum("ij,ij->i", C, C)), 1.0), self.tolerance)

    def _dual(self, C: np.ndarray, slack: np.ndarray, W: np.ndarray, gradient: np.ndarray, bound: np.ndarray,
              guess: np.ndarray, budget: int, deadline: float) -> tuple[np.ndarray, int, str, bool]:
        """Solve the reduced dual with ProxQP from ``guess``; returns (λ, iterations, status, solved).

        The dual is Jacobi-scaled (unit diagonal: ``λ = D μ``) and its hard rows
        regularized (:data:`HARD_ROW_REGULARIZATION`). ProxQP has no time limit
        and its ``max_iter`` bounds outer iterations only, so it runs in calls
        of a few iterations, each resuming from the previous result: the first
        call is one outer iteration; each next one is sized by the measured time
        per iteration to take at most :data:`CHUNK_SHARE` of the budget and to
        end by ``deadline`` (perf_counter time); none starts past it, nor past
        ``budget`` iterations.
        """
        m = len(bound)
        hard = slack < 0
        inverse_weight = np.where(hard, 0.0, 1.0 / W[np.maximum(slack, 0)])
        same = slack[:, None] == slack[None, :]
        hessian = C @ C.T + same * inverse_weight[:, None]
        diagonal = np.diag(hessian).copy()
        scale = 1.0 / np.sqrt(np.where(diagonal > 0.0, diagonal, 1.0))
        hessian *= scale[:, None] * scale[None, :]
        hessian[np.flatnonzero(hard), np.flatnonzero(hard)] += HARD_ROW_REGULARIZATION
        linear = scale * (C @ gradient + bound)
        qp = proxsuite.proxqp.dense.QP(m, 0, 0, True)
        settings = qp.settings
        settings.eps_abs, settings.eps_rel = self.eps_abs, 0.0
        # No duality-gap test: on duals made degenerate by hard rows it kept ProxQP
        # iterating (500-5000 iterations where the residuals met eps_abs after 5-34);
        # exactness comes from the polish (:meth:`_polish`) and the row check after it.
        settings.check_duality_gap = False
        settings.verbose = False
        # A small proximal step (rho) suits these dense, ill-conditioned duals
        # (eigenvalues 1e-6 to 20): 7 iterations instead of 150 on a measured one.
        qp.init(hessian, linear, None, None, None, None, None, np.zeros(m), np.full(m, INFINITY),
                compute_preconditioner=False, rho=PROXIMAL_RHO)
        x, iterations, status, solved = self._run(qp, (guess / scale, None) if np.any(guess > 0.0) else None,
                                                  budget, deadline, "dual")
        return scale * x, iterations, status, solved


def _solve_consistent(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """A solution of ``matrix @ x = rhs`` (a symmetric positive semi-definite system that is consistent): by LU,
    or by least squares where LU fails or leaves a residual above 1e-10 of the right-hand side (a singular or
    nearly singular matrix)."""
    try:
        x = np.linalg.solve(matrix, rhs)
        if np.all(np.isfinite(x)):
            residual = matrix @ x - rhs
            if float(residual @ residual) <= 1e-20 * max(float(rhs @ rhs), 1e-300):
                return x
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(matrix, rhs, rcond=1e-13)[0]


#: What daqp takes as an infinite bound.
DAQP_INFINITY: float = 1e30
#: The status of a :class:`HotDaqp` answer certified optimal.
HOT_SOLVED: str = "DAQP_SOLVED"
#: :class:`HotDaqp` keeps daqp's row count a multiple of this (zero padding rows at +∞), so that the few
#: constraint points that come and go (phase changes inside an interval) do not set daqp up again.
ROW_BLOCK: int = 32
#: Duality gap, relative to ``max(1, ½‖g‖²)`` (the unconstrained optimum's cost), under which a
#: :class:`HotDaqp` answer is certified optimal; daqp's own exit flag is not trusted.
CERTIFIED_GAP: float = 1e-10


def daqp_available() -> bool:
    """Whether the daqp solver can be used."""
    try:
        import daqp  # noqa: F401
    except ImportError:
        return False
    return True


#: QP shapes (dimensions, slack weights) :class:`HotDaqp` keeps a daqp model for (the most recently used).
HOT_MODELS: int = 6
#: :class:`HotDaqp` pads its variables (zero columns) to a multiple of this many: the stepping QP with 1 to 4
#: adjustable footsteps (2 variables each) has one shape.
VARIABLE_BLOCK: int = 8


def _daqp_dimensions(m: int, n2: int) -> tuple[int, int]:
    """The row and whitened-variable counts :class:`HotDaqp` gives daqp for ``m`` rows and ``n2`` variables: the rows
    padded to a multiple of :data:`ROW_BLOCK` (zero rows at +∞) and the variables to one of :data:`VARIABLE_BLOCK`
    (zero columns, zero gradient: they stay 0), so that the constraint points coming and going at phase changes
    and the stepping QP's footstep count (2 variables each) do not make another shape."""
    return -(-m // ROW_BLOCK) * ROW_BLOCK, -(-n2 // VARIABLE_BLOCK) * VARIABLE_BLOCK


@dataclass
class _HotSlot:
    """What :class:`HotDaqp` keeps for one shape of the QP: the ``daqp.Model`` (None: not set up), the
    (iteration limit, time limit) it was last given and :meth:`HotDaqp._matrix`'s cache ([structure, matrix,
    normals, point basis, extra rows])."""

    model: object = None
    settings: tuple[int, float] | None = None
    rows_cache: list | None = None


class HotDaqp:
    """daqp's dual active set (C) on the whole soft QP of a :class:`SoftRows`, hot-started, and certified.

    The first try of the MPCs' QP solves where daqp is installed (the ProxQP working sets,
    :class:`WorkingSetProxQp`, solve what it does not certify). Variables ``[s (S), w (2n)]``
    (slacks first: daqp's simple bounds ``s >= 0``), Hessian ``diag(W, I)``; every row of
    ``rows`` (padding rows at +∞). One ``daqp.Model`` is kept per shape of the QP (dimensions and
    slack weights; the :data:`HOT_MODELS` shapes used last), updated each call (``f``, ``A``,
    bounds), so that each solve starts from the last working set of its shape: a few iterations a
    tick (13 at most on the pushed walk of ``bench tick``, 30 with ``jerk_limit: 10``). A QP whose
    shape comes back (the stepping QP's footstep count, the fixed MPC's constraint points, which
    change with the phases in the horizon) is not set up anew (about 150 µs, and a cold solve).

    daqp's exit flag is not trusted: the answer is *certified* by the duality gap between the
    primal point (its slacks raised to what the rows need, the hard rows checked) and the
    Lagrange dual of daqp's multipliers (clipped to ``λ >= 0``), below :data:`CERTIFIED_GAP`.
    A solve runs only if ``deadline`` (on ``clock``) is ahead, with daqp's time limit the time
    left; an answer that comes back past it is not solved (``DAQP_TIME_BUDGET``).

    Args:
        feasibility_tolerance: daqp's primal tolerance, in the rows' units (m for the ZMP rows).
    """

    name = "daqp_hot"

    def __init__(self, feasibility_tolerance: float = 1e-9) -> None:
        import daqp

        self._daqp = daqp
        self.tolerance = feasibility_tolerance
        #: Per shape of the QP (:meth:`solve`'s key), the most recent last: its model, daqp settings and
        #: :meth:`_matrix` cache.
        self._slots: dict[tuple, _HotSlot] = {}
        self._slot = _HotSlot()

    def reset(self) -> None:
        """Forget the working sets (the next solve of every shape is cold)."""
        self._slots, self._slot = {}, _HotSlot()

    def __getstate__(self) -> dict:
        """A copy (``copy.deepcopy``, pickling) starts cold: daqp's workspace is not copied."""
        return {"tolerance": self.tolerance}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["tolerance"])

    def solve(self, rows: SoftRows, gradient: np.ndarray, bound: np.ndarray, deadline: float,
              clock: Callable[[], float], max_iterations: int) -> tuple[QpResult, np.ndarray]:
        """Minimize ``½‖w‖² + gᵀw + ½ Σ W s²`` s.t. ``C w - s <= bound`` (see the class doc).

        Returns the result (``x = [w, s]``, ``solved``: certified within the deadline) and the rows'
        multipliers (m,) (zeros where nothing was solved).
        """
        m, S, n2 = rows.n_rows, rows.n_slacks, len(gradient)
        multipliers = np.zeros(m)
        now = clock()
        if now >= deadline:
            return QpResult(np.concatenate([-gradient, np.zeros(S)]), False, "DAQP_TIME_BUDGET", 0), multipliers
        key, slot, rows_kept, n2_kept = self._take_slot(rows, n2)
        A, changed = self._matrix(rows, S, n2)
        finite = bound < INFINITY / 2
        upper = np.full(S + rows_kept, DAQP_INFINITY)
        upper[S:S + m] = np.where(finite, bound, DAQP_INFINITY)
        lower = np.full(S + rows_kept, -DAQP_INFINITY)
        lower[:S] = 0.0
        f = np.zeros(S + n2_kept)
        f[S:S + n2] = gradient
        if slot.model is None:
            flag = self._setup(key, slot, rows.slack_weight, n2_kept, f, A, upper, lower)
            if flag < 0:
                return QpResult(np.concatenate([-gradient, np.zeros(S)]), False, f"DAQP_SETUP_{flag}", 0), multipliers
        elif changed:
            slot.model.update(f=f, A=A, bupper=upper, blower=lower)
        else:  # the same rows as this shape's last call: daqp keeps their factorization
            slot.model.update(f=f, bupper=upper, blower=lower)
        # daqp's time limit (s, its own wall clock; 0 means none): what is left of the deadline.
        limits = (int(max_iterations), max(float(deadline - now), 1e-7))
        if slot.settings is None or slot.settings[0] != limits[0] or abs(slot.settings[1] - limits[1]) > 1e-4:
            settings = slot.model.settings
            settings.update(iter_limit=limits[0], time_limit=limits[1], primal_tol=self.tolerance)
            slot.model.settings = settings
            slot.settings = limits
        x, _, flag, info = slot.model.solve()
        iterations = int(info.get("iterations", 0))
        x = np.asarray(x, dtype=float)
        late = clock() >= deadline
        if not np.all(np.isfinite(x)):
            self._slots.pop(key, None)  # this shape's model starts cold
            self._slot = _HotSlot()
            return QpResult(np.concatenate([-gradient, np.zeros(S)]), False, f"DAQP_EXITFLAG_{flag}",
                            iterations), multipliers
        w = x[S:S + n2].copy()
        lam = np.where(finite, np.maximum(np.asarray(info["lam"], dtype=float)[S:S + m], 0.0), 0.0)
        slacks, certified = self._certify(rows, A[:m, S:S + n2], gradient, bound, finite, w, lam)
        if late:
            status = "DAQP_TIME_BUDGET"
        elif certified:
            status = HOT_SOLVED
        else:
            status = f"DAQP_EXITFLAG_{flag}" if flag < 1 else "DAQP_UNCERTIFIED"
        solved = certified and not late
        if solved:
            multipliers = lam
        return QpResult(np.concatenate([w, slacks]), solved, status, iterations), multipliers

    def prepare(self, rows: SoftRows, n2: int) -> bool:
        """Set daqp up ahead of time for the shape of ``rows`` with ``n2`` whitened variables (its model and
        constraint matrix, as :meth:`solve` keeps them; no working set yet: the first solve of that shape is cold,
        as without), so that the first QP tick of that shape does not pay it (about 135 µs for the fixed MPC's
        rows). The rows' normals may be placeholders (zeros): :meth:`solve` writes each tick's. Returns whether
        the model is set up."""
        S = rows.n_slacks
        key, slot, rows_kept, n2_kept = self._take_slot(rows, n2)
        if slot.model is not None:
            return True
        A, _ = self._matrix(rows, S, n2)
        lower = np.full(S + rows_kept, -DAQP_INFINITY)
        lower[:S] = 0.0
        return self._setup(key, slot, rows.slack_weight, n2_kept, np.zeros(S + n2_kept), A,
                           np.full(S + rows_kept, DAQP_INFINITY), lower) >= 0

    def _take_slot(self, rows: SoftRows, n2: int) -> tuple[tuple, _HotSlot, int, int]:
        """The slot of the shape of ``rows`` with ``n2`` variables (a new one if none: the least recently used
        dropped past :data:`HOT_MODELS`), made the current and most recent one; with its key and its padded row
        and variable counts."""
        rows_kept, n2_kept = _daqp_dimensions(rows.n_rows, n2)
        key = (rows_kept, rows.n_slacks, n2_kept, rows.slack_weight.tobytes())
        slot = self._slots.pop(key, None)
        if slot is None:
            slot = _HotSlot()
            if len(self._slots) >= HOT_MODELS:
                self._slots.pop(next(iter(self._slots)))
        self._slots[key] = self._slot = slot  # the most recent last
        return key, slot, rows_kept, n2_kept

    def _setup(self, key: tuple, slot: _HotSlot, W: np.ndarray, n2_kept: int, f: np.ndarray, A: np.ndarray,
               upper: np.ndarray, lower: np.ndarray) -> int:
        """A new ``daqp.Model`` in ``slot`` (Hessian ``diag(W, I)``); daqp's setup flag (< 0: failed, the slot
        dropped)."""
        model = self._daqp.Model()
        flag, _ = model.setup(np.diag(np.concatenate([W, np.ones(n2_kept)])), f, A, upper, lower)
        if flag < 0:
            self._slots.pop(key)
            self._slot = _HotSlot()
        else:
            slot.model, slot.settings = model, None
        return flag

    def _matrix(self, rows: SoftRows, S: int, n2: int) -> tuple[np.ndarray, bool]:
        """daqp's constraint matrix (m and 2n padded with zeros, :func:`_daqp_dimensions`: S + padded 2n columns)
        of ``rows`` (kept between calls, in the current shape's slot: the slack columns are written once
        while the rows' layout stays, the extra rows when ``rows.extra`` is another array, the polygon rows when their
        normals or point basis change), and whether it changed since that shape's last call."""
        m, n = rows.n_rows, n2 // 2
        normals, basis = rows.normals, rows.point_basis
        cache = self._slot.rows_cache
        structure = (m, S, n2, rows.slack.tobytes())
        if cache is None or cache[0] != structure:
            rows_kept, n2_kept = _daqp_dimensions(m, n2)
            A = np.zeros((rows_kept, S + n2_kept))
            A[rows.soft, rows.soft_slack] = -1.0
            cache = self._slot.rows_cache = [structure, A, None, None, None]
        A, P = cache[1], rows.n_polygon_rows
        changed = False
        if rows.extra is not cache[4]:  # (the array itself is kept: no other array can take its id)
            if rows.extra is not None:
                A[P:m, S:S + n2] = rows.extra
            cache[4], changed = rows.extra, True
        if cache[3] is basis and np.array_equal(cache[2], normals):
            return A, changed
        polygon = A[:P].reshape(len(normals), rows.edges, A.shape[1])
        np.multiply(normals[:, :, 0, None], basis[:, None, :], out=polygon[:, :, S:S + n])
        np.multiply(normals[:, :, 1, None], basis[:, None, :], out=polygon[:, :, S + n:S + n2])
        cache[2], cache[3] = normals.copy(), basis
        return A, True

    @staticmethod
    def _certify(rows: SoftRows, C: np.ndarray, gradient: np.ndarray, bound: np.ndarray, finite: np.ndarray,
                 w: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, bool]:
        """The least slacks (S,) the rows need at ``w``, and whether ``(w, those slacks)`` is optimal within
        :data:`CERTIFIED_GAP`: the hard rows met (to :data:`INFEASIBILITY_RATIO` of their bound) and the
        primal cost within the gap of the Lagrange dual at ``lam`` (λ >= 0: a lower bound on the optimum)."""
        W = rows.slack_weight
        excess = C @ w - bound  # rows at +∞ (padding): -∞ in effect
        P = rows.n_polygon_rows
        if P and rows.n_slacks * rows.edges == P and len(rows.soft) == P:  # one point per slack, in order
            slacks = np.maximum(excess[:P].reshape(-1, rows.edges).max(axis=1), 0.0)
        else:
            slacks = np.zeros(rows.n_slacks)
            np.maximum.at(slacks, rows.soft_slack, excess[rows.soft])
        if rows.has_hard:
            hard = rows.slack < 0
            if np.any(excess[hard] > INFEASIBILITY_RATIO * np.maximum(np.abs(bound[hard]), 1.0)):
                return slacks, False
        primal = 0.5 * float(w @ w) + float(gradient @ w) + 0.5 * float(W @ (slacks * slacks))
        residual = gradient + lam @ C
        pushed = np.bincount(rows.soft_slack, lam[rows.soft], minlength=rows.n_slacks)  # Eᵀλ per slack
        dual = (-0.5 * float(residual @ residual) - 0.5 * float(pushed @ (pushed / W))
                - float(lam @ np.where(finite, bound, 0.0)))
        scale = max(1.0, 0.5 * float(gradient @ gradient))
        return slacks, bool(primal - dual <= CERTIFIED_GAP * scale)


class DaqpSolver:
    """daqp's exact dual active-set method (optional dependency ``daqp``) on the whole primal QP, cold each tick.

    Rows with infinite bounds (polygon padding) are dropped before the call.

    Args:
        hessian: (n, n) constant Hessian of ``x = [w, s]``.
        box: ``(lb, ub)`` constant bounds on x.
        eps_abs: Primal feasibility tolerance.
        max_iterations: Iteration budget of one solve.
        time_budget: Wall-time budget of one solve, in s.
    """

    name = "daqp"

    def __init__(self, hessian: np.ndarray, box: tuple[np.ndarray, np.ndarray], eps_abs: float,
                 max_iterations: int, time_budget: float) -> None:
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


