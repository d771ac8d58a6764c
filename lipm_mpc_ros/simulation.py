"""Closed-loop simulation without ROS: a simulated LIPM robot and the controller.

The robot integrates the commanded jerk exactly over each control period. It
may differ from the controller's model: its true CoM height sets its true ZMP
``z = c - (h_true/g) c''``, its measurements (CoM position, velocity, ZMP) can
be noisy and arrive late (``delay`` s, any value: the state of that instant,
exact between ticks; stamped at their arrival, the tick's time, as a robot
without measurement stamps, or with the time they were taken), and pushes
change its CoM velocity at given times. Its feet are physical (:class:`~lipm_mpc_ros.physical_feet.PhysicalFeet`,
as the fake robot's): they follow the controller's own swing references
(:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`, sampled at the next tick
each tick) continuously, never faster than ``max_foot_speed`` (a commanded
jump is counted, ``foot_jumps``); its support polygon is the soles on the
ground.

The true ZMP is checked at every instant, not only at ticks: between two
ticks the jerk is constant, so the ZMP is a cubic in time, and its distance
to each edge line is extreme at the interval's ends, at the instants a
foot's contact changes inside it (found on the feet's height polynomials,
:meth:`~lipm_mpc_ros.physical_feet.PhysicalFeet.advance`), or where its
derivative (a quadratic) vanishes (:func:`interval_zmp_violation`).

A robot whose true ZMP left the soles by more than :data:`FALL_DISTANCE` has
fallen (``WalkResult.fell``, at ``WalkResult.fell_at``); once it is *down* —
the true ZMP more than :data:`DOWN_DISTANCE` outside, or no sole on the
ground — nothing after it means anything (the LIPM would run on to 1e27 m):
the integration stops there and the arrays end with that tick.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .controller import WalkingController
from .exceptions import LipmMpcError
from .footsteps import FootstepPlan
from .model import integrate
from .physical_feet import MAX_FOOT_SPEED, PhysicalFeet, SupportPiece
from .settings import ControllerSettings, with_values
from .solution import Solution
from .steps_taken import StepsTaken
from .swing_foot import FeetTrajectory
from .timeline import FootGeometry

#: The robot fell: its true ZMP was outside the true support polygon by more than this, in m.
FALL_DISTANCE: float = 1e-3
#: The robot is down: its true ZMP more than this outside the support polygon (m; half a sole's width), or no
#: sole on the ground. The simulation stops integrating at the tick it happens in.
DOWN_DISTANCE: float = 0.05
#: A tick's QP time past this factor of ``solver_time_budget`` (per solve phase) counts as over budget.
BUDGET_OVERSHOOT: float = 1.2


@dataclass(frozen=True)
class Push:
    """A CoM velocity change (m/s) applied at time ``t`` (s)."""

    t: float
    vx: float
    vy: float


@dataclass(frozen=True)
class Replan:
    """A new plan arriving at time ``t`` (s), as on the ``footstep_plan`` topic (the mid-walk format of
    :mod:`~lipm_mpc_ros.plan_checks`): admitted like the mpc node does, or rejected with the reason."""

    t: float
    plan: FootstepPlan


@dataclass(frozen=True)
class SettingChange:
    """New values of controller settings (name → value) at time ``t`` (s), applied like a ROS parameter change
    on the mpc node (:meth:`~lipm_mpc_ros.controller.WalkingController.update_settings`), or rejected."""

    t: float
    values: Mapping[str, Any]


#: Settings the offline simulator cannot change during a run (its ticks are fixed at the start).
FIXED_OFFLINE = frozenset({"control_period"})


class _Events:
    """The replans and setting changes of a run, each applied at its own time (after the tick before it, as
    the mpc node takes a plan or a parameter between ticks), effective from the next tick.

    Attributes:
        log: One mapping per event applied: ``t``, ``kind`` (``replan``, ``set``), ``accepted``, ``reason``
            (rejected), ``shift`` and ``admission`` (replans: ``new``, ``continued``, ``restarted``), ``values``
            (changes).
    """

    def __init__(self, events: Sequence[Replan | SettingChange]) -> None:
        self._queue = sorted(events, key=lambda e: e.t)  # stable: events at the same time in the order given
        self._next = 0
        self.log: list[dict] = []

    def due(self, t: float) -> bool:
        return self._next < len(self._queue) and self._queue[self._next].t <= t + 1e-12

    def apply(self, t: float, previous: float, controller: WalkingController, feet: FeetTrajectory) -> bool:
        """Apply the events due by the tick ``t`` (the previous one was at ``previous``, s); whether a new plan
        was admitted (its footsteps are others: the steps taken follow it)."""
        replanned = False
        while self.due(t):
            event = self._queue[self._next]
            self._next += 1
            at = min(max(event.t, previous), t)  # an event before the first tick: at the first tick
            entry: dict = {"t": float(event.t)}
            try:
                if isinstance(event, Replan):
                    entry["kind"] = "replan"
                    estimator = controller.estimator
                    com = estimator.predict(at)[:2] if estimator.has_state else None
                    admission = controller.admit(event.plan, at, com, feet)
                    controller.set_plan(admission.plan, admission.timeline)
                    entry.update(shift=admission.shift, admission=admission.kind, footsteps=len(admission.plan))
                    replanned = True
                else:
                    entry.update(kind="set", values=dict(event.values))
                    fixed = sorted(set(event.values) & FIXED_OFFLINE)
                    if fixed:
                        raise LipmMpcError(f"{fixed[0]}: the offline simulator's ticks are fixed at the start")
                    new = with_values(controller.settings, event.values)
                    controller.update_settings(new)
                    feet.reconfigure(at, new)
                entry["accepted"] = True
            except LipmMpcError as error:
                entry.update(accepted=False, reason=str(error))
            self.log.append(entry)
        return replanned


@dataclass(frozen=True)
class RobotOptions:
    """How the simulated robot differs from the controller's model.

    Attributes:
        com_height: True CoM height in m (None: the controller's).
        position_noise: Std of the CoM position measurement noise, in m.
        velocity_noise: Std of the CoM velocity measurement noise, in m/s.
        zmp_noise: Std of the ZMP measurement noise, in m.
        delay: Measurement latency, in s (≥ 0): the controller gets at each tick the state (and ZMP) of this long
            before, exact between ticks (the jerk is constant over a tick); before the walk, the robot at rest.
        stamped: Whether a measurement carries the time it was taken (the controller then predicts it to the
            tick exactly); False: stamped at its arrival (a robot without measurement stamps, the mpc node's zero
            stamp), and the controller takes it as ``measurement_delay`` old.
        measure_zmp: Whether the controller gets the measured ZMP (force sensors).
        pushes: Velocity pushes.
        seed: Seed of the noise generator.
        max_foot_speed: Largest speed of a physical foot, in m/s (a commanded move needing more is a jump).
    """

    com_height: float | None = None
    position_noise: float = 0.0
    velocity_noise: float = 0.0
    zmp_noise: float = 0.0
    delay: float = 0.0
    stamped: bool = False
    measure_zmp: bool = True
    pushes: tuple[Push, ...] = ()
    seed: int = 0
    max_foot_speed: float = MAX_FOOT_SPEED

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delay) and self.delay >= 0.0):
            raise ValueError(f"delay must be a finite number of s >= 0, got {self.delay!r}")


@dataclass
class WalkResult:
    """Trajectory and figures of one simulated walk (true robot state, SI units).

    Arrays have one row per control tick.
    """

    time: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    zmp: np.ndarray
    jerk: np.ndarray
    zmp_violation: np.ndarray  # worst distance of the true ZMP outside the soles on the ground per tick (m), ≤ 0: in
    solve_time: np.ndarray
    sources: list[str]
    final_stance_center: np.ndarray
    settings: ControllerSettings
    plan: FootstepPlan
    extra: dict = field(default_factory=dict)
    steps_taken: FootstepPlan | None = None     # where the feet touched down (the plan, without step adjustment)
    com_acceleration: np.ndarray | None = None  # (ticks, 2) true CoM acceleration at each tick, m/s²
    qp_time: np.ndarray | None = None           # (ticks,) wall time inside the QP solver, s
    qp_phases: np.ndarray | None = None         # (ticks,) QP solve phases of each tick (0, 1, or 2 with relief)
    margins: np.ndarray | None = None           # (ticks,) ZMP margin each tick's plan kept, m (nan: no margin)
    feet: np.ndarray | None = None              # (ticks, 2, 4) left, right physical foot x, y, z (m), yaw (rad)
    foot_jumps: int = 0                         # commanded foot moves the physical feet could not make (jumps, slides)
    max_foot_speed: float = 0.0                 # largest speed a physical foot moved at, m/s
    down_at: float | None = None                # tick the robot was down at (DOWN_DISTANCE): the arrays end there

    @property
    def max_zmp_violation(self) -> float:
        """Worst distance of the true ZMP outside the true support polygon, in m (0 if never)."""
        return float(max(self.zmp_violation.max(initial=0.0), 0.0))

    @property
    def final_error(self) -> float:
        """Distance of the final CoM to the final stance centre, in m."""
        return float(np.linalg.norm(self.com[-1] - self.final_stance_center))

    @property
    def final_speed(self) -> float:
        return float(np.linalg.norm(self.com_velocity[-1]))

    @property
    def fell_at(self) -> float | None:
        """Time (s) of the tick in whose interval the true ZMP first left the true support polygon by more than
        :data:`FALL_DISTANCE` (or no sole was on the ground); None if it never did."""
        v = self.zmp_violation
        fallen = np.flatnonzero(~np.isfinite(v) | (v > FALL_DISTANCE))
        return float(self.time[fallen[0]]) if len(fallen) else None

    @property
    def fell(self) -> bool:
        """The true ZMP left the true support polygon by more than :data:`FALL_DISTANCE` at some instant."""
        return self.fell_at is not None

    @property
    def completed(self) -> bool:
        """Walked to the end without falling: CoM within 2 cm of the final stance centre, speed < 1 cm/s."""
        return bool(np.all(np.isfinite(self.com)) and not self.fell and self.final_error < 0.02
                    and self.final_speed < 0.01)

    @property
    def margin_relieved_ticks(self) -> int:
        """Ticks whose plan gave ``zmp_margin`` up (kept less than it)."""
        if self.margins is None:
            return 0
        return int(np.sum(self.margins < self.settings.zmp_margin - 1e-12))

    @property
    def qp_ticks_over_budget(self) -> int:
        """Ticks whose QP time exceeded :data:`BUDGET_OVERSHOOT` × ``solver_time_budget`` per solve phase."""
        if self.qp_time is None:
            return 0
        phases = np.maximum(self.qp_phases, 1) if self.qp_phases is not None else 1
        return int(np.sum(self.qp_time > BUDGET_OVERSHOOT * self.settings.solver_time_budget * phases))

    @property
    def fallbacks(self) -> int:
        return sum(1 for s in self.sources if s.startswith("fallback"))

    @property
    def max_com_deviation(self) -> float:
        """Largest distance of the CoM from the footsteps' bounding box, in m."""
        feet = np.array([[s.x, s.y] for s in self.plan.steps])
        low, high = feet.min(axis=0), feet.max(axis=0)
        outside = np.maximum(low - self.com, 0.0) + np.maximum(self.com - high, 0.0)
        return float(np.linalg.norm(outside, axis=1).max())

    def summary(self) -> dict:
        """The figures of the walk as a JSON-ready mapping."""
        times = self.solve_time * 1e6
        return {
            "completed": self.completed,
            "fell": self.fell,
            "fell_at": self.fell_at,
            "down_at": self.down_at,
            "max_zmp_violation_m": self.max_zmp_violation,
            "final_com_error_m": self.final_error,
            "final_speed_mps": self.final_speed,
            "solve_time_us": {
                "median": float(np.median(times)), "p99": float(np.percentile(times, 99)), "max": float(times.max()),
            },
            "fallbacks": self.fallbacks,
            "foot_jumps": self.foot_jumps,
            "max_foot_speed_mps": self.max_foot_speed,
            "qp_ticks_over_budget": self.qp_ticks_over_budget,
            "margin_relieved_ticks": self.margin_relieved_ticks,
            "ticks": int(len(self.time)),
            "qp_ticks": sum(1 for s in self.sources if s not in ("unconstrained", "riccati", "preview")),
            "method": self.settings.method,
        }

    def trajectory_rows(self) -> np.ndarray:
        """The columns of :data:`TRAJECTORY_HEADER`, one row per tick (NaN where not recorded)."""
        n = len(self.time)
        acceleration = self.com_acceleration if self.com_acceleration is not None else np.full((n, 2), np.nan)
        feet = self.feet.reshape(n, 8) if self.feet is not None else np.full((n, 8), np.nan)
        return np.column_stack([self.time, self.com, self.com_velocity, self.zmp, self.jerk, acceleration, feet])


#: CSV columns of a walk: the true CoM state, true ZMP and jerk, then where the feet physically are.
TRAJECTORY_HEADER = ("t,com_x,com_y,com_vx,com_vy,zmp_x,zmp_y,jerk_x,jerk_y,"
                     "com_ax,com_ay,left_x,left_y,left_z,left_yaw,right_x,right_y,right_z,right_yaw")


@dataclass(frozen=True)
class Tick:
    """What the controller was given and answered at one tick (for recorders: ``simulate --bag``).

    Attributes:
        t: Tick time, in s.
        measured_at: When the measurement given was taken, in s (``t`` minus the latency).
        com: Measured CoM position (2,), in m.
        velocity: Measured CoM velocity (2,), in m/s.
        zmp: Measured ZMP (2,) in m, or None when the controller got none.
        solution: The controller's answer (its arrays may be reused by the next tick: copy what you keep).
    """

    t: float
    measured_at: float
    com: np.ndarray
    velocity: np.ndarray
    zmp: np.ndarray | None
    solution: Solution


def simulate_walk(
    plan: FootstepPlan,
    settings: ControllerSettings | None = None,
    robot: RobotOptions | None = None,
    duration: float | None = None,
    controller: WalkingController | None = None,
    on_tick: Callable[[Tick], None] | None = None,
    events: Sequence[Replan | SettingChange] = (),
    footsteps: Callable[[float, WalkingController], bool] | None = None,
) -> WalkResult:
    """Walk ``plan`` in closed loop, from rest with the CoM above the initial stance centre.

    Args:
        duration: Simulated time in s from the plan's first step; default
            until 3 s after the last touchdown.
        on_tick: Called at each tick, after the solve, with a :class:`Tick`.
        events: New plans and setting changes, each applied at its time (between the ticks around it, as the
            mpc node takes them; effective from the next tick); what became of each is in
            ``result.extra["events"]``.
        footsteps: An online footstep source (a velocity walk, :meth:`~lipm_mpc_ros.velocity_command.VelocityWalk.update`):
            called at each tick before the solve, returns whether it gave the controller a new plan (the true
            support then follows it, as for a replan).
    """
    settings = settings or ControllerSettings()
    robot = robot or RobotOptions()
    controller = controller or WalkingController(settings)
    controller.set_plan(plan)
    settings = controller.settings
    h_true = robot.com_height if robot.com_height is not None else settings.com_height
    g = settings.gravity
    taken = StepsTaken(  # the true support polygons follow the feet where they touch down (reactive stepping)
        plan, FootGeometry(settings.foot_length, settings.foot_width, settings.double_support_duration),
        controller.model.omega)
    physical = PhysicalFeet(settings.foot_length, settings.foot_width, robot.max_foot_speed)
    dt = settings.control_period
    t0 = plan.steps[0].t
    end = t0 + (duration if duration is not None else plan.last_touchdown - t0 + 3.0)
    n_ticks = int(np.floor((end - t0) / dt + 1e-9)) + 1
    rng = np.random.default_rng(robot.seed)
    state = np.zeros((3, 2))
    state[0] = (plan.steps[0].position + plan.steps[1].position) / 2.0
    rest = state.copy()  # before the walk: what a late measurement of the first ticks shows
    pushes = sorted(robot.pushes, key=lambda p: p.t)
    next_push = 0
    history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()  # (tick, true state, jerk) for the latency
    rows = {k: np.empty((n_ticks, 2)) for k in ("com", "vel", "acc", "zmp", "jerk")}
    times = t0 + dt * np.arange(n_ticks)
    violation = np.empty(n_ticks)
    solve_time, qp_time, qp_phases, margins = (np.empty(n_ticks) for _ in range(4))
    sources: list[str] = []
    feet_reference, feet = FeetTrajectory.from_settings(settings), np.empty((n_ticks, 2, 4))
    queue = _Events(events)
    for i, t in enumerate(times):
        replanned = queue.due(t) and queue.apply(t, times[max(i - 1, 0)], controller, feet_reference)
        if footsteps is not None and footsteps(t, controller):
            replanned = True
        if replanned:  # a new plan: the true support follows it
            taken = StepsTaken(controller.adapted_plan, FootGeometry(
                settings.foot_length, settings.foot_width, controller.settings.double_support_duration),
                controller.model.omega)
        while next_push < len(pushes) and pushes[next_push].t <= t + 1e-12:
            state[1] += [pushes[next_push].vx, pushes[next_push].vy]
            next_push += 1
        true_zmp = state[0] - (h_true / g) * state[2]
        measured_at = t - robot.delay
        sample = _state_at(history, measured_at, t, state, rest)
        sample_zmp = sample[0] - (h_true / g) * sample[2]
        com_m = sample[0] + rng.normal(0.0, robot.position_noise, 2) if robot.position_noise else sample[0].copy()
        vel_m = sample[1] + rng.normal(0.0, robot.velocity_noise, 2) if robot.velocity_noise else sample[1].copy()
        zmp_m = sample_zmp + rng.normal(0.0, robot.zmp_noise, 2) if robot.zmp_noise else sample_zmp
        solution = controller.step(t, com_m, vel_m, zmp_m if robot.measure_zmp else None,
                                   measured_at=measured_at if robot.stamped else None)
        if on_tick is not None:
            on_tick(Tick(float(t), float(measured_at), com_m, vel_m, zmp_m if robot.measure_zmp else None, solution))
        jerk = np.asarray(solution.jerk, dtype=float)
        rows["com"][i], rows["vel"][i], rows["acc"][i] = state
        rows["zmp"][i], rows["jerk"][i] = true_zmp, jerk
        taken.touch_down(t + dt, controller.adapted_plan)  # where the feet touch down (steps_taken)
        solve_time[i], qp_time[i], margins[i] = solution.solve_time, solution.qp_time, solution.margin
        qp_phases[i] = getattr(controller.solver, "qp_phases", 0)
        sources.append(solution.source)
        feet_reference.update(t, controller.adapted_plan)  # the plan being walked (a moved footstep replans the swing)
        # The feet commanded as the mpc node's walking_trajectory does: at the next tick (its time exactly).
        following = times[i + 1:i + 2] if i + 1 < n_ticks else np.array([t + dt])
        command = feet_reference.sample_values(following)
        physical.command(t, following, command[:, :, 0], command[:, :, 1], command[:, :, 2])
        feet[i] = physical.poses
        violation[i] = interval_zmp_violation(physical.advance(t + dt, pieces=True), t, state, jerk, h_true / g)
        history.append((float(t), state, jerk.copy()))
        while len(history) > 1 and history[1][0] <= measured_at + dt - 1e-12:  # the oldest is no longer needed
            history.popleft()
        state = integrate(state, jerk, dt)
        if not violation[i] <= DOWN_DISTANCE:  # down (or no sole on the ground): nothing after it means anything
            down_at, n_ticks = float(t), i + 1
            break
    else:
        down_at = None
    times, violation, feet, solve_time, qp_time, qp_phases, margins = (
        a[:n_ticks] for a in (times, violation, feet, solve_time, qp_time, qp_phases, margins))
    rows = {k: v[:n_ticks] for k, v in rows.items()}
    steps_taken = taken.steps_taken(controller.adapted_plan)
    return WalkResult(
        time=times, com=rows["com"], com_velocity=rows["vel"], zmp=rows["zmp"], jerk=rows["jerk"],
        zmp_violation=violation, solve_time=solve_time, sources=sources,
        final_stance_center=steps_taken.final_stance_center, settings=settings, plan=plan, steps_taken=steps_taken,
        com_acceleration=rows["acc"], qp_time=qp_time, qp_phases=qp_phases, margins=margins, feet=feet,
        foot_jumps=physical.fault_count, max_foot_speed=float(physical.max_speeds.max()), down_at=down_at,
        extra={"events": queue.log, "plan_walked": taken.planned} if events else {},
    )


def _state_at(history: Sequence[tuple[float, np.ndarray, np.ndarray]], at: float, now: float,
              current: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """The true state (3, 2) at ``at`` (s): ``current`` (the state at the tick ``now``) if ``at`` is not before it,
    else from the ticks integrated before — ``(tick, state, jerk)``, oldest first, each jerk held to the next
    tick — exactly; before the first of them (before the walk), ``rest`` (the robot stood there at rest)."""
    if at >= now - 1e-12:
        return current.copy()
    for t_k, state_k, jerk_k in reversed(history):
        if t_k <= at + 1e-12:
            return integrate(state_k, jerk_k, max(at - t_k, 0.0))
    return rest.copy()


def interval_zmp_violation(support: Sequence[SupportPiece], t: float, state: np.ndarray, jerk: np.ndarray,
                           height_over_gravity: float) -> float:
    """Worst signed distance (m) of the ZMP to the support over the pieces of ``support`` (from ``t`` on).

    ``state`` (3, 2) is ``[c, c', c'']`` at ``t``, ``jerk`` (2,) held over the
    interval; the ZMP ``z(s) = c + c' s + c'' s²/2 + u s³/6 - (h/g)(c'' + u s)``
    is a cubic in ``s``. ``support`` splits the interval where the soles on
    the ground change (:meth:`~lipm_mpc_ros.physical_feet.PhysicalFeet.advance`);
    on each piece the distance to each edge line is extreme at the piece's ends
    or where its derivative (a quadratic in ``s``) vanishes, and the polygon's
    signed distance (:meth:`~lipm_mpc_ros.support_polygon.SupportPolygon.signed_distance`)
    is evaluated at all those instants. At a change the ZMP is checked
    against both polygons that meet there. Positive: outside; +inf on a piece
    with no sole on the ground (a fall).
    """
    c, v, a = state
    u = np.asarray(jerk, dtype=float)
    k = height_over_gravity
    worst = -np.inf
    for piece in support:
        s0, s1, polygon = piece.start - t, piece.end - t, piece.polygon
        if polygon is None:
            return np.inf
        normals, offsets = polygon.normals, polygon.offsets
        # d/ds (n · z) = (n·u/2) s² + (n·a) s + n·(v - k u), per edge.
        qa, qb, qc = normals @ u / 2.0, normals @ a, normals @ (v - k * u)
        s = np.concatenate([[s0, s1], _quadratic_roots(qa, qb, qc)])
        s = s[(s >= s0) & (s <= s1)]
        zmp = (c + np.outer(s, v) + np.outer(s * s / 2.0, a) + np.outer(s ** 3 / 6.0, u)
               - k * (a + np.outer(s, u)))
        edges = zmp @ normals.T - offsets
        outside = edges.max(axis=1)
        if outside.max() <= 0.0:
            worst = max(worst, float(outside.max()))
        else:
            worst = max(worst, max(polygon.signed_distance(p) for p in zmp[outside > 0.0]))
    return worst


def _quadratic_roots(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Real roots of ``a s² + b s + c`` per entry (linear where ``a`` is 0), all in one array."""
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(b * b - 4.0 * a * c)
        quadratic = np.concatenate([(-b + root) / (2.0 * a), (-b - root) / (2.0 * a)])
        linear = -c / b
    roots = np.where(np.tile(a != 0.0, 2), quadratic, np.tile(linear, 2))
    return roots[np.isfinite(roots)]


def parse_push(text: str) -> Push:
    """``T:VX:VY`` (s, m/s, m/s) → :class:`Push`. Raises ValueError."""
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"push {text!r} must be T:VX:VY")
    t, vx, vy = (float(p) for p in parts)
    if not all(np.isfinite([t, vx, vy])):
        raise ValueError(f"push {text!r} must be finite")
    return Push(t, vx, vy)


def pushes_from(texts: Sequence[str]) -> tuple[Push, ...]:
    return tuple(parse_push(t) for t in texts)
