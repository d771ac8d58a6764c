"""The offline simulator ``simulate`` (lipm_mpc_ros.cli.simulate), its parameter file and its plot.

Runs the CLI in-process through ``main([...])`` (output captured with capsys)
and, to check the real entry point, as ``python -m lipm_mpc_ros.cli.simulate``.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from lipm_mpc_ros.cli.simulate import main
from lipm_mpc_ros.footsteps import Footstep, FootstepPlan, load_plan, plan_to_dict
from lipm_mpc_ros.settings import ControllerSettings, describe, load_settings
from lipm_mpc_ros.simulation import TRAJECTORY_HEADER
from lipm_mpc_ros.timeline import FootGeometry

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
PLANS = CONFIG / "plans"
STRAIGHT = str(PLANS / "straight.yaml")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DT = ControllerSettings().control_period

JSON_FIELDS = {
    "completed": bool,
    "fell": bool,
    "max_zmp_violation_m": float,
    "qp_ticks_over_budget": int,
    "margin_relieved_ticks": int,
    "final_com_error_m": float,
    "fallbacks": int,
    "ticks": int,
    "method": str,
}

VALID_STEPS = [
    "  - {foot: right, x: 0.0, y: -0.1, yaw: 0.0, t: 0.0}",
    "  - {foot: left,  x: 0.0, y: 0.1, yaw: 0.0, t: 1.0}",
    "  - {foot: right, x: 0.2, y: -0.1, yaw: 0.0, t: 1.8}",
    "  - {foot: left,  x: 0.2, y: 0.1, yaw: 0.0, t: 2.6}",
]


def run(capsys, *args: str) -> tuple[int, str, str]:
    """``main(args)`` in-process: exit status, stdout, stderr."""
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def run_json(capsys, *args: str) -> dict:
    status, out, err = run(capsys, *args, "--json")
    assert status == 0, err
    return json.loads(out)  # the whole stdout is one JSON object


#: The JSON summaries of the walks that several tests read (arguments naming no output file), by arguments.
_WALKS: dict[tuple[str, ...], dict] = {}


def walk_json(capsys, *args: str) -> dict:
    """:func:`run_json` of a walk that writes no file, run once per module (a copy of its summary)."""
    key = tuple(str(a) for a in args)
    if key not in _WALKS:
        _WALKS[key] = run_json(capsys, *args)
    return copy.deepcopy(_WALKS[key])


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array(rows[1:], dtype=float)


def assert_one_line_error(status: int, out: str, err: str, *names: str) -> None:
    assert status == 2
    assert out == ""
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("simulate: error: "), err
    for name in names:
        assert name in lines[0], f"{name!r} not named in {lines[0]!r}"


# ------------------------------------------------------------- parameter file
def test_parameter_file_lists_every_setting_at_its_default():
    path = CONFIG / "lipm_mpc.yaml"
    assert load_settings(path, "lipm_mpc") == ControllerSettings()
    assert load_settings(str(path)) == ControllerSettings()
    values = yaml.safe_load(path.read_text())["/**/lipm_mpc"]["ros__parameters"]
    names = [f.name for f in describe()]
    assert set(values) == set(names) | {"world_frame", "left_foot_id", "right_foot_id", "max_open_loop",
                                        "max_prediction_error", "max_tick_gap", "release_after",
                                        "realtime_priority"}
    assert values["world_frame"] == "odom"
    assert values["left_foot_id"] == "left" and values["right_foot_id"] == "right"
    for f in describe():
        # Exactly the default's type: ROS types a parameter from the YAML (0.0 vs 0).
        assert type(values[f.name]) is type(f.default), f.name
        assert values[f.name] == f.default, f.name
    text = path.read_text()
    for f in describe():  # one comment line per parameter, right above it
        lines = text.splitlines()
        index = next(i for i, line in enumerate(lines) if line.strip().startswith(f"{f.name}:"))
        assert lines[index - 1].strip().startswith("#"), f.name


# ------------------------------------------------------------ complete walks
@pytest.mark.parametrize("plan", ["straight", "turning", "lateral", "walk_and_stop"])
def test_shipped_plans_complete_with_the_default_method(capsys, plan):
    data = walk_json(capsys, "--plan", PLANS / f"{plan}.yaml")
    assert data["method"] == "proxqp"
    assert data["completed"] is True, data
    assert data["max_zmp_violation_m"] <= 0.001, data
    steps = load_plan(PLANS / f"{plan}.yaml").steps
    assert data["ticks"] == math.floor((steps[-1].t + 3.0 - steps[0].t) / DT + 1e-9) + 1


@pytest.mark.parametrize("method", ["riccati", "preview"])
def test_other_methods_run_and_report(capsys, method):
    data = run_json(capsys, "--plan", STRAIGHT, "--method", method, "--duration", "3")
    assert data["method"] == method
    assert data["ticks"] == 301
    assert data["fallbacks"] == 0
    assert data["max_zmp_violation_m"] >= 0.0


def test_true_com_height_differs_and_the_walk_still_completes(capsys):
    data = run_json(capsys, "--plan", PLANS / "walk_and_stop.yaml", "--com-height-true", "0.88")
    assert data["com_height_true_m"] == 0.88
    assert data["completed"] is True, data


def test_human_summary(capsys):
    status, out, err = run(capsys, "--plan", STRAIGHT, "--duration", "1")
    assert status == 0 and err == ""
    assert "completed: NO" in out  # 1 s is not enough to walk the plan
    assert "max ZMP violation" in out and "solve time" in out and "fallbacks" in out


# --------------------------------------------------------------- outputs
def test_json_has_every_field_with_its_type(capsys):
    data = run_json(capsys, "--plan", STRAIGHT, "--duration", "2")
    for name, kind in JSON_FIELDS.items():
        assert type(data[name]) is kind, (name, data[name])
    assert set(data["solve_time_us"]) >= {"median", "p99", "max"}
    for name in ("median", "p99", "max"):
        assert isinstance(data["solve_time_us"][name], float) and data["solve_time_us"][name] > 0.0
    times = data["solve_time_us"]
    assert times["median"] <= times["p99"] <= times["max"]
    assert data["completed"] is False  # stopped mid-walk
    assert data["ticks"] == 201
    assert data["fallbacks"] >= 0 and data["max_zmp_violation_m"] >= 0.0


@pytest.mark.parametrize("duration", ["2.5", "1.234"])
def test_trajectory_csv_has_one_row_per_tick(capsys, tmp_path, duration):
    out = tmp_path / "walk.csv"
    data = run_json(capsys, "--plan", STRAIGHT, "--duration", duration, "--trajectory", out)
    header, rows = read_csv(out)
    assert ",".join(header) == TRAJECTORY_HEADER == ("t,com_x,com_y,com_vx,com_vy,zmp_x,zmp_y,jerk_x,jerk_y,"
                                                     "com_ax,com_ay,left_x,left_y,left_z,left_yaw,"
                                                     "right_x,right_y,right_z,right_yaw")
    assert len(rows) == math.floor(float(duration) / DT + 1e-9) + 1 == data["ticks"]
    steps = np.diff(rows[:, 0])
    assert np.all(steps > 0.0)
    np.testing.assert_allclose(steps, DT, atol=1e-9)
    assert rows[0, 0] == 0.0
    np.testing.assert_allclose(rows[0, 1:3], [0.0, 0.0], atol=1e-12)  # CoM above the initial stance centre
    np.testing.assert_allclose(rows[0, 3:5], [0.0, 0.0], atol=1e-12)  # at rest
    assert np.all(np.isfinite(rows))


def test_plot_writes_a_png(capsys, tmp_path):
    out = tmp_path / "walk.png"
    status, stdout, err = run(capsys, "--plan", PLANS / "turning.yaml", "--duration", "3", "--plot", out)
    assert status == 0, err
    assert f"wrote {out}" in stdout
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > 10_000


def test_plot_walk_with_the_shared_signature(tmp_path):
    """plot_walk(path, plan, geometry, time, com, zmp, title="") as the ROS demo calls it."""
    from lipm_mpc_ros.plotting import plot_walk

    plan = load_plan(PLANS / "walk_and_stop.yaml")
    time = np.linspace(0.0, 8.0, 81)
    com = np.column_stack([0.1 * time, 0.05 * np.sin(3.0 * time)])
    out = tmp_path / "demo.png"
    plot_walk(out, plan, FootGeometry(), time, com, com + 0.01)
    plot_walk(tmp_path / "titled.png", plan, FootGeometry(0.22, 0.12, 0.1), time, com, com, title="demo",
              zmp_reference=com)
    for path in (out, tmp_path / "titled.png"):
        data = path.read_bytes()
        assert data[:8] == PNG_SIGNATURE and len(data) > 10_000


def test_push_changes_the_trajectory(capsys, tmp_path):
    plain, pushed = tmp_path / "plain.csv", tmp_path / "pushed.csv"
    run_json(capsys, "--plan", STRAIGHT, "--duration", "2", "--trajectory", plain)
    data = run_json(capsys, "--plan", STRAIGHT, "--duration", "2", "--trajectory", pushed,
                    "--push", "1.0:0.05:-0.02")
    assert data["pushes"] == [{"t": 1.0, "vx": 0.05, "vy": -0.02}]
    _, a = read_csv(plain)
    _, b = read_csv(pushed)
    k = int(round(1.0 / DT))  # the tick at which the push is applied
    np.testing.assert_allclose(b[:k], a[:k], atol=1e-9)
    # The velocity jumps by the push at its tick, then the controller reacts.
    np.testing.assert_allclose((b[k, 3:5] - b[k - 1, 3:5]) - (a[k, 3:5] - a[k - 1, 3:5]), [0.05, -0.02], atol=1e-3)
    assert np.abs(b[k + 1:, 1:3] - a[k + 1:, 1:3]).max() > 0.001  # CoM moved by millimetres (the MPC corrects within the step)


# ------------------------------------------------------------- error paths
def write_plan(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "plan.yaml"
    path.write_text(text)
    return path


def steps_with(index: int, replacement: str) -> str:
    steps = list(VALID_STEPS)
    steps[index] = replacement
    return "steps:\n" + "\n".join(steps) + "\n"


BAD_PLANS = {
    "bad_yaml": ("steps: [ {foot: left, x: 0\n  - ]\n", ["plan", "YAML"]),
    "missing_steps": ("footsteps: []\n", ["steps", "missing"]),
    "missing_x": (steps_with(1, "  - {foot: left, y: 0.1, yaw: 0.0, t: 1.0}"), ["steps[1].x", "missing"]),
    "wrong_type": (steps_with(2, '  - {foot: right, x: "a", y: -0.1, yaw: 0.0, t: 1.8}'), ["steps[2].x", "number"]),
    "non_increasing_t": (steps_with(3, "  - {foot: left, x: 0.2, y: 0.1, yaw: 0.0, t: 1.8}"), ["steps[3].t"]),
    "unknown_foot": (steps_with(2, "  - {foot: middle, x: 0.2, y: -0.1, yaw: 0.0, t: 1.8}"), ["steps[2].foot"]),
    "not_a_mapping": ("- 1\n- 2\n", ["plan"]),
    "empty": ("", ["plan"]),
}


@pytest.mark.parametrize("case", sorted(BAD_PLANS))
def test_malformed_plan_is_one_line_error(capsys, tmp_path, case):
    text, names = BAD_PLANS[case]
    status, out, err = run(capsys, "--plan", write_plan(tmp_path, text))
    assert_one_line_error(status, out, err, *names)


def test_valid_plan_of_the_error_tests_runs(capsys, tmp_path):
    """The error cases above differ from this plan by the one field they name."""
    data = run_json(capsys, "--plan", write_plan(tmp_path, "steps:\n" + "\n".join(VALID_STEPS) + "\n"),
                    "--duration", "0.5")
    assert data["ticks"] == 51


def test_unreadable_plan_is_one_line_error(capsys, tmp_path):
    status, out, err = run(capsys, "--plan", tmp_path / "missing.yaml")
    assert_one_line_error(status, out, err, "plan", "cannot read")


def test_plan_rejected_by_the_limits_is_one_line_error(capsys, tmp_path):
    text = steps_with(2, "  - {foot: right, x: 2.0, y: -0.1, yaw: 0.0, t: 1.8}")
    status, out, err = run(capsys, "--plan", write_plan(tmp_path, text))
    assert_one_line_error(status, out, err, "steps[2]", "max_step_length")


BAD_PARAMS = {
    "unknown_method": ("method: magic", ["method", "magic"]),
    "negative_weight": ("weight_zmp: -1.0", ["weight_zmp"]),
    "zero_horizon": ("horizon_steps: 0", ["horizon_steps"]),
    "wrong_type": ("com_height: tall", ["com_height"]),
    "margin_too_wide": ("zmp_margin: 0.06", ["zmp_margin"]),
}


@pytest.mark.parametrize("case", sorted(BAD_PARAMS))
def test_invalid_parameter_file_is_one_line_error(capsys, tmp_path, case):
    line, names = BAD_PARAMS[case]
    params = tmp_path / "params.yaml"
    params.write_text(f"lipm_mpc:\n  ros__parameters:\n    {line}\n")
    status, out, err = run(capsys, "--plan", STRAIGHT, "--params", params)
    assert_one_line_error(status, out, err, str(params), *names)


def test_parameter_file_with_bad_yaml_or_missing_is_one_line_error(capsys, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("lipm_mpc:\n  ros__parameters: [\n")
    assert_one_line_error(*run(capsys, "--plan", STRAIGHT, "--params", params), "params", "YAML")
    assert_one_line_error(*run(capsys, "--plan", STRAIGHT, "--params", tmp_path / "none.yaml"), "params")


def test_parameter_file_values_are_used(capsys, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("lipm_mpc:\n  ros__parameters:\n    control_period: 0.02\n    method: riccati\n"
                      "    world_frame: map\n")
    data = run_json(capsys, "--plan", STRAIGHT, "--params", params, "--duration", "1")
    assert data["method"] == "riccati" and data["control_period_s"] == 0.02 and data["ticks"] == 51
    data = run_json(capsys, "--plan", STRAIGHT, "--params", params, "--method", "preview", "--duration", "1")
    assert data["method"] == "preview"  # --method overrides the file


def test_unknown_parameter_name_is_warned_about(capsys, tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text("lipm_mpc:\n  ros__parameters:\n    horizon_step: 8\n")
    status, out, err = run(capsys, "--plan", STRAIGHT, "--params", params, "--duration", "0.2", "--json")
    assert status == 0
    json.loads(out)
    assert "warning" in err and "horizon_step" in err


@pytest.mark.parametrize("push", ["1:2", "1:a:0", "1:2:3:4", "nan:0:0", ""])
def test_bad_push_is_one_line_error(capsys, push):
    status, out, err = run(capsys, "--plan", STRAIGHT, "--push", push)
    assert_one_line_error(status, out, err, "--push")


@pytest.mark.parametrize("args", [["--method", "magic"], ["--duration", "-1"], ["--com-height-true", "0"],
                                  ["--duration", "nan"], ["--seed", "x"], []])
def test_bad_options_exit_2(capsys, args):
    with pytest.raises(SystemExit) as exit_info:
        main((["--plan", STRAIGHT] if args else []) + args)
    assert exit_info.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err and "simulate: error:" in err


def test_missing_output_directory_is_one_line_error(capsys, tmp_path):
    status, out, err = run(capsys, "--plan", STRAIGHT, "--plot", tmp_path / "nowhere" / "walk.png")
    assert_one_line_error(status, out, err, "--plot")


# --------------------------------------------------------------- subprocess
def run_module(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lipm_mpc_ros.cli.simulate", *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_module_entry_point(tmp_path):
    out = tmp_path / "walk.csv"
    process = run_module("--plan", STRAIGHT, "--duration", "1.5", "--json", "--trajectory", out,
                         "--push", "0.5:0.02:0")
    assert process.returncode == 0, process.stderr
    assert process.stderr == ""
    data = json.loads(process.stdout)
    assert data["ticks"] == 151 and data["method"] == "proxqp"
    _, rows = read_csv(out)
    assert len(rows) == 151


def test_module_entry_point_error(tmp_path):
    plan = write_plan(tmp_path, BAD_PLANS["missing_x"][0])
    process = run_module("--plan", plan)
    assert_one_line_error(process.returncode, process.stdout, process.stderr, "steps[1].x")
    process = run_module("--plan", STRAIGHT, "--push", "1:2")
    assert_one_line_error(process.returncode, process.stdout, process.stderr, "--push")


def test_defaults_equal_the_parameter_file(capsys):
    """The CLI's defaults (config/lipm_mpc.yaml) are ControllerSettings()."""
    data = run_json(capsys, "--plan", STRAIGHT, "--duration", "0.1")
    assert data["params_files"] == [str(CONFIG / "lipm_mpc.yaml")]
    assert data["control_period_s"] == ControllerSettings().control_period
    assert data["method"] == ControllerSettings().method


