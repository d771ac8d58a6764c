"""G1 walks closed loop in MuJoCo on the controller (lipm_mpc_ros.body.walk), offline, deterministically.

A 4-step walk (0.15 m steps, 0.8 s each): every footstep lands within 2 cm, the stance soles stay flat, the
CoP stays inside the soles; what each part of the stabilizer does is measured against the walk without it;
a push at mid single support is caught by reactive stepping only when the measured body feeds the MPC.
Each walk takes a few seconds; the controller's time budget is large, so no verdict depends on the machine.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("mink")

from lipm_mpc_ros.body.preset import PLANS_DIR, load_preset  # noqa: E402
from lipm_mpc_ros.body.stabilizer import stabilizer_settings  # noqa: E402
from lipm_mpc_ros.body.walk import BodyLoop, main, walk_body  # noqa: E402
from lipm_mpc_ros.footsteps import load_plan, plan_to_dict, walking_plan  # noqa: E402
from lipm_mpc_ros.simulation import Push  # noqa: E402

PLAN = walking_plan(steps=4, step_length=0.15, step_width=0.2)
DURATION = PLAN.last_touchdown - PLAN.steps[0].t + 0.6
#: The stabilizer off: no feedback at all (swing-foot tracking kept); with BLIND, the MPC open loop on its own pendulum.
OPEN_LOOP = {"dcm_gain": 0.0, "ankle_admittance": 0.0, "force_difference_gain": 0.0}
#: The controller's reference_blend so slow that the MPC never sees the measured body (0 would be the raw body).
BLIND = 1e-9


@pytest.fixture(scope="module")
def g1():
    return load_preset("g1")


def walk(preset, stabilizer=None, step_adjustment=False, pushes=(), duration=DURATION, **values):
    settings = preset.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": step_adjustment,
                                                  **values})
    return walk_body(PLAN, preset, settings, stabilizer_settings(stabilizer or {}), pushes=pushes,
                     duration=duration)


@pytest.fixture(scope="module")
def closed_loop(g1):
    return walk(g1)


def test_g1_walks_closed_loop_every_footstep_landed_within_2_cm_feet_flat(closed_loop):
    result = closed_loop
    assert not result.fell and result.completed and result.steps_walked == 4
    assert result.max_landing_error < 0.02
    assert all(abs(landing.yaw_error) < 0.02 for landing in result.landings)
    assert np.degrees(result.stance_tilt.max()) < 2.0
    assert np.nanmin(result.cop_margin) > 0.0
    assert np.linalg.norm(result.com[-1, :2] - PLAN.final_stance_center) < 0.02
    summary = result.summary()
    assert summary["fell"] is False and summary["steps_walked"] == 4 and summary["max_stance_tilt_deg"] < 2.0


def test_the_stabilizer_keeps_the_cop_off_the_sole_edges(g1, closed_loop):
    open_loop = walk(g1, OPEN_LOOP, reference_blend=BLIND)
    assert not open_loop.fell  # it walks, on the edges of its soles
    assert np.nanmin(open_loop.cop_margin) < 0.001 < 0.003 < np.nanmin(closed_loop.cop_margin)
    assert closed_loop.summary()["cop_minus_zmp_reference_rms_m"] < 0.5 * open_loop.summary()[
        "cop_minus_zmp_reference_rms_m"]
    assert np.degrees(closed_loop.stance_tilt.max()) < 0.5 * np.degrees(open_loop.stance_tilt.max())


def test_swing_foot_tracking_lands_the_footsteps_where_planned(g1, closed_loop):
    untracked = walk(g1, {"swing_tracking": 0.0})
    assert closed_loop.max_landing_error < 0.003 < 0.005 < untracked.max_landing_error


def test_a_push_at_mid_single_support_is_caught_by_stepping_on_the_measured_body(g1):
    push = [Push(2.25, 0.0, -0.15)]  # towards the swing side, mid single support of footstep 3
    caught = walk(g1, step_adjustment=True, pushes=push)
    assert not caught.fell and caught.steps_walked == 4 and caught.max_landing_error < 0.02
    moved = max(np.linalg.norm(a.position - p.position) for a, p in zip(caught.adapted_plan.steps, PLAN.steps))
    assert moved > 0.02  # the MPC moved a footstep
    blind = walk(g1, step_adjustment=True, pushes=push, reference_blend=BLIND)
    assert blind.fell  # the MPC on its own pendulum never sees the push


def test_a_footstep_moved_late_by_a_push_is_reached_in_the_air(g1):
    """Pushed sideways at mid single support towards the swinging foot, the MPC moves that footstep late (it
    sees the push through reference_blend): with the landing clearance the foot is still in the air until it is
    over the moved footstep, and the body walks on; without it the foot strikes the floor early, short of it."""
    plan = load_plan(PLANS_DIR / "g1" / "walk_and_stop.yaml")
    settings = g1.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": True})
    push = [Push(2.25, 0.0, 0.3)]  # the left foot swings from 1.9 s to 2.6 s

    def pushed(stabilizer):
        return walk_body(plan, g1, settings, stabilizer_settings(stabilizer), pushes=push)

    cleared = pushed({"landing_clearance": 0.5})  # (off by default: see its setting)
    assert cleared.completed and cleared.max_landing_error < 0.02
    assert cleared.adapted_plan.steps[3].position[1] > 0.15  # the left footstep moved out by 5 cm or more
    dragged = pushed({})
    assert dragged.fell or dragged.max_landing_error > 0.02


def test_planning_on_the_cop_region_its_ankles_can_hold_catches_a_forward_push(g1):
    """Pushed forward at mid single support by 0.42 m/s, G1 walks on when its MPC plans the ZMP in the preset's
    cop_region (35 N·m of ankle pitch hold the CoP 0.109 m ahead of the ankle, 34 mm short of the toe), with
    stepping and with fixed footsteps; planning on the whole sole, the ankle saturates where the MPC puts the ZMP and
    the body falls with fixed footsteps. (With stepping, since session 12 the handover runs the stepping QP at the
    push and the catch step absorbs it on either sole.)"""
    plan = load_plan(PLANS_DIR / "g1" / "walk_and_stop.yaml")
    push = [Push(2.25, 0.42, 0.0)]

    def pushed(preset, stepping=True):
        settings = preset.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": stepping})
        return walk_body(plan, preset, settings, stabilizer_settings(preset.stabilizer), pushes=push)

    region = pushed(g1)
    assert region.settings.foot_length < g1.sole.length - 0.03
    assert region.completed and region.max_landing_error < 0.02
    fixed = pushed(g1, stepping=False)
    assert fixed.completed and fixed.max_landing_error < 0.02
    whole = pushed(dataclasses.replace(g1, cop_region=None), stepping=False)
    assert whole.settings.foot_length == g1.sole.length
    assert not whole.completed


def test_the_dcm_error_the_soles_cannot_hold_reaches_the_mpcs_stepping_at_once(g1):
    """Pushed forward at mid single support by 0.5 m/s, G1's stance ankle holds the CoP at the front of its
    cop_region from the push on: the DCM error grows whatever the ankles do. Handed over to the MPC's reference
    (``dcm_handover``, G1's preset; the core controller's, as the mpc node's) the MPC moves the swinging foot's
    footstep forward in time and the body walks on; seen only through reference_blend, the footstep moves 15 mm
    and the body falls. (At the package's ``weight_footstep`` of 20 /m²: with the preset's 0.1 the stepping QP
    moves the footstep far enough to catch this push without the handover too.)"""
    plan = load_plan(PLANS_DIR / "g1" / "walk_and_stop.yaml")
    push = [Push(2.25, 0.5, 0.0)]

    def pushed(**values):
        settings = g1.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": True,
                                                  "weight_footstep": 20.0, **values})
        return walk_body(plan, g1, settings, stabilizer_settings(g1.stabilizer), pushes=push)

    handed = pushed()
    assert handed.settings.dcm_handover == 1.0 and handed.settings.dcm_handover_lateral == 0.0
    assert handed.completed and handed.max_landing_error < 0.02
    assert handed.adapted_plan.steps[3].x > plan.steps[3].x + 0.1  # the swinging foot's footstep moved forward
    kept = pushed(dcm_handover=0.0)
    assert not kept.completed


def test_on_the_turning_plan_a_forward_push_is_caught_by_a_longer_catch_step(g1):
    """Pushed forward (world x) by 0.47 m/s at mid single support of the turning plan, G1's MPC (its preset's
    ``weight_footstep``) moves the swinging foot's footstep 0.17 m and the body walks on. With the package's weight
    of 20 /m² the stepping QP keeps the planned ZMP on the cop_region's front edge instead (a footstep move of d
    costs about as much as a ZMP held d off its reference over the horizon): the catch step moves 55 mm, leaving the
    stabilizer no room on the ankle, the next footstep is thrown 0.40 m forward and the body falls."""
    plan = load_plan(PLANS_DIR / "g1" / "turning.yaml")
    push = [Push(2.25, 0.47, 0.0)]

    def pushed(**values):
        settings = g1.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": True, **values})
        return walk_body(plan, g1, settings, stabilizer_settings(g1.stabilizer), pushes=push)

    caught = pushed()
    assert caught.settings.weight_footstep < 1.0
    assert caught.completed and caught.max_landing_error < 0.02
    assert caught.adapted_plan.steps[3].x > plan.steps[3].x + 0.1  # the catch step moved forward by 10 cm or more
    assert not pushed(weight_footstep=20.0).completed


def test_the_cop_margin_is_measured_on_the_real_sole_not_the_controllers(g1):
    """The sole site (the footstep's point) is the cop_region's centre; the margin's polygon is the whole sole."""
    loop = BodyLoop(PLAN, g1, g1.controller_settings(values={"solver_time_budget": 10.0}))
    polygon = loop.real_support(np.array([[1.0, 0.5, 0.5 * np.pi], [0.0, -0.1, 0.0]]), np.array([100.0, 0.0]))
    offset = g1.sole.center[0] - g1.cop_region.center[0]
    toe = np.array([1.0, 0.5 + offset + g1.sole.length / 2 - 0.002])  # turned 90°: the toe points along +y
    heel = np.array([1.0, 0.5 + offset - g1.sole.length / 2 + 0.002])
    assert polygon.signed_distance(toe) == pytest.approx(-0.002)
    assert polygon.signed_distance(heel) == pytest.approx(-0.002)
    region_toe = 0.5 + g1.cop_region.length / 2  # the controller's sole ends 34 mm before the toe
    assert toe[1] - region_toe > 0.03


def test_the_walk_is_deterministic(g1, closed_loop):
    again = walk(g1, duration=1.5)
    n = len(again.time)
    assert np.array_equal(again.com, closed_loop.com[:n]) and np.array_equal(again.cop, closed_loop.cop[:n],
                                                                             equal_nan=True)


def test_the_walk_command_prints_the_summary_and_rejects_bad_input(tmp_path, capsys):
    plan = tmp_path / "plan.yaml"
    plan.write_text(json.dumps(plan_to_dict(PLAN)))
    assert main(["--robot", "g1", "--plan", str(plan), "--duration", "1.2", "--set", "solver_time_budget=10.0"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["robot"] == "g1" and summary["fell"] is False and summary["ticks"] == 121
    assert main(["--robot", "no_such_robot", "--plan", str(plan)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("walk: error: unknown robot 'no_such_robot'") and "\n" not in error
