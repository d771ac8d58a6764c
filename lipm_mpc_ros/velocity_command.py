"""Walking on a velocity command (``cmd_vel``): the footsteps ahead placed online, handed to the MPC.

A velocity command ``(vx, vy, wz)`` — m/s forward and to the left in the robot's heading frame, rad/s about
the vertical — is clamped to the ``cmd_vel_max_*`` limits (counted), non-finite commands are ignored (counted),
and the command walked follows it at the ``cmd_vel_acceleration_*`` rate limits (:class:`CommandFilter`). A
command older than ``cmd_vel_timeout`` counts as zero.

:class:`VelocityWalk` turns it into footsteps, Herdt-style but outside the QP: at each touchdown (the first tick
of the double support after it) it re-places the footsteps that have not started yet — every one after the
footstep that just landed — by integrating a unicycle over the nominal step duration
(``cmd_vel_step_duration``, touchdown to touchdown: :func:`step_duration`), feet alternating at
``cmd_vel_step_width`` (:func:`step_width`)
(:func:`place_footsteps`), and hands the plan to the controller (:meth:`WalkingController.set_plan`). The
footstep in progress (in the air) is never moved by it: between touchdowns the plan is the controller's, and
with ``step_adjustment`` the stepping QP moves the next footsteps to catch a push as it does on a fixed plan.
Why a generator and not Herdt's velocity term in the QP: the stepping MPC, its reach rows, its fallbacks and its
checks stay exactly those a fixed plan is walked with (tested), the footsteps ahead are a plan the
``adapted_footstep_plan`` topic and the markers show as they are, and a footstep plan can take over (and hand
back) through the same splice.

Footstep placement (:func:`place_footsteps`), from the footstep ``p_k`` (foot side ``s_k``, +1 left) that
landed last: the walking frame is ``P_k = p_k - s_k w/2 n(ψ_k)`` (``n`` the yaw frame's left axis), moved each
step by ``(vx T, 2 vy T or 0)`` at the heading ``ψ + wz T / 2`` and turned by ``wz T``; the next foot lands at
``P_{k+1} + s_{k+1} w/2 n(ψ_{k+1})``. Sideways, only the foot on the side walked towards steps out (by
``2 vy T``), the other closes to the nominal width: the legs never cross. Each footstep is then clamped, in the
previous footstep's yaw frame, to ``|dx| <= cmd_vel_max_step_length`` (and ``step_reach_length`` with
``step_adjustment``), ``min_step_width <= s dy <= max_step_width`` and ``|dψ| <= cmd_vel_max_step_yaw``: every
footstep is within the reach limits the plan checks apply (:mod:`~lipm_mpc_ros.footstep_reach`). The command of
each future step is the rate-limited command as it will be at the step's middle.

Start, stop, hand-over:

* Standing (no footstep ahead, or the last one landed) and a nonzero command: a new start from the stance the
  feet are on, the first lift-off ``min_lift_off_lead`` ahead (the weight shift needs it, as for a plan). The
  foot on the side of the command (left for ``vy > 0`` or ``wz > 0``) lifts off first.
* A zero command (or none for ``cmd_vel_timeout``): at the next touchdown the plan ends with at most one more
  footstep beside the last one (none if the feet are already side by side at the nominal width): the robot stops
  on two feet.
* A plan of the caller's own (``footstep_plan``) takes precedence while it is walked: the generator does not
  touch it (commands still count, as ``while_plan``). Once it ended (both feet down after its last touchdown),
  a nonzero command starts walking from where it left the feet.

Units: m, s, rad; world frame, except the command (heading frame).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .exceptions import LipmMpcError, PlanError
from .footstep_reach import side
from .footsteps import Foot, Footstep, FootstepPlan
from .plan_checks import walk_phase
from .settings import ControllerSettings

_ZERO3 = [0.0, 0.0, 0.0]
#: A command component below this (m/s, rad/s) counts as zero.
ZERO_COMMAND: float = 1e-3
#: Footsteps landed kept at the head of each generated plan (the timeline of the current phase needs two before
#: the one that landed last).
LANDED_KEPT: int = 3
#: Feet this close (m, rad) to the nominal stance are side by side already: stopping needs no closing step.
SQUARE_TOLERANCE: float = 0.01


@dataclass
class CommandStatus:
    """Counts of the commands received (reported in the status, ``/diagnostics``).

    Attributes:
        received: Commands received.
        ignored: Non-finite commands (NaN, inf): ignored, the previous command holds until its timeout.
        clamped: Commands beyond a ``cmd_vel_max_*`` limit: clamped to it.
        while_plan: Commands received while a footstep plan of the caller's own was walked (it takes precedence).
        rejected_plans: Generated plans the controller rejected (not expected: the footsteps are clamped to its
            limits); the walk goes on with the plan before.
    """

    received: int = 0
    ignored: int = 0
    clamped: int = 0
    while_plan: int = 0
    rejected_plans: int = 0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def _limits(settings: ControllerSettings) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) bounds of the command (vx, vy, wz)."""
    s = settings
    high = np.array([s.cmd_vel_max_forward, s.cmd_vel_max_lateral, s.cmd_vel_max_yaw_rate])
    low = -np.array([s.cmd_vel_max_backward, s.cmd_vel_max_lateral, s.cmd_vel_max_yaw_rate])
    return low, high


