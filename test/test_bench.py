"""The ``bench`` console script runs and prints its output contracts (issues 4 and 5). No timing assertions.

* ``bench --json --quick``: every field of issue 5's contract, numbers finite
  and positive, ``null`` only for a peer whose packages are not importable;
  the exact peers (daqp) agree with the MPC on the ticks they were timed on;
* ``bench --json push --quick`` and ``bench push --json --quick``: issue 4's
  push contract with issue 13's stepping fields (``limit_steps_mps``,
  ``proxqp_stepping``, ``stepping_ratios``) and issue 20's exact N-step limit
  (its bracket, the weighted-pair bound below it), both orders of the
  options, and the text table of the same result; ``stepping_directions``
  (the sweep over directions and plans) in-process with a fake bisection;
* ``bench realtime``: the block's contract through a fake
  :func:`lipm_mpc_ros.benchmarks.realtime.measure` (the real one runs the
  nodes for a minute per configuration: ``make bench``);
* the peers solve the MPC's own problem: on a tick where the constraints
  are active, every installed peer's plan matches the MPC's.
* ``bench --json trajectory`` (issue 14) on 40 ticks: the tick with and
  without a ``walking_trajectory`` subscriber (same process, other process),
  the ratios and the parts, every field finite (never the timings' values).
* ``bench --json --quick long_plan`` (issue 19) with a 300-pose plan: both
  walks' ``jerk_command`` gaps, the plan's fate, the markers, the ratios.

The two command-line runs (``--json --quick`` and ``push --json --quick``) are started together (they take
30-60 s each); the other order of the push options, ``--json push --quick``, runs in-process on the push
measurement of that run: the same call (the same options reach :func:`~lipm_mpc_ros.benchmarks.push.measure`),
the same JSON printed, without measuring the same pushes twice.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from lipm_mpc_ros.benchmarks import peers, push, walks
from lipm_mpc_ros.capturability import EXACT_GAP
from lipm_mpc_ros.cli import bench

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("S1", "S2", "S3")
PEERS = ("qpmpc_proxqp", "qpmpc_daqp", "daqp_model", "cvxpy")
TIMED = ("ours", "closed_form", "preview") + PEERS
TIME_KEYS = ("median_us", "p99_us", "max_us")
REALTIME_KEYS = ("rate_hz", "miss_pct", "latency_median_us", "latency_p99_us")
#: The command lines run as processes; and those run in-process on the measurement of another (same mode).
COMMANDS = {
    "quick": ["--json", "--quick"],
    "push_json": ["push", "--json", "--quick"],
}
SAME_MEASUREMENT = {"json_push": (["--json", "push", "--quick"], "push_json")}


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(scope="module")
def outputs() -> dict[str, dict]:
    """The JSON object of each command of :data:`COMMANDS`, run concurrently, and of :data:`SAME_MEASUREMENT`."""
    running = {
        key: subprocess.Popen([sys.executable, "-m", "lipm_mpc_ros.cli.bench", *args], cwd=REPO, env=_env(),
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for key, args in COMMANDS.items()
    }
    results = {}
    for key, process in running.items():
        try:
            out, err = process.communicate(timeout=600)
        except subprocess.TimeoutExpired:
            for other in running.values():
                other.kill()
            pytest.fail(f"bench {' '.join(COMMANDS[key])} did not finish in 600 s")
        assert process.returncode == 0, f"bench {' '.join(COMMANDS[key])} exited {process.returncode}\n{err[-3000:]}"
        lines = [line for line in out.splitlines() if line.strip()]
        assert len(lines) == 1, f"expected one JSON line on stdout, got {len(lines)}:\n{out[-2000:]}"
        results[key] = json.loads(lines[0])
    for key, (args, measured) in SAME_MEASUREMENT.items():
        status, options, printed = _in_process(args, results[measured])
        _, reference, _ = _in_process(COMMANDS[measured], results[measured])
        assert status == 0, f"bench {' '.join(args)} exited {status}"
        # The same options reach the measurement (``progress`` is a new closure per run: the same function).
        assert set(options) == set(reference) and options.get("quick") is True, (options, reference)
        assert {k: v for k, v in options.items() if k != "progress"} == {
            k: v for k, v in reference.items() if k != "progress"}, (options, reference)
        lines = [line for line in printed.splitlines() if line.strip()]
        assert len(lines) == 1, f"expected one JSON line on stdout, got {len(lines)}:\n{printed[-2000:]}"
        results[key] = json.loads(lines[0])
        assert results[key] == results[measured]
    return results


def _in_process(command: list[str], result: dict) -> tuple[int, dict, str]:
    """``bench command`` in-process with :func:`push.measure` replaced by one returning ``result``: the exit
    status, the options the measurement was called with, stdout."""
    calls = []

    def measure(**options):
        calls.append(options)
        return json.loads(json.dumps(result))

    out = io.StringIO()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(push, "measure", measure)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            status = bench.main(command)
    (options,) = calls
    return status, options, out.getvalue()


def _positive(value, where: str) -> None:
    assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{where}: {value!r} is not a number"
    assert math.isfinite(value) and value > 0, f"{where}: {value!r} is not finite and positive"


def _timed_entry(entry, where: str) -> None:
    assert isinstance(entry, dict), f"{where}: {entry!r}"
    for key in TIME_KEYS:
        _positive(entry[key], f"{where}.{key}")
    assert entry["median_us"] <= entry["p99_us"] <= entry["max_us"], where
    assert isinstance(entry["ticks"], int) and entry["ticks"] >= 1, where


def test_quick_bench_has_every_field(outputs):
    result = outputs["quick"]
    assert result["quick"] is True
    assert set(SCENARIOS) <= set(result["scenarios"])
    for name in SCENARIOS:
        block = result["scenarios"][name]
        for key in TIMED:
            assert key in block, f"{name}.{key} missing (a peer that is not installed must be null)"
            if key in PEERS and not peers.available(key):
                assert block[key] is None, f"{name}.{key}: not importable here, must be null"
                continue
            _timed_entry(block[key], f"{name}.{key}")
        assert isinstance(block["ours"]["qp_ticks"], int) and block["ours"]["qp_ticks"] >= 0
        # (A quick walk stops after 5 s, before the plan ends: balance, not completion.)
        assert block["walk"]["max_zmp_violation_m"] <= 1e-3, f"{name}: the benchmark walk fell"
        # The closed form is the MPC's unconstrained optimum: equal where the MPC took it.
        assert block["closed_form"]["max_jerk_mismatch_vs_ours"] < 1e-6
        ratios = block["ratios"]
        _positive(ratios["ours_over_closed_form"], f"{name}.ratios.ours_over_closed_form")
        for key in PEERS:
            ratio = ratios[f"{key}_over_ours"]
            if block[key] is None:
                assert ratio is None
            else:
                _positive(ratio, f"{name}.ratios.{key}_over_ours")
                assert ratio == pytest.approx(block[key]["median_us"] / block["ours"]["median_us"], rel=1e-2)
        for key in ("daqp_model", "qpmpc_daqp"):  # exact solvers: the same optimum as the MPC's
            if block[key] is not None:
                assert block[key]["agrees"] is True, (name, key, block[key])
                assert block[key]["ticks_compared"] >= 1
        if block["cvxpy"] is not None:
            assert block["cvxpy"]["max_cost_excess_rel"] < 1e-6, block["cvxpy"]
        pushed = block["pushed"]
        assert pushed["ours"]["qp_ticks"] > 0, f"{name}: the pushed walk never needed the QP"
        _timed_entry(pushed["ours"]["qp_ticks_only"], f"{name}.pushed.ours.qp_ticks_only")
        if peers.available("daqp_model"):
            _timed_entry(pushed["daqp_model"]["qp_ticks_only"], f"{name}.pushed.daqp_model.qp_ticks_only")
            assert pushed["daqp_model"]["agrees"] is True, pushed["daqp_model"]
    scaling = result["scaling"]
    assert scaling["N"] == [16, 32, 64, 128, 256]
    assert len(scaling["median_us"]) == len(scaling["N"])
    for value in scaling["median_us"]:
        _positive(value, "scaling.median_us")
    assert isinstance(scaling["exponent"], float) and math.isfinite(scaling["exponent"])
    assert "realtime" in result and result["realtime"] is None  # --quick: no realtime run
    for key, target in result["targets"].items():
        assert set(target) >= {"value", "target", "met"}, key


@pytest.mark.parametrize("key", ["json_push", "push_json"])
def test_push_contract_in_both_option_orders(outputs, key):
    result = outputs[key]
    for direction in ("lateral", "forward"):
        block = result["push"][direction]
        _positive(block["limit_mps"], f"push.{direction}.limit_mps")
        for method in ("proxqp", "riccati", "preview"):
            value = block[method]
            assert isinstance(value, float) and 0.0 <= value <= 1.25 * block["limit_mps"] + 1e-9, (direction, method)
            assert block["ratios"][method] == pytest.approx(value / block["limit_mps"], abs=2e-3)
        _positive(block["limit_with_margin_mps"], f"push.{direction}.limit_with_margin_mps")
        # Reactive stepping (issue 13): the limit of stepping and the MPC with step_adjustment on.
        limit_steps = block["limit_steps_mps"]
        _positive(limit_steps, f"push.{direction}.limit_steps_mps")
        assert limit_steps >= block["limit_mps"] - 1e-4, (direction, block)  # free footsteps catch at least as much
        # Issue 20: limit_steps_mps is the exact N-step limit, bracketed; the weighted-pair LPs are lower bounds.
        assert limit_steps <= block["limit_steps_upper_mps"] <= limit_steps + EXACT_GAP + 1e-4, (direction, block)
        assert 0.0 < block["limit_steps_pair_mps"] <= limit_steps + 1e-4, (direction, block)
        assert 0.0 < block["limit_steps_ramp_mps"] <= block["limit_steps_pair_mps"] + 1e-4, (direction, block)
        stepping = block["proxqp_stepping"]
        assert isinstance(stepping, float) and 0.0 < stepping <= 1.25 * limit_steps + 1e-9, (direction, block)
        ratios = block["stepping_ratios"]
        assert ratios["to_limit_steps"] == pytest.approx(stepping / limit_steps, abs=2e-3)
        assert ratios["to_limit_steps_pair"] == pytest.approx(stepping / block["limit_steps_pair_mps"], abs=2e-3)
        assert ratios["to_fixed_proxqp"] == pytest.approx(stepping / block["proxqp"], abs=2e-3)
        assert ratios["limit_steps_to_limit"] == pytest.approx(limit_steps / block["limit_mps"], abs=2e-3)
        failed = block["failed_mps"]["proxqp_stepping"]
        assert failed is None or stepping < failed <= 1.25 * limit_steps + 1e-9, (direction, block)
        assert 0.0 <= block["max_step_adjustment_m"] <= 0.3 * 2 ** 0.5 + 1e-6  # inside step_adjustment_range's box
    assert "lateral_inward" not in result["push"]  # --quick: one lateral sign unless --both-signs
    assert "stepping_directions" not in result  # --quick: no sweep unless --directions
    text = push.table(result)  # the text table renders the same result, stepping columns included
    assert "proxqp_stepping" in text and f"{result['push']['forward']['proxqp_stepping']:.3f}" in text
    for n in ("16", "32"):
        ratio = result["horizons"][n]["lateral_ratio"]
        assert isinstance(ratio, float) and 0.0 < ratio <= 1.25


def test_stepping_directions_contract(monkeypatch):
    """The sweep over directions (issue 20): per plan and direction the limits (fixed <= exact N-step, its
    bracket), the survived pushes with and without stepping and their ratios to their limits, the directions
    below the target; a fake bisection (with stepping it survives 0.95, then 0.85, of what it is given as the
    bracket's top, 1.25 × the limit; without, 0.92) keeps it in-process and quick; and its text table."""
    calls = []

    def fake_bisect(scenario, settings, direction, upper, tolerance):
        calls.append((settings.step_adjustment, settings.method, upper))
        stepping = [call for call in calls if call[0]]
        share = (0.95 if len(stepping) % 2 else 0.85) if settings.step_adjustment else 0.92
        return push.Bisection(share * upper / push.UPPER_FACTOR, upper, 3, 0.1)

    monkeypatch.setattr(push, "bisect", fake_bisect)
    result = push.sweep(push.default_scenario().settings, directions=2, tolerance=0.01)
    assert set(result["plans"]) == {"straight", "turning"} and result["target_ratio"] == 0.9
    assert all(call[1] == "proxqp" for call in calls) and [call[0] for call in calls] == [False, True] * 4
    for name, entry in result["plans"].items():
        assert entry["t_push_s"] == pytest.approx(5.45)
        assert list(entry["directions"]) == ["0", "180"]
        for angle, row in entry["directions"].items():
            _positive(row["limit_mps"], f"{name}.{angle}.limit_mps")
            assert row["limit_mps"] - 1e-4 <= row["limit_steps_mps"] <= row["limit_steps_upper_mps"], row
            assert row["limit_steps_upper_mps"] <= row["limit_steps_mps"] + EXACT_GAP + 1e-4, row
            assert row["ratio"] == pytest.approx(row["proxqp_stepping"] / row["limit_steps_mps"], abs=2e-3)
            assert np.linalg.norm(row["direction"]) == pytest.approx(1.0)
            assert row["proxqp_ratio"] == pytest.approx(0.92, abs=2e-3)
        assert entry["below_target"] == ["180"] and entry["min_ratio"] == pytest.approx(0.85, abs=2e-3)
        assert entry["proxqp_below_target"] == [] and entry["min_proxqp_ratio"] == pytest.approx(0.92, abs=2e-3)
    # 0 deg is forward along the stance foot's heading: the turning plan's stance foot (5.0 s) has yaw 0.75.
    assert result["plans"]["turning"]["directions"]["0"]["direction"] == pytest.approx([np.cos(0.75), np.sin(0.75)])
    text = push.table({"push": {}, "horizons": {}, "stepping_directions": result})
    assert "turning" in text and "(0.85)" in text and "(0.95)" in text and "[0.92]" in text


def test_options_before_or_after_the_mode():
    parser = bench.build_parser()
    for args in (["--json", "--quick", "push"], ["push", "--json", "--quick"], ["--json", "push", "--quick"]):
        options = parser.parse_args(args)
        assert (options.mode, options.json, options.quick) == ("push", True, True), args
    options = parser.parse_args(["push", "--directions", "8"])
    assert (options.mode, options.directions) == ("push", 8)
    assert parser.parse_args(["push", "--directions", "0"]).directions == 0
    with pytest.raises(SystemExit):
        parser.parse_args(["push", "--directions", "-1"])
    options = parser.parse_args(["scaling"])
    assert (options.mode, options.json, options.quick) == ("scaling", False, False)
    options = parser.parse_args([])
    assert options.mode is None and not options.json
    options = parser.parse_args(["soak"])
    assert options.duration is None  # soak's own default (600 s) applies
    with pytest.raises(SystemExit):
        parser.parse_args(["soak", "--duration", "-1"])


def _fake_realtime(monkeypatch, fail: str | None = None) -> list:
    calls = []

    def measure(rate_hz: float, scenario: str, duration_s: float, domain_id: int) -> dict:
        calls.append((rate_hz, scenario, duration_s, domain_id))
        if scenario == fail:
            raise RuntimeError("mpc_node exited with 1")
        return {"rate_hz": 0.99 * rate_hz, "miss_pct": 0.5, "latency_median_us": 300.0 + rate_hz,
                "latency_p99_us": 900.0, "scenario": scenario}

    module = types.ModuleType("lipm_mpc_ros.benchmarks.realtime")
    module.measure = measure
    monkeypatch.setitem(sys.modules, "lipm_mpc_ros.benchmarks.realtime", module)
    return calls


def test_realtime_block_through_a_fake_measure(monkeypatch, capsys):
    calls = _fake_realtime(monkeypatch)
    assert bench.main(["realtime", "--json", "--duration", "2.5", "--domain-id", "77"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert sorted(calls) == sorted([(100.0, "S1", 2.5, 77), (500.0, "S1", 2.5, 77), (100.0, "S3", 2.5, 77)])
    assert set(result["realtime"]) == {"100Hz_S1", "500Hz_S1", "100Hz_S3"}
    for key, entry in result["realtime"].items():
        for field in REALTIME_KEYS:
            _positive(entry[field], f"realtime.{key}.{field}")
    assert result["realtime"]["500Hz_S1"]["rate_hz"] == pytest.approx(495.0)
    assert "scenarios" not in result and "errors" not in result


def test_realtime_failure_is_reported_not_hidden(monkeypatch, capsys):
    _fake_realtime(monkeypatch, fail="S3")
    assert bench.main(["--json", "realtime", "--duration", "1", "--domain-id", "78"]) == 1
    result = json.loads(capsys.readouterr().out)
    assert result["realtime"]["100Hz_S3"] is None
    assert result["realtime"]["100Hz_S1"]["rate_hz"] == pytest.approx(99.0)
    assert any("100Hz_S3" in error and "exited" in error for error in result["errors"])


def test_peers_solve_the_mpcs_problem_on_an_active_tick():
    """A pushed state at mid single support: the constraints bind, every installed peer finds the MPC's plan."""
    from lipm_mpc_ros.controller import WalkingController
    from lipm_mpc_ros.mpc import WalkingMpc

    settings = walks.scenario_settings(0.1, 16)
    timeline = WalkingController(settings).check_plan(walks.benchmark_plan())
    t = walks.PUSH_TIME
    zmp, com, velocity = (timeline.zmp_reference(np.array([t])), *timeline.com_reference(np.array([t])))
    state = np.vstack([com, velocity + [0.0, -0.05], (settings.gravity / settings.com_height) * (com - zmp)])
    mpc = WalkingMpc(settings)
    ours = mpc.solve(t, state, timeline)
    assert ours.source != "unconstrained" and not ours.fallback, ours.message
    # The peers keep zmp_margin; the MPC gives it up only when it cannot be kept (larger pushes).
    assert getattr(ours, "margin", settings.zmp_margin) == settings.zmp_margin, ours.message
    data = peers.TickData(mpc, timeline).compute(t, state)
    evaluate = peers.CostEvaluator(mpc)
    best = evaluate(data, state, ours.jerks)
    unconstrained = -np.linalg.solve(mpc.cost.hessian, data.gradient)
    assert evaluate(data, state, unconstrained) > best * (1 + 1e-3)  # the constraints matter here
    checked = 0
    for name in peers.PEERS + peers.EXTRA_PEERS:
        if not peers.available(name):
            continue
        jerks = peers.make_peer(name, WalkingMpc(settings), timeline).solve(t, state)
        cost = evaluate(data, state, jerks)
        if name == "qpmpc_proxqp":  # qpsolvers' default accuracy: close, not exact (reported as such)
            assert cost <= best * (1 + 1e-3), name
            continue
        assert cost <= best * (1 + peers.COST_TOLERANCE), (name, cost, best)
        assert np.abs(jerks[0] - ours.jerk).max() <= peers.JERK_TOLERANCE, (name, jerks[0], ours.jerk)
        checked += 1
    assert checked >= 1 or not peers.available("daqp_model")


def test_tick_data_is_the_condensed_qp_of_the_mpc():
    """The peers' per-tick vectors equal those of ``WalkingMpc.condensed_qp`` (the QP the MPC solves)."""
    import daqp

    from lipm_mpc_ros.controller import WalkingController
    from lipm_mpc_ros.mpc import WalkingMpc

    settings = walks.scenario_settings(0.05, 32)
    timeline = WalkingController(settings).check_plan(walks.benchmark_plan())
    t = 3.0
    zmp, com, velocity = (timeline.zmp_reference(np.array([t])), *timeline.com_reference(np.array([t])))
    state = np.vstack([com, velocity + [0.05, 0.12], (settings.gravity / settings.com_height) * (com - zmp)])
    mpc = WalkingMpc(settings)
    qp = mpc.condensed_qp(t, state, timeline)
    n = mpc.n_samples
    # Solve the core's QP exactly and compare with the peer's loop on its own data.
    finite = qp.upper < 1e19
    bu = np.concatenate([np.where(qp.box_upper < 1e19, qp.box_upper, 1e30), qp.upper[finite]])
    bl = np.concatenate([np.where(qp.box_lower > -1e19, qp.box_lower, -1e30), np.maximum(qp.lower[finite], -1e30)])
    x, _, flag, _ = daqp.solve(qp.hessian, qp.gradient, qp.constraints[finite], bu, bl)
    assert flag == 1
    reference = qp.jerks(np.asarray(x))
    peer = peers.DaqpModelPeer(WalkingMpc(settings), timeline)
    jerks = peer.solve(t, state)
    assert np.allclose(jerks, reference, atol=1e-6 * max(1.0, np.abs(reference).max())), np.abs(jerks - reference).max()
    gradient = peers.TickData(mpc, timeline).compute(t, state).gradient
    assert np.allclose(mpc.basis.T @ gradient[:, 0], qp.gradient[:n])


def test_trajectory_cost_reports_every_field(request):
    """``bench --json trajectory`` (issue 14) on a few ticks: both subscribers, the ratio and the parts, all finite.

    A smoke test of the command: it asserts on the fields, never on the timings or the ratio.
    """
    from ros_harness import allocate_domain

    lease = allocate_domain(request.node.nodeid)
    try:
        process = subprocess.run(
            [sys.executable, "-m", "lipm_mpc_ros.cli.bench", "--json", "trajectory", "--runs", "1", "--ticks", "40",
             "--domain-id", str(lease.domain_id)],
            check=False, cwd=REPO, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    finally:
        lease.release()
    assert process.returncode == 0, process.stderr[-3000:]
    lines = [line for line in process.stdout.splitlines() if line.strip()]
    assert len(lines) == 1, process.stdout[-2000:]
    result = json.loads(lines[0])
    assert result["runs"] == 1 and result["domain_id"] == lease.domain_id
    for kind in ("in_process", "other_process", "other_process_with_commands"):
        block = result[kind]
        for side in ("with", "without"):
            for key in ("median_us", "p90_us"):
                _positive(block[side][key], f"{kind}.{side}.{key}")
            assert block[side]["ticks"] == 40 and len(block[side]["run_medians_us"]) == 1
        _positive(block["ratio"], f"{kind}.ratio")
        assert block["subscribers"] == [1], block["subscribers"]  # the with node had its one subscriber
        assert math.isfinite(block["extra_us"])
        for key in ("back_to_back_us", "paced_us", "paced_one_point_us"):
            _positive(block["publish_us"][key], f"{kind}.publish_us.{key}")
    assert result["ratio"] == result["in_process"]["ratio"]
    parts = result["parts"]
    assert parts["points"] == 17 and parts["bytes"] > 0
    for key in ("feet_sampling_us", "encoding_us", "sampled_into_message_us", "next_state_us", "walking_trajectory_us", "publish_us",
                "subscription_count_us"):
        _positive(parts[key], f"parts.{key}")
    load = result["machine"]["loadavg"]
    assert len(load) == 3 and all(math.isfinite(value) and value >= 0.0 for value in load), load


def test_long_plan_reports_both_walks(request):
    """``bench --json --quick long_plan`` (issue 19, item 5) with a 300-pose plan: both walks' gap figures, the plan's
    fate, the markers received, the ratios. Fields and their consistency only: never the timings' values."""
    from lipm_mpc_ros.benchmarks.long_plan import KINDS, SHORT_STEPS
    from ros_harness import allocate_domain

    lease = allocate_domain(request.node.nodeid)
    try:
        process = subprocess.run(
            [sys.executable, "-m", "lipm_mpc_ros.cli.bench", "--json", "--quick", "long_plan", "--steps", "300",
             "--domain-id", str(lease.domain_id)],
            check=False, cwd=REPO, env=_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=600)
    finally:
        lease.release()
    assert process.returncode == 0, process.stderr[-3000:]
    result = json.loads(process.stdout)
    assert result["plan_steps"] == 300 and result["window_s"] == 2.0 and result["quick"] is True
    for kind in KINDS:
        entry = result[kind]
        for window in ("before", "after"):
            gaps = entry[window]
            assert 0.0 <= gaps["median_ms"] <= gaps["p99_ms"] <= gaps["max_ms"], (kind, gaps)
            assert gaps["max_at_s"] >= 0.0 and gaps["commands"] >= 0 and gaps["missed"] >= 0, (kind, gaps)
        assert 0.0 <= entry["after"]["max_at_s"] <= result["window_s"], entry["after"]  # where, not how long
        assert isinstance(entry["plan_status"], str) and entry["plan_status"], entry
        assert entry["load_before"] >= 0.0 and entry["load_after"] >= 0.0
    assert result["short"]["mid_walk_plan_poses"] == SHORT_STEPS - 3 and result["long"]["mid_walk_plan_poses"] == 300
    assert result["short"]["markers_messages"] == 0  # no subscriber in the short walk
    assert result["long"]["markers_messages"] >= 1 and result["long"]["markers_kbytes"] > 0.0
    assert set(result["ratios"]) == {"p99_gap", "max_gap", "missed"}
    for value in result["ratios"].values():
        assert value is None or value > 0.0


def test_bounds_reports_every_case():
    """``bench --json --quick bounds`` (issue 11): every case with its counts, consistent with each other.

    Counts and fields only: the over-budget and fallback figures depend on the machine (no timed assert).
    """
    from lipm_mpc_ros.benchmarks.bounds import CASES

    process = subprocess.run([sys.executable, "-m", "lipm_mpc_ros.cli.bench", "--json", "--quick", "bounds"],
                             check=False, cwd=REPO, env=_env(), stdin=subprocess.DEVNULL, capture_output=True,
                             text=True, timeout=600)
    assert process.returncode == 0, process.stderr[-3000:]
    result = json.loads(process.stdout)
    assert set(result["cases"]) == set(CASES)
    for name, case in result["cases"].items():
        assert 0 <= case["over_budget"] <= case["qp_ticks"], (name, case)
        assert 0 <= case["fallbacks"] <= case["qp_ticks"], (name, case)
        q = case["qp_time_ms"]
        assert 0.0 <= q["median"] <= q["p99"] <= q["max"], (name, q)
        assert case["budget_ms"] == 5.0 and isinstance(case["fell"], bool)
    # The walks that need the QP in their first 2 s do (the defaults may not).
    assert result["cases"]["jerk_limit 5"]["qp_ticks"] > 0
