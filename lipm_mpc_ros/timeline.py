"""What the feet do over time: support polygons and ZMP/CoM/DCM references.

Timing model of a plan with steps ``0..M`` touching down at ``t_0..t_M``
(``ds`` is the double-support duration):

* until ``t_1 + ds``: double support on the initial stance (soles 0 and 1);
* after step ``i >= 2`` touches down: double support on the hull of soles
  ``i-1`` and ``i`` for ``ds``, then single support on sole ``i`` until
  ``t_{i+1}``; from ``t_M`` on, double support on soles ``M-1``, ``M`` for good.

The ZMP reference is piecewise linear: at the initial stance's midpoint until
``t_1``, then moving linearly across each double support to the next
single-support sole's centre, and to the final stance's midpoint after
``t_M``. The DCM and CoM references are the bounded solutions of the LIPM for
that ZMP path (closed form per segment), so they are consistent with it:
``ξ = c + c'/ω`` and ``c'' = ω² (c - z)``.

At a phase change the ZMP must be inside both polygons that meet there (it
is continuous): in this timing model one of them is always a sole and the
other the hull that contains it, so the support polygon *at* a phase change
is the smaller one. Instants within :data:`PHASE_TOLERANCE` of a phase change
count as at it, so that rounding (``2.69 + 0.01 = 2.6999999999999997``) never
puts a constraint point on the wrong side of a lift-off or touchdown.

All times are in s in the caller's clock, positions in m in the world frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .exceptions import PlanError
from .footsteps import FootstepPlan
from .support_polygon import MAX_EDGES, SupportPolygon, double_support, sole

#: Instants this close to a phase change (s) count as at it: far above the rounding of
#: times (1e-12 s at 1e4 s), far below any phase (a control period is 0.5 ms at least).
PHASE_TOLERANCE: float = 1e-7


@dataclass(frozen=True)
class FootGeometry:
    """Sole size and double-support duration shared by all steps.

    Attributes:
        foot_length: Sole length along the foot's yaw, in m.
        foot_width: Sole width, in m.
        double_support_duration: Duration of each double support, in s.
    """

    foot_length: float = 0.2
    foot_width: float = 0.1
    double_support_duration: float = 0.1


#: Largest exponent (ω Δt) inside one block of :func:`_discounted_sums` (e^300 ≈ 1e130: far from overflow).
_BLOCK_EXPONENT: float = 300.0


#: One block of :func:`_discounted_sums`: ``(start, end, e^{-(φ_j - φ_start)} (len, 1), e^{φ_k - φ_start} (len, 1),
#: e^{-(φ_end - φ_start)} or None for the last block)``, what depends on the phase only.
_Block = tuple[int, int, np.ndarray, np.ndarray, "np.float64 | None"]


def _discount_blocks(phase: np.ndarray) -> list[_Block]:
    """The blocks of :func:`_discounted_sums` (backward) over a non-decreasing ``phase`` (n,), last first: each spans
    at most :data:`_BLOCK_EXPONENT` of ``φ``, so that its exponentials neither overflow nor vanish."""
    n = len(phase)
    blocks: list[_Block] = []
    end = n  # the block [start, end); x_end (already computed) carries the rest
    while end > 0:
        start = int(np.searchsorted(phase, phase[end - 1] - _BLOCK_EXPONENT, "left"))
        start = min(start, end - 1)
        block = phase[start:end] - phase[start]  # in [0, _BLOCK_EXPONENT]
        carry = np.exp(-(phase[end] - phase[start])) if end < n else None
        blocks.append((start, end, np.exp(-block)[:, None], np.exp(block)[:, None], carry))
        end = start
    return blocks


def _discounted_sums(blocks: list[_Block], values: np.ndarray) -> np.ndarray:
    """``x_k = Σ_{j >= k} e^{-(φ_j - φ_k)} v_j`` for ``values`` (n, c), over the :func:`_discount_blocks` of ``φ``.

    The solution of ``x_k = v_k + e^{-(φ_{k+1} - φ_k)} x_{k+1}``, vectorized: each block summed with one
    cumulative sum, the blocks chained by their end values. (The forward sums ``Σ_{j <= k} e^{-(φ_k - φ_j)} v_j``
    are these over the reversed ``-φ`` and ``values``.) The blocks are computed once per knot times
    (:meth:`Timeline._prepare_references`: a moved timeline shares them).
    """
    if len(blocks) == 1:  # (most plans: φ spans less than _BLOCK_EXPONENT)
        _, _, down, up, _ = blocks[0]
        return up * np.cumsum((down * values)[::-1], axis=0)[::-1]
    out = np.empty_like(values, dtype=float)
    for start, end, down, up, carry in blocks:
        sums = np.cumsum((down * values[start:end])[::-1], axis=0)[::-1]  # Σ_{j=k}^{end-1}
        if carry is not None:
            sums = sums + carry * out[end]
        out[start:end] = up * sums
    return out


def _phase_soles(k: int) -> tuple[int, ...]:
    """The footsteps phase ``k`` of a plan's timeline stands on: 0 the initial stance (footsteps 0 and 1), odd
    ``2i-3`` the sole of footstep i-1, even ``2i-2`` footsteps i-1 and i."""
    i = (k + 3) // 2
    return (0, 1) if k == 0 else (i - 1,) if k % 2 else (i - 1, i)


def phase_polygon(plan: FootstepPlan, geometry: FootGeometry, k: int,
                  sole_of: Callable[[int], SupportPolygon] | None = None) -> SupportPolygon:
    """The support polygon of phase ``k`` of ``plan``'s timeline (world frame, m): the sole of its footstep, or the
    hull of both soles in double support (:func:`_phase_soles`). ``sole_of(j)``: footstep j's sole, where the
    caller keeps them (default: built here)."""
    if sole_of is None:
        values = plan.values

        def sole_of(j: int) -> SupportPolygon:
            return sole(*values[j, :3], geometry.foot_length, geometry.foot_width)

    feet = _phase_soles(k)
    return sole_of(feet[0]) if len(feet) == 1 else double_support(sole_of(feet[0]), sole_of(feet[1]))


class _LazyPolygons(Sequence):
    """The support polygon of each phase, built on first access (a plan of 1000 footsteps has 2000 of them,
    of which a tick looks at the few in its horizon)."""

    def __init__(self, count: int, build: Callable[[int], SupportPolygon | None]) -> None:
        self._items: list[SupportPolygon | None | bool] = [False] * count  # False: not built yet
        self._build = build

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        item = self._items[k]
        if item is False:
            item = self._items[k] = self._build(k if k >= 0 else k + len(self))
        return item


#: Where each entry (row, x/y pair) of the reference table comes from in :meth:`Timeline._prepare_references`'
#: parts: rows [z_a, z_a, m], [m, m, 0], [0, A/2, ω A/2], [0, B/2, -ω B/2].
_TABLE_PARTS = np.array([0, 0, 1, 1, 1, 6, 6, 2, 4, 6, 3, 5])


def _knot_zmp(centres: np.ndarray) -> np.ndarray:
    """The ZMP reference's knots (2M - 2, 2), m, of the sole centres ``centres`` (M, 2) (:meth:`Timeline.from_plan`):
    the initial stance's midpoint, then per footstep i >= 1 its centre twice (the ends of the double support that
    reaches it and of the one that leaves it), the last one the final stance's midpoint."""
    knot_zmp = np.empty((2 * len(centres) - 2, 2))
    knot_zmp[0] = (centres[0] + centres[1]) / 2.0
    knot_zmp[2::2] = centres[1:-1]
    knot_zmp[1::2] = centres[1:]
    knot_zmp[-1] = (centres[-2] + centres[-1]) / 2.0
    return knot_zmp