class CommandFilter:
    """The command walked: clamped, rate limited, zero after ``cmd_vel_timeout`` (see the module doc)."""

    def __init__(self, settings: ControllerSettings) -> None:
        self.status = CommandStatus()
        self.configure(settings)
        self.target = np.zeros(3)       # latest valid command, clamped (vx m/s, vy m/s, wz rad/s)
        self._last = [0.0, 0.0, 0.0]    # the same, as floats
        self.received_at = -math.inf    # when it came, s
        self.current = np.zeros(3)      # the rate-limited command walked now
        self._current = [0.0, 0.0, 0.0]  # the same, as floats
        self.time: float | None = None  # of :attr:`current`

    def configure(self, settings: ControllerSettings) -> None:
        s = settings
        self.low, self.high = _limits(s)
        self._low, self._high = self.low.tolist(), self.high.tolist()
        self.rates = np.array([s.cmd_vel_acceleration_x, s.cmd_vel_acceleration_y, s.cmd_vel_acceleration_yaw])
        self._rates = self.rates.tolist()
        self.timeout = s.cmd_vel_timeout

    def receive(self, t: float, command: Sequence[float]) -> str:
        """Take a command ``(vx, vy, wz)`` received at ``t`` (s); ``accepted``, ``clamped`` or ``ignored``."""
        self.status.received += 1
        value = [float(v) for v in command]  # plain floats: this runs per message (a few µs)
        if len(value) != 3 or not all(math.isfinite(v) for v in value):
            self.status.ignored += 1
            return "ignored"
        clamped = [min(max(v, low), high) for v, low, high in zip(value, self._low, self._high)]
        self.received_at = float(t)
        if clamped != self._last:
            self.target, self._last = np.array(clamped), clamped
        if clamped != value:
            self.status.clamped += 1
            return "clamped"
        return "accepted"

    def wanted(self, t: float) -> np.ndarray:
        """The command to reach at ``t``: the latest valid one, zero once older than the timeout."""
        return self.target if t - self.received_at <= self.timeout else np.zeros(3)

    def advance(self, t: float) -> np.ndarray:
        """The rate-limited command at ``t`` (s), towards :meth:`wanted`."""
        if self.time is not None and t > self.time:
            wanted = self._last if t - self.received_at <= self.timeout else _ZERO3
            current = self._current
            if wanted != current:  # plain floats: this runs every tick
                dt = t - self.time
                self._current = [c + min(max(w - c, -r * dt), r * dt) for c, w, r in zip(current, wanted, self._rates)]
                self.current = np.array(self._current)
        self.time = float(t) if self.time is None else max(self.time, float(t))
        return self.current

    def projected(self, times: np.ndarray) -> np.ndarray:
        """(n, 3) the rate-limited command at future ``times`` (s) if the wanted command stays as it is now."""
        now = self.time if self.time is not None else 0.0
        target = self.wanted(now)
        step = self.rates[None, :] * np.maximum(np.asarray(times, dtype=float)[:, None] - now, 0.0)
        return self.current[None, :] + np.clip(target - self.current, -step, step)