# ----------------------------------------------------------------- operations during the walk (issue 19)
def write_steps(tmp_path, name: str, steps) -> str:
    """A plan file of ``steps`` (Footsteps), touchdown times as given (the clock of --plan's)."""
    path = tmp_path / name
    path.write_text(yaml.safe_dump(plan_to_dict(FootstepPlan(tuple(steps))), sort_keys=False))
    return str(path)


def test_replan_mid_swing_offline(capsys, tmp_path):
    """Issue 19 case 1 through simulate: at plan time 2.2 (the left foot in the air, landing at 2.6 s) the rest
    of the walk from [stance, landing], once as it was, once turning; the physical feet never jump and the
    walks complete."""
    straight = load_plan(STRAIGHT)
    rest = write_steps(tmp_path, "rest.yaml", straight.steps[2:])
    data = run_json(capsys, "--plan", STRAIGHT, "--replan", f"2.2:{rest}")
    assert data["completed"] and not data["fell"] and data["foot_jumps"] == 0
    assert data["replans"] == [{"t": 2.2, "plan": rest, "accepted": True, "admission": "continued", "shift_s": 0.0}]
    assert data["rejections"] == 0 and data["parameter_changes"] == []
    plain = walk_json(capsys, "--plan", STRAIGHT)  # the walk of test_shipped_plans_complete_with_the_default_method
    assert data["final_com_error_m"] < 0.02 and data["ticks"] == plain["ticks"]
    turning = write_steps(tmp_path, "turn.yaml", turned(straight.steps[2:], 1, 0.25))
    data = run_json(capsys, "--plan", STRAIGHT, "--replan", f"2.2:{turning}", "--steps-taken", tmp_path / "taken.yaml")
    assert data["completed"] and not data["fell"] and data["foot_jumps"] == 0 and data["replans"][0]["accepted"]
    taken = load_plan(tmp_path / "taken.yaml")
    assert taken.steps[2].yaw == pytest.approx(0.25)  # the left foot landed turned, at 2.6 s
    assert taken.steps[2].t == pytest.approx(2.6)


