"""Per-tick time of the MPC against the number of samples N at a fixed horizon length (issue 5, item 2).

N in :data:`SAMPLES`, T = :data:`HORIZON` / N (1.6 s of horizon each), the
default settings otherwise, control period ``min(0.01 s, T)`` (the MPC needs
``control_period <= T``; only N = 256, T = 6.25 ms, runs faster than the
default 100 Hz). Each N is one closed-loop walk of the benchmark plan
(:func:`.walks.walk`); the figure is the median of ``controller.step``'s wall
time over its ticks (µs), as in the scenarios.

The exponent is the slope of a least-squares line through ``log(median)``
against ``log(N)``. The MPC's first sample is split into control periods, so
the number of jerks per axis (``intervals``) is ``N + T/control_period - 1``
where T > control period: it is reported beside N, with the exponent
against it too.
"""

from __future__ import annotations

import time

import numpy as np

from .walks import CONTROL_PERIOD, QUICK_DURATION, scenario_settings, walk

#: Horizon length of every point, in s.
HORIZON: float = 1.6
#: Numbers of samples measured.
SAMPLES: tuple[int, ...] = (16, 32, 64, 128, 256)


def exponent(x, y) -> float:
    """Slope of the least-squares line of ``log y`` against ``log x``."""
    return float(np.polyfit(np.log(np.asarray(x, dtype=float)), np.log(np.asarray(y, dtype=float)), 1)[0])


def measure(quick: bool = False, samples=SAMPLES, progress=None) -> dict:
    """The ``scaling`` block: N, median (and p99) µs per tick, intervals, fitted exponents."""
    say = progress or (lambda _: None)
    medians, p99s, intervals, periods, ticks = [], [], [], [], []
    for n in samples:
        start = time.perf_counter()
        T = HORIZON / n
        settings = scenario_settings(T, n, control_period=min(CONTROL_PERIOD, T))
        record = walk(settings, duration=QUICK_DURATION if quick else None, others=False)
        stats = record.summary()
        ours, facts = stats["ours"], stats["walk"]
        medians.append(ours["median_us"])
        p99s.append(ours["p99_us"])
        intervals.append(facts["intervals"])
        periods.append(settings.control_period)
        ticks.append(ours["ticks"])
        say(f"  N = {n}: median {ours['median_us']} us, p99 {ours['p99_us']} us, {facts['intervals']} intervals, "
            f"{ours['qp_ticks']} QP ticks ({time.perf_counter() - start:.1f} s)")
    return {
        "N": list(samples),
        "median_us": medians,
        "exponent": round(exponent(samples, medians), 3),
        "p99_us": p99s,
        "p99_exponent": round(exponent(samples, p99s), 3),
        "intervals": intervals,
        "exponent_vs_intervals": round(exponent(intervals, medians), 3),
        "horizon_s": HORIZON,
        "control_period_s": periods,
        "ticks": ticks,
    }