#: Shortest swing of a velocity walk, s: the step duration used is at least ``double_support_duration`` + this.
MIN_SWING: float = 0.1


def step_duration(settings: ControllerSettings) -> float:
    """The step duration walked (touchdown to touchdown), s: ``cmd_vel_step_duration``, at least
    ``double_support_duration`` + :data:`MIN_SWING`."""
    return max(settings.cmd_vel_step_duration, settings.double_support_duration + MIN_SWING)


def step_width(settings: ControllerSettings) -> float:
    """The step width walked, m: ``cmd_vel_step_width`` within [``min_step_width``, ``max_step_width``]."""
    return min(max(settings.cmd_vel_step_width, settings.min_step_width), settings.max_step_width)


def _normal(yaw: float) -> np.ndarray:
    return np.array([-math.sin(yaw), math.cos(yaw)])


def _forward(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw), math.sin(yaw)])


def is_zero(command: np.ndarray) -> bool:
    return bool(np.all(np.abs(command) < ZERO_COMMAND))


def clamp_to_reach(previous: Footstep, foot: Foot, position: np.ndarray, yaw: float,
                   settings: ControllerSettings) -> tuple[np.ndarray, float]:
    """``(position, yaw)`` of a footstep of ``foot`` after ``previous``, clamped to the reach in ``previous``'s
    yaw frame: ``|dx| <= cmd_vel_max_step_length`` (and ``step_reach_length`` with ``step_adjustment``),
    ``min_step_width <= side dy <= max_step_width``, ``|dψ| <= cmd_vel_max_step_yaw``."""
    s = settings
    length = min(s.cmd_vel_max_step_length, s.step_reach_length) if s.step_adjustment else s.cmd_vel_max_step_length
    length = min(length, s.max_step_length * 0.95)
    turn = float(np.clip(math.remainder(yaw - previous.yaw, math.tau), -s.cmd_vel_max_step_yaw, s.cmd_vel_max_step_yaw))
    delta = position - previous.position
    dx, dy = float(delta @ _forward(previous.yaw)), float(delta @ _normal(previous.yaw))
    dx = float(np.clip(dx, -length, length))
    lateral = float(np.clip(side(foot) * dy, s.min_step_width, s.max_step_width))
    dy = side(foot) * lateral
    if math.hypot(dx, dy) > s.max_step_length * 0.99:  # the plan's limit on the distance between soles
        dx = math.copysign(math.sqrt(max((s.max_step_length * 0.99) ** 2 - dy * dy, 0.0)), dx)
    return previous.position + dx * _forward(previous.yaw) + dy * _normal(previous.yaw), float(previous.yaw + turn)


def place_footsteps(last: Footstep, commands: np.ndarray, first_touchdown: float,
                    settings: ControllerSettings) -> list[Footstep]:
    """The footsteps after ``last`` (the one that landed last), one per row of ``commands``.

    Args:
        last: The footstep the walk goes on from (its foot, pose).
        commands: (n, 3) the command ``(vx, vy, wz)`` of each step (heading frame), in m/s and rad/s.
        first_touchdown: Touchdown time of the first footstep placed, in s; the next ones every
            :func:`step_duration`.

    Returns:
        The footsteps (feet alternating from the other foot than ``last``'s), within the reach limits
        (:func:`clamp_to_reach`); see the module doc.
    """
    s = settings
    period, half = step_duration(s), step_width(s) / 2.0
    steps: list[Footstep] = []
    previous = last
    for k, (vx, vy, wz) in enumerate(np.asarray(commands, dtype=float).reshape(-1, 3)):
        foot: Foot = "right" if previous.foot == "left" else "left"
        frame = previous.position - side(previous.foot) * half * _normal(previous.yaw)
        turn = float(np.clip(wz * period, -s.cmd_vel_max_step_yaw, s.cmd_vel_max_step_yaw))
        heading = previous.yaw + turn / 2.0
        lateral = 2.0 * vy * period if vy * side(foot) > 0.0 else 0.0  # only the leading foot steps out
        frame = frame + vx * period * _forward(heading) + lateral * _normal(heading)
        yaw = previous.yaw + turn
        position, yaw = clamp_to_reach(previous, foot, frame + side(foot) * half * _normal(yaw), yaw, s)
        step = Footstep(foot, float(position[0]), float(position[1]), float(yaw), float(first_touchdown + k * period))
        steps.append(step)
        previous = step
    return steps


