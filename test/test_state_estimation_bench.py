"""``bench scenarios`` splits ours into the MPC's part and the rest (the state estimate, the latency
identification): the figures of issue 20's S1 target come from one run. No time is asserted, only what holds
whatever the load: each tick's solve is inside its step."""

from __future__ import annotations

import numpy as np

from lipm_mpc_ros.benchmarks import walks


def test_the_scenario_walk_reports_the_mpcs_part_of_ours():
    T, N = walks.SCENARIOS["S1"]
    record = walks.walk(walks.scenario_settings(T, N), duration=0.6)
    ours = record.summary()["ours"]
    solve = ours["solve_only"]
    assert solve["ticks"] == ours["ticks"] == len(record.ticks) > 50
    assert np.all(np.asarray(record.ours_solve) < np.asarray(record.ours))  # the solve is inside the step
    assert solve["median_us"] <= ours["median_us"] and solve["max_us"] <= ours["max_us"]
    closed = record.summary()["closed_form"]["median_us"]
    assert solve["over_closed_form"] == round(solve["median_us"] / closed, 3)
    assert solve["rest_over_closed_form"] == round((ours["median_us"] - solve["median_us"]) / closed, 3)


def test_the_scenario_walk_reports_its_latency_fit_ticks_apart():
    """What the median tick holds (issue 20): the ticks whose step ran a fit of the measurement latency are marked
    (one per FIT_INTERVAL of arrivals: every fifth tick at 100 Hz on this walk, whose latency the fits never move)
    and reported apart from the others."""
    from lipm_mpc_ros.measurement_latency import FIT_INTERVAL

    T, N = walks.SCENARIOS["S1"]
    record = walks.walk(walks.scenario_settings(T, N), duration=1.0)
    fitted = np.asarray(record.ours_fitted)
    assert len(fitted) == len(record.ours) == len(record.ticks)
    ticks = np.flatnonzero(fitted)
    interval = round(FIT_INTERVAL / walks.CONTROL_PERIOD)
    assert len(ticks) > 10 and np.all(np.diff(ticks) == interval)
    ours = record.summary()["ours"]
    assert ours["latency_fit_ticks_only"]["ticks"] == len(ticks)
    assert ours["ticks_without_fit"]["ticks"] == len(fitted) - len(ticks)
