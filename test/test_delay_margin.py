"""Unmodelled measurement latency (issue 20 item 5): the delay margin, ``simulate --delay``, the stop at a fall.

Measurements stamped at their arrival (a robot without measurement stamps, the node's zero stamp) but taken
``--delay`` s earlier: before the controller identified the latency, 15-25 ms made the example walks fall and
30 ms diverge (4.7e32 mm, the simulation running on to 1e27 m). Every walk here is judged from the true ZMP
against the soles on the ground (``simulate``'s physical feet), offline and deterministic (a solver time budget
no load can reach).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.cli.simulate import main
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import SettingsError
from lipm_mpc_ros.footsteps import load_plan
from lipm_mpc_ros.measurement_latency import LatencyEstimator
from lipm_mpc_ros.model import integrate
from lipm_mpc_ros.settings import ControllerSettings, with_values
from lipm_mpc_ros.simulation import DOWN_DISTANCE, FALL_DISTANCE, Push, RobotOptions, simulate_walk

PLANS = Path(__file__).resolve().parents[1] / "config" / "plans"
EXAMPLE_PLANS = sorted(p.stem for p in PLANS.glob("*.yaml"))
EXACT = ["--set", "solver_time_budget=1.0"]  # deterministic on a loaded machine
SETTINGS = ControllerSettings(solver_time_budget=1.0)
UNIDENTIFIED = with_values(SETTINGS, {"estimate_measurement_delay": False})
DT = SETTINGS.control_period


def simulate_json(capsys, *args: str) -> dict:
    status = main([str(a) for a in args] + ["--json"])
    out, err = capsys.readouterr()
    assert status == 0, err
    return json.loads(out)


def assert_walked(data: dict) -> None:
    assert data["completed"] and not data["fell"], data
    assert data["max_zmp_violation_m"] <= FALL_DISTANCE and data["fell_at"] is None and data["down_at"] is None
    assert data["foot_jumps"] == 0


# ------------------------------------------------------------------------------------------ the divergence
@pytest.mark.parametrize("plan", ["straight", "turning"])
def test_thirty_ms_unmodelled_delay_made_the_walk_diverge_and_the_run_now_stops_at_the_fall(capsys, plan):
    """Without the identification (the controller of before, which took every measurement as fresh) 30 ms of
    delay diverged (4.7e32 mm, 1043 fallbacks); the run now stops once the robot is down, figures finite."""
    data = simulate_json(capsys, "--plan", PLANS / f"{plan}.yaml", "--delay", "0.03", *EXACT,
                         "--set", "estimate_measurement_delay=false")
    assert data["fell"] and not data["completed"]
    assert data["fell_at"] is not None and data["down_at"] is not None and data["fell_at"] <= data["down_at"]
    assert DOWN_DISTANCE < data["max_zmp_violation_m"] < 1.0  # stopped at the tick it was down: finite
    assert data["duration_s"] == pytest.approx(data["down_at"] - load_plan(PLANS / f"{plan}.yaml").steps[0].t)
    assert data["measurement_delay_identified_s"] == 0.0


# ------------------------------------------------------------------------------------------ the margin
@pytest.mark.parametrize("zmp", [True, False], ids=["measured-zmp", "no-zmp"])
@pytest.mark.parametrize("plan", EXAMPLE_PLANS)
def test_example_plans_walk_with_50_ms_of_unmodelled_delay(capsys, plan, zmp):
    """The target: 50 ms late, stamped at arrival, every example plan with and without the measured ZMP
    (before: 15-25 ms). The latency identified is the true one."""
    data = simulate_json(capsys, "--plan", PLANS / f"{plan}.yaml", "--delay", "0.05", *EXACT,
                         *([] if zmp else ["--no-zmp"]))
    assert_walked(data)
    assert data["delay_s"] == 0.05 and data["stamped"] is False and data["measured_zmp"] is zmp
    assert data["measurement_delay_identified_s"] == pytest.approx(0.05, abs=1e-3)


def test_noisy_measurements_50_ms_late():
    """Noise of a real estimator (1 mm, 5 mm/s, 2 mm ZMP) on top of the latency: identified within 5 ms."""
    controller = WalkingController(SETTINGS)
    robot = RobotOptions(position_noise=0.001, velocity_noise=0.005, zmp_noise=0.002, delay=0.05, seed=1)
    result = simulate_walk(load_plan(PLANS / "lateral.yaml"), SETTINGS, robot, controller=controller)
    assert result.completed and result.max_zmp_violation <= FALL_DISTANCE, result.summary()
    assert controller.latency.delay == pytest.approx(0.05, abs=0.005)


@pytest.mark.parametrize("robot", [RobotOptions(com_height=0.88, delay=0.05),
                                   RobotOptions(pushes=(Push(5.45, 0.0, 0.15),), delay=0.05),
                                   RobotOptions(pushes=(Push(3.0, 0.1, 0.1),), delay=0.04)],
                         ids=["height+10%", "push-lateral", "push-diagonal"])
def test_latency_with_model_errors_and_pushes(robot):
    result = simulate_walk(load_plan(PLANS / "turning.yaml"), SETTINGS, robot)
    assert result.completed and result.max_zmp_violation <= FALL_DISTANCE, result.summary()


def test_an_assumed_latency_too_long_is_corrected():
    """measurement_delay 50 ms on a robot 20 ms late: taken as it is, the robot falls standing (0.33 s); the
    identification brings the estimate down to 20 ms."""
    wrong = with_values(SETTINGS, {"measurement_delay": 0.05})
    plan, robot = load_plan(PLANS / "straight.yaml"), RobotOptions(delay=0.02)
    assert simulate_walk(plan, with_values(wrong, {"estimate_measurement_delay": False}), robot).fell
    controller = WalkingController(wrong)
    result = simulate_walk(plan, wrong, robot, controller=controller)
    assert result.completed and result.max_zmp_violation <= FALL_DISTANCE, result.summary()
    assert controller.latency.delay == pytest.approx(0.02, abs=1e-3)


def test_stamped_measurements_are_predicted_exactly():
    """With the time they were taken, measurements 50 ms late give the commands of a robot without latency."""
    plan = load_plan(PLANS / "turning.yaml")
    fresh = simulate_walk(plan, UNIDENTIFIED, RobotOptions())
    late = simulate_walk(plan, UNIDENTIFIED, RobotOptions(delay=0.05, stamped=True))
    assert late.completed
    assert np.abs(late.jerk - fresh.jerk).max() <= 1e-6 * np.abs(fresh.jerk).max()


@pytest.mark.parametrize("robot", [RobotOptions(), RobotOptions(pushes=(Push(5.45, 0.0, 0.15),)),
                                   RobotOptions(pushes=(Push(5.45, 0.2, 0.0),))], ids=["nominal", "push-y", "push-x"])
def test_identification_changes_nothing_on_fresh_measurements(robot):
    """A robot without latency (every walk and push test of the suite): the same commands, to the bit."""
    plan = load_plan(PLANS / "straight.yaml")
    controller = WalkingController(SETTINGS)
    identified = simulate_walk(plan, SETTINGS, robot, controller=controller)
    assert controller.latency.updates == 0 and controller.latency.delay == 0.0
    assert np.array_equal(identified.jerk, simulate_walk(plan, UNIDENTIFIED, robot).jerk)


# ------------------------------------------------------------------------------------------ the identification
def commanded_walk(jerks: np.ndarray, dt: float = DT) -> np.ndarray:
    """The velocities (len(jerks) + 1, 2) of a CoM from rest under ``jerks`` held ``dt`` each."""
    state, velocities = np.zeros((3, 2)), [np.zeros(2)]
    for jerk in jerks:
        state = integrate(state, jerk, dt)
        velocities.append(state[1].copy())
    return np.array(velocities)


def smooth_jerks(n: int, seed: int = 0) -> np.ndarray:
    """Jerks of a walking CoM's order (tens of m/s³, changing over tenths of a second)."""
    rng = np.random.default_rng(seed)
    knots = rng.normal(0.0, 15.0, (n // 20 + 2, 2))
    return np.array([knots[k // 20] + (knots[k // 20 + 1] - knots[k // 20]) * (k % 20) / 20 for k in range(n)])


def feed(estimator: LatencyEstimator, velocities: np.ndarray, jerks: np.ndarray, delay_ticks: int,
         noise: float = 0.0, seed: int = 0) -> list[float]:
    """Arrivals every DT of the velocity ``delay_ticks`` ticks old, then the command; the estimate after each."""
    rng = np.random.default_rng(seed)
    estimates = []
    for k, jerk in enumerate(jerks):
        measured = velocities[max(k - delay_ticks, 0)] + rng.normal(0.0, noise, 2)
        estimator.observe(k * DT, measured)
        estimator.command(k * DT, jerk)
        estimates.append(estimator.delay)
    return estimates


@pytest.mark.parametrize("delay_ticks", [1, 3, 5, 7])
@pytest.mark.parametrize("noise", [0.0, 0.005])
def test_the_latency_is_identified_from_the_commanded_motion(delay_ticks, noise):
    jerks = smooth_jerks(300)
    estimates = feed(LatencyEstimator(), commanded_walk(jerks), jerks, delay_ticks, noise)
    tolerance = 5e-4 if noise == 0.0 else 0.004
    assert estimates[100] == pytest.approx(delay_ticks * DT, abs=tolerance)  # within a second
    assert np.abs(np.array(estimates[100:]) - delay_ticks * DT).max() <= tolerance


def test_a_push_noise_or_a_robot_not_following_the_commands_is_not_a_latency():
    jerks = smooth_jerks(300, seed=1)
    velocities = commanded_walk(jerks)
    pushed = velocities + np.where(np.arange(len(velocities))[:, None] >= 150, [0.2, -0.1], 0.0)
    for stream, noise in ((pushed, 0.0), (velocities, 0.005), (np.zeros_like(velocities), 0.005)):
        estimator = LatencyEstimator()
        assert max(feed(estimator, stream, jerks, 0, noise)) <= 1e-3, estimator.updates
    estimator = LatencyEstimator(0.03, 0.08)
    assert max(feed(estimator, pushed, jerks, 3)[100:], key=lambda d: abs(d - 0.03)) == pytest.approx(0.03, abs=1e-3)


def test_the_estimate_stays_in_its_bounds_and_measurement_times_keep_increasing():
    jerks = smooth_jerks(300, seed=2)
    estimator = LatencyEstimator(0.0, 0.04)
    velocities, times = commanded_walk(jerks), []
    for k, jerk in enumerate(jerks):
        times.append(estimator.observe(k * DT, velocities[max(k - 8, 0)]))  # 80 ms: beyond the bound
        estimator.command(k * DT, jerk)
    assert 0.03 <= estimator.delay <= 0.04  # towards the bound, never past it
    assert np.all(np.diff(times) > 0.0)
    fixed = LatencyEstimator(0.02, 0.08, identify=False)
    assert max(feed(fixed, velocities, jerks, 5)) == min(feed(fixed, velocities, jerks, 5)) == 0.02


@pytest.mark.parametrize("values, name", [
    ({"measurement_delay": 0.1}, "measurement_delay"),                       # not below state_timeout
    ({"measurement_delay": 0.05, "max_measurement_delay": 0.04}, "max_measurement_delay"),
    ({"max_measurement_delay": 0.1}, "max_measurement_delay"),               # not below state_timeout
    ({"measurement_delay": -0.01}, "measurement_delay"),
    ({"estimate_measurement_delay": 1}, "estimate_measurement_delay"),
])
def test_latency_settings_are_validated(values, name):
    with pytest.raises(SettingsError, match=name):
        with_values(ControllerSettings(), values)


# ------------------------------------------------------------------------------------------ simulate --delay
@pytest.mark.parametrize("value", ["-0.01", "nan", "inf", "late", ""])
def test_bad_delay_is_one_line_error(capsys, value):
    with pytest.raises(SystemExit) as exit_:
        main(["--plan", str(PLANS / "straight.yaml"), "--delay", value])
    out, err = capsys.readouterr()
    assert exit_.value.code == 2 and out == ""
    assert "--delay" in err and "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("simulate: error: argument --delay")


def test_the_latency_identified_survives_a_parameter_change(capsys):
    """A parameter change mid-walk (the node's parameter service, offline --set-at) keeps the estimate."""
    data = simulate_json(capsys, "--plan", PLANS / "turning.yaml", "--delay", "0.05", *EXACT,
                         "--set-at", "3.0:zmp_margin=0.011", "--set-at", "4.0:weight_jerk=2.0e-6")
    assert_walked(data)
    assert [c["accepted"] for c in data["parameter_changes"]] == [True, True]
    assert data["measurement_delay_identified_s"] == pytest.approx(0.05, abs=1e-3)


def test_delay_is_reported_in_the_human_summary(capsys):
    status = main(["--plan", str(PLANS / "walk_and_stop.yaml"), "--delay", "0.03", *EXACT])
    out, _ = capsys.readouterr()
    assert status == 0
    assert "measurements 30 ms late, stamped at arrival: latency identified 30.0 ms" in out
    assert "completed: yes" in out


# ------------------------------------------------------------------------------------------ stop at the fall
def test_the_simulation_stops_integrating_once_the_robot_is_down():
    """A push no footstep catches: fell after the push, then down; the arrays end there, finite."""
    plan = load_plan(PLANS / "straight.yaml")
    result = simulate_walk(plan, SETTINGS, RobotOptions(pushes=(Push(5.45, 0.0, 1.5),)))
    full = int(math.floor((plan.last_touchdown + 3.0 - plan.steps[0].t) / DT + 1e-9)) + 1
    assert result.fell and result.down_at is not None
    assert 5.45 <= result.fell_at <= result.down_at < plan.last_touchdown
    assert len(result.time) == len(result.jerk) == len(result.zmp_violation) == len(result.sources) < full
    assert result.time[-1] == pytest.approx(result.down_at)
    assert np.all(np.isfinite(result.trajectory_rows()))
    assert result.zmp_violation[-1] > DOWN_DISTANCE >= result.zmp_violation[:-1].max()
    summary = result.summary()
    assert summary["fell_at"] == result.fell_at and summary["down_at"] == result.down_at


def test_a_fall_that_recovers_is_integrated_to_the_end():
    """A ZMP a few mm outside for a moment is a fall (the verdict) but not down: the walk goes on."""
    plan = load_plan(PLANS / "straight.yaml")
    result = simulate_walk(plan, UNIDENTIFIED, RobotOptions(delay=0.025))
    assert result.fell and result.down_at is None
    assert FALL_DISTANCE < result.max_zmp_violation < DOWN_DISTANCE
    assert result.time[-1] == pytest.approx(plan.last_touchdown + 3.0)