def turned(steps, first: int, yaw: float):
    """``steps`` with those from ``first`` on turned by ``yaw`` about the footstep before them."""
    pivot = steps[first - 1]
    c, s = math.cos(yaw), math.sin(yaw)
    out = list(steps[:first])
    for step in steps[first:]:
        dx, dy = step.x - pivot.x, step.y - pivot.y
        out.append(Footstep(step.foot, pivot.x + c * dx - s * dy, pivot.y + s * dx + c * dy, step.yaw + yaw, step.t))
    return out


@pytest.mark.parametrize("change", ["zmp_margin=0.011", "step_adjustment=false"])
def test_parameter_change_after_a_push_offline(capsys, change):
    """Issue 19 case 2 through simulate: stepping catches the push (a footstep moved ~0.23 m), then a parameter
    changes at 6.1 s: the moved footstep stays, nothing jumps, the walk completes."""
    args = ("--plan", STRAIGHT, "--set", "step_adjustment=true", "--push", "5.45:0:0.35",
            "--set", "solver_time_budget=1.0")  # no load can reach it: the verdict does not depend on the machine
    plain = walk_json(capsys, *args)  # the same for both changes
    assert plain["completed"] and plain["max_step_adjustment_m"] > 0.2
    data = run_json(capsys, *args, "--set-at", f"6.1:{change}")
    assert data["completed"] and not data["fell"] and data["foot_jumps"] == 0
    name, value = change.split("=")
    assert data["parameter_changes"] == [{"t": 6.1, "name": name, "value": yaml.safe_load(value), "accepted": True}]
    assert data["max_step_adjustment_m"] == pytest.approx(plain["max_step_adjustment_m"], abs=1e-3)


