"""Peers of the MPC on the same problem: qpmpc (proxqp, daqp), a daqp ``Model`` loop, cvxpy.

Every peer solves, at a tick of the benchmark walk (:mod:`.walks`: the same
time and the same state as this package's MPC had), the problem
:class:`~lipm_mpc_ros.mpc.WalkingMpc` solves: the same horizon grid, cost
(ZMP, CoM velocity and position tracking at the samples, jerk weighed by each
interval's share of T, terminal DCM) and soft ZMP constraints (every edge of
the support polygon at every interval end, one slack per point weighted
``weight_zmp_slack``; the MPC's optional jerk/velocity/acceleration bounds are
off in the benchmark and not supported here). Each is built once where the
library allows and updated per tick; the per-tick time of a peer is the wall
time of :meth:`Peer.solve`: from the tick's time and state to the plan's jerks,
including the per-tick data it needs (references, polygon half-planes, its
own vectors), so it is comparable with the MPC's ``controller.step``.

* ``daqp_model``: a hand-written loop on the MPC's own condensed, whitened QP
  (:meth:`~lipm_mpc_ros.mpc.WalkingMpc.condensed_qp`: identity Hessian on the
  jerks' whitened coordinates, slacks weighted): one ``daqp.Model`` set up at
  the first tick, then ``update(f, bupper)`` (and ``A`` when the polygons'
  edge directions change) and ``solve()``, which starts from the previous
  active set (warm). Exact dual active set; it solves the QP at every tick.
* ``qpmpc_proxqp``, ``qpmpc_daqp``: qpmpc as its examples use it: an
  ``MPCProblem`` whose state, targets and constraint lists are updated each
  tick, then ``solve_mpc(problem, solver)`` (a new ``MPCQP`` and a
  ``qpsolvers`` call each tick). qpmpc's cost is ``w ||x_k - x*_k||²`` on the
  whole state plus ``w_u ||u_k||²``, so the problem is written in lifted
  coordinates: state ``[ε X_x, ε X_y, o]`` with ``o`` the weighted outputs
  (ZMP, CoM velocity, CoM position if weighted, and the DCM at the end) of the
  state that the step produced, zero where the MPC has no tracking term (the
  split first sample); ε = :data:`QPMPC_EPSILON` leaves a cost of ε² on the raw
  state, the only difference from the MPC's problem. Inputs ``[σ_k j_x, σ_k j_y,
  τ s_k]`` with ``σ_k² = d_k/T`` and ``τ² = W_s/R`` give the interval-weighted
  jerk cost and the slack cost through qpmpc's single input weight; the ZMP
  constraint at the end of step ``k`` is ``C_k x_k + D_k u_k <= e_k``.
* ``cvxpy``: a straightforward cvxpy model as cvxpy's MPC example writes one:
  states, jerks and slacks as variables, the exact dynamics of each interval
  as equalities, DPP parameters for everything that changes per tick (initial
  state, references, polygon normals and offsets), compiled once and solved
  with Clarabel (:data:`CVXPY_SOLVER`) each tick.

Each peer's plan is checked against the MPC's on the timed ticks (but those
where the MPC applied a fallback, its time budget spent under the machine's
load, or relieved its margin: another problem; counted in
``ticks_skipped_fallback``): the worst
difference of the first jerk (m/s³) and the worst relative excess of its true
cost (:class:`CostEvaluator`: the full cost with the least slack the plan
needs) over the MPC's (relative to the MPC's cost plus a floor, see
:data:`COST_TOLERANCE`); ``agrees`` says whether both are within
:data:`JERK_TOLERANCE` / :data:`COST_TOLERANCE`.

Peers that are slow (``qpmpc_*``, ``cvxpy``: cold solvers, no state kept
between ticks) may be timed on an evenly spaced subsample of the walk's
ticks (the same states); ``ticks`` in each entry says how many were timed.
A peer whose package is not installed is reported as ``null``.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Sequence

import numpy as np

from ..controller import WalkingController
from ..horizon import sample_references
from ..mpc import WalkingMpc
from .walks import WalkTimes, time_stats

#: Scale of the raw state in qpmpc's lifted state (its cost weight is ε²).
QPMPC_EPSILON: float = 1e-6
#: Solver of the cvxpy model.
CVXPY_SOLVER: str = "CLARABEL"
#: A peer agrees with the MPC when its first jerk is within this (m/s³) ...
JERK_TOLERANCE: float = 1e-2
#: ... and its true cost exceeds the MPC's by less than this fraction of the MPC's cost plus
#: :attr:`CostEvaluator.floor` (the cost of a negligible :data:`NEGLIGIBLE_ZMP_ERROR` at every
#: sample: near standing still the optimal cost is ~1e-15 and a bare ratio means nothing).
COST_TOLERANCE: float = 1e-6
NEGLIGIBLE_ZMP_ERROR: float = 1e-4
#: Fewest ticks a cold peer is timed on, whatever its time budget.
MIN_COLD_TICKS: int = 3
#: What daqp takes as an infinite bound.
DAQP_INFINITY: float = 1e30
#: Bound written for padding rows (no edge) in the cvxpy model, in m.
CVXPY_PADDING_BOUND: float = 10.0

PEERS: tuple[str, ...] = ("qpmpc_proxqp", "qpmpc_daqp", "daqp_model", "cvxpy")
#: Reported beside them: qpmpc with ProxQP at the MPC's own accuracy (``eps_abs = solver_eps_abs``,
#: ``eps_rel = 0``) instead of qpsolvers' defaults, which stop short of the optimum on this problem.
EXTRA_PEERS: tuple[str, ...] = ("qpmpc_proxqp_tight",)
#: Python modules each peer needs.
REQUIREMENTS: dict[str, tuple[str, ...]] = {
    "qpmpc_proxqp": ("qpmpc", "qpsolvers", "proxsuite"),
    "qpmpc_daqp": ("qpmpc", "qpsolvers", "daqp"),
    "qpmpc_proxqp_tight": ("qpmpc", "qpsolvers", "proxsuite"),
    "daqp_model": ("daqp",),
    "cvxpy": ("cvxpy", "clarabel"),
}


def available(peer: str) -> bool:
    """Whether the packages ``peer`` needs are importable (and daqp has ``Model``)."""
    if not all(importlib.util.find_spec(module) is not None for module in REQUIREMENTS[peer]):
        return False
    if peer == "daqp_model":
        import daqp

        return hasattr(daqp, "Model")
    if peer == "cvxpy":
        import cvxpy

        return CVXPY_SOLVER in cvxpy.installed_solvers()
    return True


class TickData:
    """The per-tick vectors of the MPC's problem, computed from public pieces of :class:`WalkingMpc`.

    Attributes (after :meth:`compute`): ``refs``, ``normals`` (P, E, 2),
    ``offsets`` (P, E) (the polygon right-hand sides less the margin, ``inf``
    on padding rows), ``bounds`` (P, E) (the same less the state's free
    response: the bound on the jerks' part), ``gradient`` (n, 2).
    """

    def __init__(self, mpc: WalkingMpc, timeline) -> None:
        s = mpc.settings
        if s.jerk_limit > 0 or s.com_velocity_limit > 0 or s.com_acceleration_limit > 0:
            raise ValueError("the peers support the ZMP constraints only (bounds off)")
        self.mpc, self.timeline = mpc, timeline
        self.sample_offsets = mpc.horizon.offsets[mpc.horizon.samples]
        self.point_offsets = mpc.point_offsets

    def compute(self, t: float, state: np.ndarray) -> TickData:
        mpc = self.mpc
        self.refs = sample_references(self.timeline, t + self.sample_offsets)
        normals, offsets = self.timeline.halfplanes(t + self.point_offsets)
        self.normals = normals
        self.offsets = offsets - mpc.settings.zmp_margin
        self.bounds = self.offsets - np.einsum("pjd,pd->pj", normals, mpc.point_state @ state)
        self.gradient = mpc.cost.gradient(state, self.refs)
        return self


class CostEvaluator:
    """The true cost of a plan of jerks (n, 2) at a tick, constants included (≥ 0).

    ``½ [Σ_k Q_z |z_k - z*_k|² + Q_v |c'_k - c'*_k|² + Q_c |c_k - c*_k|² + Σ_j R_j |u_j|²
    + P |ξ_N - ξ*_N|² + W_s Σ_p s_p²]`` with ``s_p`` the least slack the plan needs
    at point ``p`` (the MPC's half-form cost plus the constant it leaves out).
    """

    def __init__(self, mpc: WalkingMpc) -> None:
        s, h, model = mpc.settings, mpc.horizon, mpc.model
        self.mpc = mpc
        k = h.samples
        self.zmp = tuple(m[k] for m in h.output(model.zmp_row))
        self.vel = tuple(m[k] for m in h.output(np.array([0.0, 1.0, 0.0])))
        self.pos = tuple(m[k] for m in h.output(np.array([1.0, 0.0, 0.0])))
        dx, du = h.output(model.dcm_row)
        self.dcm = (dx[-1], du[-1])
        self.jerk_weights = s.weight_jerk * h.durations / s.sampling_period
        self.floor = 0.5 * max(s.weight_zmp, 1e-12) * len(k) * 2 * NEGLIGIBLE_ZMP_ERROR**2

    def __call__(self, data: TickData, state: np.ndarray, jerks: np.ndarray) -> float:
        s, refs = self.mpc.settings, data.refs
        cost = 0.0
        for (mx, mu), weight, ref in ((self.zmp, s.weight_zmp, refs.zmp), (self.vel, s.weight_com_velocity,
                                      refs.com_velocity), (self.pos, s.weight_com_position, refs.com)):
            if weight > 0:
                cost += weight * float(np.sum((mx @ state + mu @ jerks - ref) ** 2))
        dx, du = self.dcm
        cost += s.weight_terminal_dcm * float(np.sum((dx @ state + du @ jerks - refs.dcm_final) ** 2))
        cost += float(np.sum(self.jerk_weights[:, None] * jerks**2))
        zmp = self.mpc.point_input @ jerks
        excess = np.einsum("pjd,pd->pj", data.normals, zmp) - data.bounds
        need = np.maximum(excess.max(axis=1), 0.0)
        cost += s.weight_zmp_slack * float(np.sum(need**2))
        return 0.5 * cost


class Peer:
    """One peer on one scenario: :meth:`solve` returns the plan's jerks (n, 2) for a tick."""

    name = "peer"
    warm = False  # keeps state between ticks: timed on consecutive ticks only

    def __init__(self, mpc: WalkingMpc, timeline) -> None:
        self.mpc, self.data = mpc, TickData(mpc, timeline)

    def solve(self, t: float, state: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def extra(self) -> dict:
        return {}


class DaqpModelPeer(Peer):
    """daqp ``Model`` on the MPC's whitened condensed QP, warm from the previous active set.

    Variables ``[s (P), w_x (n), w_y (n)]`` (slacks first: daqp's simple bounds
    cover the leading variables, here ``s >= 0``); Hessian ``diag(W_s, I)``
    (the MPC's, :data:`~lipm_mpc_ros.mpc.SLACK_SCALE` = 1); one row per polygon
    edge and point, ``n·(Z w) - s_p <= bound`` (padding rows at +∞).
    """

    name = "daqp_model"
    warm = True

    def __init__(self, mpc: WalkingMpc, timeline) -> None:
        import daqp

        super().__init__(mpc, timeline)
        n, P = mpc.n_samples, mpc.n_points
        self.n, self.P = n, P
        self.hessian = np.diag(np.concatenate([np.full(P, mpc.settings.weight_zmp_slack * mpc.slack_scale**2),
                                               np.ones(2 * n)]))
        self.point_basis = mpc.point_input @ mpc.basis  # (P, n)
        self.model = daqp.Model()
        self._normals: np.ndarray | None = None
        self.setup_time = 0.0
        self.iterations: list[int] = []
        self.failures = 0

    def _matrix(self, normals: np.ndarray) -> np.ndarray:
        P, n, E = self.P, self.n, normals.shape[1]
        rows = np.zeros((P, E, P + 2 * n))
        rows[np.arange(P), :, np.arange(P)] = -self.mpc.slack_scale
        rows[:, :, P:P + n] = normals[:, :, 0, None] * self.point_basis[:, None, :]
        rows[:, :, P + n:] = normals[:, :, 1, None] * self.point_basis[:, None, :]
        return rows.reshape(P * E, P + 2 * n)

    def solve(self, t: float, state: np.ndarray) -> np.ndarray:
        d = self.data.compute(t, state)
        basis, P, n = self.mpc.basis, self.P, self.n
        f = np.concatenate([np.zeros(P), basis.T @ d.gradient[:, 0], basis.T @ d.gradient[:, 1]])
        upper = np.concatenate([np.full(P, DAQP_INFINITY), np.minimum(d.bounds.reshape(-1), DAQP_INFINITY)])
        if self._normals is None:
            lower = np.concatenate([np.zeros(P), np.full(d.bounds.size, -DAQP_INFINITY)])
            start = time.perf_counter()
            flag, _ = self.model.setup(self.hessian, f, self._matrix(d.normals), upper, lower)
            self.setup_time = time.perf_counter() - start
            if flag < 0:
                raise RuntimeError(f"daqp setup failed ({flag})")
            self._normals = d.normals.copy()
        elif not np.array_equal(d.normals, self._normals):
            self.model.update(f=f, A=self._matrix(d.normals), bupper=upper)
            self._normals = d.normals.copy()
        else:
            self.model.update(f=f, bupper=upper)
        x, _, flag, info = self.model.solve()
        self.iterations.append(int(info.get("iterations", 0)))
        self.failures += flag < 1
        x = np.asarray(x)
        return np.column_stack([basis @ x[P:P + n], basis @ x[P + n:]])

    def extra(self) -> dict:
        its = np.asarray(self.iterations)
        return {"iterations_median": float(np.median(its)) if len(its) else None,
                "iterations_max": int(its.max()) if len(its) else None, "failures": int(self.failures)}


class QpmpcPeer(Peer):
    """qpmpc's ``MPCProblem`` + ``solve_mpc(problem, solver)`` per tick (see the module doc)."""

    def __init__(self, mpc: WalkingMpc, timeline, backend: str, tight: bool = False) -> None:
        from qpmpc import MPCProblem

        from ..model import transition

        super().__init__(mpc, timeline)
        self.backend, self.name = backend, f"qpmpc_{backend}" + ("_tight" if tight else "")
        self.options = {"eps_abs": mpc.settings.solver_eps_abs, "eps_rel": 0.0} if tight else {}
        s, h, model = mpc.settings, mpc.horizon, mpc.model
        eps = QPMPC_EPSILON
        steps = h.steps
        outputs = [(model.zmp_row, s.weight_zmp, "track"), (np.array([0.0, 1.0, 0.0]), s.weight_com_velocity, "track")]
        if s.weight_com_position > 0:
            outputs.append((np.array([1.0, 0.0, 0.0]), s.weight_com_position, "track"))
        outputs.append((model.dcm_row, s.weight_terminal_dcm, "final"))
        self.outputs = outputs
        D = 6 + 2 * len(outputs)
        self.state_dim = D
        is_sample = np.zeros(steps, dtype=bool)
        is_sample[h.samples] = True
        self.sigma = np.sqrt(h.durations / s.sampling_period)
        self.tau = np.sqrt(s.weight_zmp_slack / s.weight_jerk)
        A_list, B_list, self.zmp_A, self.zmp_B = [], [], [], []
        for k, duration in enumerate(h.durations):
            A, B = transition(duration)
            A_lift, B_lift = np.zeros((D, D)), np.zeros((D, 3))
            for axis in range(2):
                block = slice(3 * axis, 3 * axis + 3)
                A_lift[block, block] = A
                B_lift[block, axis] = eps * B / self.sigma[k]
                for i, (row, weight, kind) in enumerate(outputs):
                    active = is_sample[k] if kind == "track" else k == steps - 1
                    if active:
                        A_lift[6 + 2 * i + axis, block] = np.sqrt(weight) * (row @ A) / eps
                        B_lift[6 + 2 * i + axis, axis] = np.sqrt(weight) * (row @ B) / self.sigma[k]
            A_list.append(A_lift)
            B_list.append(B_lift)
            self.zmp_A.append(model.zmp_row @ A / eps)
            self.zmp_B.append(float(model.zmp_row @ B) / self.sigma[k])
        self.is_sample = is_sample
        # Target of state k (k = 0..steps-1) and goal (state `steps`): the outputs' weighted references.
        self._targets = np.zeros((steps, D))
        self._goal = np.zeros(D)
        # Which output slots of state j = k + 1 are active.
        self._sample_states = np.flatnonzero(is_sample) + 1  # state indices (1..steps) that are samples
        zero_vector = np.zeros(1)
        self.problem = MPCProblem(
            transition_state_matrix=A_list, transition_input_matrix=B_list,
            ineq_state_matrix=[np.zeros((1, D))] * steps, ineq_input_matrix=[np.zeros((1, 3))] * steps,
            ineq_vector=[zero_vector] * steps, nb_timesteps=steps, terminal_cost_weight=1.0,
            stage_state_cost_weight=1.0, stage_input_cost_weight=s.weight_jerk,
            initial_state=np.zeros(D), goal_state=np.zeros(D), target_states=np.zeros(steps * D))
        self.failures = 0

    def solve(self, t: float, state: np.ndarray) -> np.ndarray:
        from qpmpc import solve_mpc

        d = self.data.compute(t, state)
        problem, D, steps = self.problem, self.state_dim, self.mpc.horizon.steps
        refs = d.refs
        targets = np.zeros((steps + 1, D))  # states 0..steps
        for i, (_, weight, kind) in enumerate(self.outputs):
            w = np.sqrt(weight)
            if kind == "track":
                ref = {0: refs.zmp, 1: refs.com_velocity}.get(i, refs.com)
                targets[self._sample_states, 6 + 2 * i:8 + 2 * i] = w * ref
            else:
                targets[steps, 6 + 2 * i:8 + 2 * i] = w * refs.dcm_final
        initial = np.zeros(D)
        initial[:3], initial[3:6] = QPMPC_EPSILON * state[:, 0], QPMPC_EPSILON * state[:, 1]
        problem.update_initial_state(initial)
        problem.update_target_states(targets[:steps])
        problem.update_goal_state(targets[steps])
        C_list, D_list, e_list = [], [], []
        slack_row = np.array([[0.0, 0.0, -1.0 / self.tau]])
        for k in range(steps):
            finite = np.isfinite(d.offsets[k])
            normals = d.normals[k][finite]
            C = np.zeros((len(normals) + 1, D))
            C[:-1, 0:3] = normals[:, :1] * self.zmp_A[k]
            C[:-1, 3:6] = normals[:, 1:] * self.zmp_A[k]
            Dk = np.empty((len(normals) + 1, 3))
            Dk[:-1, :2] = normals * self.zmp_B[k]
            Dk[:-1, 2] = -1.0 / self.tau
            Dk[-1:] = slack_row
            C_list.append(C)
            D_list.append(Dk)
            e_list.append(np.append(d.offsets[k][finite], 0.0))
        problem.ineq_state_matrix, problem.ineq_input_matrix, problem.ineq_vector = C_list, D_list, e_list
        plan = solve_mpc(problem, solver=self.backend, **self.options)
        if plan.is_empty:
            self.failures += 1
            return np.full((steps, 2), np.nan)
        inputs = plan.inputs
        return inputs[:, :2] / self.sigma[:, None]

    def extra(self) -> dict:
        return {"failures": int(self.failures), "epsilon": QPMPC_EPSILON, "solver_options": self.options}


class CvxpyPeer(Peer):
    """A straightforward cvxpy model (states, jerks and slacks as variables), DPP, solved with :data:`CVXPY_SOLVER`.

    Written as cvxpy's own MPC example writes a linear MPC: the states
    ``X_a`` (3, n + 1) per axis are variables tied by the exact dynamics of
    each interval (one vectorized equality per distinct interval length), the
    initial state, the references and the polygons are parameters; the ZMP
    ``z = C X`` enters the cost and the constraints linearly. Built and
    compiled once (the first solve); per tick the parameters are set and
    ``problem.solve()`` runs.
    """

    name = "cvxpy"

    def __init__(self, mpc: WalkingMpc, timeline) -> None:
        import cvxpy as cp

        from ..model import transition

        super().__init__(mpc, timeline)
        s, h, model = mpc.settings, mpc.horizon, mpc.model
        n, P = mpc.n_samples, mpc.n_points
        E = timeline.halfplanes(np.zeros(1))[0].shape[1]
        K = len(h.samples)
        samples = h.samples + 1  # state index of each sample (state j ends interval j - 1)
        self.U = cp.Variable((n, 2), name="jerks")
        self.slack = cp.Variable(P, nonneg=True, name="slack")
        self.x0 = cp.Parameter((3, 2), name="initial_state")
        self.refs = {key: cp.Parameter((K, 2), name=f"{key}_reference") for key in ("zmp", "vel", "pos")}
        self.dcm_ref = cp.Parameter(2, name="dcm_reference")
        self.nx = cp.Parameter((P, E), name="normal_x")
        self.ny = cp.Parameter((P, E), name="normal_y")
        self.offset = cp.Parameter((P, E), name="offset")
        rounded = np.round(h.durations, 12)
        terms, constraints, zmp = [], [], []
        jerk_weights = s.weight_jerk * h.durations / s.sampling_period
        for axis in range(2):
            X = cp.Variable((3, n + 1), name=f"states_{'xy'[axis]}")
            u = self.U[:, axis]
            constraints.append(X[:, 0] == self.x0[:, axis])
            for duration in np.unique(rounded):
                index = np.flatnonzero(rounded == duration)
                A, B = transition(float(h.durations[index[0]]))
                constraints.append(X[:, index + 1] == A @ X[:, index] + np.outer(B, np.ones(len(index))) @ cp.diag(u[index]))
            z = model.zmp_row @ X  # (n + 1,)
            zmp.append(z[1:])
            terms.append(s.weight_zmp * cp.sum_squares(z[samples] - self.refs["zmp"][:, axis]))
            if s.weight_com_velocity > 0:
                terms.append(s.weight_com_velocity * cp.sum_squares(X[1, samples] - self.refs["vel"][:, axis]))
            if s.weight_com_position > 0:
                terms.append(s.weight_com_position * cp.sum_squares(X[0, samples] - self.refs["pos"][:, axis]))
            terms.append(s.weight_terminal_dcm * cp.square(model.dcm_row @ X[:, n] - self.dcm_ref[axis]))
            terms.append(cp.sum(cp.multiply(jerk_weights, cp.square(u))))
        terms.append(s.weight_zmp_slack * cp.sum_squares(self.slack))
        constraints += [cp.multiply(self.nx[:, e], zmp[0]) + cp.multiply(self.ny[:, e], zmp[1])
                        - mpc.slack_scale * self.slack <= self.offset[:, e] for e in range(E)]
        self.problem = cp.Problem(cp.Minimize(0.5 * sum(terms)), constraints)
        if not self.problem.is_dpp():
            raise RuntimeError("the cvxpy model is not DPP")
        self.setup_time: float | None = None
        self.failures = 0
        self.solver_times: list[float] = []

    def solve(self, t: float, state: np.ndarray) -> np.ndarray:
        d = self.data.compute(t, state)
        refs = d.refs
        self.x0.value = state
        self.refs["zmp"].value, self.refs["vel"].value, self.refs["pos"].value = refs.zmp, refs.com_velocity, refs.com
        self.dcm_ref.value = refs.dcm_final
        self.nx.value = d.normals[:, :, 0]
        self.ny.value = d.normals[:, :, 1]
        self.offset.value = np.where(np.isfinite(d.offsets), d.offsets, CVXPY_PADDING_BOUND)
        start = time.perf_counter()
        self.problem.solve(solver=CVXPY_SOLVER)
        if self.setup_time is None:
            self.setup_time = time.perf_counter() - start
        stats = self.problem.solver_stats
        if stats is not None and stats.solve_time is not None:
            self.solver_times.append(float(stats.solve_time))
        if self.U.value is None or self.problem.status not in ("optimal", "optimal_inaccurate"):
            self.failures += 1
            return np.full(self.U.shape, np.nan)
        return np.asarray(self.U.value, dtype=float)

    def extra(self) -> dict:
        # The solver's own time (Clarabel's report) against the whole call: the rest is cvxpy's
        # per-solve work (parameters to problem data, solution back), first (compiling) call excluded.
        solver = np.asarray(self.solver_times[2:] or self.solver_times) * 1e6
        return {"solver": CVXPY_SOLVER.lower(), "failures": int(self.failures),
                "solver_time_median_us": round(float(np.median(solver)), 1) if len(solver) else None}


def make_peer(name: str, mpc: WalkingMpc, timeline) -> Peer:
    if name == "daqp_model":
        return DaqpModelPeer(mpc, timeline)
    if name == "qpmpc_proxqp_tight":
        return QpmpcPeer(mpc, timeline, "proxqp", tight=True)
    if name.startswith("qpmpc_"):
        return QpmpcPeer(mpc, timeline, name.split("_", 1)[1])
    if name == "cvxpy":
        return CvxpyPeer(mpc, timeline)
    raise ValueError(f"unknown peer {name!r}")


def subsample(count: int, limit: int | None) -> np.ndarray:
    """``limit`` evenly spaced tick indices out of ``count`` (all if ``limit`` is None or larger)."""
    if limit is None or limit >= count:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).round().astype(int))


def run_peer(name: str, walk: WalkTimes, limit: int | None = None, time_budget: float | None = None) -> dict | None:
    """Time peer ``name`` on the ticks of ``walk``.

    A warm peer (daqp_model) runs on every tick, in order. A cold one on
    ``limit`` evenly spaced ticks, fewer if they would take more than
    ``time_budget`` s (estimated from one solve; at least :data:`MIN_COLD_TICKS`).

    Returns the entry of the peer (µs statistics, ``ticks``, the mismatch with the
    MPC, ``agrees``), or None when its packages are not installed.
    """
    if not available(name):
        return None
    mpc = WalkingMpc(walk.settings)
    peer = make_peer(name, mpc, walk.timeline)
    evaluator = CostEvaluator(mpc)
    check = TickData(mpc, walk.timeline)
    ticks = walk.ticks
    setup = None
    if peer.warm:
        indices = np.arange(len(ticks))
    else:
        # One untimed solve first (cvxpy compiles its model there; imports, caches), one
        # more to estimate how many ticks fit in the time budget.
        start = time.perf_counter()
        peer.solve(ticks[0].t, ticks[0].state)
        setup = time.perf_counter() - start
        start = time.perf_counter()
        peer.solve(ticks[-1].t, ticks[-1].state)
        estimate = time.perf_counter() - start
        if time_budget is not None:
            fit = max(MIN_COLD_TICKS, int(time_budget / max(estimate, 1e-6)))
            limit = fit if limit is None else min(limit, fit)
        indices = subsample(len(ticks), limit)
    times, jerk_gap, cost_excess, compared, fallbacks = [], 0.0, 0.0, 0, 0
    # Ours again on the same ticks, each timed just before the peer: the ratio is
    # then taken in the same seconds of the run, whatever the machine's load did
    # since the walk (a fresh controller; the measured ZMP gives it the state's
    # acceleration back).
    replay = WalkingController(walk.settings)
    replay.set_plan(walk.plan)
    ours_times = []
    zmp_factor = walk.settings.com_height / walk.settings.gravity
    margin = walk.settings.zmp_margin
    for i in indices:
        tick = ticks[i]
        zmp = tick.state[0] - zmp_factor * tick.state[2]
        start = time.perf_counter()
        replay.step(tick.t, tick.state[0], tick.state[1], zmp)
        ours_times.append(time.perf_counter() - start)
        start = time.perf_counter()
        jerks = peer.solve(tick.t, tick.state)
        times.append(time.perf_counter() - start)
        if abs(tick.margin - margin) > 1e-12:
            continue  # the MPC relieved its margin here: another problem than the peers'
        if tick.source.startswith("fallback"):
            fallbacks += 1
            continue  # the MPC's budget ran out here (the machine's load): its plan is not the optimum
        compared += 1
        data = check.compute(tick.t, tick.state)
        if not np.all(np.isfinite(jerks)):
            jerk_gap = cost_excess = float("inf")
            continue
        jerk_gap = max(jerk_gap, float(np.abs(jerks[0] - tick.jerks[0]).max()))
        ours = evaluator(data, tick.state, tick.jerks)
        theirs = evaluator(data, tick.state, jerks)
        cost_excess = max(cost_excess, (theirs - ours) / (ours + evaluator.floor))
    entry = time_stats(times)
    qp = walk.qp_mask[indices] if len(indices) else np.zeros(0, dtype=bool)
    entry["qp_ticks_only"] = time_stats(np.asarray(times)[qp]) if qp.any() else None
    entry["ours_same_ticks"] = time_stats(ours_times)
    entry["over_ours_same_ticks"] = (round(float(np.median(times) / np.median(ours_times)), 3)
                                     if len(times) else None)
    entry.update({
        "ticks_of_walk": len(ticks),
        "ticks_compared": compared,
        "ticks_skipped_fallback": fallbacks,
        "max_jerk_mismatch": jerk_gap if np.isfinite(jerk_gap) else None,
        "max_cost_excess_rel": cost_excess if np.isfinite(cost_excess) else None,
        "agrees": bool(jerk_gap <= JERK_TOLERANCE and cost_excess <= COST_TOLERANCE),
    })
    if setup is not None:
        entry["first_solve_s"] = round(setup, 4)
    entry.update(peer.extra())
    return entry


def run_peers(walk: WalkTimes, limit: int | None, time_budget: float | None = None,
              names: Sequence[str] = PEERS + EXTRA_PEERS, progress=None) -> dict:
    """Every peer's entry (None where not installed) on ``walk`` (see :func:`run_peer`)."""
    say = progress or (lambda _: None)
    out = {}
    for name in names:
        start = time.perf_counter()
        out[name] = run_peer(name, walk, limit, time_budget)
        say(f"  {name}: {'not installed' if out[name] is None else out[name]['median_us']} "
            f"({time.perf_counter() - start:.1f} s)")
    return out
