"""``simulate --robot g1|talos`` (lipm_mpc_ros.body.cli.run_body), called directly with the arguments simulate's
own parser reads (plus the ``--robot`` and ``--video`` options the lead adds to it): a G1 walk with a push, its
JSON (fell, steps walked, the CoP's margin, the feet's tilt), its trajectory and its steps taken; a replan spliced
mid-walk; a video; bad input (an unknown robot, a preset that does not match its model, an option a body has no
use for) is one line and exit 2. Deterministic: the controller's time budget is large."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("mujoco")
pytest.importorskip("mink")

from lipm_mpc_ros.body.cli import TRAJECTORY_HEADER, run_body  # noqa: E402
from lipm_mpc_ros.cli.simulate import build_parser  # noqa: E402
from lipm_mpc_ros.footsteps import load_plan, plan_to_dict, walking_plan  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BUDGET = "solver_time_budget=10.0"


def parse(argv):
    """simulate's command line (its --robot and --video lead to the body)."""
    return build_parser().parse_args(argv)


def write_plan(path: Path, plan) -> Path:
    path.write_text(yaml.safe_dump(plan_to_dict(plan), sort_keys=False))
    return path


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    return write_plan(tmp_path_factory.mktemp("plans") / "two.yaml",
                      walking_plan(steps=2, step_length=0.15, step_width=0.2))


def test_g1_walks_pushed_with_json_trajectory_and_steps_taken(plan_file, tmp_path, capsys):
    csv, taken = tmp_path / "walk.csv", tmp_path / "taken.yaml"
    status = run_body(parse(["--robot", "g1", "--plan", str(plan_file), "--set", BUDGET, "--push", "1.4:0.05:0.0",
                             "--json", "--trajectory", str(csv), "--steps-taken", str(taken)]))
    assert status == 0
    data = json.loads(capsys.readouterr().out)
    assert data["robot"] == "g1" and data["fell"] is False and data["completed"] is True
    assert data["steps_walked"] == data["steps_planned"] == 2
    assert 0.0 < data["cop_margin_min_m"] < 0.05 and 0.0 <= data["max_foot_tilt_deg"] < 2.0
    assert data["max_landing_error_m"] < 0.02 and data["pushes"] == [{"t": 1.4, "vx": 0.05, "vy": 0.0}]
    header = csv.read_text().splitlines()[0]
    assert header == TRAJECTORY_HEADER
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert rows.shape == (data["ticks"], len(header.split(",")))
    column = {name: rows[:, i] for i, name in enumerate(header.split(","))}
    assert np.allclose(column["com_z"], 0.66, atol=0.02)  # the body's CoM, at the preset's height
    weight = column["left_force"] + column["right_force"]
    assert np.median(weight) == pytest.approx(33.34 * 9.81, rel=0.05)  # the contact forces carry the body
    plan = load_plan(plan_file)
    steps = load_plan(taken).steps
    assert len(steps) == len(plan)
    for landing in data["landings"]:
        assert np.hypot(steps[landing["step"]].x - landing["landed"][0],
                        steps[landing["step"]].y - landing["landed"][1]) < 2e-6  # measured (plan files: 1 µm)
        assert np.hypot(steps[landing["step"]].x - plan.steps[landing["step"]].x,
                        steps[landing["step"]].y - plan.steps[landing["step"]].y) < 0.02


def test_a_replan_during_the_initial_stance_is_spliced_and_walked(plan_file, tmp_path, capsys):
    longer = walking_plan(steps=3, step_length=0.1, step_width=0.2)  # same stance, same times: continued
    replan = write_plan(tmp_path / "longer.yaml", longer)
    status = run_body(parse(["--robot", "g1", "--plan", str(plan_file), "--set", BUDGET,
                             "--replan", f"0.5:{replan}", "--json"]))
    assert status == 0
    data = json.loads(capsys.readouterr().out)
    assert data["replans"] == [{"t": 0.5, "plan": str(replan), "accepted": True, "admission": "continued",
                                "shift_s": 0.0}]
    assert data["rejections"] == 0 and data["fell"] is False
    assert data["steps_walked"] == data["steps_planned"] == 3  # the new plan's footsteps, landed
    assert data["landings"][0]["planned"] == pytest.approx([0.1, -0.1])


def test_the_video_option_writes_the_walks_video(plan_file, tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    video = tmp_path / "walk.mp4"
    status = run_body(parse(["--robot", "g1", "--plan", str(plan_file), "--set", BUDGET, "--duration", "0.3",
                             "--video", str(video)]))
    assert status == 0
    out = capsys.readouterr().out
    assert "video: 11 frames at 33.3 fps" in out and f"wrote {video}" in out
    assert video.stat().st_size > 1000


def mismatched_preset(tmp_path) -> Path:
    data = yaml.safe_load((REPO / "config" / "robots" / "g1.yaml").read_text())
    data["stance"]["com_height"] = 0.9  # the legs are 0.7 m long straight
    path = tmp_path / "tall_g1.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("extra, message", [
    (["--robot", "no_such_robot"], "--robot: unknown robot 'no_such_robot' (expected one of g1, talos"),
    (["--robot", "MISMATCHED"], "stance.com_height: the legs cannot put the CoM 0.9 m above the floor"),
    (["--robot", "g1", "--com-height-true", "0.7"], "--com-height-true with --robot g1: the body's CoM height"),
    (["--robot", "g1", "--set", "no_such_setting=1"], "--set no_such_setting=1"),
    (["--robot", "g1", "--video", "/no/such/dir/v.mp4"], "--video: directory '/no/such/dir' does not exist"),
])
def test_bad_input_is_one_line_and_exit_2(plan_file, tmp_path, capsys, extra, message):
    extra = [str(mismatched_preset(tmp_path)) if x == "MISMATCHED" else x for x in extra]
    assert run_body(parse(["--plan", str(plan_file), *extra])) == 2
    captured = capsys.readouterr()
    error = captured.err.strip()
    assert error.startswith("simulate: error: ") and "\n" not in error and captured.out == ""
    assert message in error, error


def test_simulate_dispatches_a_body_and_refuses_a_video_without_one(plan_file, tmp_path, capsys):
    """``simulate --robot`` leads to the body (an unknown robot: exit 2); ``--video`` without a body: exit 2."""
    from lipm_mpc_ros.cli.simulate import main as simulate

    assert simulate(["--plan", str(REPO / "config" / "plans" / "straight.yaml"), "--video", str(tmp_path / "v.mp4")]) == 2
    assert "--video needs --robot" in capsys.readouterr().err
    assert simulate(["--robot", "unknown_robot", "--plan", str(plan_file)]) == 2