def test_rejected_operations_are_counted_with_their_reason(capsys, tmp_path):
    straight = load_plan(STRAIGHT)
    landing = straight.steps[3]
    late = write_steps(tmp_path, "late.yaml", [straight.steps[2], Footstep("left", landing.x + 0.05, landing.y,
                                                                          landing.yaw, landing.t)]
                       + list(straight.steps[4:]))
    data = run_json(capsys, "--plan", STRAIGHT, "--replan", f"2.599:{late}",
                    "--set-at", "3.0:double_support_duration=0.2", "--set-at", "3.0:zmp_margin=0.012")
    assert data["completed"] and not data["fell"] and data["rejections"] == 2
    (replan,) = data["replans"]
    assert not replan["accepted"] and "the left foot would jump" in replan["reason"]
    ds, margin = data["parameter_changes"]
    assert not ds["accepted"] and "cannot change while a plan is walked" in ds["reason"]
    assert margin["accepted"]
    status, out, _ = run(capsys, "--plan", STRAIGHT, "--replan", f"2.599:{late}")
    assert status == 0 and "at 2.599 s: replan" in out and "REJECTED" in out


def test_replans_apply_in_time_order_and_after_the_walk(capsys, tmp_path):
    """Two replans given out of order (the later first); a plan after the walk ended is a new start."""
    straight = load_plan(STRAIGHT)
    first = write_steps(tmp_path, "a.yaml", straight.steps[2:])
    final = straight.steps[-2:]
    again = write_steps(tmp_path, "b.yaml", list(final) + [Footstep("right", 2.0, -0.1, 0.0, 9.8),
                                                           Footstep("left", 2.0, 0.1, 0.0, 10.6)])
    data = run_json(capsys, "--plan", STRAIGHT, "--replan", f"10.0:{again}", "--replan", f"2.2:{first}",
                    "--duration", "14")
    assert [(r["t"], r["plan"], r["admission"]) for r in data["replans"]] == [(2.2, first, "continued"),
                                                                            (10.0, again, "restarted")]
    assert data["replans"][1]["shift_s"] > 0.0 and data["completed"] and data["foot_jumps"] == 0


