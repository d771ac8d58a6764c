"""Swing-foot trajectories: where each foot is, at any time, for a whole-body controller.

Timing (the plan's, see :mod:`.timeline`; ``ds`` is the double-support
duration): the foot of footstep ``i >= 2`` lifts off at ``t_{i-1} + ds`` (the
end of the double support that follows the touchdown of footstep ``i-1``) and
touches down at ``t_i``. Outside its swings a foot stands exactly on its last
footstep (the initial stance: footsteps 0 and 1), at height 0.

Nominal swing of duration ``D`` with ``s = (t - t_lift) / D`` in [0, 1]:

* horizontal position and yaw: minimum jerk (quintic)
  ``p = p_0 + (p_1 - p_0) (10 s³ - 15 s⁴ + 6 s⁵)``, zero velocity and
  acceleration at both ends; the yaw turns the short way (the footstep's yaw is
  unwrapped onto the foot's current yaw, so the yaw reference is continuous
  and equals the footstep's yaw modulo 2π);
* height: ``z = 64 H s³ (1 - s)³`` (degree 6), zero vertical velocity and
  acceleration at both ends, apex exactly ``H = swing_height`` at mid-swing.

Moving targets (reactive stepping, a plan replaced mid-swing): :meth:`FeetTrajectory.update` compares the
swing in progress with the one the new plan asks for. When its footstep moved
(or its touchdown time), the rest of the swing is a new quintic per
horizontal channel and yaw, from the foot's current position, velocity and
acceleration to rest on the new footstep at its touchdown time, so the
reference stays C2 from one tick to the next. The height keeps its profile
when the swing's timing is unchanged; otherwise it too is replanned from its
current state to rest on the ground (:func:`height_to_rest`: never below the
ground, fitted to the old height's rest stretched to the new touchdown, and at
least a nominal arc over what is left when the target moved, so that the foot
clears the ground while it moves; no apex guarantee). A retarget whose peak
horizontal speed exceeds ``swing_max_speed`` is applied all the same and
reported (:class:`Retarget`, with its peak speed in x, y, z and how far the
sole would move while in contact with the ground); :meth:`FeetTrajectory.preview`
tells it without applying it (a plan's admission,
:func:`~lipm_mpc_ros.plan_checks.admit_plan`, rejects what a foot cannot do).
New swing settings apply from ``t`` on without touching the swing in progress
(:meth:`FeetTrajectory.reconfigure`).

Each foot's reference is one piecewise polynomial (one segment per stance and
per swing, coefficients in the time since the segment's origin), so
:meth:`FeetTrajectory.sample_values` evaluates both feet at any number of times
in one call (:func:`~lipm_mpc_ros.feet_kernel.evaluate`: numpy, or with
``LIPM_MPC_NUMBA=1`` numba's compiled loop, the same results;
:meth:`FeetTrajectory.sample` adds the named views, and
:meth:`FeetTrajectory.sample_into` writes the values where a message wants
them). Positions in m in the world frame, yaw in rad, times in s in the plan's
clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .feet_kernel import evaluate as _evaluate
from .footsteps import FEET, Foot, FootstepPlan
from .physical_feet import CONTACT_HEIGHT
from .settings import ControllerSettings

#: Channels of a foot's polynomial, in this order: x, y, z (m) and yaw (rad).
CHANNELS: tuple[str, ...] = ("x", "y", "z", "yaw")
X, Y, Z, YAW = range(4)
#: Polynomial degree of every segment (the nominal height is degree 6).
DEGREE: int = 6
#: Swings shorter than this (s) are instantaneous: the foot is moved, not swung.
MIN_SWING_DURATION: float = 1e-6
#: Changes of a target (m, rad) or a time (s) below this are no change.
SAME_TOLERANCE: float = 1e-9
#: Points per retarget at which its peak speed and lowest height are measured.
_SPEED_SAMPLES: int = 129

_POWERS = np.arange(DEGREE + 1)
# Derivative matrices: coefficients of d^k/dt^k of a polynomial, same layout (k = 0, 1, 2).
_DERIVATIVE = np.zeros((3, DEGREE + 1, DEGREE + 1))
for _k in range(3):
    for _j in range(_k, DEGREE + 1):
        _DERIVATIVE[_k, _j - _k, _j] = math.perm(_j, _k)


def _wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle in [-π, π)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Retarget:
    """A swing in progress replanned because its footstep (or touchdown time) changed.

    Attributes:
        t: When, in s.
        foot: Which foot.
        step: Index of the footstep in the new plan.
        shift: Distance between the old and the new target, in m.
        remaining: Time left until touchdown, in s.
        peak_speed: Largest horizontal speed of the replanned swing, in m/s.
        over_speed: Whether ``peak_speed`` exceeds ``swing_max_speed`` (applied anyway).
        peak_foot_speed: Largest speed of the replanned swing in x, y, z together, in m/s.
        lowest_height: Lowest height of the sole above the ground over the replanned swing, in m (>= 0).
        ground_travel: How far the sole moves horizontally while in contact with the ground (at most
            :data:`~lipm_mpc_ros.physical_feet.CONTACT_HEIGHT` high) over the replanned swing, in m: it slides.
    """

    t: float
    foot: Foot
    step: int
    shift: float
    remaining: float
    peak_speed: float
    over_speed: bool
    peak_foot_speed: float = 0.0
    lowest_height: float = 0.0
    ground_travel: float = 0.0


@dataclass(frozen=True)
class FootSamples:
    """One foot's reference at ``n`` times (world frame).

    Attributes:
        position: (n, 3) x, y, z in m (z = height of the sole above the ground).
        yaw: (n,) in rad (continuous: the footstep's yaw modulo 2π).
        velocity: (n, 3) in m/s.
        yaw_rate: (n,) in rad/s.
        acceleration: (n, 3) in m/s².
        yaw_acceleration: (n,) in rad/s².
        swinging: (n,) whether the foot is in a swing (from lift-off, before touchdown).
    """

    position: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray
    yaw_rate: np.ndarray
    acceleration: np.ndarray
    yaw_acceleration: np.ndarray
    swinging: np.ndarray


@dataclass(frozen=True)
class FeetSamples:
    """Both feet's references at ``times`` (n,), in s.

    ``values`` (2, n, 3, 4) holds them all: foot (left, right), time, derivative
    (position, velocity, acceleration), channel (x, y, z, yaw); ``left`` and
    ``right`` are views of it.
    """

    times: np.ndarray
    left: FootSamples
    right: FootSamples
    values: np.ndarray

    def __getitem__(self, foot: Foot) -> FootSamples:
        return self.left if foot == "left" else self.right


@dataclass
class _Piecewise:
    """One foot's reference: segment k applies on ``[starts[k], starts[k+1])``.

    Attributes:
        starts: (K,) segment starts in s (the first is -inf).
        origins: (K,) time at which each segment's polynomial variable is 0, in s.
        coeffs: (K, 7, 4) coefficients (power, channel) in the time since the origin.
        ends: (K,) touchdown time of a swing (its end); for a stance, the next lift-off.
        swing: (K,) whether the segment is a swing.
        steps: (K,) index of the footstep landed on (swing) or stood on (stance).
    """

    starts: np.ndarray
    origins: np.ndarray
    coeffs: np.ndarray
    ends: np.ndarray
    swing: np.ndarray
    steps: np.ndarray

    def segment(self, t: float) -> int:
        return int(np.searchsorted(self.starts, t, "right")) - 1

    def derivatives(self) -> np.ndarray:
        """(K, 7, 12): per segment, the coefficients of position, velocity, acceleration (4 channels each)."""
        stacked = _DERIVATIVE[None] @ self.coeffs[:, None]  # (K, 3, 7, 4)
        return stacked.transpose(0, 2, 1, 3).reshape(len(self.coeffs), DEGREE + 1, 12)

    def state(self, t: float) -> np.ndarray:
        """(3, 4): position, velocity, acceleration per channel at ``t``."""
        k = self.segment(t)
        return (t - self.origins[k]) ** _POWERS @ (_DERIVATIVE @ self.coeffs[k])

    def target(self, k: int) -> np.ndarray:
        """Pose (x, y, z, yaw) at the end of segment ``k`` (a stance's: its constant pose)."""
        if not self.swing[k]:
            return self.coeffs[k, 0].copy()
        return self.coeffs[k].T @ ((self.ends[k] - self.origins[k]) ** _POWERS)

    def replace(self, k: int, start: float, origin: float, coeffs: np.ndarray) -> None:
        self.starts[k], self.origins[k], self.coeffs[k] = start, origin, coeffs

    def shift_yaw(self, first: int, turns: int) -> None:
        """Add ``turns`` full turns to the yaw of segments ``first..``."""
        self.coeffs[first:, 0, YAW] += 2.0 * np.pi * turns


def rest_to_rest(start: np.ndarray, end: np.ndarray, duration: np.ndarray) -> np.ndarray:
    """Minimum-jerk coefficients (m, 7, c) from ``start`` to ``end`` (m, c) over ``duration`` (m,) s.

    At rest (zero velocity and acceleration) at both ends.
    """
    delta = end - start
    d = duration[:, None]
    coeffs = np.zeros((len(start), DEGREE + 1, start.shape[1]))
    coeffs[:, 0] = start
    coeffs[:, 3], coeffs[:, 4], coeffs[:, 5] = 10.0 * delta / d**3, -15.0 * delta / d**4, 6.0 * delta / d**5
    return coeffs


def to_rest(state: np.ndarray, end: np.ndarray, duration: float) -> np.ndarray:
    """Quintic coefficients (7, c) from ``state`` to rest at ``end`` (c,) after ``duration`` s.

    ``state`` (3, c): position, velocity and acceleration at the start, per channel.
    """
    p0, v0, a0 = state
    h, d = end - p0, duration
    coeffs = np.zeros((DEGREE + 1, len(end)))
    coeffs[0], coeffs[1], coeffs[2] = p0, v0, a0 / 2.0
    coeffs[3] = (20.0 * h - 12.0 * v0 * d - 3.0 * a0 * d**2) / (2.0 * d**3)
    coeffs[4] = (-30.0 * h + 16.0 * v0 * d + 3.0 * a0 * d**2) / (2.0 * d**4)
    coeffs[5] = (12.0 * h - 6.0 * v0 * d - a0 * d**2) / (2.0 * d**5)
    return coeffs


def height_to_rest(state: np.ndarray, duration: float, profile: np.ndarray | None = None) -> np.ndarray:
    """Coefficients (7,) of a height from ``state`` (3,) (z m, ż m/s, z̈ m/s²) to rest on the ground after
    ``duration`` s, never below it.

    The quintic :func:`to_rest` plus ``c · 64 s³ (1 - s)³`` (``s = τ / duration``: zero value, velocity and
    acceleration at both ends, so the ends are kept): ``c`` fits the height to ``profile`` (heights at
    :data:`_SPEED_SAMPLES` evenly spaced instants of the duration, least squares; e.g. the old swing's rest
    stretched to the new touchdown, so that the foot clears the ground as long as it moves), and is at
    least the lift that keeps ``z >= 0`` (a foot descending fast towards a later touchdown would otherwise
    dip under the ground).
    """
    coeffs = to_rest(state[:, None], np.zeros(1), duration)[:, 0]
    bump = swing_height_coeffs(1.0, np.array([duration]))[0]
    tau = np.linspace(0.0, duration, _SPEED_SAMPLES) ** _POWERS[:, None]  # (7, n)
    quintic, shape = coeffs @ tau, bump @ tau
    inner = slice(1, -1)
    lift = float((-quintic[inner] / shape[inner]).max(initial=0.0))
    if profile is not None:
        lift = max(lift, float((profile - quintic) @ shape / (shape @ shape)))
    if lift > 0.0:
        coeffs = coeffs + (lift * (1.0 + 1e-9) + 1e-12) * bump
    return coeffs


def swing_height_coeffs(height: float, duration: np.ndarray) -> np.ndarray:
    """Coefficients (m, 7) of ``z = 64 H s³ (1 - s)³``, ``s = τ / D``: apex ``H`` at mid-swing, rest at both ends."""
    d = duration
    coeffs = np.zeros((len(d), DEGREE + 1))
    coeffs[:, 3], coeffs[:, 4], coeffs[:, 5], coeffs[:, 6] = (
        64.0 * height / d**3, -192.0 * height / d**4, 192.0 * height / d**5, -64.0 * height / d**6)
    return coeffs


#: ``rotation_slots`` of :func:`_evaluate` when no rotation is wanted.
_NO_ROTATIONS = np.zeros((0, 2, 0), dtype=np.int64)

_BINOMIAL = np.array([[math.comb(j, k) for j in range(DEGREE + 1)] for k in range(DEGREE + 1)], dtype=float)
_SHIFT_POWERS = np.maximum(_POWERS[None, :] - _POWERS[:, None], 0)  # j - k above the diagonal


def _shifted(coeffs: np.ndarray, offset: float) -> np.ndarray:
    """Coefficients (7, c) of ``p(τ' + offset)`` in τ' (the polynomial re-expressed from a later origin)."""
    return (_BINOMIAL * offset**_SHIFT_POWERS) @ coeffs  # _BINOMIAL is 0 below the diagonal


def nominal_trajectories(plan: FootstepPlan, double_support_duration: float,
                         swing_height: float) -> dict[Foot, _Piecewise]:
    """The reference of each foot walking ``plan`` with nominal swings (no retarget).

    Feet alternate: the foot of footstep 0 owns the even footsteps, the other the odd
    ones; footstep i >= 2 is a swing from footstep i - 2.
    """
    steps = plan.steps
    values = np.array([(s.x, s.y, s.yaw, s.t) for s in steps])  # (M, 4)
    m_all = len(steps)
    poses = np.zeros((m_all, 4))
    poses[:, [X, Y, YAW]] = values[:, :3]
    # Unwrap the yaw along each foot's footsteps: every turn the short way.
    turns = _wrap(values[2:, 2] - values[:-2, 2])
    for parity in (0, 1):
        poses[parity + 2::2, YAW] = values[parity, 2] + np.cumsum(turns[parity::2])
    touchdown = values[:, 3]
    lift = touchdown[1:-1] + double_support_duration  # of footsteps 2..M-1
    duration = touchdown[2:] - lift
    swung = duration >= MIN_SWING_DURATION
    safe = np.where(swung, duration, 1.0)
    swings = rest_to_rest(poses[:-2], poses[2:], safe)  # (M-2, 7, 4): the swing to footstep i at row i - 2
    swings[:, :, Z] = swing_height_coeffs(swing_height, safe)
    feet: dict[Foot, _Piecewise] = {}
    for parity in (0, 1):
        index = np.arange(parity, m_all, 2)  # this foot's footsteps
        m = len(index) - 1  # its swings
        rows = index[1:] - 2
        # Segments: stance 0, swing 1, stance 1, ..., swing m, stance m (instant swings dropped below).
        k = 2 * m + 1
        starts, ends = np.empty(k), np.empty(k)
        starts[0] = -np.inf
        starts[1::2], starts[2::2] = lift[rows], touchdown[index[1:]]
        ends[0::2] = np.append(lift[rows], np.inf)
        ends[1::2] = touchdown[index[1:]]
        origins = starts.copy()
        origins[0] = ends[0] if m else touchdown[index[0]]  # keeps τ small (a constant anyway)
        coeffs = np.zeros((k, DEGREE + 1, 4))
        coeffs[0::2, 0] = poses[index]
        coeffs[1::2] = swings[rows]
        swing = np.zeros(k, dtype=bool)
        swing[1::2] = swung[rows]
        step_of = np.empty(k, dtype=int)
        step_of[0::2], step_of[1::2] = index, index[1:]
        keep = np.ones(k, dtype=bool)
        keep[1::2] = swung[rows]  # an instant swing: the next stance starts at its touchdown
        feet[steps[parity].foot] = _Piecewise(starts[keep], origins[keep], coeffs[keep], ends[keep], swing[keep],
                                              step_of[keep])
    return feet


def _keep_swing(old: _Piecewise, k: int, new: _Piecewise) -> _Piecewise:
    """``new`` with the swing ``k`` of ``old`` kept until it touches down (``old.ends[k]``): the same polynomial,
    then ``new``'s segments from that touchdown on."""
    touchdown = old.ends[k]
    after = int(np.searchsorted(new.starts, touchdown - SAME_TOLERANCE, "left"))
    return _Piecewise(
        starts=np.concatenate([[-np.inf], new.starts[after:]]),
        origins=np.concatenate([old.origins[k:k + 1], new.origins[after:]]),
        coeffs=np.concatenate([old.coeffs[k:k + 1], new.coeffs[after:]]),
        ends=np.concatenate([old.ends[k:k + 1], new.ends[after:]]),
        swing=np.concatenate([[True], new.swing[after:]]),
        steps=np.concatenate([old.steps[k:k + 1], new.steps[after:]]),
    )


class _SegmentGrid:
    """Both feet's piecewise polynomials indexed together, for sampling in one call (:mod:`.feet_kernel`).

    The segment starts of both feet, merged, cut the time line into intervals
    on which each foot is on one segment: a ``searchsorted`` over them gives
    a sample's interval, and the tables per interval (built once per plan)
    give both feet's origin, derivative coefficients and swing flag.

    Attributes:
        starts: (G,) merged finite segment starts, in s; interval g is [starts[g-1], starts[g]).
        origins: (2, G + 1) per foot and interval, the segment's polynomial origin, in s.
        derivatives: (2, G + 1, 7, 12) the segment's coefficients of position, velocity and acceleration.
        swing: (2, G + 1) whether the segment is a swing.
    """

    def __init__(self, left: _Piecewise, right: _Piecewise) -> None:
        self.starts = np.unique(np.concatenate([left.starts[1:], right.starts[1:]]))
        # The segment of each foot at each interval: the one in force at the interval's start.
        segments = np.zeros((2, len(self.starts) + 1), dtype=int)
        for side, piecewise in enumerate((left, right)):
            segments[side, 1:] = np.searchsorted(piecewise.starts, self.starts, "right") - 1
        feet = (left, right)
        self.origins = np.stack([feet[f].origins[segments[f]] for f in range(2)])
        self.derivatives = np.stack([feet[f].derivatives()[segments[f]] for f in range(2)])
        self.swing = np.stack([feet[f].swing[segments[f]] for f in range(2)])

    def values(self, times: np.ndarray) -> np.ndarray:
        """(2, n, 3, 4) at ``times`` (n,): see :meth:`FeetTrajectory.sample_values`."""
        n = len(times)
        out = np.empty(24 * n)
        self.write(out, np.arange(24 * n).reshape(2, n, 3, 4), _NO_ROTATIONS, times)
        return out.reshape(2, n, 3, 4)

    def write(self, out: np.ndarray, slots: np.ndarray, rotation_slots: np.ndarray, times: np.ndarray) -> float:
        """See :meth:`FeetTrajectory.sample_into`."""
        return _evaluate(out, slots, rotation_slots, times, self.starts, self.origins, self.derivatives)

    def swinging(self, times: np.ndarray) -> np.ndarray:
        """(2, n) whether each foot is in a swing at ``times``."""
        return self.swing.take(np.searchsorted(self.starts, times, "right"), axis=1)


class FeetTrajectory:
    """The reference of both feet, kept C2 while the plan's footsteps move.

    Call :meth:`update` once per tick with the plan being walked (the same
    object again is free), then :meth:`sample` at the times needed (the next
    tick, the horizon's samples). Samples are meant for times at or after the
    last update: a retarget replaces the rest of a swing, not its past.

    Attributes:
        retargets: How many swings in progress were replanned.
        over_speed: How many of those needed more than ``swing_max_speed``.
        max_retarget_speed: Largest peak speed of a replanned swing, in m/s.
        last_retarget: The latest :class:`Retarget`, if any.
        jumps: How many times a new plan put a foot somewhere it could not
            reach continuously (e.g. on the ground elsewhere while it was in
            the air); the reference then jumps to the new plan.
    """

    def __init__(self, double_support_duration: float, swing_height: float = 0.05,
                 swing_max_speed: float = 2.0) -> None:
        if swing_height < 0.0 or not math.isfinite(swing_height):
            raise ValueError(f"swing_height must be >= 0, got {swing_height!r}")
        self.double_support_duration = float(double_support_duration)
        self.swing_height = float(swing_height)
        self.swing_max_speed = float(swing_max_speed)
        self.plan: FootstepPlan | None = None
        self._feet: dict[Foot, _Piecewise] = {}
        self._grid: _SegmentGrid | None = None  # both feet, indexed for sampling
        self.retargets = 0
        self.over_speed = 0
        self.max_retarget_speed = 0.0
        self.last_retarget: Retarget | None = None
        self.jumps = 0

    @classmethod
    def from_settings(cls, settings: ControllerSettings) -> FeetTrajectory:
        return cls(settings.double_support_duration, settings.swing_height, settings.swing_max_speed)

    @property
    def has_feet(self) -> bool:
        """Whether a plan was ever given (before it, there is no foot to sample)."""
        return bool(self._feet)

    def update(self, t: float, plan: FootstepPlan | None) -> tuple[Retarget, ...]:
        """Follow ``plan`` from ``t`` on; returns the swings replanned at ``t``.

        A swing in progress whose footstep and times are unchanged keeps its
        polynomial; one whose footstep or touchdown time changed is replanned
        from the foot's state at ``t``. ``None`` (no plan: standing) keeps the
        current references (a foot in the air lands where it was going).
        """
        if plan is None or plan is self.plan:
            return ()
        if self.plan is not None and plan.steps == self.plan.steps:
            self.plan = plan  # the same footsteps: nothing to replan
            return ()
        new, events, jumped = self._continued(t, plan)
        for event in events:
            self.retargets += 1
            self.over_speed += event.over_speed
            self.max_retarget_speed = max(self.max_retarget_speed, event.peak_speed)
            self.last_retarget = event
        self.jumps += len(jumped)
        self.plan, self._feet = plan, new
        self._grid = _SegmentGrid(new["left"], new["right"])
        return events

    def preview(self, t: float, plan: FootstepPlan) -> tuple[tuple[Retarget, ...], tuple[Foot, ...]]:
        """What :meth:`update` ``(t, plan)`` would do, without doing it: the swings it would replan and the feet
        whose reference would jump (a foot on the ground put elsewhere, a swing with no time left to land)."""
        if not self._feet or plan is self.plan or (self.plan is not None and plan.steps == self.plan.steps):
            return (), ()
        _, events, jumped = self._continued(t, plan)
        return events, jumped

    def reconfigure(self, t: float, settings: ControllerSettings) -> None:
        """Take new ``swing_height``, ``swing_max_speed`` and ``double_support_duration`` from ``t`` on.

        The swing in progress at ``t`` is kept as it is (its polynomial, C2); later swings of the plan are
        nominal swings of the new settings. A foot on the ground whose lift-off the new double support would
        put before ``t`` lifts off at ``t`` (a nominal swing over what is left until its touchdown).

        Raises:
            ValueError: for a negative ``swing_height``.
        """
        if settings.swing_height < 0.0 or not math.isfinite(settings.swing_height):
            raise ValueError(f"swing_height must be >= 0, got {settings.swing_height!r}")
        same = (settings.swing_height == self.swing_height
                and settings.double_support_duration == self.double_support_duration)
        self.swing_max_speed = float(settings.swing_max_speed)
        if same:
            return
        self.double_support_duration = float(settings.double_support_duration)
        self.swing_height = float(settings.swing_height)
        if not self._feet:
            return
        new = nominal_trajectories(self.plan, self.double_support_duration, self.swing_height)
        for foot in FEET:
            old, fresh = self._feet[foot], new[foot]
            k_old = old.segment(t)
            if old.swing[k_old]:
                new[foot] = _keep_swing(old, k_old, fresh)
            else:
                self._continue(t, foot, old, fresh)
        self._feet = new
        self._grid = _SegmentGrid(new["left"], new["right"])

    def _continued(self, t: float, plan: FootstepPlan):
        """The nominal references of ``plan`` made to continue the current ones at ``t``: (feet, retargets, feet
        that jump)."""
        new = nominal_trajectories(plan, self.double_support_duration, self.swing_height)
        events: list[Retarget] = []
        jumped: list[Foot] = []
        if self._feet:
            for foot in FEET:
                event, jump = self._continue(t, foot, self._feet[foot], new[foot])
                if event is not None:
                    events.append(event)
                if jump:
                    jumped.append(foot)
        return new, tuple(events), tuple(jumped)

    def _continue(self, t: float, foot: Foot, old: _Piecewise, new: _Piecewise) -> tuple[Retarget | None, bool]:
        """Make ``new`` continue ``old`` at ``t`` (in place); the retarget if one was needed, and whether the
        reference jumps."""
        k_old, k_new = old.segment(t), new.segment(t)
        state, planned = old.state(t), new.state(t)
        # Same orientation, same number: put the new yaw chain on the old one's turn.
        turns = round(float(state[0, YAW] - planned[0, YAW]) / (2.0 * np.pi))
        if turns:
            new.shift_yaw(0, turns)
            planned[0, YAW] += 2.0 * np.pi * turns
        if not new.swing[k_new]:
            return None, bool(np.max(np.abs(planned - state)) > SAME_TOLERANCE)
        target = new.target(k_new)
        same_target = bool(old.swing[k_old]) and np.max(np.abs(old.target(k_old) - target)) <= SAME_TOLERANCE
        same_timing = bool(old.swing[k_old]) and abs(old.ends[k_old] - new.ends[k_new]) <= SAME_TOLERANCE \
            and abs(old.starts[k_old] - new.starts[k_new]) <= SAME_TOLERANCE
        if same_target and same_timing:
            new.replace(k_new, new.starts[k_new], old.origins[k_old], old.coeffs[k_old])
            return None, False
        remaining = float(new.ends[k_new] - t)
        if remaining < MIN_SWING_DURATION:
            return None, True  # touching down now: nothing left to replan
        coeffs = np.zeros((DEGREE + 1, 4))
        horizontal = [X, Y, YAW]
        coeffs[:, horizontal] = to_rest(state[:, horizontal], target[horizontal], remaining)
        if same_timing:
            coeffs[:, Z] = _shifted(old.coeffs[k_old, :, Z], t - old.origins[k_old])
        elif not old.swing[k_old]:  # on the ground until now: a nominal height from here (a late lift-off)
            coeffs[:, Z] = swing_height_coeffs(self.swing_height, np.array([remaining]))[0]
        else:  # retimed: the rest of the old height stretched to the new touchdown, as a guide
            left = max(float(old.ends[k_old] - t), 0.0)
            stretched = t + np.linspace(0.0, left, _SPEED_SAMPLES) - old.origins[k_old]
            profile = (stretched[:, None] ** _POWERS) @ old.coeffs[k_old, :, Z]
            if not same_target:  # it goes elsewhere: at least a nominal arc over what is left, to clear the ground
                arc = swing_height_coeffs(self.swing_height, np.array([remaining]))[0]
                profile = np.maximum(profile, (np.linspace(0.0, remaining, _SPEED_SAMPLES)[:, None] ** _POWERS) @ arc)
            coeffs[:, Z] = height_to_rest(state[:, Z], remaining, profile)
        new.replace(k_new, new.starts[k_new], t, coeffs)
        tau = np.linspace(0.0, remaining, _SPEED_SAMPLES)
        powers = tau[:, None] ** _POWERS
        velocity = powers @ (_DERIVATIVE[1] @ coeffs[:, [X, Y, Z]])
        peak = float(np.hypot(velocity[:, 0], velocity[:, 1]).max())
        peak_3d = float(np.sqrt((velocity**2).sum(axis=1)).max())
        path = powers @ coeffs[:, [X, Y, Z]]
        lowest = float(path[:, 2].min())
        grounded = (path[1:, 2] <= CONTACT_HEIGHT) & (path[:-1, 2] <= CONTACT_HEIGHT)
        ground = float(np.hypot(*np.diff(path[:, :2], axis=0).T)[grounded].sum())
        shift = float(np.hypot(*(target[:2] - (old.target(k_old)[:2] if old.swing[k_old] else state[0, :2]))))
        event = Retarget(t=float(t), foot=foot, step=int(new.steps[k_new]), shift=shift, remaining=remaining,
                         peak_speed=peak, over_speed=peak > self.swing_max_speed, peak_foot_speed=peak_3d,
                         lowest_height=lowest, ground_travel=ground)
        return event, False

    def sample_values(self, times: np.ndarray) -> np.ndarray:
        """Both feet's references at ``times`` (n,) s as one (2, n, 3, 4) array (the fast path of :meth:`sample`).

        Foot (left, right), time, derivative (position, velocity, acceleration),
        channel (x, y, z in m, m/s, m/s²; yaw in rad, rad/s, rad/s²).

        Raises:
            RuntimeError: before the first plan (no feet known).
        """
        if not self._feet:
            raise RuntimeError("no footstep plan yet: the feet are unknown")
        return self._grid.values(np.asarray(times, dtype=float).reshape(-1))

    def sample_into(self, out: np.ndarray, slots: np.ndarray, rotation_slots: np.ndarray,
                    times: np.ndarray) -> float:
        """Both feet at ``times`` (n,) s written where a message wants them, in one compiled call.

        Args:
            out: (m,) float64 array written into (it may be unaligned, e.g. a view of a serialized message).
            slots: (2, n, 3, 4) int64 index into ``out`` of each value of :meth:`sample_values`.
            rotation_slots: (2, 2, n) int64 index of ``sin(yaw/2)`` then ``cos(yaw/2)`` per foot and time
                (the z and w of the foot's orientation quaternion), or an empty (0, 2, 0) array.
            times: (n,) float64, in s.

        Returns the sum of the values written (finite exactly when every value is).

        Raises:
            RuntimeError: before the first plan (no feet known).
        """
        if not self._feet:
            raise RuntimeError("no footstep plan yet: the feet are unknown")
        return self._grid.write(out, slots, rotation_slots, times)

    def sample(self, times: np.ndarray) -> FeetSamples:
        """Both feet's references at ``times`` (n,), in s.

        Raises:
            RuntimeError: before the first plan (no feet known).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        values = self.sample_values(times)
        swinging = self._grid.swinging(times)  # a swing segment ends where the next stance starts: at touchdown
        feet = [FootSamples(position=v[:, 0, :3], yaw=v[:, 0, YAW], velocity=v[:, 1, :3], yaw_rate=v[:, 1, YAW],
                            acceleration=v[:, 2, :3], yaw_acceleration=v[:, 2, YAW], swinging=swinging[side])
                for side, v in enumerate(values)]
        return FeetSamples(times, feet[0], feet[1], values)

    def poses(self, times: np.ndarray) -> np.ndarray:
        """(n, 2, 4): per time, left then right foot x, y, z (m) and yaw (rad)."""
        return self.sample_values(times)[:, :, 0].transpose(1, 0, 2).copy()  # channels: x, y, z, yaw
