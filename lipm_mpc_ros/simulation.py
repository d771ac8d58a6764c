"""Closed-loop simulation without ROS: a simulated LIPM robot and the controller.

The robot integrates the commanded jerk exactly over each control period. It
may differ from the controller's model: its true CoM height sets its true ZMP
``z = c - (h_true/g) c''``, its measurements (CoM position, velocity, ZMP) can
be noisy and arrive one tick late, and pushes change its CoM velocity at
given times. Its support polygon follows the same plan and timing model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .controller import WalkingController
from .footsteps import FootstepPlan
from .model import integrate
from .settings import ControllerSettings
from .timeline import FootGeometry, Timeline


@dataclass(frozen=True)
class Push:
    """A CoM velocity change (m/s) applied at time ``t`` (s)."""

    t: float
    vx: float
    vy: float


@dataclass(frozen=True)
class RobotOptions:
    """How the simulated robot differs from the controller's model.

    Attributes:
        com_height: True CoM height in m (None: the controller's).
        position_noise: Std of the CoM position measurement noise, in m.
        velocity_noise: Std of the CoM velocity measurement noise, in m/s.
        zmp_noise: Std of the ZMP measurement noise, in m.
        delay_ticks: Measurement latency, in control ticks.
        measure_zmp: Whether the controller gets the measured ZMP (force sensors).
        pushes: Velocity pushes.
        seed: Seed of the noise generator.
    """

    com_height: float | None = None
    position_noise: float = 0.0
    velocity_noise: float = 0.0
    zmp_noise: float = 0.0
    delay_ticks: int = 0
    measure_zmp: bool = True
    pushes: tuple[Push, ...] = ()
    seed: int = 0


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
    zmp_violation: np.ndarray  # distance of the true ZMP outside the true polygon (m), ≤ 0 inside
    solve_time: np.ndarray
    sources: list[str]
    final_stance_center: np.ndarray
    settings: ControllerSettings
    plan: FootstepPlan
    extra: dict = field(default_factory=dict)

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
    def completed(self) -> bool:
        """Ended standing: CoM within 2 cm of the final stance centre, speed < 1 cm/s."""
        return bool(np.all(np.isfinite(self.com)) and self.final_error < 0.02 and self.final_speed < 0.01)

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
            "max_zmp_violation_m": self.max_zmp_violation,
            "final_com_error_m": self.final_error,
            "final_speed_mps": self.final_speed,
            "solve_time_us": {
                "median": float(np.median(times)), "p99": float(np.percentile(times, 99)), "max": float(times.max()),
            },
            "fallbacks": self.fallbacks,
            "ticks": int(len(self.time)),
            "qp_ticks": sum(1 for s in self.sources if s not in ("unconstrained", "riccati", "preview")),
            "method": self.settings.method,
        }

    def trajectory_rows(self) -> np.ndarray:
        """Columns t, com_x, com_y, com_vx, com_vy, zmp_x, zmp_y, jerk_x, jerk_y."""
        return np.column_stack([self.time, self.com, self.com_velocity, self.zmp, self.jerk])


TRAJECTORY_HEADER = "t,com_x,com_y,com_vx,com_vy,zmp_x,zmp_y,jerk_x,jerk_y"


def simulate_walk(
    plan: FootstepPlan,
    settings: ControllerSettings | None = None,
    robot: RobotOptions | None = None,
    duration: float | None = None,
    controller: WalkingController | None = None,
) -> WalkResult:
    """Walk ``plan`` in closed loop, from rest with the CoM above the initial stance centre.

    Args:
        duration: Simulated time in s from the plan's first step; default
            until 3 s after the last touchdown.
    """
    settings = settings or ControllerSettings()
    robot = robot or RobotOptions()
    controller = controller or WalkingController(settings)
    controller.set_plan(plan)
    settings = controller.settings
    h_true = robot.com_height if robot.com_height is not None else settings.com_height
    g = settings.gravity
    true_timeline = Timeline.from_plan(
        plan, FootGeometry(settings.foot_length, settings.foot_width, settings.double_support_duration),
        controller.model.omega)
    dt = settings.control_period
    t0 = plan.steps[0].t
    end = t0 + (duration if duration is not None else plan.last_touchdown - t0 + 3.0)
    n_ticks = int(np.floor((end - t0) / dt + 1e-9)) + 1
    rng = np.random.default_rng(robot.seed)
    state = np.zeros((3, 2))
    state[0] = (plan.steps[0].position + plan.steps[1].position) / 2.0
    pushes = sorted(robot.pushes, key=lambda p: p.t)
    next_push = 0
    measurements: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    rows = {k: np.empty((n_ticks, 2)) for k in ("com", "vel", "zmp", "jerk")}
    times = t0 + dt * np.arange(n_ticks)
    violation = np.empty(n_ticks)
    solve_time = np.empty(n_ticks)
    sources: list[str] = []
    for i, t in enumerate(times):
        while next_push < len(pushes) and pushes[next_push].t <= t + 1e-12:
            state[1] += [pushes[next_push].vx, pushes[next_push].vy]
            next_push += 1
        true_zmp = state[0] - (h_true / g) * state[2]
        polygon = true_timeline.support_polygon(t)
        violation[i] = polygon.signed_distance(true_zmp)
        measurements.append((
            state[0] + rng.normal(0.0, robot.position_noise, 2) if robot.position_noise else state[0].copy(),
            state[1] + rng.normal(0.0, robot.velocity_noise, 2) if robot.velocity_noise else state[1].copy(),
            true_zmp + rng.normal(0.0, robot.zmp_noise, 2) if robot.zmp_noise else true_zmp,
        ))
        com_m, vel_m, zmp_m = measurements[max(0, len(measurements) - 1 - robot.delay_ticks)]
        if len(measurements) > robot.delay_ticks + 1:
            measurements.pop(0)
        solution = controller.step(t, com_m, vel_m, zmp_m if robot.measure_zmp else None)
        jerk = np.asarray(solution.jerk, dtype=float)
        rows["com"][i], rows["vel"][i], rows["zmp"][i], rows["jerk"][i] = state[0], state[1], true_zmp, jerk
        solve_time[i] = solution.solve_time
        sources.append(solution.source)
        state = integrate(state, jerk, dt)
    return WalkResult(
        time=times, com=rows["com"], com_velocity=rows["vel"], zmp=rows["zmp"], jerk=rows["jerk"],
        zmp_violation=violation, solve_time=solve_time, sources=sources,
        final_stance_center=plan.final_stance_center, settings=settings, plan=plan,
    )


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