def beside(stance: Footstep, foot: Foot, t: float, width: float) -> Footstep:
    """A footstep of ``foot`` beside ``stance`` at ``width`` (same yaw), touching down at ``t``."""
    p = stance.position + (side(foot) - side(stance.foot)) / 2.0 * width * _normal(stance.yaw)
    return Footstep(foot, float(p[0]), float(p[1]), float(stance.yaw), float(t))


def is_square(a: Footstep, b: Footstep, width: float, tolerance: float = SQUARE_TOLERANCE) -> bool:
    """Whether ``b`` stands beside ``a`` at ``width`` with the same yaw (to ``tolerance`` m, rad)."""
    target = beside(a, b.foot, b.t, width)
    turn = abs(math.remainder(b.yaw - a.yaw, math.tau))
    return bool(math.hypot(b.x - target.x, b.y - target.y) <= tolerance and turn <= tolerance)


def standing_stance(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, width: float = 0.2,
                    t: float = 0.0) -> FootstepPlan:
    """A plan of the stance alone (standing), right then left foot, its midpoint at ``(x, y)`` m facing ``yaw``."""
    middle = Footstep("right", x, y, yaw, t)
    right = beside(middle, "right", t, 0.0)
    x_right, y_right = (float(v) for v in right.position - width / 2.0 * _normal(yaw))
    right = Footstep("right", x_right, y_right, float(yaw), float(t))
    return FootstepPlan((right, beside(right, "left", t, width)))


