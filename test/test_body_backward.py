"""G1 walking backward, pushed at mid single support with stepping (issue 21, session 12): the catch step.

The left foot swings from x = 0 back to -0.2 m (1.9 s to 2.6 s) when the body is pushed at 2.25 s. Two things made
G1 fall here where its LIPM robot walks on (docs/humanoid_body.md, "Session 12"):

- along x (against the walk), the stepping QP ran only at the footstep's lock, 0.1 s before touchdown: the fixed
  plan of the MPC's reference kept its margin while the body's ankle held its ZMP at the toe. A handover (the
  stance cannot hold the measured DCM error) now runs the stepping QP in that tick
  (:meth:`~lipm_mpc_ros.stepping_mpc.SteppingMpc.request_step`);
- the catch step, turned round at speed, landed with its IK target still raised by its swing offset: the landed
  sole bore nothing for 60 ms of its double support while the DCM ran off sideways. G1's preset releases a landed
  foot's swing offset in height within 0.1 s (``swing_release_height``, not ``swing_release``'s 0.2 s).
"""
from __future__ import annotations

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("mink")

import lipm_mpc_ros.stepping_mpc as stepping_mpc  # noqa: E402
from lipm_mpc_ros.body.preset import PLANS_DIR, load_preset  # noqa: E402
from lipm_mpc_ros.body.stabilizer import StabilizerSettings, stabilizer_settings  # noqa: E402
from lipm_mpc_ros.body.walk import walk_body  # noqa: E402
from lipm_mpc_ros.footsteps import load_plan  # noqa: E402
from lipm_mpc_ros.simulation import Push  # noqa: E402

T_PUSH = 2.25  # mid single support of footstep 3 (the left foot, from x = 0 to -0.2 m)


@pytest.fixture(scope="module")
def g1():
    return load_preset("g1")


def walked(preset, vx: float, vy: float, **stabilizer):
    plan = load_plan(PLANS_DIR / "g1" / "backward.yaml")
    settings = preset.controller_settings(values={"solver_time_budget": 10.0, "step_adjustment": True})
    return walk_body(plan, preset, settings, stabilizer_settings({**preset.stabilizer, **stabilizer}),
                     pushes=[Push(T_PUSH, vx, vy)])


def walks_on(result) -> bool:
    return result.completed and result.max_landing_error < 0.02


def test_a_push_against_the_walk_moves_the_catch_step_when_the_stance_cannot_hold_it(g1, monkeypatch):
    """0.45 m/s along +x: the handover runs the stepping QP from 2.30 s on and the body walks on, every footstep
    within 2 cm; without the request the footstep moves only at its lock, +0.1 m while the sole is 5 mm above the
    floor, and the body falls (or lands beyond 2 cm)."""
    requested = walked(g1, 0.45, 0.0)
    assert walks_on(requested)
    assert requested.adapted_plan.steps[3].position[0] > -0.15  # the catch step moved forward
    monkeypatch.setattr(stepping_mpc.SteppingMpc, "request_step", lambda self: None)
    assert not walks_on(walked(g1, 0.45, 0.0))


def test_a_landed_catch_step_bears_its_load(g1):
    """0.28 m/s towards the swing foot: with the preset's ``swing_release_height`` the body walks on; with the
    default (swing_release's 0.2 s) the landed sole is held above the floor by its swing offset and the body falls."""
    assert 0.0 < g1.stabilizer["swing_release_height"] < StabilizerSettings().swing_release
    assert walks_on(walked(g1, 0.0, 0.28))
    assert not walks_on(walked(g1, 0.0, 0.28, swing_release_height=0.0))