@pytest.mark.parametrize("args, names", [
    (["--replan", "2.2"], ["--replan", "T:PLAN.yaml"]),
    (["--replan", "soon:plan.yaml"], ["--replan"]),
    (["--replan", "2.2:/nonexistent/plan.yaml"], ["--replan", "cannot read"]),
    (["--set-at", "2.0:zmp_margin"], ["--set-at", "NAME=VALUE"]),
    (["--set-at", "inf:zmp_margin=0.01"], ["--set-at"]),
    (["--set-at", "2.0:no_such=1"], ["no_such", "unknown parameter"]),
    (["--set-at", "2.0:zmp_margin=wide"], ["zmp_margin"]),
    (["--set-at", "2.0:zmp_margin=0.3"], ["zmp_margin"]),
    (["--set-at", "2.0:control_period=0.005"], ["control_period", "ticks are fixed"]),
])
def test_bad_operations_are_one_line_errors(capsys, args, names):
    assert_one_line_error(*run(capsys, "--plan", STRAIGHT, *args), *names)


def test_bad_replan_file_is_one_line_error(capsys, tmp_path):
    plan = write_plan(tmp_path, BAD_PLANS["missing_x"][0])
    assert_one_line_error(*run(capsys, "--plan", STRAIGHT, "--replan", f"2.0:{plan}"), "--replan", "steps[1].x")