class VelocityWalk:
    """The footsteps of a velocity walk, placed online (see the module doc). One per controller.

    Call :meth:`command` when a command arrives and :meth:`update` at every tick before the solve.

    Attributes:
        filter: The command walked (:class:`CommandFilter`); its ``status`` counts the commands.
        landed: Every footstep that landed in the plans it generated, in order (the steps taken, for
            ``simulate --steps-taken``): the generated plans keep only the last :data:`LANDED_KEPT`.
        plans: How many plans it handed to the controller.
        starts: The first lift-off time (s) of each new start from standing.
    """

    def __init__(self, settings: ControllerSettings) -> None:
        self.settings = settings
        self.filter = CommandFilter(settings)
        self.landed: list[Footstep] = []
        self.plans = 0
        self.starts: list[float] = []
        self._own: FootstepPlan | None = None  # the last plan it generated
        self._index = -1  # the footstep of _own it re-placed the rest after
        self._logged: set[Footstep] = set()
        self._restamped: set[Footstep] = set()  # the stances of new starts (no touchdown)
        self._next_touchdown = math.inf  # of _own after _index (inf: none)
        self._other_plan = False

    @property
    def status(self) -> CommandStatus:
        return self.filter.status

    def configure(self, settings: ControllerSettings) -> None:
        """New settings (limits, rates, step geometry) from the next footsteps placed on."""
        self.settings = settings
        self.filter.configure(settings)

    def command(self, t: float, vx: float, vy: float, wz: float) -> str:
        """A command received at ``t`` (s): ``accepted``, ``clamped`` or ``ignored`` (non-finite)."""
        verdict = self.filter.receive(t, (vx, vy, wz))
        if self._other_plan:
            self.status.while_plan += 1
        return verdict

    def owns(self, plan: FootstepPlan | None) -> bool:
        """Whether ``plan`` (the controller's :attr:`plan`) is one this walk generated."""
        return plan is not None and plan is self._own

    def update(self, t: float, controller, set_plan=None) -> bool:
        """At the tick ``t`` (s), before the solve: re-place the footsteps ahead if due; whether a new plan was
        given to ``controller`` (a :class:`~lipm_mpc_ros.controller.WalkingController`), through ``set_plan(plan)``
        if given (the mpc node's, which also tells the topics), else ``controller.set_plan``.

        Raises nothing: a generated plan the controller rejects is counted (``rejected_plans``) and the walk goes
        on with the plan it had.
        """
        s = self.settings
        command = self.filter.advance(t)
        plan = controller.plan
        if plan is None:
            return False  # standing without feet known: a velocity walk needs a stance (give a plan first)
        own = plan is self._own
        if own and t < self._next_touchdown - 1e-9:
            return False  # nothing due before the next touchdown of its own plan (most ticks: a few µs)
        wanted = self.filter.wanted(t)
        if own and self._next_touchdown == math.inf and is_zero(wanted):
            return False  # standing at the end of its own walk, no command
        phase = walk_phase(plan, t, s.double_support_duration)
        self._other_plan = not own and phase.walking_on
        if self._other_plan:
            return False  # a footstep plan of the caller's is walked: it takes precedence
        walked = controller.adapted_plan
        if phase.walking_on:
            if phase.kind != "double" or phase.index <= self._index:
                if own:
                    self._next_touchdown = float(plan.values[phase.index + 1, 3])
                return False  # only at a touchdown (no swing in progress); once per footstep
            new = self._continued(t, walked, phase.index, command)
        else:  # the last footstep landed (final double support or standing after it)
            if is_zero(wanted):
                return False  # (a command walked still ramping down after a stop starts nothing)
            new = self._start(t, walked, wanted)
        return self._hand(controller, new, t, set_plan or controller.set_plan)

    def _continued(self, t: float, walked: FootstepPlan, i: int, command: np.ndarray) -> FootstepPlan:
        """The plan walked up to footstep ``i`` (landed), then the footsteps placed from it."""
        s = self.settings
        head = list(walked.steps[max(0, i + 1 - LANDED_KEPT):i + 1])
        period = step_duration(s)
        count = self.lookahead()
        first = walked.steps[i].t + period
        middles = first - period / 2.0 + period * np.arange(count)
        commands = self.filter.projected(middles)
        moving = [not is_zero(c) for c in commands]
        if all(moving):
            return FootstepPlan(tuple(head) + tuple(place_footsteps(walked.steps[i], commands, first, s)))
        stop = moving.index(False)  # the walk ends: one footstep beside the last one, unless they are side by side
        steps = place_footsteps(walked.steps[i], commands[:stop], first, s) if stop else []
        last = steps[-1] if steps else walked.steps[i]
        before = (steps[-2] if len(steps) >= 2 else walked.steps[i]) if steps else walked.steps[i - 1]
        if not is_square(before, last, step_width(s)):
            steps.append(self._closing(last, first + len(steps) * period))
        return FootstepPlan(tuple(head) + tuple(steps))

    def _closing(self, last: Footstep, t: float) -> Footstep:
        foot: Foot = "right" if last.foot == "left" else "left"
        target = beside(last, foot, t, step_width(self.settings))
        position, yaw = clamp_to_reach(last, foot, target.position, target.yaw, self.settings)
        return Footstep(foot, float(position[0]), float(position[1]), yaw, t)

    def _start(self, t: float, walked: FootstepPlan, wanted: np.ndarray) -> FootstepPlan:
        """A new start from the stance the feet stand on, the first lift-off ``min_lift_off_lead`` ahead."""
        s = self.settings
        a, b = walked.steps[-2], walked.steps[-1]
        lead_side = 1.0 if (wanted[1] > ZERO_COMMAND or (abs(wanted[1]) <= ZERO_COMMAND and wanted[2] > ZERO_COMMAND)) \
            else -1.0
        first_swing, stance = (a, b) if side(a.foot) == lead_side else (b, a)
        t1 = t + s.min_lift_off_lead - s.double_support_duration
        t1 = float(max(t1, t + 1e-3))
        self.starts.append(t1 + s.double_support_duration)
        stance_steps = (Footstep(first_swing.foot, first_swing.x, first_swing.y, first_swing.yaw, t1),
                        Footstep(stance.foot, stance.x, stance.y, stance.yaw, t1))
        self._restamped.update(stance_steps)
        period = step_duration(s)
        first = t1 + period
        middles = first - period / 2.0 + period * np.arange(self.lookahead())
        commands = self.filter.projected(middles)
        commands[np.all(np.abs(commands) < ZERO_COMMAND, axis=1)] = 0.0
        moving = [not is_zero(c) for c in commands]
        count = moving.index(False) if not all(moving) else len(commands)
        steps = place_footsteps(stance_steps[1], commands[:max(count, 1)], first, s)
        if count < len(commands):
            steps.append(self._closing(steps[-1], first + len(steps) * period))
        return FootstepPlan(stance_steps + tuple(steps))

    def lookahead(self) -> int:
        """Footsteps placed ahead: past the horizon by one step, so the MPC never sees the walk end unless it
        does."""
        s = self.settings
        return int(math.ceil(s.horizon_duration / step_duration(s))) + 2

    def _hand(self, controller, plan: FootstepPlan, t: float, set_plan) -> bool:
        before = controller.adapted_plan
        try:
            set_plan(plan)
        except LipmMpcError:
            self.status.rejected_plans += 1
            return False
        if before is not None:
            self._record(before, t)
        self._own = controller.plan
        times = plan.values[:, 3]
        self._index = int(np.searchsorted(times, t, "right")) - 1
        self._next_touchdown = float(times[self._index + 1]) if self._index + 1 < len(times) else math.inf
        self.plans += 1
        return True

    def _record(self, plan: FootstepPlan, t: float) -> None:
        """Log the footsteps of the plan walked until now (``plan``, the one replaced) that landed by ``t``."""
        for step in plan.steps:
            if step.t <= t and step not in self._logged:
                self._logged.add(step)
                self.landed.append(step)

    def steps_taken(self, final: FootstepPlan | None) -> FootstepPlan | None:
        """Every footstep landed (:attr:`landed`), then those of ``final`` (the steps taken of the last plan) not
        logged, as one plan (:func:`touchdowns`)."""
        if final is None:
            return None
        steps = self.landed + [step for step in final.steps if step not in self._logged]
        return touchdowns(steps, self._restamped)


