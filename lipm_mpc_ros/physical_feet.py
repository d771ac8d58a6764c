"""Physical feet: where a robot's two feet really are, moved only continuously by commanded samples.

A foot is a rigid sole of ``foot_length`` × ``foot_width`` (m). Its pose is
``(x, y, z, yaw)`` in the world frame: ``x, y`` (m) the sole's centre, ``z``
(m) the height of the sole above the ground (0: on it), ``yaw`` (rad) about
the vertical; its velocity ``(x', y', z', yaw')`` (m/s, rad/s) and
acceleration (m/s², rad/s²). Times are in s on the robot's clock.

Contact. A foot is *in contact* (it can carry weight) while
``z <= contact_height`` (:data:`CONTACT_HEIGHT`, 10 µm). A commanded stance
is exactly at height 0 (:mod:`~lipm_mpc_ros.swing_foot`'s references, the
``walking_trajectory`` message), so a foot is in contact from its touchdown
until it lifts; a nominal swing rises 10 µm within about 1.5 % of its duration
(``64 H s³ (1 - s)³``). The support is the convex hull of the soles in
contact, true foot size (:meth:`PhysicalFeet.support`); with no sole in
contact there is none (a LIPM robot falls).

Commands. :meth:`PhysicalFeet.command` gives samples ``(time, pose,
velocity, acceleration)`` of both feet ahead of now (what
``walking_trajectory`` carries, or
:meth:`~lipm_mpc_ros.swing_foot.FeetTrajectory.sample_values` offline); they
replace the previous ones. The feet are unknown until the first command,
which puts them where its first sample says (the robot stood there). From
then on a foot follows, from its own state, the quintic Hermite interpolant
to the next sample and from sample to sample (C2, exact at the samples:
commanded each control period, the feet are the reference at every tick;
the references' swings are quintics and the degree-6 height, so even the
horizon's samples 0.1 s apart are followed to a few tenths of a µm). Past the
last sample it stays.

Speed limit, jumps. A foot never moves faster than ``max_speed`` (linear
speed of x, y, z). A segment that would need more is replaced by a straight
line at ``max_speed`` towards its sample: the foot lags, and catches up on
later segments (reaching a sample, it takes that sample's motion on). When
it falls short of the commanded pose by more than :data:`JUMP_TOLERANCE` the
command was a jump (a teleport): a :class:`FootFault` ``"jump"``, counted
once per episode (until the foot reaches a sample again). A foot in contact
that moves horizontally or turns by more than :data:`SLIDE_TOLERANCE` (sole
corners' travel) within one contact phase slides under its load: a
:class:`FootFault` ``"slide"``, once per contact phase (not on top of a
jump). The ground stops a foot: where a segment would take it below the
ground the sole rests on it (height, vertical velocity and acceleration 0: a
segment planned from there does not rebound off the ground, as one from the
interpolant's upward acceleration would).

No fresh command. After :meth:`PhysicalFeet.hold` (the caller's timeout), a
foot in contact stays; a foot in the air follows the last command until it
touches down (to the end of the segment in which it touches: the sample
after its touchdown, on the ground), then stays. The next command ends the
hold.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .footsteps import FEET, Foot
from .support_polygon import SupportPolygon, double_support, sole

#: A sole at most this high above the ground is in contact, in m.
CONTACT_HEIGHT: float = 1e-5
#: Travel of a loaded sole's corners within one contact phase beyond which it slides (a fault), in m.
SLIDE_TOLERANCE: float = 1e-3
#: Shortfall of a speed-limited foot from its commanded pose beyond which the command was a jump, in m.
JUMP_TOLERANCE: float = 1e-3
#: Largest magnitude of a feet command's position (m), yaw (rad) or rate: anything beyond is a broken producer
#: (as the nodes' MAX_MAGNITUDE for other inputs), and the soles' hull would lose its precision there.
MAX_COMMAND_MAGNITUDE: float = 1e6
#: Default largest speed of a foot, in m/s (the fake robot's ``max_foot_speed``).
MAX_FOOT_SPEED: float = 3.0
#: A first sample closer to now than this fraction of its lead over the command's issue time is skipped
#: (a command delivered late: the foot goes to the next sample rather than rushing to this one).
MIN_LEAD_FRACTION: float = 0.25
#: Two times closer than this are the same instant, in s.
SAME_TIME: float = 1e-9
#: Faults kept in :attr:`PhysicalFeet.recent_faults`.
RECENT_FAULTS: int = 100
#: Fractions of a segment at which its speed is measured (peak speed, speed limit).
_SPEED_POINTS: tuple[float, ...] = tuple(k / 8 for k in range(9))
#: Pieces a segment is cut into to bracket the instants its height crosses the contact height.
_CROSSING_GRID: int = 16
X, Y, Z, YAW = range(4)
_ZERO: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FootFault:
    """A commanded foot move the physical foot could not make.

    Attributes:
        t: When it started, in s.
        foot: Which foot.
        kind: ``"jump"`` (would have needed more than the speed limit) or ``"slide"`` (moved while in contact).
        size: Commanded displacement (jump) or distance slid (slide), in m.
        speed: Speed the commanded move needed (jump) or the foot's speed when it slid too far (slide), in m/s.
    """

    t: float
    foot: Foot
    kind: Literal["jump", "slide"]
    size: float
    speed: float

    def describe(self) -> str:
        what = "jump" if self.kind == "jump" else "slide on the ground"
        return f"{self.foot} foot {what} of {self.size * 1e3:.1f} mm at {self.speed:.2f} m/s at {self.t:.3f} s"


@dataclass(frozen=True)
class SupportPiece:
    """The support over ``[start, end]`` (s): the soles in contact (None: no foot on the ground)."""

    start: float
    end: float
    polygon: SupportPolygon | None


class _Segment:
    """One foot's motion on ``[start, end]``: ``Σ_k c_k τ^k`` (k = 0..5) per channel, ``τ = t - start``.

    Channels x, y, z (m) and yaw (rad), as lists of Python floats (cheaper than arrays for 4-vectors).

    Attributes:
        coeffs: Six 4-vectors: the coefficients of τ⁰ … τ⁵.
        end_state: Pose, velocity and acceleration where it ends (exactly the sample's for a Hermite segment).
        still: The foot rests at ``coeffs[0]``.
        arrives: It ends on its sample (False: a speed-limited line that falls short).
        speeds: Linear speed at ``start + f (end - start)`` for f in :data:`_SPEED_POINTS`, in m/s.
    """

    __slots__ = ("start", "end", "coeffs", "end_state", "still", "arrives", "speeds")

    def __init__(self, start: float, end: float, coeffs: list[list[float]], end_state: tuple[list[float], ...],
                 still: bool = False, arrives: bool = True) -> None:
        self.start, self.end, self.coeffs, self.end_state = start, end, coeffs, end_state
        self.still, self.arrives = still, arrives
        self.speeds = [0.0] * len(_SPEED_POINTS) if still else [self._speed(f * (end - start)) for f in _SPEED_POINTS]

    def _speed(self, tau: float) -> float:
        _, c1, c2, c3, c4, c5 = self.coeffs
        return math.sqrt(sum((c1[i] + tau * (2.0 * c2[i] + tau * (3.0 * c3[i] + tau * (4.0 * c4[i]
                                                                                      + tau * 5.0 * c5[i])))) ** 2
                             for i in (X, Y, Z)))

    @property
    def peak(self) -> float:
        """Largest speed measured on the whole segment, in m/s."""
        return max(self.speeds)

    def state(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Pose, velocity and acceleration at ``t`` (height not clamped)."""
        c0, c1, c2, c3, c4, c5 = self.coeffs
        if self.still:
            return list(c0), list(_ZERO), list(_ZERO)
        tau = t - self.start
        return ([c0[i] + tau * (c1[i] + tau * (c2[i] + tau * (c3[i] + tau * (c4[i] + tau * c5[i]))))
                 for i in range(4)],
                [c1[i] + tau * (2.0 * c2[i] + tau * (3.0 * c3[i] + tau * (4.0 * c4[i] + tau * 5.0 * c5[i])))
                 for i in range(4)],
                [2.0 * c2[i] + tau * (6.0 * c3[i] + tau * (12.0 * c4[i] + tau * 20.0 * c5[i])) for i in range(4)])

    def peak_speed(self, until: float) -> float:
        """Largest speed measured on ``[start, until]``, in m/s."""
        if self.still:
            return 0.0
        span = self.end - self.start
        return max((s for f, s in zip(_SPEED_POINTS, self.speeds) if self.start + f * span <= until + SAME_TIME),
                   default=0.0)

    def contact_changes(self, a: float, b: float, height: float) -> list[float]:
        """Times in ``(a, b)`` at which the height crosses ``height`` (to float resolution)."""
        if self.still:
            return []
        z = [c[Z] for c in self.coeffs]
        z[0] -= height
        lo, hi = a - self.start, b - self.start
        reach = sum(abs(c) * hi ** k for k, c in enumerate(z) if k)  # bound of |z(τ) - z(0)| on [0, hi]
        if z[0] - reach > 0.0 or z[0] + reach <= 0.0:
            return []  # in the air, or on the ground, throughout

        def value(tau: float) -> float:
            return z[0] + tau * (z[1] + tau * (z[2] + tau * (z[3] + tau * (z[4] + tau * z[5]))))

        crossings = []
        grid = [lo + (hi - lo) * k / _CROSSING_GRID for k in range(_CROSSING_GRID + 1)]
        for left, right in zip(grid[:-1], grid[1:]):
            down = value(left) <= 0.0
            if down == (value(right) <= 0.0):
                continue
            for _ in range(80):  # bisection to float resolution (the crossing is bracketed)
                middle = 0.5 * (left + right)
                if middle in (left, right):
                    break
                if (value(middle) <= 0.0) == down:
                    left = middle
                else:
                    right = middle
            crossings.append(self.start + right)
        return crossings


def _hermite(p: list[float], v: list[float], a: list[float], target: list[float], target_velocity: list[float],
             target_acceleration: list[float], h: float) -> list[list[float]]:
    """Quintic coefficients from ``(p, v, a)`` to ``(target, target_velocity, target_acceleration)`` in ``h`` s."""
    c3, c4, c5 = [], [], []
    for i in range(4):
        gap = target[i] - p[i] - v[i] * h - 0.5 * a[i] * h * h
        gap_velocity = target_velocity[i] - v[i] - a[i] * h
        gap_acceleration = target_acceleration[i] - a[i]
        c3.append((10.0 * gap - 4.0 * gap_velocity * h + 0.5 * gap_acceleration * h * h) / h ** 3)
        c4.append((-15.0 * gap + 7.0 * gap_velocity * h - gap_acceleration * h * h) / h ** 4)
        c5.append((6.0 * gap - 3.0 * gap_velocity * h + 0.5 * gap_acceleration * h * h) / h ** 5)
    return [list(p), list(v), [0.5 * x for x in a], c3, c4, c5]


class _Foot:
    """One physical foot: its state, its command, its segment in progress and its bookkeeping."""

    def __init__(self, name: Foot, feet: PhysicalFeet) -> None:
        self.name, self.feet = name, feet
        self.t = math.nan
        self.pose, self.velocity, self.acceleration = list(_ZERO), list(_ZERO), list(_ZERO)
        self.times: list[float] = []
        self.samples: list[tuple[list[float], list[float], list[float]]] = []  # pose, velocity, acceleration
        self.next = 0  # index of the next sample
        self.segment: _Segment | None = None
        self.contact = True
        self.slide = 0.0  # travel of the sole in contact since this contact phase began, in m
        self.faulted = False  # a fault was counted in this contact phase
        self.lagging = False  # behind its command after a jump, until it reaches a sample
        self.hold = False
        self.peak = 0.0

    # ----------------------------------------------------------- commands
    def place(self, t: float, pose: list[float], velocity: list[float], acceleration: list[float]) -> None:
        self.t, self.pose, self.velocity, self.acceleration = t, list(pose), list(velocity), list(acceleration)
        self.pose[Z] = max(self.pose[Z], 0.0)
        self.contact = self.pose[Z] <= self.feet.contact_height

    def set_command(self, times: list[float], samples: list[tuple[list[float], list[float], list[float]]]) -> None:
        self._cut()
        self.times, self.samples, self.next = times, samples, 0
        self.hold = False

    def stop(self) -> None:
        """Stay where it is: no segment, no command."""
        self._cut()
        self.times, self.samples, self.next = [], [], 0
        self.velocity, self.acceleration = list(_ZERO), list(_ZERO)

    def _cut(self) -> None:
        """End the segment in progress at the foot's time (its speed so far counted)."""
        if self.segment is not None:
            self.peak = max(self.peak, self.segment.peak_speed(self.t))
            self.segment = None

    # ------------------------------------------------------------- motion
    def _plan(self) -> _Segment | None:
        """The segment from the foot's state to its next sample (None: nothing commanded, it stays)."""
        if self.hold and self.contact:
            return None
        times, t = self.times, self.t
        k = self.next
        while k < len(times) and times[k] <= t + SAME_TIME:
            k += 1
        self.next = k
        if k >= len(times):
            return None
        end, (target, target_velocity, target_acceleration) = times[k], self.samples[k]
        p, v, a = self.pose, self.velocity, self.acceleration
        target = list(target)
        turns = round((p[YAW] - target[YAW]) / (2.0 * math.pi))  # sample yaws are in (-π, π]: the short way
        if turns:
            target[YAW] += 2.0 * math.pi * turns
        if target == p and not (any(v) or any(a) or any(target_velocity) or any(target_acceleration)):
            return _Segment(t, end, [p] + [list(_ZERO)] * 5, (p, list(_ZERO), list(_ZERO)), still=True)
        h = end - t
        segment = _Segment(t, end, _hermite(p, v, a, target, target_velocity, target_acceleration, h),
                           (target, list(target_velocity), list(target_acceleration)))
        peak, limit = segment.peak, self.feet.max_speed
        if peak <= limit * (1.0 + 1e-9):
            return segment
        # Too fast: a straight line at the speed limit towards the sample.
        distance = math.sqrt(sum((target[i] - p[i]) ** 2 for i in (X, Y, Z)))
        reach = limit * h
        fraction = 1.0 if distance <= reach else reach / distance
        reached = [p[i] + fraction * (target[i] - p[i]) for i in range(4)]
        if distance - reach > JUMP_TOLERANCE and not self.lagging:
            self.lagging = self.faulted = True
            self.feet._fault(FootFault(t, self.name, "jump", distance, peak))
        line = [(reached[i] - p[i]) / h for i in range(4)]
        if fraction == 1.0:  # there: it takes the sample's motion on (stopping dead rather than overshooting)
            return _Segment(t, end, [p, line] + [list(_ZERO)] * 4,
                            (target, list(target_velocity), list(target_acceleration)))
        return _Segment(t, end, [p, line] + [list(_ZERO)] * 4, (reached, list(line), list(_ZERO)), arrives=False)

    def advance(self, t_end: float, record: list | None) -> None:
        """Move to ``t_end``; with ``record``, append ``(start, end, segment or None, pose)`` per stretch.

        A move shorter than :data:`SAME_TIME` is none (times computed two ways differ by rounding).
        """
        if t_end - self.t <= SAME_TIME:
            return
        while self.t < t_end:
            segment = self.segment
            if segment is None:
                segment = self.segment = self._plan()
                if segment is None:
                    if record is not None:
                        record.append((self.t, t_end, None, self.pose))
                    if any(self.velocity) or any(self.acceleration):
                        self.velocity, self.acceleration = list(_ZERO), list(_ZERO)
                    self.t = t_end
                    return
            end = min(t_end, segment.end)
            if record is not None:
                record.append((self.t, end, segment, None))
            self.t = end
            if segment.still:
                if end >= segment.end:
                    self.segment = None
                    if self.lagging:  # at its command's pose: the jump is over
                        self.lagging, self.slide = False, 0.0
                continue
            before, arrived = self.pose, end >= segment.end
            if arrived:
                pose, velocity, acceleration = (list(x) for x in segment.end_state)
                self._cut()
            else:
                pose, velocity, acceleration = segment.state(end)
            if pose[Z] < 0.0:  # the ground stops the sole: at rest on it (no rebound from the interpolant's curve)
                pose[Z] = velocity[Z] = acceleration[Z] = 0.0
            self.pose, self.velocity, self.acceleration = pose, velocity, acceleration
            self._touch(before, end)
            if arrived and segment.arrives and self.lagging:  # caught up with its command: the jump is over
                self.lagging, self.slide = False, 0.0

    def _touch(self, before: list[float], t: float) -> None:
        """Contact bookkeeping after a move from ``before``: slides, lift-offs, touchdowns."""
        pose = self.pose
        contact = pose[Z] <= self.feet.contact_height
        if contact and self.contact:
            self.slide += (math.hypot(pose[X] - before[X], pose[Y] - before[Y])
                           + self.feet.sole_radius * abs(pose[YAW] - before[YAW]))
            if self.slide > SLIDE_TOLERANCE and not self.faulted and not self.lagging:
                self.faulted = True
                self.feet._fault(FootFault(t, self.name, "slide", self.slide, math.hypot(*self.velocity[:3])))
        elif not contact:
            self.slide, self.faulted = 0.0, False
        self.contact = contact  # held: a foot that touches ends its segment (on its sample), then stays


class PhysicalFeet:
    """The two feet of a robot as physical objects (see the module docstring).

    Args:
        foot_length, foot_width: True sole size, in m.
        max_speed: Largest linear speed of a foot, in m/s.
        contact_height: Height up to which a sole is in contact, in m.

    Attributes:
        fault_count: Jumps and slides since start.
        recent_faults: The latest :data:`RECENT_FAULTS` faults.
    """

    def __init__(self, foot_length: float, foot_width: float, max_speed: float = MAX_FOOT_SPEED,
                 contact_height: float = CONTACT_HEIGHT) -> None:
        self.contact_height = float(contact_height)
        self._feet = (_Foot("left", self), _Foot("right", self))
        self.known = False
        self.fault_count = 0
        self.recent_faults: deque[FootFault] = deque(maxlen=RECENT_FAULTS)
        self.configure(foot_length, foot_width, max_speed)

    def configure(self, foot_length: float, foot_width: float, max_speed: float) -> None:
        """New sole size and speed limit, from now on (ValueError unless the speed limit is > 0)."""
        if not max_speed > 0.0:
            raise ValueError(f"max_speed must be > 0, got {max_speed!r}")
        self.foot_length, self.foot_width, self.max_speed = float(foot_length), float(foot_width), float(max_speed)
        self.sole_radius = 0.5 * math.hypot(foot_length, foot_width)  # corner travel per rad of turn
        self._polygon_key: tuple | None = None
        self._polygon: SupportPolygon | None = None

    # ------------------------------------------------------------ commands
    @staticmethod
    def check_command(times: np.ndarray, poses: np.ndarray, velocities: np.ndarray,
                      accelerations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A feet command's arrays as floats (accelerations None: zero), checked as :meth:`command` needs them.

        Raises:
            ValueError: on mismatched shapes, non-finite values, or times that go back.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        poses, velocities = np.asarray(poses, dtype=float), np.asarray(velocities, dtype=float)
        accelerations = np.zeros_like(poses) if accelerations is None else np.asarray(accelerations, dtype=float)
        n = len(times)
        if n == 0:
            raise ValueError("a feet command needs at least one sample")
        if not poses.shape == velocities.shape == accelerations.shape == (2, n, 4):
            raise ValueError(f"feet poses, velocities and accelerations must have shape (2, {n}, 4), got "
                             f"{poses.shape}, {velocities.shape}, {accelerations.shape}")
        if not math.isfinite(float(times.sum()) + float(poses.sum()) + float(velocities.sum())
                             + float(accelerations.sum())):
            raise ValueError("feet command is not finite")
        if n > 1 and bool((times[1:] <= times[:-1]).any()):
            raise ValueError("feet command sample times must increase")
        largest = max(float(np.abs(poses).max()), float(np.abs(velocities).max()), float(np.abs(accelerations).max()))
        if largest > MAX_COMMAND_MAGNITUDE:
            raise ValueError(f"feet command has a value of magnitude {largest:.3g}, beyond {MAX_COMMAND_MAGNITUDE:g}"
                             " (m, rad and their rates)")
        return times, poses, velocities, accelerations

    def command(self, t: float, times: np.ndarray, poses: np.ndarray, velocities: np.ndarray,
                accelerations: np.ndarray | None = None, issued: float | None = None) -> None:
        """Samples of both feet from ``t`` (s) on, replacing the previous ones.

        Args:
            t: Now (the feet are moved there first).
            times: (n,) sample times in s, increasing; those not after ``t`` are dropped.
            poses: (2, n, 4) left, right foot x, y, z (m), yaw (rad) at ``times``.
            velocities: (2, n, 4) their velocities (m/s, rad/s).
            accelerations: (2, n, 4) their accelerations (m/s², rad/s²); None: zero.
            issued: When the command was computed, in s (e.g. the message stamp): a first sample
                closer to ``t`` than :data:`MIN_LEAD_FRACTION` of its lead over ``issued`` is skipped
                when later samples follow.

        Raises:
            ValueError: on mismatched shapes, non-finite values, or times that go back (:meth:`check_command`).
        """
        times, poses, velocities, accelerations = self.check_command(times, poses, velocities, accelerations)
        n = len(times)
        if self.known:
            self.advance(t)
        sample_times = times.tolist()
        first = bisect.bisect_right(sample_times, t + SAME_TIME)
        if issued is not None and n - first > 1 and sample_times[first] - t < MIN_LEAD_FRACTION * (
                sample_times[first] - issued):
            first += 1
        if not self.known:  # the robot stood there
            at = min(first, n - 1)
            for side, foot in enumerate(self._feet):
                foot.place(t, poses[side, at].tolist(), velocities[side, at].tolist(),
                           accelerations[side, at].tolist())
            self.known = True
        samples = np.stack([poses[:, first:], velocities[:, first:], accelerations[:, first:]], axis=2).tolist()
        for side, foot in enumerate(self._feet):
            foot.set_command(sample_times[first:], samples[side])

    def hold(self) -> None:
        """No fresh command: feet in contact stay, feet in the air land along the last command, then stay."""
        for foot in self._feet:
            if not foot.hold:
                foot.hold = True
                if foot.contact:
                    foot.stop()

    @property
    def holding(self) -> bool:
        return all(foot.hold for foot in self._feet)

    def restart(self, t: float) -> None:
        """The clock restarted at ``t`` (s): the feet stay where they are, their command is dropped."""
        for foot in self._feet:
            foot.stop()
            foot.t = t

    # -------------------------------------------------------------- motion
    def advance(self, t: float, pieces: bool = False) -> list[SupportPiece]:
        """Move both feet to ``t`` (s; nothing before the first command or backwards).

        Returns:
            With ``pieces``, the support over the interval moved through, split where a foot's
            contact changes (its height, a quintic, crossing the contact height: bracketed on a grid
            of :data:`_CROSSING_GRID` pieces, then bisected to float resolution); else an empty list.
        """
        if not self.known:
            return []
        start = self._feet[0].t
        if not t > start:
            return []
        records: tuple[list, list] | tuple[None, None] = ([], []) if pieces else (None, None)
        for foot, record in zip(self._feet, records):
            foot.advance(t, record)
        return self._pieces(start, t, records) if pieces else []

    def _pieces(self, start: float, end: float, records: tuple[list, list]) -> list[SupportPiece]:
        cuts = {start, end}
        for record in records:
            for a, b, segment, _ in record:
                if segment is not None:
                    cuts.update(segment.contact_changes(a, b, self.contact_height))
        times = sorted(cuts)
        result = []
        for a, b in zip(times[:-1], times[1:]):
            if b - a <= 0.0:
                continue
            middle = 0.5 * (a + b)
            poses = []
            for foot, record in zip(self._feet, records):
                covering = next((r for r in record if r[0] <= middle <= r[1]), None)
                if covering is None:  # it did not move (a step shorter than SAME_TIME)
                    poses.append(foot.pose)
                else:
                    poses.append(covering[3] if covering[2] is None else covering[2].state(middle)[0])
            contact = [p[Z] <= self.contact_height for p in poses]
            result.append(SupportPiece(a, b, self._support(contact, poses)))
        return result

    # ------------------------------------------------------------- outputs
    def support(self) -> SupportPolygon | None:
        """The convex hull of the soles in contact now (None: no foot in contact, or feet unknown)."""
        if not self.known:
            return None
        return self._support([f.contact for f in self._feet], [f.pose for f in self._feet])

    def _support(self, contact: list[bool], poses: list[list[float]]) -> SupportPolygon | None:
        key = tuple((p[X], p[Y], p[YAW]) if c else None for p, c in zip(poses, contact))
        if key != self._polygon_key:
            soles = [sole(p[0], p[1], p[2], self.foot_length, self.foot_width) for p in key if p is not None]
            self._polygon = None if not soles else soles[0] if len(soles) == 1 else double_support(*soles)
            self._polygon_key = key
        return self._polygon

    @property
    def time(self) -> float | None:
        """Time of the feet's state, in s (None: unknown)."""
        return self._feet[0].t if self.known else None

    @property
    def poses(self) -> np.ndarray:
        """(2, 4) left, right: x, y, z (m), yaw (rad) (NaN while unknown)."""
        return np.array([f.pose for f in self._feet]) if self.known else np.full((2, 4), np.nan)

    @property
    def velocities(self) -> np.ndarray:
        """(2, 4) left, right: m/s, rad/s."""
        return np.array([f.velocity for f in self._feet])

    @property
    def in_contact(self) -> tuple[bool, bool]:
        """Whether the left, right sole is in contact (both False while unknown)."""
        return tuple(self.known and f.contact for f in self._feet)  # type: ignore[return-value]

    @property
    def contact_names(self) -> str:
        """``left,right``, ``left``, ``right`` or ``none`` (``unknown`` before the first command)."""
        if not self.known:
            return "unknown"
        names = [name for name, c in zip(FEET, self.in_contact) if c]
        return ",".join(names) if names else "none"

    @property
    def max_speeds(self) -> np.ndarray:
        """(2,) largest linear speed each foot moved at since start (left, right), in m/s."""
        return np.array([max(f.peak, f.segment.peak_speed(f.t) if f.segment is not None else 0.0)
                         for f in self._feet])

    @property
    def last_fault(self) -> FootFault | None:
        return self.recent_faults[-1] if self.recent_faults else None

    def _fault(self, fault: FootFault) -> None:
        self.fault_count += 1
        self.recent_faults.append(fault)
