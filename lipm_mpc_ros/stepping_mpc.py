"""Reactive stepping: the walking MPC with the next footsteps' positions as decision variables.

Beside the x and y jerks of the horizon (as in :mod:`~lipm_mpc_ros.mpc`), the
QP's variables are the deviations ``d_j = p_j - p̄_j`` (m, world frame) of the
(x, y) positions of the plan's footsteps ``j >= 2`` that touch down inside the
horizon and later than ``step_adjustment_lock`` from now. A footstep that has
touched down, or is locked, stays where it is (its adapted position); yaws and
touchdown times never change.

Cost (half form, per axis, the fixed MPC's terms and weights): the ZMP, CoM
velocity and CoM position tracking at the N samples, the jerk, the terminal
DCM, plus ``weight_footstep · |p - p̄|²`` and the slacks. The references move
with the footsteps: the timeline's ZMP reference is a piecewise-linear
interpolation of sole centres and its CoM/DCM references are the LIPM's
closed forms for it, all linear in the knots, so each reference is its value
for the planned positions plus a constant matrix times ``d``
(:func:`reference_sensitivity`).

Constraints (all linear, soft ZMP rows with the fixed MPC's slack weights,
hard reach rows of :mod:`~lipm_mpc_ros.footstep_reach`):

* single support on an adjustable sole ``j``: ``N_j (z - p_j) <= b_j - margin``
  (the sole at the origin with its planned yaw);
* double support with a moving sole: the hull of two soles is not linear in
  their positions, so the ZMP is kept in the **weighted pair of points**
  ``z = (1 - s) u + s v`` (``u`` in the sole left, ``v`` in the sole landed)
  with the ``ramp`` schedule of :func:`~lipm_mpc_ros.capturability.stepping_push_limit`:
  ``s`` goes 0 → 1 across the double support (0 → 1/2 into the final stance).
  That set is the sole-shaped Minkowski combination ``(1-s) S_u + s S_v``
  centred at ``(1-s) p_u + s p_v``: half-planes on the union of both soles'
  normals, offsets ``(1-s) h_u(n) + s h_v(n)``. The ``immediate`` schedule
  (all the weight on the landed sole at touchdown) gave larger LP limits but
  needs a ZMP jump at touchdown, which the jerk-driven ZMP of this model
  (continuous) cannot make: ``ramp`` is the one the MPC can follow;
* double supports whose soles are both fixed keep the exact hull (the timeline's rows).
  A footstep stops being a variable ``step_adjustment_lock`` before it lands, so
  the double support that follows its touchdown is planned on the exact hull
  from then on: the weighted pair only restricts the forecast of footsteps that
  may still move (the survivable pushes exceed the weighted-pair LP's figure).

Each tick:

1. unless stepping is under way (a footstep in the horizon already moved), the
   fixed-footstep MPC (:class:`~lipm_mpc_ros.mpc.WalkingMpc`) runs on the plan
   with the footsteps where they are: if its plan (its QP's or a fallback's) keeps the full
   margin without slack (the unconstrained shortcut included), it is applied and no footstep
   moves — nominal ticks cost what they cost without stepping;
2. otherwise the stepping QP is solved with ProxQP (dense, box constraints on
   the slacks) under ``solver_max_iterations`` outer and
   :data:`MAX_INNER_ITERATIONS` inner iterations, with the margin
   ``min(zmp_margin_min, zmp_margin)``: it runs only when the full margin could
   not be kept (a push) or while a footstep it moved has not landed, so it
   spends the reserve as the fixed MPC's margin relief does. The tick-to-tick
   warm start is the previous stepping plan (jerks shifted, footsteps where it
   put them) as a candidate of step 3 and as the footsteps the next tick starts
   from; ProxQP's own ``WARM_START`` from the previous primal/dual point was
   measured and dropped: it took 20-44 iterations where a cold solve takes 20-24,
   and reached the iteration limit on 2 ticks of 8 (and, without an inner bound,
   300 000 inner iterations, 10 s). ``WARM_START_WITH_PREVIOUS_RESULT`` is never set;
3. its answer is checked, not trusted: the true cost (least slacks) and the reach
   rows of the solver's answer, of the shifted previous plan and of the
   unconstrained optimum with the footsteps where they are are compared, and the
   best feasible one is applied; if the solver's answer is not finite or breaks
   the reach, the fixed-footstep MPC's answer joins the candidates.

The optional jerk/velocity/acceleration bounds are not rows of the stepping QP:
with one of them set, a stepping answer that breaks it is replaced by the
fixed-footstep MPC's.

Units: m, s, m/s, m/s², m/s³; world frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import proxsuite

from .footstep_reach import StepReach, reach_rows
from .footsteps import Footstep, FootstepPlan
from .model import LipmModel
from .mpc import RELIEF_THRESHOLD, SAME_COST, WalkingMpc
from .settings import ControllerSettings
from .solution import Solution
from .support_polygon import sole
from .timeline import FootGeometry, Timeline

#: A footstep moved by more than this counts as adjusted (reports, ``steps_adjusted``), in m.
ADJUSTED_DISTANCE: float = 1e-3
#: Stepping stays under way while a footstep of the horizon is this far from its plan, in m.
STEPPING_DISTANCE: float = 1e-4
#: Excess of a reach row (m) past which a candidate does not meet it.
REACH_TOLERANCE: float = 1e-6
#: Share of the double support over which the weighted pair's weight goes from the sole left to the
#: sole landed (1: the ZMP reference's ramp; the ``ramp`` schedule of the stepping LP).
WEIGHT_TRANSFER: float = 1.0
#: Inner (Newton) iterations ProxQP may spend per outer one (its default is unbounded in practice:
#: a badly warm-started solve spent 300 000 of them, 10 s).
MAX_INNER_ITERATIONS: int = 100
#: Infinite bound for ProxQP.
INFINITY: float = 1e20


@dataclass(slots=True)
class SteppingSolution(Solution):
    """A :class:`~lipm_mpc_ros.solution.Solution` with the footsteps as they will now be walked.

    Attributes:
        adapted_plan: The plan with the adjusted positions (None without a plan).
        max_adjustment: Largest distance of a footstep of ``adapted_plan`` from its plan, in m.
        adjusted: Indices of the footsteps that were variables of this tick's QP.
    """

    adapted_plan: FootstepPlan | None = None
    max_adjustment: float = 0.0
    adjusted: tuple[int, ...] = field(default_factory=tuple)


def step_reach(settings: ControllerSettings) -> StepReach:
    """The reach limits of ``settings``."""
    return StepReach(settings.step_reach_length, settings.min_step_width, settings.max_step_width,
                     settings.step_adjustment_range)


def with_positions(plan: FootstepPlan, positions: np.ndarray) -> FootstepPlan:
    """``plan`` with the sole centres ``positions`` (M, 2), in m (yaws and times kept)."""
    return FootstepPlan(tuple(Footstep(s.foot, float(x), float(y), s.yaw, s.t)
                              for s, (x, y) in zip(plan.steps, positions)))


def adjustments(walked: FootstepPlan, planned: FootstepPlan) -> np.ndarray:
    """Distance (m) of each footstep of ``walked`` from the same footstep of ``planned``."""
    a = np.array([s.position for s in walked.steps])
    b = np.array([s.position for s in planned.steps])
    return np.linalg.norm(a - b, axis=1)


def _hat(plan: FootstepPlan, j: int, ds: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots (times, values) of the ZMP reference's change per metre of footstep ``j``'s coordinate.

    From the timing model of :mod:`~lipm_mpc_ros.timeline` (footstep ``j >= 2``
    of ``M``): the reference reaches sole ``j`` at ``t_j + ds`` and leaves it at
    ``t_{j+1}``; the final stance's midpoint takes half of each of its soles.
    """
    steps = plan.steps
    last = len(steps) - 1
    t = [s.t for s in steps]
    if j == last:
        return np.array([t[j], t[j] + ds]), np.array([0.0, 0.5])
    end = 0.5 if j == last - 1 else 0.0
    return np.array([t[j], t[j] + ds, t[j + 1], t[j + 1] + ds]), np.array([0.0, 1.0, 1.0, end])