def touchdowns(steps: Sequence[Footstep], restamped: set[Footstep] | frozenset = frozenset()) -> FootstepPlan:
    """The footsteps of successive plans as one plan of touchdowns.

    A new start re-stamps the stance the feet stand on (``restamped``): such an entry is no touchdown and is
    left out, unless the foot after it would follow its own foot (the other foot stepped twice in a row): then
    it stays, as a stance that did not move. The first two entries are the initial stance.
    """
    out: list[Footstep] = []
    pending: dict[str, Footstep] = {}
    for step in sorted(steps, key=lambda s: s.t):
        if len(out) >= 2 and step in restamped:
            pending[step.foot] = step
            continue
        if out and out[-1].foot == step.foot:
            other = "right" if step.foot == "left" else "left"
            if other in pending and pending[other].t > out[-1].t:
                out.append(pending[other])
        if len(out) < 2 or step.t > out[-1].t:
            out.append(step)
        pending.clear()
    return FootstepPlan(tuple(out))


@dataclass(frozen=True)
class CommandProfile:
    """A piecewise-constant velocity command: row ``k`` holds from ``times[k]`` on (``simulate --cmd-vel``).

    Attributes:
        times: (n,) increasing times in s.
        commands: (n, 3) ``vx`` m/s, ``vy`` m/s, ``wz`` rad/s (heading frame); NaN/inf kept (bad input tests).
    """

    times: np.ndarray
    commands: np.ndarray

    def at(self, t: float) -> np.ndarray:
        """The command at ``t`` (s): zero before the first row."""
        k = int(np.searchsorted(self.times, t + 1e-12, "right")) - 1
        return np.zeros(3) if k < 0 else self.commands[k]

    @property
    def end(self) -> float:
        return float(self.times[-1])


