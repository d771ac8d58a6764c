"""Walking on a velocity command (issue 22), judged from the simulated robot's true state.

Every walk: the true ZMP within 1 mm of the soles physically on the ground at every instant (``simulation``
with ``physical_feet``), no foot jump, every footstep taken within the reach limits, a 1 s QP budget.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings as hsettings, strategies as st

from lipm_mpc_ros.benchmarks.cmd_vel import command_step, reach_faults, random_pushes, settings_for, step_profile
from lipm_mpc_ros.cli import simulate as cli
from lipm_mpc_ros.controller import WalkingController
from lipm_mpc_ros.exceptions import PlanError, SettingsError
from lipm_mpc_ros.footstep_reach import side
from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.settings import ControllerSettings, with_values
from lipm_mpc_ros.simulation import RobotOptions, simulate_walk
from lipm_mpc_ros.velocity_command import (
    CommandFilter,
    CommandProfile,
    VelocityWalk,
    load_profile,
    place_footsteps,
    random_profile,
    simulate_profile,
    standing_stance,
    step_duration,
    step_width,
)


def _physical(result, settings) -> None:
    assert not result.fell, f"fell at {result.fell_at} s ({result.max_zmp_violation * 1e3:.2f} mm)"
    assert result.foot_jumps == 0
    assert reach_faults(result, settings) == 0
    assert result.completed  # stopped on two feet, at rest over the last stance


@pytest.mark.parametrize("name, command", [("forward", (0.3, 0.0, 0.0)), ("sideways", (0.0, 0.1, 0.0)),
                                           ("turn", (0.0, 0.0, 0.3)), ("forward_turn", (0.3, 0.0, 0.3))])
def test_command_steps_are_tracked_within_ten_percent(name, command):
    settings = settings_for(False)
    row = command_step(name, command, settings, hold=6.0)
    assert row["cycles_measured"] >= 1
    assert row["max_error"] <= 0.10, row
    assert not row["fell"] and row["reach_faults"] == 0 and row["foot_jumps"] == 0 and row["completed"]
    assert row["steps_to_stop"] <= 3  # a zero command: on two feet within a few steps
    assert row["start_delay_s"] == pytest.approx(settings.min_lift_off_lead)


def test_forward_walk_moves_the_robot_and_stops_on_two_feet():
    settings = settings_for(False)
    result, walk = simulate_profile(step_profile((0.3, 0.0, 0.0), 1.0, 5.0), settings)
    _physical(result, settings)
    taken = result.steps_taken
    assert taken.steps[-1].x == pytest.approx(taken.steps[-2].x, abs=1e-9)  # side by side
    assert abs(taken.steps[-1].y - taken.steps[-2].y) == pytest.approx(settings.cmd_vel_step_width)
    assert result.com[-1, 0] > 1.2  # about 0.3 m/s for 5 s
    assert walk.status.clamped == walk.status.ignored == 0


def test_turning_in_place_turns_by_yaw_steps_without_crossing_the_legs():
    settings = settings_for(False)
    result, _ = simulate_profile(step_profile((0.0, 0.0, -0.5), 1.0, 6.0), settings)
    _physical(result, settings)
    yaws = result.steps_taken.values[:, 2]
    assert yaws[-1] < -2.5  # about -0.5 rad/s for 6 s, turned right
    assert np.all(np.abs(np.diff(yaws)) <= settings.cmd_vel_max_step_yaw + 1e-9)


def test_stepping_mpc_walks_the_command_under_pushes():
    settings = settings_for(True)
    profile = CommandProfile(np.array([0.0, 1.0, 6.0, 11.0]),
                             np.array([[0, 0, 0], [0.3, 0.0, 0.2], [0.0, -0.1, 0.0], [0, 0, 0]], dtype=float))
    robot = RobotOptions(pushes=random_pushes(14.0, seed=3))
    result, _ = simulate_profile(profile, settings, robot)
    _physical(result, settings)


def test_zero_command_while_standing_places_no_footstep():
    settings = settings_for(False)
    result, walk = simulate_profile(step_profile((0.0, 0.0, 0.0), 0.5, 2.0), settings)
    assert walk.plans == 0 and len(result.steps_taken) == 2 and not result.fell


def test_a_command_that_stops_coming_stops_the_robot_after_the_timeout():
    settings = settings_for(False)
    walk = VelocityWalk(settings)

    def footsteps(t, controller):
        if t <= 3.0:  # the publisher dies at 3 s
            walk.command(t, 0.3, 0.0, 0.0)
        return walk.update(t, controller)

    result = simulate_walk(standing_stance(), settings, duration=9.0, footsteps=footsteps)
    taken = walk.steps_taken(result.steps_taken)
    assert not result.fell and result.final_speed < 0.01
    last = taken.values[-1, 3]
    assert last <= 3.0 + settings.cmd_vel_timeout + 3 * settings.cmd_vel_step_duration  # stopped soon after
    assert taken.values[-1, 0] == pytest.approx(taken.values[-2, 0], abs=1e-9)


def test_non_finite_commands_are_ignored_and_counted():
    settings = settings_for(False)
    profile = CommandProfile(np.array([0.0, 1.0, 4.0, 4.5, 5.0]),
                             np.array([[0, 0, 0], [0.2, 0, 0], [math.nan, 0, 0], [0.2, math.inf, 0], [0, 0, 0]]))
    result, walk = simulate_profile(profile, settings)
    assert walk.status.ignored == 100  # 1 s at 100 Hz of NaN and inf
    assert walk.status.clamped == 0
    _physical(result, settings)
    # Within the timeout the last valid command holds: the walk went on through the half second of NaN.
    steps = result.steps_taken.values
    assert np.all(np.diff(steps[2:-1, 0]) > 0.1)


def test_commands_beyond_the_limits_are_clamped_and_counted():
    settings = settings_for(False)
    over, _ = simulate_profile(step_profile((5.0, 0.0, 0.0), 1.0, 5.0), settings)
    at, walk_at = simulate_profile(step_profile((settings.cmd_vel_max_forward, 0.0, 0.0), 1.0, 5.0), settings)
    assert over.extra["cmd_vel"]["clamped"] == 500 and walk_at.status.clamped == 0
    np.testing.assert_allclose(over.steps_taken.values, at.steps_taken.values, atol=1e-12)
    _physical(over, settings)


def test_filter_rate_limits_and_times_out():
    settings = settings_for(False)
    f = CommandFilter(settings)
    assert f.receive(0.0, (0.3, 0.0, 0.0)) == "accepted"
    f.advance(0.0)
    assert f.advance(0.2)[0] == pytest.approx(0.2 * settings.cmd_vel_acceleration_x)
    f.receive(0.5, (0.3, 0.0, 0.0))
    assert f.advance(0.9)[0] == pytest.approx(0.3)  # reached, never beyond
    assert f.wanted(0.5 + settings.cmd_vel_timeout + 0.01)[0] == 0.0  # too old: zero
    assert f.advance(1.2)[0] == pytest.approx(0.3 - 0.3 * settings.cmd_vel_acceleration_x, abs=1e-9)
    assert f.receive(1.0, (0.0, -9.0, 9.0)) == "clamped"
    assert f.target.tolist() == [0.0, -settings.cmd_vel_max_lateral, settings.cmd_vel_max_yaw_rate]
    assert f.receive(1.0, (math.nan, 0.0, 0.0)) == "ignored"
    assert f.status.received == 4 and f.status.ignored == 1 and f.status.clamped == 1


@hsettings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2)), min_size=1, max_size=8),
       st.sampled_from(["left", "right"]), st.booleans())
def test_placed_footsteps_never_cross_and_stay_within_reach(commands, foot, stepping):
    settings = settings_for(stepping)
    stance = standing_stance(width=settings.cmd_vel_step_width)
    last = stance.steps[1] if stance.steps[1].foot == foot else stance.steps[0]
    steps = place_footsteps(last, np.array(commands), 1.0, settings)
    previous = last
    for step in steps:
        delta = step.position - previous.position
        c, s = math.cos(previous.yaw), math.sin(previous.yaw)
        dx, dy = c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]
        assert side(step.foot) * dy >= settings.min_step_width - 1e-9  # never crossing
        assert side(step.foot) * dy <= settings.max_step_width + 1e-9
        assert abs(dx) <= settings.cmd_vel_max_step_length + 1e-9
        assert abs(math.remainder(step.yaw - previous.yaw, math.tau)) <= settings.cmd_vel_max_step_yaw + 1e-9
        assert step.foot != previous.foot
        previous = step


@pytest.mark.parametrize("seed", [11, 12])
def test_random_joystick_profiles_walk_without_a_fall(seed):
    settings = settings_for(False)
    profile = random_profile(40.0, settings, seed=seed)
    result, walk = simulate_profile(profile, settings, duration=40.0)
    _physical(result, settings)
    assert len(result.steps_taken) > 20 and walk.status.rejected_plans == 0


def test_random_joystick_profile_with_pushes_and_stepping():
    settings = settings_for(True)
    profile = random_profile(30.0, settings, seed=21)
    result, walk = simulate_profile(profile, settings, RobotOptions(pushes=random_pushes(30.0, seed=21)), duration=30.0)
    _physical(result, settings)


def test_a_footstep_plan_takes_precedence_while_it_is_walked():
    settings = settings_for(False)
    controller = WalkingController(settings)
    plan = walking_plan(steps=4, step_length=0.1)
    controller.set_plan(plan)
    walk = VelocityWalk(settings)
    t = 1.5
    walk.update(t, controller)  # the plan is walked: the generator stays off it
    walk.command(t, 0.3, 0.0, 0.0)
    assert not walk.update(t + 0.01, controller) and controller.plan is plan
    assert walk.status.while_plan == 1
    end = plan.last_touchdown + 0.2  # the plan ended: the command walks on from its final stance
    assert not walk.update(end - 0.1, controller) and controller.plan is plan  # a stale command starts nothing
    walk.command(end, 0.3, 0.0, 0.0)
    assert walk.update(end, controller)
    new = controller.plan
    assert {new.steps[0].position.tobytes(), new.steps[1].position.tobytes()} == {
        plan.steps[-1].position.tobytes(), plan.steps[-2].position.tobytes()}
    assert new.steps[1].t + settings.double_support_duration == pytest.approx(end + settings.min_lift_off_lead)


def test_settings_are_validated():
    with pytest.raises(SettingsError, match="cmd_vel_step_width"):
        with_values(ControllerSettings(), {"cmd_vel_step_width": 0.01})
    with pytest.raises(SettingsError, match="cmd_vel_step_duration"):
        with_values(ControllerSettings(), {"cmd_vel_step_duration": 0.15})
    with pytest.raises(SettingsError, match="cmd_vel_timeout"):
        with_values(ControllerSettings(), {"cmd_vel_timeout": math.inf})
    # Within their ranges but against the plan's limits: what is walked is brought within them.
    odd = with_values(ControllerSettings(), {"cmd_vel_step_width": 0.1, "double_support_duration": 1.0})
    assert step_width(odd) == odd.min_step_width and step_duration(odd) == pytest.approx(1.1)
    with pytest.raises(SettingsError, match="cmd_vel_max_forward"):
        with_values(ControllerSettings(), {"cmd_vel_max_forward": -0.1})


def test_profile_file_errors_name_the_line(tmp_path):
    good = tmp_path / "p.csv"
    good.write_text("# comment\nt,vx,vy,wz\n0,0,0,0\n1,0.2,0,0.1\n")
    profile = load_profile(good)
    assert profile.at(1.5).tolist() == [0.2, 0.0, 0.1] and profile.at(-1).tolist() == [0, 0, 0]
    bad = tmp_path / "bad.csv"
    bad.write_text("0,0,0,0\n0,0.2,0,0\n")
    with pytest.raises(PlanError, match="line 2.*increase"):
        load_profile(bad)
    bad.write_text("0,0,0\n")
    with pytest.raises(PlanError, match="4 columns"):
        load_profile(bad)


def test_simulate_cmd_vel_cli(tmp_path, capsys):
    profile = tmp_path / "p.csv"
    profile.write_text("t,vx,vy,wz\n0,0,0,0\n0.5,0.3,0,0.2\n4,0,0,0\n")
    taken, trajectory = tmp_path / "taken.yaml", tmp_path / "t.csv"
    status = cli.main(["--cmd-vel", str(profile), "--set", "solver_time_budget=1.0", "--json", "--push", "2.5:0.05:0",
                       "--steps-taken", str(taken), "--trajectory", str(trajectory)])
    assert status == 0
    data = json.loads(capsys.readouterr().out)
    assert data["completed"] and not data["fell"] and data["cmd_vel"]["plans"] > 0 and data["steps_taken"] > 4
    from lipm_mpc_ros.footsteps import load_plan

    assert len(load_plan(taken)) == data["steps_taken"]
    assert trajectory.read_text().startswith("t,com_x")
    assert cli.main(["--cmd-vel", str(profile), "--replan", "1:x.yaml"]) == 2
    assert "needs --plan" in capsys.readouterr().err
    assert cli.main(["--cmd-vel", str(tmp_path / "none.csv")]) == 2


def test_a_plan_sent_mid_walk_is_walked_then_the_command_walks_on():
    """The hand-over: a footstep plan arriving while the command is walked (the mid-walk format, both feet down:
    the stance and the walked touchdown, then its own footsteps) is admitted and walked as sent; once it ended,
    the command (still coming) walks on from its final stance."""
    from lipm_mpc_ros.footsteps import Footstep, FootstepPlan
    from lipm_mpc_ros.plan_checks import current_stance

    settings = settings_for(False)
    walk = VelocityWalk(settings)
    arrival, sent = 3.65, {}  # in the double support after the 3.6 s touchdown

    def footsteps(t, controller):
        walk.command(t, 0.2, 0.0, 0.0)
        if abs(t - arrival) < 1e-6:
            a, b = current_stance(controller.adapted_plan, t, settings.double_support_duration)
            rest = [Footstep(a.foot, a.x + 0.3, a.y, 0.0, b.t + 0.8), Footstep(b.foot, b.x + 0.3, b.y, 0.0, b.t + 1.6),
                    Footstep(a.foot, b.x + 0.3, a.y, 0.0, b.t + 2.4)]
            sent["plan"] = FootstepPlan((a, b, *rest))
            admission = controller.admit(sent["plan"], t, controller.estimator.predict(t)[:2])
            controller.set_plan(admission.plan, admission.timeline)
            sent["kind"] = admission.kind
            return True
        return walk.update(t, controller)

    result = simulate_walk(standing_stance(), settings, duration=12.0, footsteps=footsteps)
    taken = walk.steps_taken(result.steps_taken)
    assert sent["kind"] == "continued"
    plan_end = sent["plan"].last_touchdown
    for step in sent["plan"].steps[2:]:  # walked as sent, not moved by the generator
        assert any(s.t == pytest.approx(step.t) and s.x == pytest.approx(step.x) and s.y == pytest.approx(step.y)
                   for s in taken.steps), step
    assert walk.status.while_plan > 50  # the commands during the plan counted
    later = [s for s in taken.steps if s.t > plan_end + 0.5]
    assert len(later) >= 3 and later[-1].x > sent["plan"].steps[-1].x + 0.3  # the command took over again
    assert not result.fell and result.foot_jumps == 0


def test_steps_taken_keep_a_step_in_place_and_leave_restamped_stances_out():
    from lipm_mpc_ros.footsteps import Footstep
    from lipm_mpc_ros.velocity_command import touchdowns

    r0, l0 = Footstep("right", 0, -0.1, 0, 0), Footstep("left", 0, 0.1, 0, 0)
    r1 = Footstep("right", 0.2, -0.1, 0, 1.0)
    l1 = Footstep("left", 0.2, 0.1, 0, 1.8)
    r2 = Footstep("right", 0.2, -0.1, 0, 2.6)  # a step in place: a touchdown
    restamp = {Footstep("left", 0.2, 0.1, 0, 4.0), Footstep("right", 0.2, -0.1, 0, 4.0)}
    l2 = Footstep("left", 0.4, 0.1, 0, 4.8)
    taken = touchdowns([r0, l0, r1, l1, r2, *restamp, l2], restamp)
    assert [s.t for s in taken.steps] == [0, 0, 1.0, 1.8, 2.6, 4.8]
    r3 = Footstep("right", 0.4, -0.1, 0, 4.8)  # the same foot steps first after the restart: its stance stays
    taken = touchdowns([r0, l0, r1, l1, r2, *restamp, r3], restamp)
    assert [(s.foot, s.t) for s in taken.steps][-2:] == [("left", 4.0), ("right", 4.8)]