class ReferenceSensitivity:
    """The timeline references' change per metre of one footstep's coordinate (the same for x and y).

    A timeline of the hat-shaped ZMP change (:func:`_hat`): its closed forms
    are linear in the knots and zero where the change is zero, so its
    references are exactly the difference the moved footstep makes.
    """

    def __init__(self, plan: FootstepPlan, j: int, ds: float, omega: float) -> None:
        times, values = _hat(plan, j, ds)
        knots = np.column_stack([values, np.zeros_like(values)])
        self._timeline = Timeline(np.array([-np.inf]), [None], times, knots, omega)
        self.omega = omega

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """ZMP, CoM, CoM velocity (each (n,)) at ``times`` and the final DCM at ``times[-1]``."""
        zmp, com, velocity = self._timeline.references(times)
        return zmp[:, 0], com[:, 0], velocity[:, 0], float(com[-1, 0] + velocity[-1, 0] / self.omega)


def reference_sensitivity(plan: FootstepPlan, j: int, ds: float, omega: float) -> ReferenceSensitivity:
    """:class:`ReferenceSensitivity` of footstep ``j`` (>= 2) of ``plan``."""
    return ReferenceSensitivity(plan, j, ds, omega)


def _phases(plan: FootstepPlan, ds: float) -> tuple[np.ndarray, list[tuple[str, tuple[int, ...], float]]]:
    """Phase starts and (kind, feet, touchdown) of the timing model: initial, single, double, final."""
    steps = plan.steps
    starts, phases = [-np.inf], [("initial", (0, 1), steps[1].t)]
    for i in range(2, len(steps)):
        starts.append(steps[i - 1].t + ds)
        phases.append(("single", (i - 1,), steps[i - 1].t))
        starts.append(steps[i].t)
        phases.append(("final" if i == len(steps) - 1 else "double", (i - 1, i), steps[i].t))
    return np.array(starts), phases


