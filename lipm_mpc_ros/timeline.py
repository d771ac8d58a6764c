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


class Timeline:
    """Support polygons and references of one footstep plan, at any time.

    Build with :meth:`from_plan` (walking) or :meth:`standing` (no plan: keep
    the ZMP at a fixed point, no known feet).
    """

    def __init__(
        self,
        phase_starts: np.ndarray,
        polygons: list[SupportPolygon | None],
        knot_times: np.ndarray,
        knot_zmp: np.ndarray,
        omega: float,
        plan: FootstepPlan | None = None,
    ) -> None:
        self.plan = plan
        self.omega = float(omega)
        self._phase_starts = np.asarray(phase_starts, dtype=float)
        self.polygons = polygons
        normals = np.zeros((len(polygons), MAX_EDGES, 2))
        offsets = np.full((len(polygons), MAX_EDGES), np.inf)
        for k, polygon in enumerate(polygons):
            if polygon is not None:
                normals[k], offsets[k] = polygon.padded_halfplanes()
        # Half-planes per phase after a leading unused row: indexed by
        # searchsorted(phase_starts, t, "right") (phase index + 1) directly.
        self._padded_normals = np.concatenate([normals[:1], normals])
        self._padded_offsets = np.concatenate([offsets[:1], offsets])
        self._areas = np.array([np.inf if p is None else p.area for p in polygons])
        self._knot_times = np.asarray(knot_times, dtype=float)
        self._knot_zmp = np.asarray(knot_zmp, dtype=float)
        self._prepare_references()

    # ------------------------------------------------------------------ build
    @classmethod
    def from_plan(cls, plan: FootstepPlan, geometry: FootGeometry, omega: float) -> Timeline:
        """Timeline of ``plan`` with the given sole size and double support.

        Raises:
            PlanError: if a single support would be shorter than zero
                (``t_{i+1} < t_i + ds``).
        """
        ds = geometry.double_support_duration
        steps = plan.steps
        for i in range(2, len(steps)):
            if steps[i].t < steps[i - 1].t + ds - 1e-9:
                raise PlanError(
                    f"steps[{i}].t",
                    f"touches down {steps[i].t - steps[i - 1].t:.3f} s after the previous step,"
                    f" less than double_support_duration = {ds} s",
                )
        soles = [sole(s.x, s.y, s.yaw, geometry.foot_length, geometry.foot_width) for s in steps]
        centres = [s.position for s in steps]
        phase_starts = [-np.inf]
        polygons: list[SupportPolygon | None] = [double_support(soles[0], soles[1])]
        start_mid = (centres[0] + centres[1]) / 2.0
        knot_times = [steps[1].t, steps[1].t + ds]
        knot_zmp = [start_mid, centres[1]]
        if len(steps) == 2:
            knot_zmp[-1] = start_mid
        for i in range(2, len(steps)):
            t_i = steps[i].t
            phase_starts += [steps[i - 1].t + ds, t_i]
            polygons += [soles[i - 1], double_support(soles[i - 1], soles[i])]
            target = centres[i] if i < len(steps) - 1 else (centres[i - 1] + centres[i]) / 2.0
            knot_times += [t_i, t_i + ds]
            knot_zmp += [centres[i - 1], target]
        # The initial stance's double support may be followed directly by the end.
        order = np.argsort(phase_starts, kind="stable")
        return cls(
            np.asarray(phase_starts)[order],
            [polygons[k] for k in order],
            np.asarray(knot_times),
            np.asarray(knot_zmp),
            omega,
            plan,
        )

    @classmethod
    def standing(cls, point: np.ndarray, omega: float) -> Timeline:
        """Standing still with the ZMP reference at ``point`` (m); no support polygon."""
        point = np.asarray(point, dtype=float)
        return cls(np.array([-np.inf]), [None], np.array([0.0]), point[None, :], omega)

    # ------------------------------------------------------------- references
    def _prepare_references(self) -> None:
        """Closed-form DCM (backward) and convergent component (forward) at the knots.

        Then, per segment of the ZMP path (before the first knot, between
        knots, after the last), the coefficients of the closed forms
        evaluated by :meth:`_components`, packed in one array.
        """
        t, z, w = self._knot_times, self._knot_zmp, self.omega
        n = len(t)
        dt = np.diff(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            slopes = np.where(dt[:, None] > 0, np.diff(z, axis=0) / np.where(dt > 0, dt, 1.0)[:, None], 0.0)
        self._slopes = slopes  # (n-1, 2): slope on [t_k, t_{k+1}]
        xi = np.empty((n, 2))
        zeta = np.empty((n, 2))
        xi[-1] = z[-1]
        for k in range(n - 2, -1, -1):
            m = slopes[k]
            xi[k] = z[k] + m / w + np.exp(-w * dt[k]) * (xi[k + 1] - z[k + 1] - m / w)
        zeta[0] = z[0]
        for k in range(1, n):
            m = slopes[k - 1]
            zeta[k] = z[k] - m / w + np.exp(-w * dt[k - 1]) * (zeta[k - 1] - z[k - 1] + m / w)
        self._xi, self._zeta = xi, zeta
        # Segment j = searchsorted(t, τ, "right"): 0 before t_0, n after t_{n-1}.
        # On each:  z = z_a + m (τ - t_a),
        #           ξ = z + m/ω + e^{-ω (t_b - τ)} A,   ζ = z - m/ω + e^{-ω max(τ - t_a, 0)} B.
        start = np.concatenate([[t[0]], t])           # t_a (before: t_0, only multiplies m = 0)
        end = np.concatenate([t, [np.inf]])           # t_b (after: ∞, e^{-∞} = 0)
        z_start = np.concatenate([z[:1], z])
        m = np.concatenate([np.zeros((1, 2)), slopes, np.zeros((1, 2))])
        A = np.concatenate([xi[:1] - z[:1], xi[1:] - z[1:] - slopes / w, np.zeros((1, 2))])
        B = np.concatenate([np.zeros((1, 2)), zeta[:-1] - z[:-1] + slopes / w, zeta[-1:] - z[-1:]])
        self._segments = np.column_stack([start, end, z_start, m, m / w, A, B])  # (n+1, 12)

    def _components(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ZMP, DCM ξ and convergent component ζ at ``times`` (n,) → three (n, 2)."""
        times = np.asarray(times, dtype=float)
        seg = self._segments[np.searchsorted(self._knot_times, times, "right")]
        w = self.omega
        since = times - seg[:, 0]
        zmp = seg[:, 2:4] + seg[:, 4:6] * since[:, None]
        to_end = np.exp(w * (times - seg[:, 1]))[:, None]
        from_start = np.exp(-w * np.maximum(since, 0.0))[:, None]
        xi = zmp + seg[:, 6:8] + to_end * seg[:, 8:10]
        zeta = zmp - seg[:, 6:8] + from_start * seg[:, 10:12]
        return zmp, xi, zeta

    def zmp_reference(self, times: np.ndarray) -> np.ndarray:
        """ZMP reference at ``times`` (n,), shape (n, 2), in m."""
        return self._components(times)[0]

    def dcm_reference(self, times: np.ndarray) -> np.ndarray:
        """DCM (capture point) reference at ``times``, shape (n, 2), in m."""
        return self._components(times)[1]

    def references(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ZMP (m), CoM position (m) and CoM velocity (m/s) references at ``times``, each (n, 2).

        One evaluation of the closed forms for all three (the MPC's per-tick call).
        """
        zmp, xi, zeta = self._components(times)
        return zmp, 0.5 * (xi + zeta), (0.5 * self.omega) * (xi - zeta)

    def com_reference(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """CoM position (m) and velocity (m/s) references at ``times``, each (n, 2)."""
        _, xi, zeta = self._components(times)
        return (xi + zeta) / 2.0, self.omega * (xi - zeta) / 2.0

    # ------------------------------------------------------- support polygons
    def phase_index(self, times: np.ndarray) -> np.ndarray:
        """Index of the support phase at each of ``times`` (exact: a phase starts at its start time)."""
        return np.searchsorted(self._phase_starts, np.asarray(times, dtype=float), side="right") - 1

    def support_index(self, times: np.ndarray) -> np.ndarray:
        """Index of the polygon the ZMP must be in at each of ``times``.

        The phase's, except within :data:`PHASE_TOLERANCE` of a phase change:
        there the smallest of the polygons that meet (the sole, inside the hull).
        """
        times = np.asarray(times, dtype=float)
        before = np.searchsorted(self._phase_starts, times - PHASE_TOLERANCE, side="right") - 1
        after = np.searchsorted(self._phase_starts, times + PHASE_TOLERANCE, side="right") - 1
        index = after.copy()
        for k in np.flatnonzero(after != before):  # at a phase change (rare)
            phases = np.arange(before[k], after[k] + 1)
            index[k] = phases[np.argmin(self._areas[phases])]
        return index

    def support_polygon(self, time: float) -> SupportPolygon | None:
        """Support polygon at ``time`` (at a phase change: the smaller one), or None when standing without known feet."""
        return self.polygons[int(self.support_index(np.array([time]))[0])]

    def halfplanes(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Padded half-planes of the support polygon at each time (:meth:`support_polygon`'s).

        Returns:
            ``(normals, offsets)`` of shapes (n, MAX_EDGES, 2) and (n, MAX_EDGES):
            the ZMP ``z`` at ``times[k]`` must satisfy
            ``normals[k] @ z <= offsets[k]``; padding rows have offset ``inf``.
        """
        k = self.support_index(times) + 1  # rows 1.. of the padded arrays
        return self._padded_normals[k], self._padded_offsets[k]

    def phase_changes(self, start: float, end: float) -> np.ndarray:
        """Times of the phase changes in ``(start, end]``, in s, ascending."""
        starts = self._phase_starts
        return starts[(starts > start) & (starts <= end)]

    @property
    def end_time(self) -> float:
        """Time after which the references are constant (end of the last double support)."""
        return float(self._knot_times[-1])

    @property
    def final_zmp(self) -> np.ndarray:
        """Where the ZMP reference rests at the end, in m."""
        return self._knot_zmp[-1].copy()