def _plan_polygons(plan: FootstepPlan, geometry: FootGeometry, soles: dict[int, SupportPolygon]) -> _LazyPolygons:
    """The support polygons of ``plan``'s phases (:func:`_phase_soles`), built on first access; each footstep's sole
    is built once, in ``soles`` (footstep index → its sole: the three phases on a footstep share it)."""
    values = plan.values

    def sole_of(j: int) -> SupportPolygon:
        found = soles.get(j)
        if found is None:
            found = soles[j] = sole(*values[j, :3], geometry.foot_length, geometry.foot_width)
        return found

    return _LazyPolygons(2 * len(values) - 3, lambda k: phase_polygon(plan, geometry, k, sole_of))


class Timeline:
    """Support polygons and references of one footstep plan, at any time.

    Build with :meth:`from_plan` (walking) or :meth:`standing` (no plan: keep
    the ZMP at a fixed point, no known feet).

    Attributes:
        plan: The plan (None when standing).
        geometry: The sole size and double support it was built with (None when standing or built directly).
        omega: ``√(g/h)``, in 1/s.
        polygons: Support polygon of each phase, in phase order (built on first access).
    """

    def __init__(
        self,
        phase_starts: np.ndarray,
        polygons: Sequence[SupportPolygon | None],
        knot_times: np.ndarray,
        knot_zmp: np.ndarray,
        omega: float,
        plan: FootstepPlan | None = None,
        geometry: FootGeometry | None = None,
    ) -> None:
        self.plan = plan
        self.geometry = geometry
        self.omega = float(omega)
        self._phase_starts = np.asarray(phase_starts, dtype=float)
        self.polygons = polygons
        k = len(polygons)
        # Half-planes per phase after a leading unused row: indexed by
        # searchsorted(phase_starts, t, "right") (phase index + 1) directly; filled as phases are first used.
        self._padded_normals = np.zeros((k + 1, MAX_EDGES, 2))
        self._padded_offsets = np.full((k + 1, MAX_EDGES), np.inf)
        self._built = np.zeros(k + 1, dtype=bool)
        self._built[0] = True
        self._areas: list[float | None] = [None] * k  # (_area: None until computed)
        self._prepare_support_lookup()
        self._knot_times = np.asarray(knot_times, dtype=float)
        self._knot_zmp = np.asarray(knot_zmp, dtype=float)
        self._time_terms: tuple | None = None  # (_prepare_references)
        self._prepare_references()

    # ------------------------------------------------------------------ build
    @classmethod
    def from_plan(cls, plan: FootstepPlan, geometry: FootGeometry, omega: float) -> Timeline:
        """Timeline of ``plan`` with the given sole size and double support.

        Linear in the plan and cheap (about 5 ms for 1000 footsteps): the support polygons are built when first
        used.

        Raises:
            PlanError: if a single support would be shorter than zero
                (``t_{i+1} < t_i + ds``).
        """
        ds = geometry.double_support_duration
        steps = plan.steps
        values = plan.values  # (M, 4): x, y, yaw, t
        t, centres = values[:, 3], values[:, :2]
        short = np.flatnonzero(t[2:] < t[1:-1] + ds - 1e-9)
        if len(short):
            i = int(short[0]) + 2
            raise PlanError(
                f"steps[{i}].t",
                f"touches down {t[i] - t[i - 1]:.3f} s after the previous step,"
                f" less than double_support_duration = {ds} s",
            )
        m = len(steps)
        # Phases: the initial stance's double support, then per footstep i >= 2 the single support on sole i-1
        # (from t_{i-1} + ds, never after t_i: rounding) and the double support on soles i-1, i (from t_i).
        phase_starts = np.empty(2 * m - 3)
        phase_starts[0] = -np.inf
        phase_starts[1::2] = np.minimum(t[1:-1] + ds, t[2:])
        phase_starts[2::2] = t[2:]
        # ZMP knots: (t_1, midpoint), (t_1 + ds, centre 1), then per footstep i >= 2 (t_i, centre i-1) and
        # (t_i + ds, centre i), the last one to the final stance's midpoint.
        knot_times = np.empty(2 * m - 2)
        knot_times[0::2] = t[1:]
        knot_times[1::2] = t[1:] + ds
        soles: dict[int, SupportPolygon] = {}
        timeline = cls(phase_starts, _plan_polygons(plan, geometry, soles), knot_times, _knot_zmp(centres), omega,
                       plan, geometry)
        timeline._soles = soles
        return timeline

    def moved(self, plan: FootstepPlan) -> Timeline:
        """The timeline of ``plan``, a plan of this timeline's footsteps (their count, times and yaws) with some of
        them at other positions: what :meth:`from_plan` builds, with this one's geometry and ω.

        What depends on the times only (the phases, the support lookup) is shared, and the half-planes, areas and
        resolved phase changes of every phase whose soles did not move are copied from this timeline (where built):
        only the moved footsteps' phases are built again when used (a stepping tick whose footstep landed away from
        its plan built every polygon of its horizon again, 0.5 ms). The references are the new positions'.

        Raises:
            ValueError: if this timeline was not built by :meth:`from_plan` (or moved) or ``plan`` has other
                footsteps' count, times or yaws.
        """
        old = self.plan
        if old is None or self.geometry is None:
            raise ValueError("only a timeline built by Timeline.from_plan can be moved")
        if len(plan.steps) != len(old.steps) or not (plan.values[:, 2:] == old.values[:, 2:]).all():
            raise ValueError("a moved plan keeps its footsteps' count, times and yaws")
        K = len(self._phase_starts)
        changed = np.flatnonzero((plan.values[:, :2] != old.values[:, :2]).any(axis=1))
        first, last = np.maximum(2 * changed - 2, 0), np.minimum(2 * changed, K - 1)  # its phases (_phase_soles)
        # A phase change's window keeps its resolved polygon if none of the phases that meet there moved: the windows
        # whose phases [before, after] (both non-decreasing) meet a footstep's [first, last] are one range.
        moved = zip(changed.tolist(), first.tolist(), last.tolist(), self._window_after.searchsorted(first).tolist(),
                    self._window_before.searchsorted(last, "right").tolist())
        new = object.__new__(Timeline)
        new._soles = dict(self._soles)  # the soles that did not move are this timeline's
        new.plan, new.geometry, new.omega = plan, self.geometry, self.omega
        new._phase_starts = self._phase_starts
        new._padded_normals, new._padded_offsets = self._padded_normals.copy(), self._padded_offsets.copy()
        new._built, new._areas, rows = self._built.copy(), self._areas.copy(), self._support_rows.copy()
        new._support_edges, new._window_before, new._window_after = (self._support_edges, self._window_before,
                                                                     self._window_after)
        for f, a, b, windows_from, windows_to in moved:
            new._soles.pop(f, None)
            new._built[a + 1:b + 2] = False  # (rebuilt, then overwritten, when used)
            new._areas[a:b + 1] = [None] * (b + 1 - a)
            rows[windows_from:windows_to] = 0
        new.polygons = _plan_polygons(plan, self.geometry, new._soles)
        new._support_rows = rows
        new._knot_times, new._time_terms = self._knot_times, self._time_terms
        new._knot_zmp = _knot_zmp(plan.values[:, :2])
        new._prepare_references()
        return new

    @classmethod
    def standing(cls, point: np.ndarray, omega: float) -> Timeline:
        """Standing still with the ZMP reference at ``point`` (m); no support polygon."""
        point = np.asarray(point, dtype=float)
        return cls(np.array([-np.inf]), [None], np.array([0.0]), point[None, :], omega)

    def _prepare_halfplanes(self, rows: np.ndarray) -> None:
        """Fill the padded half-planes of the phases ``rows - 1`` not built yet."""
        for row in sorted(set(rows[~self._built[rows]].tolist())):
            polygon = self.polygons[row - 1]
            if polygon is not None:
                polygon.padded_halfplanes(out=(self._padded_normals[row], self._padded_offsets[row]))
            self._built[row] = True

    def _prepare_support_lookup(self) -> None:
        """The table behind :meth:`support_index`: one search over the tolerance windows' edges.

        ``before(τ)`` (the phase at ``τ - tol``) counts the phase starts ``b <= τ - tol``, ``after(τ)`` (at
        ``τ + tol``) those ``b <= τ + tol``: both are piecewise constant with steps at ``b + tol`` and
        ``b - tol``. Sorted together those edges cut time into windows; in window ``j`` (``j`` edges
        ``<= τ``) ``before`` is the number of ``+tol`` edges among the first ``j``, ``after`` that of the
        ``-tol`` ones. :attr:`_support_rows` holds per window the padded-array row (phase + 1) of the
        polygon the ZMP must be in, or 0 until it has been resolved (areas compared, half-planes built):
        a tick's lookup is one :func:`numpy.searchsorted` and one gather.
        """
        starts = self._phase_starts[1:]
        edges = np.concatenate([starts - PHASE_TOLERANCE, starts + PHASE_TOLERANCE])
        order = np.argsort(edges, kind="stable")
        self._support_edges = edges[order]
        plus = (order >= len(starts)).astype(np.int64)
        self._window_before = np.concatenate([[0], np.cumsum(plus)])
        self._window_after = np.concatenate([[0], np.cumsum(1 - plus)])
        self._support_rows = np.zeros(len(edges) + 1, dtype=np.int64)

    def _resolve_windows(self, windows: np.ndarray) -> None:
        """Fill :attr:`_support_rows` for ``windows`` (the smallest polygon of the phases that meet there)
        and build the half-planes of those polygons."""
        for j in sorted(set(windows[self._support_rows[windows] == 0].tolist())):
            first, last = int(self._window_before[j]), int(self._window_after[j])
            if first == last:
                phase = last
            else:  # at a phase change (or several, zero-length phases): the smallest polygon
                phases = range(first, last + 1)
                phase = min(phases, key=self._area)
            self._support_rows[j] = phase + 1
        self._prepare_halfplanes(self._support_rows[windows])

    def _support_rows_at(self, times) -> np.ndarray:
        """Padded-array rows (support index + 1) at ``times``, their half-planes built."""
        windows = self._support_edges.searchsorted(times, "right")
        rows = self._support_rows[windows]
        if np.count_nonzero(rows) < rows.size:  # (count_nonzero: a third of rows.all()'s cost)
            self._resolve_windows(np.atleast_1d(windows))
            rows = self._support_rows[windows]
        return rows

    def _area(self, k: int) -> float:
        area = self._areas[k]
        if area is None:
            polygon = self.polygons[k]
            area = self._areas[k] = np.inf if polygon is None else polygon.area
        return area

    # ------------------------------------------------------------- references
    def _prepare_references(self) -> None:
        """Closed-form DCM (backward) and convergent component (forward) at the knots.

        Then, per segment of the ZMP path (before the first knot, between
        knots, after the last), the coefficients of the closed forms
        evaluated by :meth:`_components`, packed in one array.
        """
        t, z, w = self._knot_times, self._knot_zmp, self.omega
        n = len(t)
        if self._time_terms is None:  # what depends on the knot times and ω only (shared by moved timelines)
            dt = np.diff(t)
            start = np.concatenate([[t[0]], t])           # t_a (before: t_0, only multiplies m = 0)
            end = np.concatenate([t, [np.inf]])           # t_b (after: ∞, e^{-∞} = 0)
            # Per segment, what reference_values subtracts from [0, τ, ωτ, -ωτ]: [-1, t_a, ω t_b, -ω t_a].
            segment_terms = np.stack([np.full(n + 1, -1.0), start, w * end, -(w * start)], axis=1)
            phase = w * t
            self._time_terms = (None if (dt > 0).all() else dt[:, None] > 0, np.where(dt > 0, dt, 1.0)[:, None],
                                np.exp(-w * dt)[:, None], _discount_blocks(phase), _discount_blocks(-phase[::-1]),
                                segment_terms, np.array([0.0, 1.0, w, -w]), np.array([[w / 2.0], [-(w / 2.0)]]))
        positive, spans, decay, backward, forward, self._segment_terms, self._weight_rates, rates = self._time_terms
        slopes = (z[1:] - z[:-1]) / spans  # (n-1, 2): slope on [t_k, t_{k+1}] (spans > 0: no division by zero)
        if positive is not None:  # (a segment of zero length: no slope)
            slopes = np.where(positive, slopes, 0.0)
        self._slopes = slopes
        # The two recurrences, solved in closed form (vectorized: a numpy call per knot cost 90 ms for 1000
        # footsteps): with e_k = e^{-ω dt_k},
        #   ξ_k = a_k + e_k ξ_{k+1},  a_k = z_k + m_k/ω - e_k (z_{k+1} + m_k/ω)   (backward, ξ_{n-1} = z_{n-1}),
        #   ζ_k = d_k + e_{k-1} ζ_{k-1},  d_k = z_k - m/ω - e (z_{k-1} - m/ω), m = m_{k-1}, e = e_{k-1}
        #                                                                       (forward, ζ_0 = z_0).
        mw = slopes / w
        a = np.empty((n, 2))
        a[:-1] = z[:-1] + mw - decay * (z[1:] + mw)
        a[-1] = z[-1]
        d = np.empty((n, 2))
        d[1:] = z[1:] - mw - decay * (z[:-1] - mw)
        d[0] = z[0]
        xi = _discounted_sums(backward, a)
        zeta = _discounted_sums(forward, d[::-1])[::-1]
        self._xi, self._zeta = xi, zeta
        # Segment j = searchsorted(t, τ, "right"): 0 before t_0, n after t_{n-1}.
        # On each:  z = z_a + m (τ - t_a),
        #           ξ = z + m/ω + e^{-ω (t_b - τ)} A,   ζ = z - m/ω + e^{-ω max(τ - t_a, 0)} B,
        # so with the weights  r = [1, τ - t_a, e^{-ω (t_b - τ)}, e^{-ω max(τ - t_a, 0)}]  the ZMP, the CoM
        # (ξ + ζ)/2 and its velocity ω (ξ - ζ)/2 are  r @ table[j]  (table (4, 6): x, y of each).
        # The table's entries gathered from parts (n + 1, 7, 2): z_a, m, A/2, B/2, ω A/2, -ω B/2 and zero.
        parts = np.zeros((n + 1, 7, 2))
        parts[0, 0], parts[1:, 0] = z[0], z                                    # z_a
        parts[1:-1, 1] = slopes                                                # m (0 before and after)
        A, B = parts[:, 2], parts[:, 3]
        np.subtract(xi, z, out=A[:-1])
        A[1:-1] -= mw                                                          # A: ξ_a - z_a - m/ω, 0 after
        np.subtract(zeta, z, out=B[1:])
        B[1:-1] += mw                                                          # B: 0 before, ζ_a - z_a + m/ω
        np.multiply(parts[:, 2:4], rates, out=parts[:, 4:6])                   # ω A/2, -ω B/2
        parts[:, 2:4] /= 2.0
        self._reference_table = parts.take(_TABLE_PARTS, 1).reshape(n + 1, 4, 6)

    def reference_values(self, times: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """ZMP (m), CoM position (m) and CoM velocity (m/s) references at ``times`` (n,) as one (n, 3, 2)
        array (:meth:`references`' three, in that order): one search and one product (the MPC's per-tick call).

        ``out``: a C-contiguous (n, 3, 2) array to write them to (returned)."""
        seg = self._knot_times.searchsorted(times, "right")
        # weights [1, τ - t_a, ωτ - ω t_b, min(ω t_a - ωτ, 0)] (the last two then exponentiated), as
        # [0, τ, ωτ, -ωτ] less the segment's terms: a handful of calls (one per column cost twice as much)
        weights = np.multiply.outer(times, self._weight_rates)
        weights -= self._segment_terms.take(seg, 0)
        last = weights[:, 3]
        np.minimum(last, 0.0, out=last)
        growing = weights[:, 2:]
        np.exp(growing, out=growing)
        # take, not [seg]: numpy's fancy indexing of a 3-d array costs 3-4 times as much here
        table = self._reference_table.take(seg, 0)
        if out is None:
            return np.matmul(weights[:, None, :], table).reshape(-1, 3, 2)
        np.matmul(weights[:, None, :], table, out=out.reshape(-1, 1, 6))
        return out

    @property
    def reference_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What :meth:`reference_values` evaluates, for a compiled evaluation (:mod:`~lipm_mpc_ros.nominal_kernel`):
        the knot times (K,) s; per segment ``j`` (K + 1: before the first knot, between knots, after the last) the
        terms (K + 1, 4) subtracted from ``[0, τ, ωτ, -ωτ]`` and the rates (4,) ``[0, 1, ω, -ω]`` that make the
        weights ``r`` (the last two exponentiated, the fourth's exponent capped at 0); and the table (K + 1, 4, 6)
        with ``r @ table[j]`` = ZMP (m), CoM (m), CoM velocity (m/s) × (x, y). Not to be written to."""
        return self._knot_times, self._segment_terms, self._weight_rates, self._reference_table

    def _components(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ZMP, DCM ξ and convergent component ζ at ``times`` (n,) → three (n, 2)."""
        values = self.reference_values(np.asarray(times, dtype=float))
        zmp, com, velocity = values[:, 0], values[:, 1], values[:, 2]
        return zmp, com + velocity / self.omega, com - velocity / self.omega

    def zmp_reference(self, times: np.ndarray) -> np.ndarray:
        """ZMP reference at ``times`` (n,), shape (n, 2), in m."""
        return self._components(times)[0]

    def dcm_reference(self, times: np.ndarray) -> np.ndarray:
        """DCM (capture point) reference at ``times``, shape (n, 2), in m."""
        return self._components(times)[1]

    def references(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ZMP (m), CoM position (m) and CoM velocity (m/s) references at ``times``, each (n, 2).

        One evaluation of the closed forms for all three (:meth:`reference_values`, as separate arrays).
        """
        values = self.reference_values(np.asarray(times, dtype=float))
        return values[:, 0], values[:, 1], values[:, 2]

    def com_reference(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM position (m) and velocity (m/s) references at ``times``, each (n, 2)."""
        return self.references(times)[1:]

    # ------------------------------------------------------- support polygons
    def phase_index(self, times: np.ndarray) -> np.ndarray:
        """Index of the support phase at each of ``times`` (exact: a phase starts at its start time)."""
        return np.searchsorted(self._phase_starts, np.asarray(times, dtype=float), side="right") - 1

    def support_index(self, times: np.ndarray) -> np.ndarray:
        """Index of the polygon the ZMP must be in at each of ``times``.

        The phase's, except within :data:`PHASE_TOLERANCE` of a phase change:
        there the smallest of the polygons that meet (the sole, inside the hull).
        One search per call (:meth:`_prepare_support_lookup`); the comparison of
        areas is made once per phase change, the first time it is needed.
        """
        return self._support_rows_at(np.asarray(times, dtype=float)) - 1

    def support_polygon(self, time: float) -> SupportPolygon | None:
        """Support polygon at ``time`` (at a phase change: the smaller one), or None when standing without known feet."""
        return self.polygons[int(self.support_index(np.array([time]))[0])]

    def support_yaw(self, time: float) -> float | None:
        """Heading (rad, world frame) of the soles the phase at ``time`` stands on: the sole's in single support,
        the circular mean of both in double support; None when standing without known feet."""
        if self.plan is None:
            return None
        yaws = self.plan.values[list(_phase_soles(int(self.phase_index(np.array([time]))[0]))), 2]
        return math.atan2(float(np.sin(yaws).sum()), float(np.cos(yaws).sum()))

    def halfplanes(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Padded half-planes of the support polygon at each time (:meth:`support_polygon`'s).

        Returns:
            ``(normals, offsets)`` of shapes (n, MAX_EDGES, 2) and (n, MAX_EDGES):
            the ZMP ``z`` at ``times[k]`` must satisfy
            ``normals[k] @ z <= offsets[k]``; padding rows have offset ``inf``.
        """
        k = self._support_rows_at(times)  # rows 1.. of the padded arrays
        return self._padded_normals.take(k, 0), self._padded_offsets.take(k, 0)

    def phase_changes(self, start: float, end: float) -> np.ndarray:
        """Times of the phase changes in ``(start, end]``, in s, ascending."""
        starts = self._phase_starts
        return starts[np.searchsorted(starts, start, "right"):np.searchsorted(starts, end, "right")]

    @property
    def phase_starts(self) -> np.ndarray:
        """(K,) start of each phase (of :attr:`polygons`), in s, ascending; the first is -inf."""
        return self._phase_starts

    @property
    def end_time(self) -> float:
        """Time after which the references are constant (end of the last double support)."""
        return float(self._knot_times[-1])

    @property
    def final_zmp(self) -> np.ndarray:
        """Where the ZMP reference rests at the end, in m."""
        return self._knot_zmp[-1].copy()
