"""Reactive stepping: the walking MPC with the next footsteps' positions as decision variables.

Beside the x and y jerks of the horizon (as in :mod:`~lipm_mpc_ros.mpc`), the
QP's variables are the deviations ``d_j = p_j - p̄_j`` (m, world frame) of the
(x, y) positions of the plan's footsteps ``j >= 2`` that touch down inside the
horizon and later than ``step_adjustment_lock`` from now. A footstep that has
touched down, or is locked, stays where it is (its adapted position); yaws and
touchdown times never change.

Cost (half form, per axis, the fixed MPC's terms and weights): the ZMP, CoM
velocity and CoM position tracking at the N samples, the jerk, the terminal
DCM, plus ``weight_footstep · |p - p̄|²``, ``FOOTSTEP_CHANGE_WEIGHT ·
weight_footstep · |p - p_held|²`` (``p_held``: where the last tick left the
footstep; a one-tick change of the constraints does not swing a footstep out and
back) and the slacks. The references move
with the footsteps: the timeline's ZMP reference is a piecewise-linear
interpolation of sole centres and its CoM/DCM references are the LIPM's
closed forms for it, all linear in the knots, so each reference is its value
for the planned positions plus a constant matrix times ``d``
(:func:`reference_sensitivity`).

Constraints (all linear, soft ZMP rows with the fixed MPC's slack weights,
hard reach rows of :mod:`~lipm_mpc_ros.footstep_reach`, and the optional bounds
``jerk_limit``, ``com_velocity_limit``, ``com_acceleration_limit`` as the fixed
MPC's hard rows on the jerks, checked where their extremes are):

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
* with ``com_reach_length`` or ``com_reach_width``, hard rows keeping each adjustable footstep within its leg's
  reach of the CoM at its touchdown (:func:`~lipm_mpc_ros.footstep_reach.com_reach_rows`; the CoM the last tick's
  jerks, shifted to now, bring the current state to: a known point, so the rows are on the positions only);
* double supports whose soles are both fixed keep the exact hull (the timeline's rows).
  A footstep stops being a variable ``step_adjustment_lock`` before it lands, so
  the double support that follows its touchdown is planned on the exact hull
  from then on: the weighted pair only restricts the forecast of footsteps that
  may still move (the survivable pushes exceed the weighted-pair LP's figure).

Each tick:

1. unless stepping is under way (a footstep in the horizon already moved) or was
   requested (:meth:`SteppingMpc.request_step`: the controller handed a DCM error the stance
   cannot hold to the state planned from), the
   fixed-footstep MPC (:class:`~lipm_mpc_ros.mpc.WalkingMpc`) runs on the plan
   with the footsteps where they are: if its plan (its QP's or a fallback's) keeps the full
   margin without slack (the unconstrained shortcut included), it is applied and no footstep
   moves — nominal ticks cost what they cost without stepping;
2. otherwise the stepping QP runs, lexicographically on the margin: first at the
   full ``zmp_margin``; only if that plan, converged, still needs its ZMP slacks
   (more than :data:`~lipm_mpc_ros.mpc.RELIEF_THRESHOLD`: no footstep move within
   reach keeps the margin) or the solve failed, it runs again with the margin
   relieved to ``zmp_margin_min`` (the full-margin plan is a candidate of step 3).
   A push that moving a footstep absorbs is so caught with the full 1 cm (the old
   QP always planned at ``zmp_margin_min``: the ZMP 2 mm from the edge at the push
   tick, a fall with a CoM 10 % higher than the model's). The relief is all or
   nothing, as the fixed MPC's: an exact penalty (a relief variable per point,
   priced per metre) gives it up only as far as needed, but took 60-130 ProxQP
   iterations per solve (median 4 without it), and a quadratic one (the full
   margin with the slack weights alone) lost 0.03-0.04 m/s of every survivable
   push (``bench push`` scenario, exact model);
3. each solve is :class:`~lipm_mpc_ros.qp_solvers.WorkingSetProxQp` (the fixed
   MPC's solver) on the QP whitened in jerks and footsteps together
   (:meth:`_SteppingQp.whitened`), under ``solver_max_iterations`` and with
   ``solver_time_budget`` from its start (the QP built, as the fixed MPC's QP gets
   its budget) as a **deadline**, on :attr:`SteppingMpc.clock`: none of the
   solver's rounds or ProxQP calls starts past it, a solve whose deadline has
   passed does not run, and a solve stopped by it is not followed by the relieved
   one. The relieved solve starts from the first one's active rows
   and multipliers. Dense ProxQP on the whole primal QP (before) took up to 17 ms
   a solve, and with ``jerk_limit: 30`` 20-40 ms (this machine, loaded);
4. its answer is checked, not trusted: the true cost (least slacks), the reach and
   the optional bounds (jerks clipped to ``jerk_limit``) of the solver's answer,
   of the shifted previous plan and of the unconstrained optimum, both with the
   footsteps held where they are, are compared, and the best that meets them is
   applied; if the solver's answer is missing (deadline), unconverged or breaks a
   constraint, the fixed-footstep MPC's answer **with the footsteps held where
   they are** (a solve of its own, with its own budget) joins the candidates. Any
   answer but the solver's is reported as a fallback (``Solution.source``
   ``fallback:<candidate>``, ``fallback``, and the reason in ``message``: ``time
   budget spent``, ``bounds infeasible from this state``); a fallback never moves
   a footstep back to its plan (before, a stepping answer that broke a bound was
   replaced by the fixed MPC's with the footsteps reset to the plan).

Units: m, s, m/s, m/s², m/s³; world frame.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .footstep_reach import StepReach, com_reach_rows, reach_rows
from .footsteps import FootstepPlan
from .model import LipmModel
from .mpc import BOUND_TOLERANCE, RELIEF_THRESHOLD, SAME_COST, WalkingMpc
from .qp_solvers import HotDaqp, SoftRows, WorkingSetProxQp, daqp_available
from .settings import ControllerSettings
from .solution import Solution
from .support_polygon import MAX_EDGES, sole
from .timeline import FootGeometry, Timeline

#: The statuses of a stepping solve whose answer is the QP's optimum (ProxQP's working sets, or daqp certified).
SOLVED: tuple[str, ...] = ("PROXQP_SOLVED", "DAQP_SOLVED")
#: A footstep moved by more than this counts as adjusted (reports, ``steps_adjusted``), in m.
ADJUSTED_DISTANCE: float = 1e-3
#: Stepping stays under way while a footstep of the horizon is this far from its plan, in m.
STEPPING_DISTANCE: float = 1e-4
#: Excess of a reach row (m) past which a candidate does not meet it.
REACH_TOLERANCE: float = 1e-6
#: Share of the double support over which the weighted pair's weight goes from the sole left to the
#: sole landed (1: the ZMP reference's ramp; the ``ramp`` schedule of the stepping LP).
WEIGHT_TRANSFER: float = 1.0
#: Largest matrix :func:`_inverse_cholesky` factors by hand.
SMALL_CHOLESKY: int = 6
#: Decimals (of a second) to which :func:`hat_shape` rounds a step's duration: 1e-12 s.
SHAPE_DIGITS: int = 12
#: Weight of an adjustable footstep's squared move from where the last tick left it, per unit of
#: ``weight_footstep``: it damps a footstep swung out and back by a one-tick change of the constraints (with
#: ``jerk_limit: 30``, a near-infeasible tick moved a footstep still on the ground 0.28 m out and back; 0.15 m with
#: this weight; a push's first reaction, from the plan, pays it once).
FOOTSTEP_CHANGE_WEIGHT: float = 1.0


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
    """``plan`` with the sole centres ``positions`` (M, 2), in m (:meth:`FootstepPlan.with_positions
    <lipm_mpc_ros.footsteps.FootstepPlan.with_positions>`)."""
    return plan.with_positions(positions)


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


def hat_shape(plan: FootstepPlan, j: int) -> tuple:
    """What the hat of footstep ``j`` (>= 2) of ``plan`` (:func:`_hat`) depends on besides its touchdown ``t_j``
    (s): the time to the next touchdown (s) and the share of the sole the final stance keeps. Footsteps of the same
    shape have the same :class:`ReferenceSensitivity`, shifted by their touchdowns."""
    steps = plan.steps
    last = len(steps) - 1
    if j == last:
        return ("last",)
    # To SHAPE_DIGITS decimals: the touchdowns' own rounding (0.8 s steps: 0.7999999999999998, 0.8000000000000007)
    # does not make another shape; the shared hat's knot is then up to 1e-12 s off, which moves its references by
    # about 1e-12 s × 10 /s (the hat's slope, 1/ds) per metre of the footstep.
    return (round(steps[j + 1].t - steps[j].t, SHAPE_DIGITS), 0.5 if j == last - 1 else 0.0)


class ReferenceSensitivity:
    """The timeline references' change per metre of one footstep's coordinate (the same for x and y).

    A timeline of the hat-shaped ZMP change (:func:`_hat`), its knot times counted from the footstep's touchdown
    (:attr:`touchdown`): its closed forms are linear in the knots and zero where the change is zero, so its
    references are exactly the difference the moved footstep makes; and the same, shifted, for any footstep of the
    same :func:`hat_shape`.
    """

    def __init__(self, plan: FootstepPlan, j: int, ds: float, omega: float) -> None:
        times, values = _hat(plan, j, ds)
        knots = np.column_stack([values, np.zeros_like(values)])
        #: The footstep's touchdown (s): the hat's knot times are counted from it.
        self.touchdown = float(times[0])
        self._timeline = Timeline(np.array([-np.inf]), [None], times - self.touchdown, knots, omega)
        self.omega = omega

    def at(self, times: np.ndarray, touchdown: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """ZMP, CoM, CoM velocity (each (n,)) at ``times`` (s) and the final DCM at ``times[-1]``; ``touchdown``: that
        of another footstep of the same :func:`hat_shape` (s; default this one's)."""
        shift = self.touchdown if touchdown is None else touchdown
        zmp, com, velocity = self._timeline.references(np.asarray(times, dtype=float) - shift)
        return zmp[:, 0], com[:, 0], velocity[:, 0], float(com[-1, 0] + velocity[-1, 0] / self.omega)

    def stacked(self, times: np.ndarray, touchdowns: np.ndarray) -> np.ndarray:
        """(3N + 1, k): per footstep of this shape touching down at ``touchdowns`` (k,) (s), :meth:`at`'s ZMP, CoM
        velocity, CoM position at ``times`` (N,) (s) and final DCM, stacked in that order (one evaluation for all)."""
        N, k = len(times), len(touchdowns)
        values = self._timeline.reference_values((times[None, :] - touchdowns[:, None]).reshape(-1))
        values = values[:, :, 0].reshape(k, N, 3)                      # (k, N, [ZMP, CoM, CoM velocity])
        out = np.empty((3 * N + 1, k))
        out[:N], out[N:2 * N], out[2 * N:3 * N] = values[:, :, 0].T, values[:, :, 2].T, values[:, :, 1].T
        out[3 * N] = values[:, -1, 1] + values[:, -1, 2] / self.omega
        return out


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
    and :attr:`adapted_plan` is the plan as it will now be walked. ``hot_daqp``: as the fixed MPC's (False:
    the ProxQP working sets alone, in both MPCs).
    """

    def __init__(self, settings: ControllerSettings, clock: Callable[[], float] = time.perf_counter,
                 hot_daqp: bool = True) -> None:
        s = self.settings = settings
        #: The clock (s) that ``solver_time_budget`` is measured on: the deadline of each stepping solve is
        #: ``clock()`` at its start plus the budget (tests inject a fake one).
        self.clock = clock
        self.fixed = WalkingMpc(settings, hot_daqp=hot_daqp)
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
        c, N = self.cost, len(k)
        #: The tracking terms stacked in the order ZMP, CoM velocity, CoM position (N samples each), final DCM:
        #: their gradient maps (n, 3N + 1), weights (3N + 1,) and free responses (3N + 1, 3), so that a tick's
        #: footstep blocks are a few products (:meth:`_problem`).
        self._gradient_stack = np.hstack([c.zmp_gradient, c.velocity_gradient, c.position_gradient,
                                          c.dcm_gradient[:, None]])
        self._weight_stack = np.concatenate([np.full(N, s.weight_zmp), np.full(N, s.weight_com_velocity),
                                             np.full(N, s.weight_com_position), [s.weight_terminal_dcm]])
        self._free_stack = np.vstack([self._zmp_free, self._velocity_free, self._position_free, self._dcm_free])
        self.n = h.steps
        self.qp_phases = 0
        #: Solve the stepping QP at every tick with an adjustable footstep, even when the fixed-footstep plan
        #: keeps its margin (tests and benchmarks: how far the footstep cost lets a nominal walk move them).
        self.always_step = False
        #: The next :meth:`solve` runs the stepping QP even when the fixed-footstep plan keeps its margin
        #: (:meth:`request_step`); cleared by that solve.
        self.step_requested = False
        #: Time (s) the weighted pair takes to put all the weight on the landed sole (see the module doc).
        self.transfer_time = WEIGHT_TRANSFER * s.double_support_duration
        #: How far (m) the relieved stepping solve gives ``zmp_margin`` up (to ``zmp_margin_min``), when no
        #: footstep move keeps it (0: never).
        self.relief = s.zmp_margin - min(s.zmp_margin_min, s.zmp_margin)
        self._bounded = s.com_velocity_limit > 0 or s.com_acceleration_limit > 0 or s.jerk_limit > 0
        #: Weight (1/m²) of an adjustable footstep's squared move from where the last tick left it.
        self.change_weight = FOOTSTEP_CHANGE_WEIGHT * s.weight_footstep
        self._solver = WorkingSetProxQp(s.solver_eps_abs, s.solver_max_iterations, s.solver_time_budget,
                                        active_set_steps=False)  # its reduced problems are too large for them
        #: daqp hot-started on the whole stepping QP and certified (:class:`~lipm_mpc_ros.qp_solvers.HotDaqp`),
        #: tried before the working sets where daqp is installed; the relieved solve of a tick starts from the
        #: full-margin one's working set (same rows: only their bounds move), as the working sets do.
        self._hot: HotDaqp | None = HotDaqp() if hot_daqp and daqp_available() else None
        #: :meth:`_sole_set`'s sole sets per tuple of yaws (they depend on the settings' sole size only).
        self._sole_sets: dict[tuple[float, ...], tuple[np.ndarray, np.ndarray]] = {}
        #: :meth:`_sensitivities`' reference sensitivities per (:func:`hat_shape`, ω): shared by footsteps and plans.
        self._sensitivity: dict[tuple, ReferenceSensitivity] = {}
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the plan's adaptation and the warm starts."""
        self.fixed.reset()
        if getattr(self, "_hot", None) is not None:
            self._hot.reset()
        self._plan: FootstepPlan | None = None
        self._positions: np.ndarray | None = None      # (M, 2) adapted positions
        self._planned: np.ndarray | None = None
        self._at_plan = True
        self._adapted_plan: FootstepPlan | None = None
        self._max_adjustment = 0.0
        self._base: tuple[bytes, Timeline, FootstepPlan] | None = None
        self._base_plan: FootstepPlan | None = None  # the plan of the base timeline
        self._row_templates: dict = {}  # :meth:`_SteppingQp.whitened`'s row layout of the last tick
        self._layout: tuple[tuple, _RowLayout] | None = None  # :meth:`_row_layout`'s last (key, layout)
        self._stepping = False
        self._previous: tuple[float, np.ndarray] | None = None  # (t, jerks) of the last tick
        self._held: tuple[bytes, Timeline] | None = None  # the timeline of the footsteps where they were held
        self._reach: tuple[FootstepPlan, tuple[int, ...], tuple[np.ndarray, np.ndarray]] | None = None
        self._last_t = -np.inf

    def request_step(self) -> None:
        """Run the stepping QP at the next :meth:`solve` (if a footstep is adjustable then) even when the
        fixed-footstep plan keeps its margin: the stance cannot hold what was measured (a body's DCM error beyond the
        support polygon's room, handed to the reference by :meth:`~lipm_mpc_ros.controller.WalkingController.planning_state`).

        The fixed plan judges the state it plans from, a reference a body's measurement reaches gradually
        (``reference_blend``): from it, the plan kept its margin for 0.15-0.25 s after a push while the body's ankle
        held its ZMP at the toe, and the footstep moved only then, 0.1 s before touchdown, with the swing turned round
        at speed (G1 walking backward pushed 0.45 m/s along x: +0.107 m at the lock, landed 21 mm past it, a fall;
        requested: it moves from 2.30 s on, 0.3 s before touchdown, and the body walks on, docs/humanoid_body.md)."""
        self.step_requested = True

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
            self._max_adjustment = _largest_distance(self._positions - self._planned)
            self._adapted_plan = with_positions(self._plan, self._positions) if self._max_adjustment > 0 else self._plan
        return self._adapted_plan

    @property
    def max_adjustment(self) -> float:
        """Largest distance of an adapted footstep from its plan, in m."""
        if self._positions is None:
            return 0.0
        self.adapted_plan  # noqa: B018 (computes it with the plan)
        return self._max_adjustment

    def _adopt(self, plan: FootstepPlan) -> None:
        self.reset()
        self._plan = plan
        self._planned = np.array([s.position for s in plan.steps])
        self._positions = self._planned.copy()
        #: Whether every footstep is at its plan (:attr:`_positions` equals :attr:`_planned`).
        self._at_plan = True
        self._phase_starts, self._phase_list = _phases(plan, self.geometry.double_support_duration)
        self._touchdowns = np.array([s.t for s in plan.steps])
        self._touchdown_list = self._touchdowns.tolist()  # (the same floats: a tick's comparisons, without numpy's)
        #: Per phase of :func:`_phases` its feet (len(plan) where a phase has one), and the sole sets of the
        #: phases used so far (:meth:`_phase_table`).
        self._phase_feet = np.full((len(self._phase_list), 2), len(plan.steps))
        for k, (_, feet, _) in enumerate(self._phase_list):
            self._phase_feet[k, :len(feet)] = feet
        self._table = _PhaseTable.empty(len(self._phase_list))
        #: The support polygons of this plan's phases built so far, per (phase, its soles' positions).
        self._polygons: dict[tuple[int, bytes], object] = {}

    def _timeline_at(self, plan: FootstepPlan, positions: np.ndarray, timeline: Timeline) -> Timeline:
        """The timeline of ``plan`` (this plan with the footsteps at ``positions`` (M, 2), m), its support polygons
        shared (:class:`_SharedPolygons`) with every timeline this method built for the plan and with ``timeline``
        (the plan's own) where the phase's soles are where they were: a footstep that lands away from its plan
        rebuilds the polygons of its own phases only (all of them, 0.6-0.9 ms at that tick, before)."""
        planned = timeline if timeline.plan is self._plan and timeline.geometry == self.geometry else None
        # The timeline of the plan this MPC last built one for (its horizon's phases built: the newest), else the
        # plan's own: the phases whose soles did not move are copied from it (Timeline.moved).
        source = self._base[1] if self._base is not None else planned
        if source is not None and source.geometry == self.geometry and source.omega == timeline.omega:
            built = source.moved(plan)
        else:
            built = Timeline.from_plan(plan, self.geometry, timeline.omega)
        built.polygons = _SharedPolygons(built.polygons, self._polygons, self._phase_feet, positions,
                                         self._planned, planned)
        return built

    def _base_timeline(self, timeline: Timeline, adjustable: list[int]) -> tuple[Timeline, np.ndarray]:
        """The timeline with the fixed footsteps where they are and the adjustable ones at their plan."""
        base = self._positions.copy()
        base[adjustable] = self._planned[adjustable]
        if _same(base, self._planned):
            self._base_plan = self._plan
            return timeline, base
        key = base.tobytes()
        if self._base is None or self._base[0] != key:
            plan = with_positions(self._plan, base)
            self._base = (key, self._timeline_at(plan, base, timeline), plan)
        self._base_plan = self._base[2]
        return self._base[1], base

    # ------------------------------------------------------------------ solve
    def solve(self, t: float, state: np.ndarray, timeline: Timeline) -> SteppingSolution:
        """Plan from ``state`` (3, 2) = [c, c', c''] × (x, y) at ``t`` (s) on ``timeline`` (its plan's footsteps may move)."""
        start = self.clock()
        s = self.settings
        plan = timeline.plan
        if plan is None:
            self._plan = None
            return self._wrap(self.fixed.solve(t, state, timeline), ())
        if plan is not self._plan or t < self._last_t:
            self._adopt(plan)
        self._last_t = t
        end = t + self._sample_offsets[-1]
        touchdowns, lock = self._touchdown_list, t + s.step_adjustment_lock
        adjustable = [j for j in range(2, len(touchdowns)) if lock < touchdowns[j] <= end]
        if self._at_plan:  # every footstep at its plan (most ticks): the plan's own timeline, nothing moved
            base_timeline, base = timeline, self._planned
            self._base_plan = self._plan
            self._stepping = False
        else:
            base_timeline, base = self._base_timeline(timeline, adjustable)
            if adjustable:
                moved = _largest_distance(self._positions[adjustable] - self._planned[adjustable])
                self._stepping = moved > STEPPING_DISTANCE
            else:
                self._stepping = False
        fixed_solution = None
        requested, self.step_requested = self.step_requested, False
        if (not self._stepping or not adjustable) and not ((self.always_step or requested) and adjustable):
            fixed_solution = self.fixed.solve(t, state, base_timeline)
            self.qp_phases = self.fixed.qp_phases
            keeps = (fixed_solution.source == "unconstrained"
                     or (fixed_solution.max_violation <= RELIEF_THRESHOLD
                         and fixed_solution.margin >= s.zmp_margin - 1e-12))
            if keeps and adjustable and base_timeline is not timeline:
                # A footstep landed away from its plan: the planned next ones may be out of its reach.
                A_reach, b_reach = self._reach_rows(adjustable, t, state)
                keeps = float((A_reach @ base[adjustable].reshape(-1) - b_reach).max()) <= REACH_TOLERANCE
            if keeps or not adjustable:
                if not self._at_plan and not _same(self._positions[adjustable], self._planned[adjustable]):
                    self._positions[adjustable] = self._planned[adjustable]
                    self._adapted_plan = None
                    self._at_plan = _same(self._positions, self._planned)
                self._previous = (t, fixed_solution.jerks.copy())
                return self._wrap(fixed_solution, ())
        solution = self._solve_stepping(t, state, base_timeline, base, adjustable, fixed_solution, start)
        return solution

    def _reach_rows(self, adjustable: list[int], t: float, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`~lipm_mpc_ros.footstep_reach.reach_rows` of the base plan (kept while it and ``adjustable`` stay),
        then, with ``com_reach_length`` or ``com_reach_width``, the
        :func:`~lipm_mpc_ros.footstep_reach.com_reach_rows` around the CoM at each touchdown (:meth:`_com_at`)."""
        key = tuple(adjustable)
        if self._reach is None or self._reach[0] is not self._base_plan or self._reach[1] != key:
            self._reach = (self._base_plan, key, reach_rows(self._base_plan, adjustable, self.reach))
        s = self.settings
        if not adjustable or not (s.com_reach_length > 0.0 or s.com_reach_width > 0.0):
            return self._reach[2]
        com = self._com_at(t, state, self._touchdowns[adjustable])
        A_com, b_com = com_reach_rows(self._base_plan, adjustable, com, s.com_reach_length, s.com_reach_width)
        A, b = self._reach[2]
        return np.vstack([A, A_com]), np.concatenate([b, b_com])

    def _com_at(self, t: float, state: np.ndarray, times: np.ndarray) -> np.ndarray:
        """The CoM (len(times), 2), m, at ``times`` (s, within the horizon) from ``state`` at ``t`` under the last
        tick's jerks, shifted to now (none yet: no jerk); linear between the horizon's interval ends."""
        jerks = self._shift(t) if self._previous is not None else np.zeros((self.n, 2))
        ends = self.horizon.states(state, jerks)[:, 0, :]
        clock = np.concatenate([[t], t + self.fixed.point_offsets])  # horizon.offsets, computed once
        com = np.vstack([state[0], ends])
        return np.column_stack([np.interp(times, clock, com[:, axis]) for axis in range(2)])

    def _wrap(self, solution: Solution, adjusted: tuple[int, ...]) -> SteppingSolution:
        """``solution`` as a :class:`SteppingSolution` with the footsteps as they now are: its fields copied one by
        one (a nominal tick's: 3.5 µs; 5.1 through ``__init__`` by keyword)."""
        wrapped = object.__new__(SteppingSolution)
        for name in Solution.__slots__:
            setattr(wrapped, name, getattr(solution, name))
        wrapped.adapted_plan, wrapped.max_adjustment, wrapped.adjusted = (self.adapted_plan, self.max_adjustment,
                                                                          adjusted)
        return wrapped

    def _sensitivities(self, adjustable: list[int], times: np.ndarray, omega: float) -> np.ndarray:
        """(3N + 1, m): the ZMP, CoM velocity, CoM position (N samples each) and final-DCM changes per metre of
        each adjustable footstep (the stacked order of :meth:`_problem`)."""
        N = len(times)
        stacked = np.empty((3 * N + 1, len(adjustable)))
        shapes: dict[tuple, list[int]] = {}
        for k, j in enumerate(adjustable):
            shapes.setdefault((hat_shape(self._plan, j), omega), []).append(k)
        for key, columns in shapes.items():  # one evaluation per shape (the footsteps of a regular plan share one)
            sensitivity = self._sensitivity.get(key)
            if sensitivity is None:  # kept per shape for every plan (a new one cost about 170 µs at its tick)
                sensitivity = reference_sensitivity(self._plan, adjustable[columns[0]],
                                                    self.geometry.double_support_duration, omega)
                if len(self._sensitivity) >= POLYGON_CACHE:
                    self._sensitivity.pop(next(iter(self._sensitivity)))
                self._sensitivity[key] = sensitivity
            touchdowns = self._touchdowns[[adjustable[k] for k in columns]]
            if len(columns) == len(adjustable):
                return sensitivity.stacked(times, touchdowns)
            stacked[:, columns] = sensitivity.stacked(times, touchdowns)
        return stacked

    def _sole_set(self, feet: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Normals (E, 2) of the union of the soles ``feet`` (at the origin, planned yaws) and each sole's
        support values along them (len(feet), E): the Minkowski combination's half-planes.

        Kept per tuple of the soles' yaws (rad), for every plan this MPC walks (the sole size is its settings'):
        a footstep entering the horizon of a plan whose soles share a few headings (a straight walk: one) finds
        its phase's set built (about 90 µs each, on the tick the footstep entered, before)."""
        yaws = tuple(self._plan.steps[f].yaw for f in feet)
        found = self._sole_sets.get(yaws)
        if found is None:
            s = self.settings
            polygons = [sole(0.0, 0.0, yaw, s.foot_length, s.foot_width) for yaw in yaws]
            normals = np.unique(np.round(np.vstack([q.normals for q in polygons]), 12), axis=0)
            support = np.array([(normals @ q.vertices.T).max(axis=1) for q in polygons])
            if len(self._sole_sets) >= POLYGON_CACHE:
                self._sole_sets.pop(next(iter(self._sole_sets)))
            found = self._sole_sets[yaws] = (normals, support)
        return found

    def _phase_table(self, phases: np.ndarray) -> _PhaseTable:
        """:class:`_PhaseTable` of the plan with the phases ``phases`` (indices of :func:`_phases`) filled in."""
        table = self._table
        missing = phases[~table.built[phases]]
        for ph in (np.unique(missing) if len(missing) else ()):
            kind, feet, touchdown = self._phase_list[ph]
            normals, support = self._sole_set(feet)
            E = len(normals)
            table.double[ph] = kind != "single"
            table.final[ph] = kind == "final"
            table.touchdown[ph] = touchdown
            table.normals[ph, :E] = normals
            table.support[ph, :len(feet), :E] = support
            table.edges[ph, :E] = True
            table.built[ph] = True
        return table

    def _rows(self, t: float, state: np.ndarray, timeline: Timeline, base: np.ndarray, adjustable: list[int],
              spare: int = 0):
        """ZMP rows over [w_x, w_y, d] (R, 2n + 2m) at ``zmp_margin``, their slack index (R,) and right-hand sides
        (R,): per phase of the timing model, the points in it at once (grouped by phase, not in time order).
        ``spare``: zero rows appended to the rows' array (the QP's other rows, written in place).

        A point in a phase with an adjustable sole gets the rows of the phase's sole set (:meth:`_sole_set`, the
        weighted pair in double support), any other point the timeline's own rows (padding rows, at infinite
        offsets, left out). Vectorized over the points on :class:`_PhaseTable` (every point as
        :data:`~lipm_mpc_ros.support_polygon.MAX_EDGES` candidate rows, the phases' sole sets padded)."""
        n = self.n
        points = self.fixed.constraint_points(t, timeline)
        m2 = 2 * len(adjustable)
        margin = self.settings.zmp_margin
        phase = np.searchsorted(self._phase_starts, points.times, "right") - 1
        layout = self._row_layout(phase, np.isfinite(points.offsets), adjustable)
        offsets = points.offsets - margin                                  # (P, E)
        moving = layout.moving
        # (take on the flattened arrays: the same gathers as [owner, edge], at a fraction of their cost)
        row_normals = points.normals.reshape(-1, 2).take(layout.flat, 0)
        if len(moving):
            share = np.zeros(len(moving))                                  # the landed sole's weight
            double = layout.double
            if len(double):
                since = points.times[moving[double]] - layout.touchdown
                ramp = (np.minimum(np.maximum(since / self.transfer_time, 0.0), 1.0) if self.transfer_time > 0
                        else 1.0)
                share[double] = np.where(layout.final, 0.5 * ramp, ramp)
            weights = np.empty((len(moving), 2))                           # (k, 2): (1, 0) in single support
            weights[:, 0], weights[:, 1] = 1.0 - share, share
            soles = base[layout.sole_feet]                                 # (k, 2 feet, 2)
            centre = weights[:, :1] * soles[:, 0] + weights[:, 1:] * soles[:, 1]
            sole_normals, support = layout.normals, layout.support         # (k, E, 2), (k, 2, E)
            moved = (weights[:, :1] * support[:, 0] + weights[:, 1:] * support[:, 1]
                     + (centre[:, :1] * sole_normals[:, :, 0] + centre[:, 1:] * sole_normals[:, :, 1]) - margin)
            offsets[moving] = np.where(layout.edges, moved, np.inf)
            row_normals[layout.moving_rows] = layout.moving_normals
        row_offsets = offsets.reshape(-1).take(layout.flat)
        count = len(layout.flat)
        block = np.zeros((count + spare, 2 * n + m2))
        basis = points.basis.take(layout.owner, 0)
        block[:count, :n] = row_normals[:, :1] * basis
        block[:count, n:2 * n] = row_normals[:, 1:] * basis
        # The footsteps' columns: -(weight of the sole) × normal, for each adjustable sole of a moving point.
        r, first, sole_weight = layout.footstep_columns
        if len(r):
            w = -weights.reshape(-1).take(sole_weight)[:, None] * row_normals[r]
            flat = block.reshape(-1)
            flat[first] = w[:, 0]
            flat[first + 1] = w[:, 1]
        free = points.state.take(layout.owner, 0) @ state  # (R, 2): the ZMP's free response at each row's point
        bounds = row_offsets - np.einsum("rd,rd->r", row_normals, free)
        return block, points.slack.take(layout.owner), bounds

    def _row_layout(self, phase: np.ndarray, finite: np.ndarray, adjustable: list[int]) -> _RowLayout:
        """:class:`_RowLayout` of the points in the phases ``phase`` (P,) whose timeline rows are ``finite`` (P, E),
        with the footsteps ``adjustable``: kept while they stay (about ten ticks at a time: a point changes phase,
        or a phase change enters an interval, every 0.1 s of a 10 ms tick; per plan)."""
        key = (phase.tobytes(), finite.tobytes(), tuple(adjustable))
        if self._layout is not None and self._layout[0] == key:
            return self._layout[1]
        n = self.n
        feet = self._phase_feet[phase]                                    # (P, 2), M where a phase has one foot
        column = np.full(len(self._touchdowns) + 1, -1)
        column[adjustable] = np.arange(len(adjustable))
        foot_column = column[feet]                                         # (P, 2): the feet's variables, or -1
        on_moving = (foot_column >= 0).any(axis=1)                         # (P,): a point with an adjustable sole
        moving = np.flatnonzero(on_moving)
        real = finite.copy()
        if len(moving):
            ph = phase[moving]
            table = self._phase_table(ph)
            double = np.flatnonzero(table.double[ph])
            touchdown, final = table.touchdown[ph[double]], table.final[ph[double]]
            sole_feet = np.minimum(feet[moving], len(self._touchdowns) - 1)
            normals, support, edges = table.normals[ph], table.support[ph], table.edges[ph]
            real[moving] = edges
        else:
            empty = np.zeros(0, dtype=int)
            double, touchdown, final, sole_feet = empty, np.zeros(0), np.zeros(0, dtype=bool), empty
            normals, support, edges = np.zeros((0, MAX_EDGES, 2)), np.zeros((0, 2, MAX_EDGES)), real[:0]
        order = np.argsort(phase, kind="stable")                           # grouped by phase, points in order
        point, edge = np.nonzero(real[order])                              # the real rows, point by point
        owner = order[point]
        rows = np.flatnonzero(on_moving[owner])
        k = (np.cumsum(on_moving) - 1)[owner[rows]]                        # each moving row's point, in moving
        # The footstep columns (row, flat index of its x column in the rows' array, flat index of the sole's weight
        # in the (k, 2) weights) of each adjustable sole slot of a moving point's rows, slot 0's first.
        columns = [np.zeros(0, dtype=int)] * 3
        if len(moving):
            c = foot_column[owner[rows]]                                   # (rows, 2 slots)
            slot, on = np.nonzero(c.T >= 0)
            width = 2 * n + 2 * len(adjustable)
            columns = [rows[on], rows[on] * width + 2 * n + 2 * c[on, slot], 2 * k[on] + slot]
        layout = _RowLayout(moving, double, touchdown, final, sole_feet, normals, support, edges, owner,
                            owner * finite.shape[1] + edge, rows, normals[k, edge[rows]], tuple(columns))
        self._layout = (key, layout)
        return layout

    def _solve_stepping(self, t, state, timeline, base, adjustable, fixed_solution, start) -> SteppingSolution:
        """The stepping QP under its deadline, then the best checked candidate (see the module doc)."""
        s, n = self.settings, self.n
        clock = self.clock
        m = len(adjustable)
        held = self._positions[adjustable] - base[adjustable]          # (m, 2): the footsteps where they are now
        problem = self._problem(t, state, timeline, base, adjustable, held)
        x, status, iterations, qp_time = self._run(problem)
        late = qp_time - s.solver_time_budget  # s past the deadline (> 0: the last round ended after it)
        phases = 1
        candidates: list[tuple[str, np.ndarray, np.ndarray]] = []   # (name, jerks (n, 2), d (m, 2))
        if (self.relief > 0
                and (x is None or status not in SOLVED
                     or float(x[2 * n + 2 * m:].max(initial=0.0)) > RELIEF_THRESHOLD)):
            # No footstep move within reach keeps zmp_margin (the converged full-margin plan needs its slacks), or
            # the solve failed, for time too (a push on a loaded machine: the relieved problem, warm-started from the
            # full-margin rows, is the one most likely to settle): the margin is relieved to zmp_margin_min, in a
            # solve with a budget of its own.
            if x is not None:
                candidates.append(("fallback:full_margin", problem.jerks(x), problem.deviations(x)))
            problem = problem.relieved(self.relief)
            x, status, more, seconds = self._run(problem, self._solver.active)
            iterations += more
            qp_time += seconds
            late = max(late, seconds - s.solver_time_budget)
            phases = 2
        solved = status in SOLVED

        # ---- candidates (name, jerks (n, 2), d (m, 2)), judged by their true cost with the least slacks
        if x is not None:
            candidates.insert(0, ("proxqp_stepping" if solved else "fallback:proxqp_stepping_iterate",
                                  problem.jerks(x), problem.deviations(x)))
        if self._previous is not None and self._previous[0] <= t:
            candidates.append(("fallback:shifted", self._shift(t), held))
        candidates.append(("fallback:unconstrained", problem.unconstrained(held), held))
        if fixed_solution is not None:  # already solved this tick (footsteps within STEPPING_DISTANCE of held)
            candidates.append(("fallback:fixed_footsteps", fixed_solution.jerks, np.zeros((m, 2))))
        checked = self._check_all(problem, state, candidates)
        qp_ok = candidates[0][0] == "proxqp_stepping" and bool(checked.feasible[0])
        if not qp_ok and fixed_solution is None:
            # The QP's answer is missing, unconverged or breaks a constraint: the fixed-footstep MPC (a solve of its
            # own, with its own budget) with the footsteps held where they are, never moved back to the plan.
            fixed_solution = self.fixed.solve(t, state, self._held_timeline(timeline, base, adjustable))
            candidates.append(("fallback:fixed_footsteps", fixed_solution.jerks, held))
            checked = checked.joined(self._check_all(problem, state, candidates[-1:]))
        feasible, reach_ok, merits = checked.feasible, checked.reach_ok, checked.merits
        infeasible_bounds = False
        if feasible.any():
            best = int(np.argmin(np.where(feasible, merits, np.inf)))
            if qp_ok and merits[0] <= merits[best] + SAME_COST * abs(merits[best]):
                best = 0
        elif reach_ok.any():
            # No candidate meets the optional bounds from this state: the one that breaks them least.
            infeasible_bounds = True
            best = int(np.argmin(np.where(reach_ok, checked.bound_excess, np.inf)))
        else:
            # No candidate keeps the reach (the plan is out of reach of a landed footstep and the QP failed):
            # the first candidate's jerks with its footsteps pulled back into the reach box by least squares.
            name0, jerks0, d0 = candidates[0]
            d_fix = _into_rows(problem.A_reach, problem.b_reach, d0.reshape(-1)).reshape(m, 2)
            candidates.append((f"fallback:{name0.split(':')[-1]}_reach_projected", jerks0, d_fix))
            checked = checked.joined(self._check_all(problem, state, candidates[-1:]))
            best = len(candidates) - 1
        name, _, d_best = candidates[best]
        jerks, slack, merit = checked.jerks[best], checked.slacks[best], float(checked.merits[best])
        self._positions[adjustable] = base[adjustable] + d_best
        self._adapted_plan = None
        self._at_plan = _same(self._positions, self._planned)
        self._previous = (t, jerks.copy())
        moves = _distances(d_best)
        self._stepping = bool(m) and float(moves.max()) > STEPPING_DISTANCE
        self.qp_phases = (self.fixed.qp_phases if fixed_solution is not None else 0) + phases
        states = self.horizon.states(state, jerks)[self.horizon.samples]
        zmp = states[:, 0] + self.model.zmp_row[2] * states[:, 2]
        margin = s.zmp_margin - problem.relief
        message = (f"{status}, {iterations} iterations, {qp_time * 1e3:.2f} ms of {s.solver_time_budget * 1e3:.2f} ms;"
                   f" footsteps {adjustable} moved by {moves.round(4).tolist()} m")
        if problem.relief > 0:
            message = f"margin relieved to {margin * 1e3:.1f} mm; {message}"
        if "TIME_BUDGET" in status:
            message += "; time budget spent"
        elif late > 0:
            message += f"; {late * 1e3:.2f} ms past the deadline"
        if infeasible_bounds:
            message += f"; bounds infeasible from this state (best plan {checked.bound_excess[best] * 100:.3g} % over)"
        if name != "proxqp_stepping":
            message += f"; applied {name.split(':', 1)[-1]} (cost {merit:.6g})"
        fallback = name != "proxqp_stepping" or infeasible_bounds
        return SteppingSolution(  # (directly: not a Solution copied into one by _wrap)
            jerk=jerks[0].copy(), times=problem.times, states=states, zmp=zmp, source=name, fallback=fallback,
            iterations=iterations, solve_time=clock() - start,
            qp_time=qp_time + (fixed_solution.qp_time if fixed_solution is not None else 0.0),
            max_violation=float(slack.max(initial=0.0)), objective=merit, message=message,
            jerks=jerks, margin=margin, adapted_plan=self.adapted_plan, max_adjustment=self.max_adjustment,
            adjusted=tuple(adjustable),
        )

    def _problem(self, t, state, timeline, base, adjustable, held) -> _SteppingQp:
        """The stepping QP of this tick (see the module doc), dense; ``held`` (m, 2): the adjustable footsteps'
        deviations from the plan as the last tick left them."""
        s, n = self.settings, self.n
        m = len(adjustable)
        times = t + self._sample_offsets
        zmp_ref, com_ref, velocity_ref = timeline.references(times)
        dcm_ref = com_ref[-1] + velocity_ref[-1] / timeline.omega
        # The tracking terms stacked (ZMP, CoM velocity, CoM position, final DCM; see __init__): references
        # (3N + 1, 2) and their change per metre of each adjustable footstep (3N + 1, m).
        refs = np.concatenate([zmp_ref, velocity_ref, com_ref, dcm_ref[None]])
        G = self._sensitivities(adjustable, times, timeline.omega)
        weighted = self._weight_stack[:, None] * G
        # Jerk block (whitened: identity) and the coupling jerks × footsteps, per axis the same.
        H_up = -(self._gradient_stack @ G)                             # (n, m)
        H_wp = self.basis.T @ H_up                                     # whitened
        H_pp = G.T @ weighted + (s.weight_footstep + self.change_weight) * np.eye(m)
        g_u = self.cost.state_gradient @ state - self._gradient_stack @ refs  # (n, 2): CondensedCost.gradient
        g_w = self.basis.T @ g_u
        g_p = -(weighted.T @ (self._free_stack @ state - refs))       # (m, 2)
        # Deviation from the *plan* (base = plan for the adjustable ones): footstep cost at d = 0 is 0.
        A_reach, b_reach = self._reach_rows(adjustable, t, state)
        limit_rows, limit_bounds = self._limit_rows(state)
        n_reach = len(A_reach)
        rows, slack_index, zmp_bounds = self._rows(t, state, timeline, base, adjustable, n_reach + len(limit_bounds))
        core = 2 * n + 2 * m
        H = np.zeros((core, core))
        H.ravel()[:2 * n * (core + 1):core + 1] = 1.0  # the whitened jerks' identity
        for axis in range(2):  # the footsteps' x (then y) columns 2n + axis, 2n + axis + 2, ...
            w_cols, d_cols = slice(axis * n, (axis + 1) * n), slice(2 * n + axis, None, 2)
            H[w_cols, d_cols] = H_wp
            H[d_cols, w_cols] = H_wp.T
            H[d_cols, d_cols] = H_pp
        g = np.empty(core)
        g[:n], g[n:2 * n] = g_w[:, 0], g_w[:, 1]
        g[2 * n::2], g[2 * n + 1::2] = (g_p[:, 0] - self.change_weight * held[:, 0],
                                        g_p[:, 1] - self.change_weight * held[:, 1])
        b_reach = b_reach - A_reach @ base[adjustable].reshape(-1)
        n_zmp = len(slack_index)
        rows[n_zmp:n_zmp + n_reach, 2 * n:] = A_reach
        if len(limit_bounds):
            rows[n_zmp + n_reach:, :2 * n] = limit_rows
        upper = np.concatenate([zmp_bounds, b_reach, limit_bounds])
        return _SteppingQp(times, H, g, self.fixed.slack_weights, rows, upper, n_zmp, slack_index, 0.0, A_reach,
                           b_reach, n, m, self.basis, self._unwhiten, templates=self._row_templates)

    def _limit_rows(self, state: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
        """The optional bounds (jerk, velocity, acceleration) as hard rows ``L w <= b`` over the whitened jerks
        ``[w_x, w_y]`` (the fixed MPC's rows: the stepping QP has the same jerks and whitening), or (None, (0,))."""
        rows = self.fixed._limit_rows[0]
        if rows is None:
            return None, np.zeros(0)
        return rows, self.fixed._row_bounds(state, np.zeros(0))

    def _check_all(self, problem: _SteppingQp, state: np.ndarray, candidates) -> _Checks:
        """Each of ``candidates`` (name, jerks (n, 2), d (m, 2)) checked, all at once: its jerks (clipped to
        ``jerk_limit``), its true cost with the least relief and slacks, and whether it keeps the reach and the optional
        bounds."""
        jerks = np.stack([c[1] for c in candidates])                   # (K, n, 2)
        d = np.stack([c[2] for c in candidates]).reshape(len(candidates), -1)
        limit = self.settings.jerk_limit
        if limit > 0:
            np.clip(jerks, -limit, limit, out=jerks)
        merits, slacks = problem.merits(jerks, d)
        reach = problem.reach_excesses(d) <= REACH_TOLERANCE
        excess = self.fixed._bound_excesses(jerks, state) if self._bounded else np.full(len(candidates), -np.inf)
        return _Checks(jerks, merits, slacks, reach, excess, reach & (excess <= BOUND_TOLERANCE))

    def _run(self, problem: _SteppingQp, warm_start: tuple[np.ndarray, np.ndarray] | None = None,
             ) -> tuple[np.ndarray | None, str, int, float]:
        """One solve of ``problem``, whitened (:meth:`_SteppingQp.whitened`): daqp hot-started
        (:class:`~lipm_mpc_ros.qp_solvers.HotDaqp`, certified; status ``DAQP_SOLVED``) where installed, else or
        where it is not certified :class:`~lipm_mpc_ros.qp_solvers.WorkingSetProxQp`, until solved,
        ``solver_max_iterations`` (each; daqp's steps are not counted in the iterations returned) or its deadline,
        ``solver_time_budget`` from now on :attr:`clock` (none of the solver's rounds or ProxQP calls starts past
        it; past it before the solver starts, it does not run).

        Returns (x = [w, d, s] or None if it did not run or gave no finite point, status, iterations, the
        solve's time on :attr:`clock` in s); status ``TIME_BUDGET``: the deadline passed before the solver ran.
        """
        clock = self.clock
        start = clock()
        deadline = start + self.settings.solver_time_budget
        rows, gradient, bound, transform = problem.whitened()
        remaining = deadline - clock()
        if remaining <= 0.0:
            return None, "TIME_BUDGET", 0, clock() - start
        core = len(gradient)
        hot = None
        if self._hot is not None:
            # daqp from its last working set on this margin's QP, certified; the working sets where it is not.
            hot, multipliers = self._hot.solve(rows, gradient, bound, deadline, clock,
                                               self.settings.solver_max_iterations)
            if hot.solved or hot.status.endswith("TIME_BUDGET"):
                if hot.solved:
                    self._solver.adopt(hot.x[:core], multipliers)
                x = np.concatenate([transform @ hot.x[:core], hot.x[core:]])
                # daqp's steps are active-set steps: capped by solver_max_iterations, not counted as iterations
                # (the fixed MPC's convention).
                return ((x if np.all(np.isfinite(x)) else None), "DAQP_SOLVED" if hot.solved else hot.status,
                        0, clock() - start)
            remaining = deadline - clock()
        start_rows = np.flatnonzero(rows.product(-gradient) - bound > 0.0)  # every row the unconstrained optimum breaks
        if not len(start_rows) and (warm_start is None or not len(warm_start[0])):
            # The unconstrained optimum (v = -gradient, no slack) meets every row: it is the QP's optimum.
            return np.concatenate([transform @ -gradient, np.zeros(rows.n_slacks)]), "PROXQP_SOLVED", 0, clock() - start
        # The solver reads the wall clock: the same deadline, as a time.perf_counter time.
        result = self._solver.solve(rows, gradient, bound, start_rows, time.perf_counter() + remaining, warm_start)
        x = np.concatenate([transform @ result.x[:core], result.x[core:]])
        status = "PROXQP_SOLVED" if result.solved else result.status
        return (x if np.all(np.isfinite(x)) else None), status, result.iterations, clock() - start

    def _held_timeline(self, timeline: Timeline, base: np.ndarray, adjustable: list[int]) -> Timeline:
        """The timeline with every footstep where it is now (``timeline``: the base one, adjustable at their plan)."""
        if _same(self._positions[adjustable], base[adjustable]):
            return timeline
        key = self._positions.tobytes()
        if self._held is None or self._held[0] != key:
            plan = with_positions(self._plan, self._positions)
            self._held = (key, self._timeline_at(plan, self._positions, timeline))
        return self._held[1]

    def _shift(self, t: float) -> np.ndarray:
        t_prev, jerks = self._previous
        starts = self.fixed._interval_starts  # horizon.starts, computed once
        index = np.searchsorted(t_prev + starts, t + starts + 1e-9, side="right") - 1
        return jerks[np.minimum(np.maximum(index, 0), len(jerks) - 1)]  # (np.clip costs twice as much)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``a`` and ``b``, two arrays of one shape, are equal (``np.array_equal``'s answer without its checks:
    3.3 µs instead of 4.7 on a plan's positions)."""
    return bool((a == b).all())


def _distances(d: np.ndarray) -> np.ndarray:
    """Length (k,) of each of the vectors ``d`` (k, 2) (``np.linalg.norm(d, axis=1)``, the same numbers, at a third of
    its cost on a few rows)."""
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def _largest_distance(d: np.ndarray) -> float:
    """The longest of the vectors ``d`` (k, 2) (0 without any)."""
    return float(_distances(d).max(initial=0.0))


def _inverse_cholesky(S: np.ndarray) -> np.ndarray:
    """``L⁻¹`` (lower triangular) with ``S = L Lᵀ`` (Cholesky) for a small positive definite ``S`` (m, m): by
    hand for m <= :data:`SMALL_CHOLESKY` (numpy's two LAPACK calls cost 25 µs on 2 × 2 to 6 × 6), else numpy."""
    m = len(S)
    if m > SMALL_CHOLESKY:
        return np.linalg.inv(np.linalg.cholesky(S))
    a = S.tolist()
    L = [[0.0] * m for _ in range(m)]
    for i in range(m):
        for j in range(i + 1):
            total = a[i][j] - sum(L[i][k] * L[j][k] for k in range(j))
            if i == j:
                if not total > 0.0:
                    raise np.linalg.LinAlgError("Matrix is not positive definite")
                L[i][i] = math.sqrt(total)
            else:
                L[i][j] = total / L[j][j]
    inverse = [[0.0] * m for _ in range(m)]
    for i in range(m):  # forward substitution, column by column of the identity
        inverse[i][i] = 1.0 / L[i][i]
        for j in range(i):
            inverse[i][j] = -sum(L[i][k] * inverse[k][j] for k in range(j, i)) / L[i][i]
    return np.array(inverse)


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


#: Support polygons kept per plan by :class:`_SharedPolygons` (the oldest go first).
POLYGON_CACHE: int = 512


class _SharedPolygons(Sequence):
    """The support polygons of a timeline of a plan with moved footsteps (:meth:`SteppingMpc._timeline_at`): phase
    ``k``'s is the one already built for the same soles at the same positions (the plan's own timeline's where they
    are at their plan, else ``cache``, which it fills), built by ``built`` (the timeline's own, lazy) otherwise.
    The same polygon as the timeline would build: it depends only on its soles' positions, yaws and size."""

    def __init__(self, built: Sequence, cache: dict, phase_feet: np.ndarray, positions: np.ndarray,
                 planned: np.ndarray, planned_timeline: Timeline | None) -> None:
        self._built, self._cache, self._feet = built, cache, phase_feet
        self._positions = np.concatenate([positions, np.zeros((1, 2))])  # phase_feet's padding: a fixed point
        at_plan = np.concatenate([np.all(positions == planned, axis=1), [True]])
        self._phase_at_plan = at_plan[phase_feet].all(axis=1).tolist()  # per phase: both its soles at their plan
        self._planned = planned_timeline

    def __len__(self) -> int:
        return len(self._built)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = k if k >= 0 else k + len(self)
        if self._planned is not None and self._phase_at_plan[k]:
            return self._planned.polygons[k]
        key = (k, self._positions[self._feet[k]].tobytes())
        polygon = self._cache.get(key)
        if polygon is None:
            polygon = self._built[k]
            if len(self._cache) >= POLYGON_CACHE:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = polygon
        return polygon


@dataclass(frozen=True)
class _PhaseTable:
    """The sole sets of a plan's phases (:meth:`SteppingMpc._sole_set`), padded to
    :data:`~lipm_mpc_ros.support_polygon.MAX_EDGES` edges, for :meth:`SteppingMpc._rows`: per phase whether it is
    double support (the weighted pair: ``final`` the final stance's), its touchdown (s), the union of its soles'
    normals (E, 2; zero padding), each sole's support values along them (2, E; m) and which edges are real."""

    built: np.ndarray
    double: np.ndarray
    final: np.ndarray
    touchdown: np.ndarray
    normals: np.ndarray
    support: np.ndarray
    edges: np.ndarray

    @classmethod
    def empty(cls, phases: int) -> _PhaseTable:
        return cls(np.zeros(phases, dtype=bool), np.zeros(phases, dtype=bool), np.zeros(phases, dtype=bool),
                   np.zeros(phases), np.zeros((phases, MAX_EDGES, 2)), np.zeros((phases, 2, MAX_EDGES)),
                   np.zeros((phases, MAX_EDGES), dtype=bool))


@dataclass(frozen=True)
class _RowLayout:
    """What :meth:`SteppingMpc._rows` builds of a tick's rows that depends only on which phase each constraint point
    is in, which of the timeline's rows are real and which footsteps are adjustable
    (:meth:`SteppingMpc._row_layout`): the points with an adjustable sole (``moving``, (k,)), those of them in
    double support (indices into ``moving``) with their phase's touchdown (s) and whether it is the final stance,
    their soles' footsteps (k, 2), their phases' sole sets (normals (k, E, 2), support values (k, 2, E), real edges
    (k, E)); the rows (their point ``owner`` and ``flat``, their index ``owner * E + edge`` into the points' (P, E)
    arrays: grouped by phase, points in order), the moving points' rows and their normals, and the footstep columns
    of every adjustable sole of a moving point's rows (rows, flat index of the x column in the rows' array, flat index
    of the sole's weight in the (k, 2) weights)."""

    moving: np.ndarray
    double: np.ndarray
    touchdown: np.ndarray
    final: np.ndarray
    sole_feet: np.ndarray
    normals: np.ndarray
    support: np.ndarray
    edges: np.ndarray
    owner: np.ndarray
    flat: np.ndarray
    moving_rows: np.ndarray
    moving_normals: np.ndarray
    footstep_columns: tuple


@dataclass(frozen=True)
class _Checks:
    """K candidates as checked (:meth:`SteppingMpc._check_all`), one row each: jerks (K, n, 2) as applied (clipped to
    ``jerk_limit``), their true costs (K,), the ZMP slack (K, n_slack) each needs at each constraint point (m), whether
    each keeps the reach (K,), its worst excess of the optional bounds (K,; relative, ≤ 0: met; -inf without bounds)
    and whether it meets both (K,)."""

    jerks: np.ndarray
    merits: np.ndarray
    slacks: np.ndarray
    reach_ok: np.ndarray
    bound_excess: np.ndarray
    feasible: np.ndarray

    def joined(self, more: _Checks) -> _Checks:
        """These candidates, then ``more``."""
        return _Checks(*(np.concatenate([getattr(self, f.name), getattr(more, f.name)])
                         for f in dataclasses.fields(self)))


@dataclass(frozen=True)
class _SteppingQp:
    """One tick's stepping QP: minimize ``½ xᵀ H x + gᵀ x + ½ Σ_p W_p s_p²`` over ``x = [w_x (n), w_y (n), d (2m)]``
    (whitened jerks; footstep deviations from the plan, x and y per footstep, m) and the ZMP slacks ``s >= 0`` (m,
    one per constraint point) s.t. ``rows @ x - s[slack_index] <= upper`` for the first ``n_zmp`` rows (the ZMP rows:
    at ``zmp_margin`` but for ``relief``, m, the margin given up) and ``rows @ x <= upper`` (hard) for the others: the
    reach rows ``A_reach d <= b_reach``, then the optional bounds on ``w``.
    """

    times: np.ndarray
    H: np.ndarray
    g: np.ndarray
    slack_weights: np.ndarray
    rows: np.ndarray
    upper: np.ndarray
    n_zmp: int
    slack_index: np.ndarray
    relief: float
    A_reach: np.ndarray
    b_reach: np.ndarray
    n: int
    m: int
    basis: np.ndarray
    unwhiten: np.ndarray
    #: What :meth:`whitened` computed, shared with :meth:`relieved` copies (the same rows and gradient).
    cache: dict = field(default_factory=dict, compare=False, repr=False)
    #: The MPC's :class:`~lipm_mpc_ros.qp_solvers.SoftRows` of the last rows' slack layout (:meth:`whitened`
    #: copies it with this QP's rows: the layout's index arrays are not rebuilt every tick).
    templates: dict = field(default_factory=dict, compare=False, repr=False)

    def relieved(self, relief: float) -> _SteppingQp:
        """The same QP with the margin relieved by ``relief`` (m) at every constraint point."""
        upper = self.upper.copy()
        upper[:self.n_zmp] += relief - self.relief
        return dataclasses.replace(self, upper=upper, relief=relief)

    def whitened(self) -> tuple[SoftRows, np.ndarray, np.ndarray, np.ndarray]:
        """The QP in the whitened variables ``v`` of ``x`` (Hessian the identity), as
        :class:`~lipm_mpc_ros.qp_solvers.WorkingSetProxQp` takes it: (rows, gradient, right-hand sides, ``T``
        with ``x = T v``).

        ``H = [[I, B], [Bᵀ, P]]`` = ``L Lᵀ`` with ``L = [[I, 0], [Bᵀ, Lₛ]]``, ``Lₛ Lₛᵀ = P - BᵀB`` (positive definite:
        ``weight_footstep > 0``), so ``T = L⁻ᵀ = [[I, -B Lₛ⁻ᵀ], [0, Lₛ⁻ᵀ]]``. Every row is dense in ``v`` (the ZMP
        rows soft, with their point's slack; the reach and bound rows hard).
        """
        if "whitened" in self.cache:  # the same QP but for the relief: only the bounds differ
            rows, gradient, transform = self.cache["whitened"]
            return rows, gradient, self.upper, transform
        n, n2, core = self.n, 2 * self.n, len(self.g)
        B = self.H[:n2, n2:]
        # P - BᵀB is the same m × m matrix for x and y (the footsteps' x and y interleaved, no coupling).
        per_axis = B[:n, 0::2]
        inverse = np.zeros((core - n2, core - n2))
        inverse[0::2, 0::2] = inverse[1::2, 1::2] = _inverse_cholesky(self.H[n2::2, n2::2] - per_axis.T @ per_axis).T
        transform = np.eye(core)
        transform[:n2, n2:] = -B @ inverse
        transform[n2:, n2:] = inverse
        whitened = self.rows.copy()  # rows @ transform, by blocks
        whitened[:, n2:] = self.rows[:, n2:] @ inverse + self.rows[:, :n2] @ transform[:n2, n2:]
        slack = np.concatenate([self.slack_index, np.full(len(self.upper) - self.n_zmp, -1)])
        key = (core, slack.tobytes())
        template = self.templates.get(key)
        if template is None or template.slack_weight.base is not self.slack_weights \
                and not np.array_equal(template.slack_weight, self.slack_weights):
            template = SoftRows(np.zeros((0, 1, 2)), np.zeros((0, core // 2)), whitened, slack, self.slack_weights)
            self.templates.clear()
            self.templates[key] = template
        rows = template.replaced(extra=whitened)
        self.cache["whitened"] = (rows, transform.T @ self.g, transform)
        return rows, self.cache["whitened"][1], self.upper, transform

    def jerks(self, x: np.ndarray) -> np.ndarray:
        """Jerks (n, 2) of a point ``x`` of the QP."""
        n = self.n
        jerks = np.empty((n, 2))
        jerks[:, 0], jerks[:, 1] = self.basis @ x[:n], self.basis @ x[n:2 * n]
        return jerks

    def deviations(self, x: np.ndarray) -> np.ndarray:
        """Footstep deviations (m, 2) of a point ``x`` of the QP, in m."""
        return x[2 * self.n:2 * self.n + 2 * self.m].reshape(self.m, 2)

    def unconstrained(self, d: np.ndarray) -> np.ndarray:
        """Jerks (n, 2) of the unconstrained optimum with the footsteps at ``d`` (m, 2) (the jerks' Hessian is
        the identity: ``w = -(g_w + H_wd d)``)."""
        n2 = 2 * self.n
        return self.jerks(-(self.g[:n2] + self.H[:n2, n2:] @ d.reshape(-1)))

    def merits(self, jerks: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True cost (K,) of each of the plans ``jerks`` (K, n, 2) with its footsteps at ``d`` (K, 2m) with the
        least slacks, and those (K, S)."""
        n, K = self.n, len(jerks)
        w = self.unwhiten @ jerks                                      # (K, n, 2)
        x = np.empty((K, len(self.g)))
        x[:, :n], x[:, n:2 * n], x[:, 2 * n:] = w[:, :, 0], w[:, :, 1], d
        slack = np.zeros((K, len(self.slack_weights)))
        excess = x @ self.rows[:self.n_zmp].T - self.upper[:self.n_zmp]
        np.maximum.at(slack, (np.arange(K)[:, None], self.slack_index[None, :]), excess)
        merits = 0.5 * np.einsum("ki,ki->k", x @ self.H, x) + x @ self.g + 0.5 * (slack * slack) @ self.slack_weights
        return merits, slack

    def reach_excesses(self, d: np.ndarray) -> np.ndarray:
        """Worst excess (K,) m of the reach rows by each of the footsteps ``d`` (K, 2m) (-inf without rows)."""
        return (d @ self.A_reach.T - self.b_reach).max(axis=1, initial=-np.inf)
