"""``benchmarks.realtime``: its figures from known arrivals, and a short run of the nodes (structure only, no timing).

The short run is on the wall clock (it measures real time): it asserts what
the package controls (the figures are there and finite, every command
finite, the nodes alive and stopped cleanly, the commands named by the
states they answer), never what the machine's scheduler decides (rates,
misses, latencies, the robot's balance under stalls).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from ros_harness import allocate_domain

from lipm_mpc_ros.benchmarks import realtime


def test_deadline_misses_count_the_periods_without_a_command() -> None:
    P = 0.01
    arrivals = np.cumsum([0.0, P, 1.4 * P, 1.6 * P, 2.0 * P, 3.0 * P, P])
    assert realtime.deadline_misses(arrivals, P) == 0 + 0 + 1 + 1 + 2  # 1.4 P is late but in time
    assert realtime.deadline_misses(np.array([0.0]), P) == 0


def test_latency_goes_from_a_state_to_the_first_command_carrying_its_stamp() -> None:
    states = np.array([10, 20, 30, 40], dtype=np.int64), np.array([1.0, 2.0, 3.0, 4.0])
    # State 20 produced two commands (a watchdog tick repeats the stamp), state 30 none, state 40 one.
    jerks = np.array([10, 20, 20, 40], dtype=np.int64), np.array([1.001, 2.0005, 2.01, 4.002])
    latencies = realtime.match_latencies(*states, *jerks)
    assert latencies == pytest.approx([0.001, 0.0005, 0.002])
    following = realtime.next_command_latencies(states[1], jerks[1])
    assert following == pytest.approx([0.001, 0.0005, 1.002, 0.002])


def test_stamps_and_vectors_are_read_from_the_cdr_bytes() -> None:
    msg = Vector3Stamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 1_797_000_000, 123_456_789, "odom"
    msg.vector.x, msg.vector.y = 1.5, -2.25
    data = serialize_message(msg)
    assert realtime.cdr_stamp_ns(data) == 1_797_000_000_123_456_789
    assert realtime.cdr_vector(data) == (1.5, -2.25, 0.0)
    for frame in ("", "a", "abcd", "abcdefg"):  # every alignment of the doubles after frame_id
        msg.header.frame_id = frame
        assert realtime.cdr_vector(serialize_message(msg)) == (1.5, -2.25, 0.0), frame
    state = Odometry()
    state.header.stamp.sec, state.header.stamp.nanosec = 5, 7
    assert realtime.cdr_stamp_ns(serialize_message(state)) == 5_000_000_007


def test_bad_arguments_are_refused_before_anything_starts() -> None:
    with pytest.raises(ValueError, match="scenario"):
        realtime.measure(100.0, "S2", 1.0, 0)
    with pytest.raises(ValueError, match="rate_hz"):
        realtime.measure(0.0, "S1", 1.0, 0)
    with pytest.raises(ValueError, match="duration_s"):
        realtime.measure(100.0, "S1", math.nan, 0)
    assert realtime.node_parameters(500.0, "S3") == (
        {"control_period": 0.002, "sampling_period": 0.01, "horizon_steps": 160},
        {"state_period": 0.002, "integration_period": 0.001, "simulation_delay": 0.0})


@pytest.mark.ros
def test_a_short_run_gives_every_figure() -> None:
    """3 s at 100 Hz: the figures exist and are finite (their values depend on the machine's load: not checked)."""
    lease = allocate_domain("test_realtime_short_run")
    try:
        result = realtime.measure(100.0, "S1", 3.0, lease.domain_id)
    finally:
        lease.release()
    print(result)
    for key in ("rate_hz", "miss_pct", "latency_median_us", "latency_p99_us", "ticks", "max_gap_ms",
                "target_hz", "next_command_median_us", "p99_gap_ms", "solve_time_us_median", "max_zmp_violation_m"):
        assert isinstance(result[key], (int, float)) and math.isfinite(result[key]), (key, result[key])
    assert result["target_hz"] == 100.0 and result["scenario"] == "S1" and result["rate_hz"] > 0.0
    assert result["ticks"] > 0 and result["states"] > 0 and 0.0 <= result["miss_pct"] <= 100.0
    # The node stamps each command with its state's stamp: some commands carry a state's stamp (how many
    # depends on the load: a watchdog tick repeats the last stamp).
    assert result["matched_pct"] > 0.0
    assert result["nonfinite_commands"] == 0
    assert result["exit_codes"] == {"fake_robot": 0, "mpc_node": 0, "echo_source": 0, "echo": 0}
    # The bare pair beside ours, same figures, and the comparison.
    bare = result["bare"]
    for key in ("rate_hz", "miss_pct", "latency_median_us", "latency_p99_us", "max_gap_ms", "matched_pct"):
        assert isinstance(bare[key], (int, float)) and math.isfinite(bare[key]), (key, bare[key])
    assert bare["ticks"] > 0 and bare["matched_pct"] > 0.0  # the echo carries its state's stamp
    assert result["vs_bare"]["miss_pp"] == pytest.approx(result["miss_pct"] - bare["miss_pct"], abs=1e-3)
    assert result["vs_bare"]["latency_p99_ratio"] == pytest.approx(
        result["latency_p99_us"] / bare["latency_p99_us"], rel=0.01)


def test_the_bare_pair_is_compared_in_points_and_as_a_ratio() -> None:
    ours = {"miss_pct": 1.25, "latency_p99_us": 900.0}
    assert realtime.compare_with_bare(ours, {"miss_pct": 0.5, "latency_p99_us": 600.0}) == {
        "miss_pp": 0.75, "latency_p99_ratio": 1.5}
    assert math.isnan(realtime.compare_with_bare(ours, {"miss_pct": 0.0, "latency_p99_us": math.nan})[
        "latency_p99_ratio"])
