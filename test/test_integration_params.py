"""Parameters of the mpc node over the parameter services (what ``ros2 param`` uses).

Set during a walk (accepted → applied at the next tick; rejected → a reason,
the old value stays, the node keeps publishing), describe (description and
range from the settings metadata), and ``--params-file`` with ``-p`` overrides.
The walk runs in lockstep (simulated time owned by the fake robot): the
control loop's figures are counted in simulated time, whatever the load.
"""

from __future__ import annotations

import dataclasses
import time

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from ros_harness import (
    check_every_state_answered,
    ERROR,
    MPC_STATUS,
    REPO,
    check_jerks_finite,
    format_figures,
    publish_walk,
    start_walk_nodes,
    wait_plan_status,
    wait_until_ros_time,
    walk_figures,
)

from lipm_mpc_ros.footsteps import walking_plan
from lipm_mpc_ros.settings import ControllerSettings, describe, parameters_from_file

pytestmark = pytest.mark.ros

DEFAULTS = ControllerSettings()
NODE_ONLY = {"world_frame": "odom", "left_foot_id": "left", "right_foot_id": "right", "max_open_loop": 1.0,
             "max_prediction_error": 0.1, "max_tick_gap": 0.1, "release_after": 1.0, "realtime_priority": 50}

#: Values the node must refuse: (name, value, why).
INVALID = [
    ("horizon_steps", 0, "below the range"),
    ("sampling_period", -0.1, "negative"),
    ("sampling_period", 0.0, "zero"),
    ("com_height", 0.0, "zero"),
    ("weight_jerk", -1.0, "negative"),
    ("method", "foo", "not a choice"),
    ("sampling_period", 0.005, "below control_period (cross-field rule)"),
    ("horizon_steps", 300, "horizon of 30 s exceeds 20 s (cross-field rule)"),
    ("horizon_steps", 16.5, "wrong type"),
]


def test_set_parameters_during_walk(ros):
    predicted = ros.node.record_predicted_com()
    setup = start_walk_nodes(ros)
    client = ros.node.parameter_client()
    assert client.get(["horizon_steps"]) == {"horizon_steps": 16}
    ros.wait_for(lambda: predicted.last() is not None, 5.0, "predicted_com")
    assert predicted.last().n == 16

    plan = walking_plan(steps=6)
    absolute = publish_walk(ros, plan, delay=0.5, diagnostics=setup.diagnostics)
    t_start = time.monotonic()
    wait_plan_status(ros, setup.diagnostics, lambda s: s.value("plan_status") == "walking", t_start, timeout=30.0)
    wait_until_ros_time(ros, absolute.steps[1].t + 0.5)  # walking: first step in the air

    # A valid change through the service, applied from the next tick on.
    t_set = time.monotonic()
    print(f"set horizon_steps at {t_set - t_start:.2f} s")
    result = client.set("horizon_steps", 32)
    assert result.successful, result.reason
    assert client.get(["horizon_steps"]) == {"horizon_steps": 32}
    ros.wait_for(lambda: any(m.n == 32 for m in predicted.since(t_set)), 30.0, "predicted_com with 32 poses")
    t_applied = time.monotonic()
    ros.wait_for(lambda: len(predicted.since(t_applied + 0.3)) > 0, 30.0, "predicted_com after the change")
    later = predicted.since(t_applied + 0.05)
    assert later and all(m.n == 32 for m in later), sorted({m.n for m in later})
    status = wait_plan_status(ros, setup.diagnostics, lambda s: s.value("horizon_steps") == "32", t_set, timeout=30.0)
    assert status.value("plan_status") == "walking"

    # Invalid values: rejected with a reason, nothing changes, publishing goes on.
    reasons = {}
    print(f"invalid sets from {time.monotonic() - t_start:.2f} s")
    for name, value, why in INVALID:
        before = client.get([name])
        result = client.set(name, value)
        assert not result.successful, f"{name} = {value!r} ({why}) was accepted"
        assert result.reason.strip(), f"{name} = {value!r} rejected without a reason"
        reasons[f"{name}={value!r}"] = result.reason
        assert client.get([name]) == before
    print("rejection reasons:\n  " + "\n  ".join(f"{k}: {v}" for k, v in reasons.items()))
    count = len(setup.jerk)
    ros.wait_for(lambda: len(setup.jerk) > count + 20, 30.0, "jerk_command keeps coming")
    assert all(m.n == 32 for m in predicted.since(time.monotonic() - 0.2))

    wait_until_ros_time(ros, absolute.last_touchdown + 3.0)
    figures = walk_figures(setup, absolute, absolute.steps[0].t, absolute.last_touchdown + 3.0,
                           DEFAULTS.control_period)
    print(format_figures("walk with parameter changes", figures))
    check_jerks_finite(setup.jerk)
    assert setup.mpc.alive() and setup.robot.alive()
    assert figures["robot_errors"] == 0, figures["robot_error_messages"]
    assert figures["max_zmp_violation_m"] <= 0.001
    assert figures["foot_jumps"] == 0, figures  # no foot teleported (the robot's physical feet)
    assert figures["final_com_error_m"] < 0.02, figures["final_com"]
    # A parameter change never drops a tick: a command answering every state, one a control period of
    # simulated time (lockstep: what the machine's scheduler does cannot change it).
    check_every_state_answered(figures)
    assert not [s for s in setup.diagnostics.of(MPC_STATUS, t_start) if s.level == ERROR]


