"""``bench bounds``: the constrained tick on the optional bounds, at the default time budget (issue 11).

The cases of issue 11 (the straight example plan, perfect model, no push):
``jerk_limit`` 5 and 10, ``com_acceleration_limit`` 1.0 and 0.8,
``com_velocity_limit`` 0.3, ``weight_jerk`` 1e-12, and the defaults, each
walked by :func:`~lipm_mpc_ros.simulation.simulate_walk` with the default
solver (ProxQP) and the default ``solver_time_budget`` (5 ms). Per case:

* ``qp_ticks``: ticks that needed the QP;
* ``over_budget``: QP ticks whose solve time exceeded 1.2 × the budget per
  solve phase (:attr:`~lipm_mpc_ros.simulation.WalkResult.qp_ticks_over_budget`);
* ``fallbacks``: ticks where something else than the solver's answer was
  applied (the budget ran out, or a candidate was better);
* ``qp_time_ms``: median, p99 and max of the QP ticks' solve time;
* ``max_zmp_violation_mm`` and ``fell`` (true ZMP at every instant).

These are wall-clock figures on whatever machine runs them: the tests check
the same cases with a 30 s budget (deterministic: every QP tick at the exact
optimum, 0 fallbacks); this benchmark says what the default budget costs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..footsteps import walking_plan
from ..settings import ControllerSettings
from ..simulation import simulate_walk

#: The cases of issue 11: name -> settings changed from the defaults.
CASES: dict[str, dict] = {
    "defaults": {},
    "jerk_limit 5": dict(jerk_limit=5.0),
    "jerk_limit 10": dict(jerk_limit=10.0),
    "com_acceleration_limit 1.0": dict(com_acceleration_limit=1.0),
    "com_acceleration_limit 0.8": dict(com_acceleration_limit=0.8),
    "com_velocity_limit 0.3": dict(com_velocity_limit=0.3),
    "weight_jerk 1e-12": dict(weight_jerk=1e-12),
}


def run_case(changes: dict, duration: float | None = None) -> dict:
    """One case's figures (see the module docstring); ``duration`` shortens the walk (s)."""
    settings = dataclasses.replace(ControllerSettings(), **changes)
    plan = walking_plan()
    result = simulate_walk(plan, settings, duration=duration)
    summary = result.summary()
    qp = np.array([s not in ("unconstrained", "riccati", "preview") for s in result.sources])
    times = result.qp_time[qp] * 1e3 if qp.any() else np.zeros(1)
    return {
        "qp_ticks": summary["qp_ticks"],
        "over_budget": summary["qp_ticks_over_budget"],
        "fallbacks": summary["fallbacks"],
        "qp_time_ms": {"median": float(np.median(times)), "p99": float(np.percentile(times, 99)),
                       "max": float(times.max())},
        "max_zmp_violation_mm": summary["max_zmp_violation_m"] * 1e3,
        "fell": summary["fell"],
        "budget_ms": settings.solver_time_budget * 1e3,
    }


def measure(quick: bool = False, progress=lambda line: None) -> dict:
    """Every case of :data:`CASES` (``quick``: the first 2 s of each walk)."""
    out = {}
    for name, changes in CASES.items():
        progress(f"bounds: {name}")
        out[name] = run_case(changes, duration=2.0 if quick else None)
    return out


def table(result: dict) -> str:
    """Text table of :func:`measure`'s result."""
    lines = ["case                          QP ticks  >1.2×budget  fallbacks  QP ms median/p99/max  ZMP out mm  fell"]
    for name, r in result.items():
        q = r["qp_time_ms"]
        lines.append(f"{name:29s} {r['qp_ticks']:8d} {r['over_budget']:12d} {r['fallbacks']:10d}  "
                     f"{q['median']:6.2f}/{q['p99']:5.2f}/{q['max']:6.2f}   {r['max_zmp_violation_mm']:9.2f}  {r['fell']}")
    return "\n".join(lines)
