"""``bench humanoid`` (issue 21; lipm_mpc_ros.benchmarks.humanoid): wired into the ``bench`` console script, and
its push limits bracketed without a fixed upper end (a cap at 0.6 m/s once biased the forward ratio). No timing
assertions: the walk's real-time factor is reported, never checked.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lipm_mpc_ros.benchmarks import humanoid
from lipm_mpc_ros.benchmarks.push import survives
from lipm_mpc_ros.cli import bench


class Threshold:
    """A fake walk that survives every push up to ``limit`` m/s; counts the walks."""

    def __init__(self, limit: float) -> None:
        self.limit, self.runs = limit, []

    def __call__(self, speed: float) -> bool:
        self.runs.append(speed)
        return speed <= self.limit


@pytest.mark.parametrize("limit", [0.0, 0.05, 0.39, 0.73, 1.9])
def test_the_bracket_grows_until_a_push_fails_then_bisects(limit):
    walk = Threshold(limit)
    found = humanoid.bracketed_limit(walk, start=0.2, tolerance=0.01)
    assert found <= limit < found + 0.01 + 1e-12
    assert any(speed > limit for speed in walk.runs)  # the limit was bracketed from above by a push that failed


def test_a_limit_above_the_ceiling_is_reported_at_the_ceiling():
    walk = Threshold(10.0)
    assert humanoid.bracketed_limit(walk, start=0.2, tolerance=0.01, ceiling=1.0) == 1.0
    assert max(walk.runs) == 1.0


def test_the_lipm_robots_forward_stepping_limit_is_not_capped():
    """The LIPM robot with G1's preset and stepping, planning on the whole sole (no cop_region: the limit is then
    0.65 m/s), survives a forward push above the old 0.6 m/s cap."""
    preset = dataclasses.replace(humanoid.load_preset("g1"), cop_region=None)
    plan = humanoid.load_plan(humanoid.PLANS_DIR / "g1" / humanoid.PUSHED_PLAN)
    settings = humanoid.lipm_robot_settings(humanoid.settings_of(preset, step_adjustment=True))
    t_push = humanoid.push_time(plan, settings.double_support_duration, step=1)
    scenario = humanoid.Scenario(plan, t_push, settings)
    assert survives(scenario, settings, np.array([0.62, 0.0]))


def test_a_footstep_beyond_the_legs_reach_is_not_a_survived_push():
    """Pushed forward at 0.8 m/s, the LIPM robot with G1's preset and stepping walks on (the old judge) only because
    the stepping MPC's fallback put a footstep 0.72 m ahead of the previous one, where G1's legs reach 0.454 m: with
    its footsteps judged within the legs' reach, as the body's are, that push is not survived; 0.6 m/s is. (At the
    package's ``weight_footstep`` of 20 /m², as in session 9; with the preset's 0.1 no footstep goes that far.)"""
    preset = humanoid.load_preset("g1")
    plan = humanoid.load_plan(humanoid.PLANS_DIR / "g1" / humanoid.PUSHED_PLAN)
    settings = humanoid.lipm_robot_settings(humanoid.settings_of(preset, step_adjustment=True,
                                                                 values={"weight_footstep": 20.0}))
    t_push = humanoid.push_time(plan, settings.double_support_duration, step=1)
    scenario = humanoid.Scenario(plan, t_push, settings)
    push = np.array([0.8, 0.0])
    assert survives(scenario, settings, push)
    assert not humanoid.lipm_survives(scenario, settings, push)
    assert humanoid.lipm_survives(scenario, settings, np.array([0.6, 0.0]))


def test_within_reach_judges_the_footsteps_walked_against_the_reach_rows():
    preset = humanoid.load_preset("g1")
    plan = humanoid.load_plan(humanoid.PLANS_DIR / "g1" / humanoid.PUSHED_PLAN)
    settings = humanoid.settings_of(preset, step_adjustment=True)
    assert humanoid.within_reach(plan, plan, settings)
    steps = list(plan.steps)
    steps[3] = dataclasses.replace(steps[3], x=steps[2].x + settings.step_reach_length + 0.01)  # 1 cm too far
    far = humanoid.FootstepPlan(tuple(steps))
    assert not humanoid.within_reach(far, plan, settings)


def test_bench_has_a_humanoid_mode_with_its_options():
    options = bench.build_parser().parse_args(["humanoid", "--robot", "talos", "--plan", "straight",
                                               "--tolerance", "0.05", "--no-pushes", "--json",
                                               "--stabilizer", "landing_clearance=0.5"])
    assert (options.mode, options.robot, options.plan, options.tolerance, options.pushes, options.json) == \
        ("humanoid", ["talos"], ["straight"], 0.05, False, True)
    assert options.stabilizer == [("landing_clearance", 0.5)]


def test_an_unknown_stabilizer_gain_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        bench.main(["humanoid", "--robot", "g1", "--no-pushes", "--stabilizer", "no_such_gain=1"])
    error = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and error.startswith("bench humanoid: error: --stabilizer:") and "\n" not in error


def test_bench_humanoid_walks_g1_and_prints_its_figures(capsys):
    pytest.importorskip("mujoco")
    pytest.importorskip("mink")
    assert bench.main(["humanoid", "--json", "--robot", "g1", "--plan", "walk_and_stop", "--no-pushes"]) == 0
    result = json.loads(capsys.readouterr().out)
    figures = result["g1"]["plans"]["walk_and_stop"]
    assert not figures["fell"] and figures["steps_walked"] == figures["steps_planned"] == 5
    assert figures["max_landing_error_m"] < 0.02 and figures["real_time_factor"] > 0.0
    assert figures["real_time_factor_cpu"] > 0.0
    assert "pushes" not in result["g1"] and result["max_rss_mib"] > 0.0
    assert result["machine"]["loadavg_end"]


@pytest.mark.parametrize("value", ["0", "-0.01", "nan", "fast"])
def test_a_bad_tolerance_is_refused_with_exit_2(value, capsys):
    with pytest.raises(SystemExit) as exit_:
        bench.build_parser().parse_args(["humanoid", "--tolerance", value])
    assert exit_.value.code == 2 and "--tolerance" in capsys.readouterr().err


def test_one_direction_and_footstep_mode_at_a_time_with_settings_for_both_robots(monkeypatch):
    """``--direction``, ``--footsteps`` and ``--set`` (a controller setting for the body and the LIPM robot alike):
    only the push asked for is bisected, on both robots with the setting."""
    options = bench.build_parser().parse_args(["humanoid", "--robot", "g1", "--direction", "lateral",
                                               "--footsteps", "stepping", "--set", "com_reach_width=0.2"])
    assert (options.direction, options.footsteps, options.values) == (["lateral"], ["stepping"],
                                                                      [("com_reach_width", 0.2)])
    seen = []
    monkeypatch.setattr(humanoid, "lipm_limit", lambda plan, s, t, d, tol: seen.append(("lipm", s, tuple(d))) or 0.4)
    monkeypatch.setattr(humanoid, "body_limit", lambda preset, plan, s, t, d, **kw: seen.append(("body", s, tuple(d)))
                        or 0.3)
    preset = humanoid.load_preset("g1")
    plan = humanoid.load_plan(humanoid.PLANS_DIR / "g1" / humanoid.PUSHED_PLAN)
    out = humanoid.pushes(preset, plan, directions=["lateral"], footsteps=["stepping"],
                          values={"com_reach_width": 0.2})
    assert set(out) == {"t_push_s", "lateral_stepping"} and out["lateral_stepping"]["ratio"] == 0.75
    assert [robot for robot, _, _ in seen] == ["lipm", "body"]
    assert all(s.step_adjustment and s.com_reach_width == 0.2 and d == (0.0, 1.0) for _, s, d in seen)


def test_an_unknown_controller_setting_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        bench.main(["humanoid", "--robot", "g1", "--no-pushes", "--set", "no_such_setting=1"])
    error = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and error.startswith("bench humanoid: error: --set:") and "\n" not in error


def test_the_pushed_plan_is_the_stop_and_go_walk_or_the_one_named(monkeypatch):
    """``--pushed-plan`` bisects the pushes on another example plan of each robot (e.g. turning); by default the
    stop-and-go walk; the plan pushed is named in the result."""
    seen = []
    monkeypatch.setattr(humanoid, "nominal", lambda *args, **kwargs: {})
    monkeypatch.setattr(humanoid, "pushes", lambda preset, plan, *args: seen.append(plan) or {"t_push_s": 2.25})
    named = humanoid.run(bench.build_parser().parse_args(["humanoid", "--robot", "g1", "--plan", "turning",
                                                          "--pushed-plan", "turning"]))
    assert named["g1"]["pushes"] == {"plan": "turning", "t_push_s": 2.25}
    turning = humanoid.load_plan(humanoid.PLANS_DIR / "g1" / "turning.yaml")
    assert np.array_equal(seen[-1].values, turning.values)
    default = humanoid.run(bench.build_parser().parse_args(["humanoid", "--robot", "g1", "--plan", "turning"]))
    assert default["g1"]["pushes"]["plan"] == "walk_and_stop"
    stop_and_go = humanoid.load_plan(humanoid.PLANS_DIR / "g1" / humanoid.PUSHED_PLAN)
    assert np.array_equal(seen[-1].values, stop_and_go.values)