def test_describe_parameters(ros):
    jerk = ros.node.record_jerk()
    mpc = ros.start_mpc()
    ros.wait_for(lambda: len(jerk) > 0, 15.0, "first jerk_command")
    client = ros.node.parameter_client()
    names = client.list()
    fields = describe(ControllerSettings)
    missing = [f.name for f in fields if f.name not in names] + [n for n in NODE_ONLY if n not in names]
    assert not missing, f"parameters not declared: {missing}"

    # Defaults are the settings' defaults.
    values = client.get([f.name for f in fields] + list(NODE_ONLY))
    for f in fields:
        assert values[f.name] == getattr(DEFAULTS, f.name), f.name
        assert type(values[f.name]) is type(f.default), f"{f.name}: {type(values[f.name]).__name__}"
    for name, default in NODE_ONLY.items():
        assert values[name] == default

    descriptors = client.describe([f.name for f in fields])
    for f in fields:
        d = descriptors[f.name]
        assert d.description.strip(), f"{f.name} has no description"
        meta = f.metadata
        if meta.get("unit"):
            assert meta["unit"] in d.description, f"{f.name}: unit {meta['unit']} not in {d.description!r}"
        if meta.get("choices"):
            for choice in meta["choices"]:
                assert choice in d.description, f"{f.name}: choice {choice} not in {d.description!r}"
        if meta.get("low") is not None and meta.get("high") is not None:
            if isinstance(f.default, int):
                assert d.type == ParameterType.PARAMETER_INTEGER
                (r,) = d.integer_range
            else:
                assert d.type == ParameterType.PARAMETER_DOUBLE
                (r,) = d.floating_point_range
            assert (r.from_value, r.to_value) == (meta["low"], meta["high"]), f.name
    h, c = descriptors["horizon_steps"], descriptors["com_height"]
    print(f"horizon_steps: {h.description!r} {h.integer_range[0].from_value}..{h.integer_range[0].to_value}")
    print(f"com_height: {c.description!r} {c.floating_point_range[0].from_value}..{c.floating_point_range[0].to_value}")
    assert mpc.alive()


def test_params_file_and_overrides(ros, tmp_path):
    """The shipped file, a second file on top of it, then -p on top of both (command-line order)."""
    config = REPO / "config" / "lipm_mpc.yaml"
    shipped = parameters_from_file(config, "lipm_mpc")  # what applies to /lipm_mpc (the file is keyed /**/lipm_mpc)
    assert shipped, f"{config} sets no parameter of lipm_mpc"
    # The shipped file's values are taken as they are (it lists the defaults).
    unknown = sorted(set(shipped) - {f.name for f in dataclasses.fields(ControllerSettings)} - set(NODE_ONLY))
    assert not unknown, f"{config} sets parameters the node does not declare: {unknown}"
    extra = tmp_path / "extra.yaml"
    on_top = {"horizon_steps": 24, "com_height": 0.75, "weight_zmp": 2.0, "world_frame": "map"}
    extra.write_text(yaml.safe_dump({"/**": {"ros__parameters": on_top}}))
    overrides = {"horizon_steps": 20, "weight_zmp": 3.0, "zmp_margin": 0.02}
    expected = {f.name: getattr(DEFAULTS, f.name) for f in dataclasses.fields(ControllerSettings)}
    expected.update(NODE_ONLY)
    expected.update(shipped)
    expected.update(on_top)
    expected.update(overrides)
    jerk = ros.node.record_jerk()
    predicted = ros.node.record_predicted_com()
    ros.node.state_source(frame=expected["world_frame"])  # a state in another frame would be rejected
    mpc = ros.start_mpc(overrides, extra_args=["--params-file", str(config), "--params-file", str(extra)])
    ros.wait_for(lambda: len(jerk) > 0, 15.0, "first jerk_command")
    client = ros.node.parameter_client()
    values = client.get(list(expected))
    wrong = {k: (values[k], v) for k, v in expected.items() if values[k] != v}
    assert not wrong, f"(got, expected): {wrong}"
    # The controller runs with them: a 20-sample horizon, in the map frame.
    ros.wait_for(lambda: predicted.last() is not None, 5.0, "predicted_com")
    assert predicted.last().n == 20
    assert mpc.alive()


@pytest.mark.parametrize("module, name, params, words", [
    ("lipm_mpc_ros.ros.mpc_node", "lipm_mpc", {"horizon_steps": 0}, ("horizon_steps",)),
    ("lipm_mpc_ros.ros.mpc_node", "lipm_mpc", {"sampling_period": 0.005}, ("sampling_period", "control_period")),
    ("lipm_mpc_ros.ros.mpc_node", "lipm_mpc", {"method": "foo"}, ("method",)),
    ("lipm_mpc_ros.ros.fake_robot_node", "fake_robot", {"com_height": -1.0}, ("com_height",)),
    ("lipm_mpc_ros.ros.footstep_plan_publisher", "footstep_plan_publisher", {"plan_file": "/nonexistent/plan.yaml"},
     ("plan",)),
], ids=["mpc_range", "mpc_cross_field", "mpc_choice", "fake_robot_range", "publisher_bad_plan_file"])
def test_invalid_start_configuration_exits_2(ros, module, name, params, words):
    """A bad parameter at start: exit code 2 and one error line, no traceback (spec DEVIATIONS 8)."""
    proc = ros.start_node(module, name, params)
    proc.process.wait(timeout=15.0)
    output = proc.output()
    errors = [line for line in output.splitlines() if "ERROR" in line or "error" in line.lower()]
    print(f"{name} {params}: exit {proc.returncode}; {errors}")
    assert proc.returncode == 2, output
    assert "Traceback" not in output, output
    assert len(errors) == 1 and any(w in errors[0] for w in words), output