def load_profile(path: str | Path) -> CommandProfile:
    """Read a CSV profile: rows ``t, vx, vy, wz`` (a header line and ``#`` comments allowed).

    Raises:
        PlanError: on an unreadable file, a malformed row or times that do not increase (naming the line).
    """
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise PlanError("cmd_vel", f"cannot read {path}: {error.strerror}") from None
    rows = []
    for number, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        try:
            values = [float(v) for v in row]
        except ValueError:
            if not rows and number == 1 or all(not _is_number(v) for v in row):
                continue  # a header
            raise PlanError(f"line {number}", f"expected t, vx, vy, wz numbers, got {','.join(row)!r}") from None
        if len(values) != 4:
            raise PlanError(f"line {number}", f"expected 4 columns t, vx, vy, wz, got {len(values)}")
        if not math.isfinite(values[0]):
            raise PlanError(f"line {number}", "t must be finite")
        if rows and values[0] <= rows[-1][0]:
            raise PlanError(f"line {number}", f"times must increase ({values[0]} after {rows[-1][0]})")
        rows.append(values)
    if not rows:
        raise PlanError("cmd_vel", f"{path}: no rows t, vx, vy, wz")
    data = np.array(rows, dtype=float)
    return CommandProfile(data[:, 0].copy(), data[:, 1:].copy())


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def random_profile(duration: float, settings: ControllerSettings, seed: int = 0, min_hold: float = 0.5,
                   max_hold: float = 3.0, stop_probability: float = 0.1) -> CommandProfile:
    """A random joystick: a new command every ``min_hold``-``max_hold`` s within the limits (zero with
    ``stop_probability``), from 1 s on; zero for the last 4 s of ``duration`` s (the last command held until
    then)."""
    rng = np.random.default_rng(seed)
    low, high = _limits(settings)
    times, commands, t = [0.0], [np.zeros(3)], 1.0
    while t < duration - 4.0:
        times.append(t)
        commands.append(np.zeros(3) if rng.random() < stop_probability else rng.uniform(low, high))
        t += float(rng.uniform(min_hold, max_hold))
    times.append(max(duration - 4.0, times[-1] + 1e-3))  # every command so far started before it
    commands.append(np.zeros(3))
    return CommandProfile(np.array(times), np.array(commands))


def simulate_profile(profile: CommandProfile, settings: ControllerSettings | None = None, robot=None,
                     duration: float | None = None, stance: FootstepPlan | None = None, controller=None,
                     on_tick=None, publish_period: float | None = None):
    """Walk the simulated robot on ``profile`` from rest (:func:`~lipm_mpc_ros.simulation.simulate_walk`).

    The command is received at every tick (a joystick publishing at the control rate; with ``publish_period`` s,
    at that period only), from standing on ``stance`` (default: :func:`standing_stance` at the origin at the
    nominal width). ``duration`` defaults to 4 s after the profile's last row.

    Returns:
        ``(result, walk)``: the :class:`~lipm_mpc_ros.simulation.WalkResult` (its ``steps_taken`` every footstep
        that landed, across the generated plans; ``extra["cmd_vel"]`` the command counts and plans) and the
        :class:`VelocityWalk`.
    """
    from .controller import WalkingController
    from .simulation import simulate_walk

    settings = settings or ControllerSettings()
    controller = controller or WalkingController(settings)
    settings = controller.settings
    stance = stance or standing_stance(width=step_width(settings))
    walk = VelocityWalk(settings)
    last_sent = [-math.inf]

    def footsteps(t: float, ctrl) -> bool:
        if publish_period is None or t - last_sent[0] >= publish_period - 1e-9:
            last_sent[0] = t
            walk.command(t, *profile.at(t))
        return walk.update(t, ctrl)

    duration = duration if duration is not None else max(profile.end - stance.steps[0].t, 0.0) + 4.0
    result = simulate_walk(stance, settings, robot, duration=duration, controller=controller, on_tick=on_tick,
                           footsteps=footsteps)
    result.steps_taken = walk.steps_taken(result.steps_taken)
    result.final_stance_center = result.steps_taken.final_stance_center
    result.extra["cmd_vel"] = {**walk.status.as_dict(), "plans": walk.plans}
    return result, walk