class SteppingMpc:
    """The walking MPC with adjustable footsteps (see the module doc), for fixed settings.

    Same interface as :class:`~lipm_mpc_ros.mpc.WalkingMpc` (``solve``,
    ``reset``, ``qp_phases``); :meth:`solve` returns a :class:`SteppingSolution`
    and :attr:`adapted_plan` is the plan as it will now be walked.
    """

    def __init__(self, settings: ControllerSettings) -> None:
        s = self.settings = settings
        self.fixed = WalkingMpc(settings)
        self.model = LipmModel(s.com_height, s.gravity)
        self.horizon = self.fixed.horizon
        self.cost = self.fixed.cost
        self.basis = self.fixed.basis
        self._unwhiten = np.linalg.cholesky(self.cost.hessian).T  # w = Lᵀ U (the fixed MPC's whitening)
        self.reach = step_reach(settings)
        self.geometry = FootGeometry(s.foot_length, s.foot_width, s.double_support_duration)
        h = self.horizon
        k = h.samples
        self._zmp_free = h.output(self.model.zmp_row)[0][k]                 # (N, 3)
        self._velocity_free = h.output(np.array([0.0, 1.0, 0.0]))[0][k]
        self._position_free = h.output(np.array([1.0, 0.0, 0.0]))[0][k]
        self._dcm_free = h.output(self.model.dcm_row)[0][-1]                # (3,)
        self._sample_offsets = h.offsets[k]
        self.n = h.steps
        self.qp_phases = 0
        #: Solve the stepping QP at every tick with an adjustable footstep, even when the fixed-footstep plan
        #: keeps its margin (tests and benchmarks: how far the footstep cost lets a nominal walk move them).
        self.always_step = False
        #: Time (s) the weighted pair takes to put all the weight on the landed sole (see the module doc).
        self.transfer_time = WEIGHT_TRANSFER * s.double_support_duration
        #: ZMP margin of the stepping QP, in m: it runs when the fixed-footstep plan cannot keep ``zmp_margin``
        #: (a push), so it spends the reserve down to ``zmp_margin_min`` as the fixed MPC's relief does.
        self.margin = min(s.zmp_margin_min, s.zmp_margin)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the plan's adaptation and the warm starts."""
        self.fixed.reset()
        self._plan: FootstepPlan | None = None
        self._positions: np.ndarray | None = None      # (M, 2) adapted positions
        self._planned: np.ndarray | None = None
        self._adapted_plan: FootstepPlan | None = None
        self._base: tuple[bytes, Timeline, FootstepPlan] | None = None
        self._base_plan: FootstepPlan | None = None  # the plan of the base timeline
        self._sensitivity: dict[int, ReferenceSensitivity] = {}
        self._sole_sets: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}
        self._stepping = False
        self._previous: tuple[float, np.ndarray, dict[int, np.ndarray]] | None = None
        self._last_t = -np.inf

    @property
    def plan(self) -> FootstepPlan | None:
        """The plan whose footsteps :attr:`adapted_plan` adapts (the latest timeline's; None before one)."""
        return self._plan

    @property
    def adapted_plan(self) -> FootstepPlan | None:
        """The plan as it will now be walked (None before a plan)."""
        if self._plan is None:
            return None
        if self._adapted_plan is None:
            moved = np.any(np.abs(self._positions - self._planned) > 0.0)
            self._adapted_plan = with_positions(self._plan, self._positions) if moved else self._plan
        return self._adapted_plan

    @property
    def max_adjustment(self) -> float:
        """Largest distance of an adapted footstep from its plan, in m."""
        if self._positions is None:
            return 0.0
        return float(np.linalg.norm(self._positions - self._planned, axis=1).max(initial=0.0))

    def _adopt(self, plan: FootstepPlan) -> None:
        self.reset()
        self._plan = plan
        self._planned = np.array([s.position for s in plan.steps])
        self._positions = self._planned.copy()
        self._phase_starts, self._phase_list = _phases(plan, self.geometry.double_support_duration)
        self._touchdowns = np.array([s.t for s in plan.steps])

    def _base_timeline(self, timeline: Timeline, adjustable: list[int]) -> tuple[Timeline, np.ndarray]:
        """The timeline with the fixed footsteps where they are and the adjustable ones at their plan."""
        base = self._positions.copy()
        base[adjustable] = self._planned[adjustable]
        if np.array_equal(base, self._planned):
            self._base_plan = self._plan
            return timeline, base
        key = base.tobytes()
        if self._base is None or self._base[0] != key:
            plan = with_positions(self._plan, base)
            self._base = (key, Timeline.from_plan(plan, self.geometry, timeline.omega), plan)
        self._base_plan = self._base[2]
        return self._base[1], base

    # ------------------------------------------------------------------ solve
    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> SteppingSolution:
        """Plan from ``state`` (3, 2) = [c, c', c''] × (x, y) at ``t`` (s) on ``timeline`` (its plan's footsteps may move)."""
        start = time.perf_counter()
        s = self.settings
        plan = timeline.plan
        if plan is None:
            self._plan = None
            return self._wrap(self.fixed.solve(t, state, timeline), ())
        if plan is not self._plan or t < self._last_t:
            self._adopt(plan)
        self._last_t = t
        end = t + self._sample_offsets[-1]
        touchdowns = self._touchdowns
        adjustable = [j for j in range(2, len(touchdowns)) if t + s.step_adjustment_lock < touchdowns[j] <= end]
        base_timeline, base = self._base_timeline(timeline, adjustable)
        if adjustable:
            moved = np.linalg.norm(self._positions[adjustable] - self._planned[adjustable], axis=1).max()
            self._stepping = moved > STEPPING_DISTANCE
        else:
            self._stepping = False
        fixed_solution = None
        if (not self._stepping or not adjustable) and not (self.always_step and adjustable):
            fixed_solution = self.fixed.solve(t, state, base_timeline)
            self.qp_phases = self.fixed.qp_phases
            keeps = (fixed_solution.source == "unconstrained"
                     or (fixed_solution.max_violation <= RELIEF_THRESHOLD
                         and fixed_solution.margin >= s.zmp_margin - 1e-12))
            if keeps and adjustable and base_timeline is not timeline:
                # A footstep landed away from its plan: the planned next ones may be out of its reach.
                A_reach, b_reach = reach_rows(self._base_plan, adjustable, self.reach)
                keeps = float((A_reach @ base[adjustable].reshape(-1) - b_reach).max()) <= REACH_TOLERANCE
            if keeps or not adjustable:
                self._positions[adjustable] = self._planned[adjustable]
                self._adapted_plan = None
                self._previous = (t, fixed_solution.jerks.copy(), {})
                return self._wrap(fixed_solution, ())
        solution = self._solve_stepping(t, state, base_timeline, base, adjustable, fixed_solution, start)
        return solution

    def _wrap(self, solution: Solution, adjusted: tuple[int, ...]) -> SteppingSolution:
        fields = {name: getattr(solution, name) for name in Solution.__slots__}
        return SteppingSolution(**fields, adapted_plan=self.adapted_plan, max_adjustment=self.max_adjustment,
                                adjusted=adjusted)

    def _sensitivities(self, adjustable: list[int], times: np.ndarray, omega: float):
        """(N, m) ZMP, CoM, velocity and (m,) final-DCM changes per metre of each adjustable footstep."""
        columns = []
        for j in adjustable:
            if j not in self._sensitivity:
                self._sensitivity[j] = reference_sensitivity(self._plan, j, self.geometry.double_support_duration,
                                                             omega)
            columns.append(self._sensitivity[j].at(times))
        zmp = np.column_stack([c[0] for c in columns])
        com = np.column_stack([c[1] for c in columns])
        velocity = np.column_stack([c[2] for c in columns])
        dcm = np.array([c[3] for c in columns])
        return zmp, com, velocity, dcm

    def _sole_set(self, feet: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Normals (E, 2) of the union of the soles ``feet`` (at the origin, planned yaws) and each sole's
        support values along them (len(feet), E): the Minkowski combination's half-planes."""
        if feet not in self._sole_sets:
            s = self.settings
            polygons = [sole(0.0, 0.0, self._plan.steps[f].yaw, s.foot_length, s.foot_width) for f in feet]
            normals = np.unique(np.round(np.vstack([q.normals for q in polygons]), 12), axis=0)
            support = np.array([(normals @ q.vertices.T).max(axis=1) for q in polygons])
            self._sole_sets[feet] = (normals, support)
        return self._sole_sets[feet]

    def _rows(self, t: float, state: np.ndarray, timeline: Timeline, base: np.ndarray, adjustable: list[int]):
        """ZMP rows over [w_x, w_y, d] (R, 2n + 2m), their slack index (R,) and right-hand sides (R,)."""
        n = self.n
        points = self.fixed.constraint_points(t, timeline)
        column = {j: 2 * k for k, j in enumerate(adjustable)}
        m2 = 2 * len(adjustable)
        transfer, margin = self.transfer_time, self.margin
        phase = np.searchsorted(self._phase_starts, points.times, "right") - 1
        all_normals, all_offsets, owners, moving_rows = [], [], [], []  # moving_rows: (first row, count, shares)
        count = 0
        for p, tau in enumerate(points.times):
            kind, feet, touchdown = self._phase_list[phase[p]]
            if not any(f in column for f in feet):
                keep = np.isfinite(points.offsets[p])
                normals, offsets = points.normals[p][keep], points.offsets[p][keep] - margin
            else:
                if kind == "single":
                    weights = np.ones(1)
                else:
                    ramp = min(1.0, max(0.0, (tau - touchdown) / transfer)) if transfer > 0 else 1.0
                    share = 0.5 * ramp if kind == "final" else ramp
                    weights = np.array([1.0 - share, share])
                normals, support = self._sole_set(feet)
                centre = weights @ base[list(feet)]
                offsets = weights @ support + normals @ centre - margin
                moving_rows.append((count, len(normals), normals, list(zip(feet, weights))))
            all_normals.append(normals)
            all_offsets.append(offsets)
            owners.append(np.full(len(normals), p))
            count += len(normals)
        normals, offsets, owner = np.vstack(all_normals), np.concatenate(all_offsets), np.concatenate(owners)
        block = np.zeros((count, 2 * n + m2))
        basis = points.basis[owner]
        block[:, :n] = normals[:, :1] * basis
        block[:, n:2 * n] = normals[:, 1:] * basis
        for first, length, rows_normals, shares in moving_rows:
            for f, w in shares:
                if f in column:
                    block[first:first + length, 2 * n + column[f]:2 * n + column[f] + 2] = -w * rows_normals
        free = points.state[owner] @ state  # (R, 2): the ZMP's free response at each row's point
        bounds = offsets - np.einsum("rd,rd->r", normals, free)
        return block, points.slack[owner], bounds

    def _solve_stepping(self, t, state, timeline, base, adjustable, fixed_solution, start) -> SteppingSolution:
        s, n = self.settings, self.n
        m = len(adjustable)
        times = t + self._sample_offsets
        refs = timeline.references(times)
        zmp_ref, com_ref, velocity_ref = refs
        dcm_ref = com_ref[-1] + velocity_ref[-1] / timeline.omega
        Gz, Gc, Gv, Gd = self._sensitivities(adjustable, times, timeline.omega)
        c = self.cost
        # Jerk block (whitened: identity) and the coupling jerks × footsteps, per axis the same.
        H_up = -(c.zmp_gradient @ Gz + c.velocity_gradient @ Gv + c.position_gradient @ Gc
                 + np.outer(c.dcm_gradient, Gd))                       # (n, m)
        H_wp = self.basis.T @ H_up                                     # whitened
        H_pp = (s.weight_zmp * Gz.T @ Gz + s.weight_com_velocity * Gv.T @ Gv + s.weight_com_position * Gc.T @ Gc
                + s.weight_terminal_dcm * np.outer(Gd, Gd) + s.weight_footstep * np.eye(m))
        g_u = c.gradient(state, _Refs(zmp_ref, com_ref, velocity_ref, dcm_ref))  # (n, 2)
        g_w = self.basis.T @ g_u
        e_z = self._zmp_free @ state - zmp_ref
        e_v = self._velocity_free @ state - velocity_ref
        e_c = self._position_free @ state - com_ref
        e_d = self._dcm_free @ state - dcm_ref
        g_p = -(s.weight_zmp * Gz.T @ e_z + s.weight_com_velocity * Gv.T @ e_v + s.weight_com_position * Gc.T @ e_c
                + s.weight_terminal_dcm * np.outer(Gd, e_d))           # (m, 2)
        # Deviation from the *plan* (base = plan for the adjustable ones): footstep cost at d = 0 is 0.
        rows, slack_index, bounds = self._rows(t, state, timeline, base, adjustable)
        n_slack = self.fixed.n_points
        nv = 2 * n + 2 * m + n_slack
        H = np.zeros((nv, nv))
        H[:2 * n, :2 * n] = np.eye(2 * n)
        dx, dy = 2 * n + 2 * np.arange(m), 2 * n + 2 * np.arange(m) + 1
        for axis, d_cols in ((0, dx), (1, dy)):
            w_cols = slice(axis * n, (axis + 1) * n)
            H[w_cols, d_cols] = H_wp
            H[d_cols, w_cols] = H_wp.T
            H[np.ix_(d_cols, d_cols)] = H_pp
        slack_weights = self.fixed.slack_weights
        H[2 * n + 2 * m:, 2 * n + 2 * m:] = np.diag(slack_weights)
        g = np.zeros(nv)
        g[:n], g[n:2 * n] = g_w[:, 0], g_w[:, 1]
        g[dx], g[dy] = g_p[:, 0], g_p[:, 1]
        A_reach, b_reach = reach_rows(self._base_plan, adjustable, self.reach)
        b_reach = b_reach - A_reach @ base[adjustable].reshape(-1)
        C = np.zeros((len(rows) + len(A_reach), nv))
        C[:len(rows), :2 * n + 2 * m] = rows
        C[np.arange(len(rows)), 2 * n + 2 * m + slack_index] = -1.0
        C[len(rows):, 2 * n:2 * n + 2 * m] = A_reach
        upper = np.concatenate([bounds, b_reach])
        lower = np.full(len(upper), -INFINITY)
        box_lower = np.full(nv, -INFINITY)
        box_lower[2 * n + 2 * m:] = 0.0
        box_upper = np.full(nv, INFINITY)
        qp_start = time.perf_counter()
        qp = proxsuite.proxqp.dense.QP(nv, 0, len(upper), True)
        qp.settings.eps_abs = max(s.solver_eps_abs, 1e-9)
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = s.solver_max_iterations
        qp.settings.verbose = False
        # Without ProxQP's equilibration: the whitened jerks and the sole-sized rows are well scaled already,
        # and computing it took a third of the solve (1.7 -> 1.2 ms, the same optimum to 1e-6).
        qp.init(H, g, None, None, C, lower, upper, box_lower, box_upper, compute_preconditioner=False)
        qp.settings.max_iter_in = MAX_INNER_ITERATIONS
        qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        qp.solve()
        qp_time = time.perf_counter() - qp_start
        x = np.array(qp.results.x)
        status = str(qp.results.info.status).split(".")[-1]
        solved = status == "PROXQP_SOLVED"
        iterations = int(qp.results.info.iter)

        # ---- candidates, judged by their true cost with the least slacks
        def need(jerks_w: np.ndarray, d: np.ndarray) -> np.ndarray:
            core = np.concatenate([jerks_w[:, 0], jerks_w[:, 1], d.reshape(-1)])
            excess = np.maximum(rows @ core - bounds, 0.0)
            slack = np.zeros(n_slack)
            np.maximum.at(slack, slack_index, excess)
            return slack

        def merit(jerks_w: np.ndarray, d: np.ndarray) -> float:
            slack = need(jerks_w, d)
            z = np.concatenate([jerks_w[:, 0], jerks_w[:, 1], d.reshape(-1), slack])
            return float(0.5 * z @ H @ z + g @ z)

        def reach_excess(d: np.ndarray) -> float:
            return float((A_reach @ d.reshape(-1) - b_reach).max(initial=-np.inf))

        unwhiten = self._unwhiten
        candidates: list[tuple[str, np.ndarray, np.ndarray]] = []  # (name, whitened jerks (n, 2), d (m, 2))
        if np.all(np.isfinite(x)):
            d_qp = x[2 * n:2 * n + 2 * m].reshape(m, 2)
            w_qp = np.column_stack([x[:n], x[n:2 * n]])
            candidates.append(("proxqp_stepping" if solved else "fallback:proxqp_stepping_iterate", w_qp, d_qp))
        if self._previous is not None and self._previous[0] <= t:
            shifted = self._shift(t)
            d_prev = np.array([self._previous[2].get(j, np.zeros(2)) for j in adjustable]).reshape(m, 2)
            candidates.append(("fallback:shifted", unwhiten @ shifted, d_prev))
        candidates.append(("fallback:unconstrained", -g_w, np.zeros((m, 2))))
        usable = candidates and candidates[0][0] == "proxqp_stepping" and reach_excess(candidates[0][2]) <= REACH_TOLERANCE
        if not usable:
            if fixed_solution is None:
                fixed_solution = self.fixed.solve(t, state, timeline)
            candidates.append(("fallback:fixed_footsteps", unwhiten @ fixed_solution.jerks, np.zeros((m, 2))))
        merits = np.array([merit(w, d) if reach_excess(d) <= REACH_TOLERANCE else np.inf for _, w, d in candidates])
        best = int(np.argmin(merits))
        if not np.isfinite(merits[best]):
            # No candidate keeps the reach (the QP failed and the plan is out of reach of a landed footstep):
            # the QP's jerks with its footsteps pulled back into the reach box by least squares on the rows.
            name0, w0, d0 = candidates[0]
            d_fix = _into_rows(A_reach, b_reach, d0.reshape(-1)).reshape(m, 2)
            candidates.append((f"fallback:{name0.split(':')[-1]}_reach_projected", w0, d_fix))
            merits = np.append(merits, merit(w0, d_fix))
            best = len(candidates) - 1
        if candidates[0][0] == "proxqp_stepping" and merits[0] <= merits[best] + SAME_COST * abs(merits[best]):
            best = 0
        name, w_best, d_best = candidates[best]
        jerks = np.column_stack([self.basis @ w_best[:, 0], self.basis @ w_best[:, 1]])
        bounded = s.com_velocity_limit > 0 or s.com_acceleration_limit > 0 or s.jerk_limit > 0
        if bounded and self.fixed.bound_excess(jerks, state) > 1e-6:
            if fixed_solution is None:
                fixed_solution = self.fixed.solve(t, state, timeline)
            name, jerks, d_best = "fallback:fixed_footsteps", fixed_solution.jerks, np.zeros((m, 2))
        self._positions[adjustable] = base[adjustable] + d_best
        self._adapted_plan = None
        self._previous = (t, jerks.copy(), {j: d_best[k].copy() for k, j in enumerate(adjustable)})
        self._stepping = bool(m) and float(np.linalg.norm(d_best, axis=1).max()) > STEPPING_DISTANCE
        self.qp_phases = (self.fixed.qp_phases if fixed_solution is not None else 0) + 1
        slack = need(w_best, d_best)
        states = self.horizon.states(state, jerks)[self.horizon.samples]
        zmp = states[:, 0] + self.model.zmp_row[2] * states[:, 2]
        message = (f"{status}, {iterations} iterations, {qp_time * 1e3:.2f} ms; footsteps {adjustable} moved by"
                   f" {np.linalg.norm(d_best, axis=1).round(4).tolist()} m")
        if name != "proxqp_stepping":
            message += f"; applied {name.split(':', 1)[-1]}"
        solution = Solution(
            jerk=jerks[0].copy(), times=times, states=states, zmp=zmp, source=name,
            fallback=name != "proxqp_stepping", iterations=iterations, solve_time=time.perf_counter() - start,
            qp_time=qp_time, max_violation=float(slack.max(initial=0.0)), objective=float(merits[best]),
            message=message, jerks=jerks, margin=self.margin,
        )
        return self._wrap(solution, tuple(adjustable))

    def _shift(self, t: float) -> np.ndarray:
        t_prev, jerks, _ = self._previous
        old_starts = t_prev + self.horizon.starts
        index = np.searchsorted(old_starts, t + self.horizon.starts + 1e-9, side="right") - 1
        return jerks[np.clip(index, 0, len(jerks) - 1)]


def _into_rows(A: np.ndarray, b: np.ndarray, x: np.ndarray, sweeps: int = 200) -> np.ndarray:
    """A point near ``x`` meeting ``A x <= b`` (cyclic projections onto the violated half-planes)."""
    x = x.copy()
    norms = np.einsum("ij,ij->i", A, A)
    for _ in range(sweeps):
        excess = A @ x - b
        worst = int(np.argmax(excess / np.sqrt(np.maximum(norms, 1e-300))))
        if excess[worst] <= 0.0:
            break
        x -= excess[worst] / norms[worst] * A[worst]
    return x


@dataclass(frozen=True)
class _Refs:
    """The reference fields :meth:`~lipm_mpc_ros.mpc.CondensedCost.gradient` reads."""

    zmp: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    dcm_final: np.ndarray
