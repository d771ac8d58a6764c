"""``bench``: the performance and robustness benchmarks of the walking MPC (issues 4 and 5).

Usage::

    bench [--json] [--quick] [--output FILE]            scenarios + scaling + realtime (--quick: no realtime)
    bench [--json] [--quick] scenarios [--scenario S1 ...] [--peer-ticks K]
    bench [--json] [--quick] scaling
    bench [--json] [--quick] realtime [--duration S] [--domain-id ID]
    bench [--json] [--quick] push [--both-signs] [--directions K]
    bench [--json] soak [--duration S] [--domain-id ID]
    bench [--json] [--quick] trajectory [--runs R] [--ticks K] [--domain-id ID]
    bench [--json] [--quick] bounds
    bench [--json] [--quick] tick
    bench [--json] [--quick] long_plan [--steps N] [--window S] [--domain-id ID]
    bench [--json] [--quick] humanoid [--robot R] [--plan STEM] [--pushed-plan STEM] [--tolerance MPS] [--no-pushes]
                                       [--stabilizer N=V] [--set N=V] [--direction D] [--footsteps F]
    bench [--json] [--quick] cmd_vel

``--json`` and ``--quick`` may come before or after the mode (``bench --json
push`` and ``bench push --json`` are the same). ``--json`` prints one JSON
object on stdout; otherwise a table. Progress goes to stderr.

* ``scenarios`` (:mod:`lipm_mpc_ros.benchmarks.walks`, :mod:`~lipm_mpc_ros.benchmarks.peers`):
  S1 (T = 0.1 s, N = 16), S2 (0.05, 32), S3 (0.01, 160) on the straight
  10-step plan, per-tick times (median, p99, max, in µs) of this package's
  MPC, the closed-form law, preview control (all at every tick of one
  closed-loop walk) and the peers (qpmpc with proxqp and daqp, a daqp
  ``Model`` loop, cvxpy; on the same ticks, a subsample of them for the slow
  cold ones: ``ticks`` says how many), the ratios ``peer / ours`` and
  ``ours / closed_form``. A peer that is not installed (``pip install
  .[bench]``) is ``null``.
* ``scaling`` (:mod:`lipm_mpc_ros.benchmarks.scaling`): N = 16 ... 256 at 1.6 s
  of horizon, median per-tick time and the fitted exponent.
* ``realtime`` (:mod:`lipm_mpc_ros.benchmarks.realtime`): both nodes as
  processes, control rate, deadline misses, ``com_state`` → ``jerk_command``
  latency at 100 Hz and 500 Hz with S1 and at 100 Hz with S3.
* ``push`` (:mod:`lipm_mpc_ros.benchmarks.push`): survivable pushes against
  the capturability limit, with the footsteps fixed (``proxqp``, ``riccati``,
  ``preview`` vs ``limit_mps``) and with reactive stepping
  (``proxqp_stepping`` vs the exact N-step limit ``limit_steps_mps``), and
  ``stepping_directions``: the MPC with stepping in K directions (default 8;
  ``--quick``: none unless ``--directions``) on the straight and turning plans.
* ``soak`` (:mod:`lipm_mpc_ros.benchmarks.soak`): the nodes for ``--duration``
  s (600 by default), RSS growth and solve-time drift.
* ``trajectory`` (:mod:`lipm_mpc_ros.benchmarks.trajectory_cost`): the mpc
  node's tick with and without a subscriber to ``walking_trajectory`` (two
  nodes in lockstep, the subscriber in-process then in another process), the
  ratio, and the parts (feet sampling, encoding, publishing) in µs.
* ``bounds`` (:mod:`lipm_mpc_ros.benchmarks.bounds`): issue 11's bound cases
  (``jerk_limit`` 5 and 10, the acceleration and velocity bounds, a tiny jerk
  weight) at the default 5 ms ``solver_time_budget``: QP ticks over 1.2 × the
  budget, fallbacks, QP time, true ZMP.
* ``tick`` (:mod:`lipm_mpc_ros.benchmarks.tick_cost`): issue 20's CPU time per
  tick of the fixed-footstep MPC (nominal, pushed, ``jerk_limit`` 10,
  ``com_acceleration_limit`` 0.8 walks, recorded then replayed), as ratios to
  the bare product of its condensed law timed in the same run.
* ``long_plan`` (:mod:`lipm_mpc_ros.benchmarks.long_plan`): issue 19's item 5,
  both nodes on the wall clock: the gaps between consecutive ``jerk_command``
  after a 1000-pose plan sent mid-walk with a ``footstep_markers`` subscriber, beside
  the same walk with a short plan and none (percentiles and ratios;
  ``--quick``: a shorter window).
* ``humanoid`` (:mod:`lipm_mpc_ros.benchmarks.humanoid`, issue 21; needs the ``humanoid`` extra): the G1
  and TALOS bodies in MuJoCo on their example plans (falls, steps, landing error, CoM tracking, CoP margin,
  tilt, real-time factor), the pushes they survive at mid single support beside the LIPM robot's, and the
  peak memory (``--quick``: G1's straight plan, no pushes).
* ``cmd_vel`` (:mod:`lipm_mpc_ros.benchmarks.cmd_vel`, issue 22): walking on a velocity command, offline:
  tracking error per command step (forward, sideways, turn, forward + turn; steps to start and stop), a 120 s
  random joystick profile with and without pushes (fixed and stepping MPC), the tick against the fixed-plan
  tick in the same run (``--quick``: 6 s steps, a 30 s profile, one round of ticks).

``targets`` (scenarios) compares the figures with issue 5's targets; nothing
here asserts on them. Exit status: 0 when the benchmark ran, 1 when a part
of it failed (the JSON then carries the error), 2 on bad options.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import sys
import time
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from ..ros.processes import default_domain  # standard library only: no ROS, no numpy
from .arguments import non_negative_int, positive_float, positive_int  # argparse and math only: no numpy yet

PROG = "bench"
#: Realtime configurations: name → (control rate in Hz, scenario).
REALTIME: dict[str, tuple[float, str]] = {"100Hz_S1": (100.0, "S1"), "500Hz_S1": (500.0, "S1"),
                                          "100Hz_S3": (100.0, "S3")}
#: Duration of each realtime measurement, in s.
REALTIME_DURATION: float = 60.0
#: Ticks the cold peers are timed on per scenario (evenly spaced over the walk), full and quick, and
#: the time each may take on one scenario (fewer ticks if needed, at least peers.MIN_COLD_TICKS), in s.
PEER_TICKS: int = 100
QUICK_PEER_TICKS: int = 8
PEER_BUDGET: float = 10.0
QUICK_PEER_BUDGET: float = 2.0
#: Packages whose versions the output records.
VERSIONS: tuple[str, ...] = ("numpy", "scipy", "proxsuite", "daqp", "qpmpc", "qpsolvers", "cvxpy", "clarabel", "osqp")


# ------------------------------------------------------------------ helpers
def _say(line: str) -> None:
    print(f"{PROG}: {line}", file=sys.stderr, flush=True)


def clean(value: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return clean(value.tolist())
    if isinstance(value, bool):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def machine() -> dict:
    """What the figures were measured on (the load matters: the machine is shared)."""
    versions = {}
    for name in VERSIONS:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform(),
            "loadavg": list(os.getloadavg()), "versions": versions, "thread_pools": list(_THREADS)}


#: Thread pools after :func:`single_thread` (recorded in ``machine``).
_THREADS: list = []


def single_thread() -> None:
    """Every solver and numpy on one thread (OpenMP and BLAS pools), for ours and the peers alike.

    The MPC's ProxQP limits OpenMP itself (qp_solvers: its threads only
    contended on these sizes); BLAS is limited here too because on this shared
    2-core machine a second BLAS thread competes with the other jobs and made
    the peers' timings erratic (up to 3x between identical runs). The
    libraries are imported first: threadpoolctl limits only loaded pools.
    """
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info, threadpool_limits

    for module in ("proxsuite", "daqp", "qpsolvers", "cvxpy", "clarabel", "osqp"):
        try:
            importlib.import_module(module)
        except ImportError:
            pass
    threadpool_limits(limits=1)
    _THREADS[:] = [{"api": i.get("internal_api"), "threads": i.get("num_threads")} for i in threadpool_info()]


# ---------------------------------------------------------------- scenarios
def _ratio(a, b) -> float | None:
    if a is None or b is None or not b:
        return None
    return round(float(a) / float(b), 3)


def scenario_block(name: str, quick: bool, peer_ticks: int | None, progress=_say,
                   peer_budget: float | None = None) -> dict:
    """One scenario's entries: ours, closed_form, preview, every peer, ratios and the walk's facts, pushed; and
    the walk again with the other nominal-tick path (``other_kernel``).

    ``kernel`` says which path ours ran: ``compiled`` with ``LIPM_MPC_NUMBA=1`` (where numba loads), else
    ``numpy`` (:mod:`~lipm_mpc_ros.nominal_kernel`).
    """
    from .. import compiled, nominal_kernel
    from ..benchmarks import peers, walks

    first = compiled.wanted() and nominal_kernel.load() is not None
    with nominal_kernel.using(first):
        start = time.perf_counter()
        record = walks.scenario_walk(name, quick=quick)
        block = record.summary()
        progress(f"{name}: walk of {len(record.ticks)} ticks, ours median {block['ours']['median_us']} us, "
                 f"closed form {block['closed_form']['median_us']} us ({time.perf_counter() - start:.1f} s)")
        budget = peer_budget if peer_budget is not None else (QUICK_PEER_BUDGET if quick else PEER_BUDGET)
        block.update(peers.run_peers(record, peer_ticks, budget, progress=progress))
        ours = block["ours"]["median_us"]
        # Peer median / ours' median over the walk. Each peer entry also has ours
        # re-timed on the peer's own ticks, alternately with it (``ours_same_ticks``,
        # ``over_ours_same_ticks``): robust to the load drifting during the run, but
        # it makes ours pay for the caches the peer just evicted (measured 1.5x
        # slower behind qpmpc and cvxpy, the same behind the light daqp loop).
        ratios = {f"{key}_over_ours": _ratio((block[key] or {}).get("median_us"), ours)
                  for key in peers.PEERS + peers.EXTRA_PEERS + ("preview",)}
        ratios["ours_over_closed_form"] = _ratio(ours, block["closed_form"]["median_us"])
        block["ratios"] = ratios
        block["kernel"] = "compiled" if first else "numpy"
        block["pushed"] = pushed_block(name, progress)
    block["other_kernel"] = other_kernel_block(name, quick, block, progress)
    return block


def other_kernel_block(name: str, quick: bool, block: dict, progress=_say) -> dict | None:
    """Scenario ``name``'s walk with the nominal-tick path ``block`` did not run: compiled after numpy (numba
    loaded for it), numpy after compiled; None where numba cannot load.

    Ours and the closed form timed in that walk, their ratio, and the peers' medians of ``block`` (timed in its
    replay: they do not depend on ours) over ours' median in this walk.
    """
    from .. import nominal_kernel
    from ..benchmarks import peers, walks

    other = block["kernel"] == "numpy"
    if other and nominal_kernel.load() is None:
        progress(f"{name}: no compiled nominal kernel ({nominal_kernel.status()})")
        return None
    start = time.perf_counter()
    with nominal_kernel.using(other):
        summary = walks.scenario_walk(name, quick=quick).summary()
    ours = summary["ours"]["median_us"]
    ratios = {f"{key}_over_ours": _ratio((block.get(key) or {}).get("median_us"), ours)
              for key in peers.PEERS + peers.EXTRA_PEERS}
    ratios["ours_over_closed_form"] = _ratio(ours, summary["closed_form"]["median_us"])
    out = {"kernel": "compiled" if other else "numpy", "load": nominal_kernel.status(), "ours": summary["ours"],
           "closed_form": summary["closed_form"], "walk": summary["walk"], "ratios": ratios}
    progress(f"{name} with the {out['kernel']} nominal tick: ours median {ours} us, closed form "
             f"{summary['closed_form']['median_us']} us ({time.perf_counter() - start:.1f} s)")
    return out


def pushed_block(name: str, progress=_say) -> dict:
    """Scenario ``name`` pushed (:func:`~lipm_mpc_ros.benchmarks.walks.pushed_walk`): the ticks that need the QP.

    ``ours`` (ProxQP), ``ours_solver_daqp`` (the same MPC with ``solver = daqp``)
    and ``daqp_model`` (the warm hand-written loop, on the recorded ticks), each
    with ``qp_ticks_only``: the ticks where the MPC's unconstrained optimum
    broke a constraint.
    """
    from ..benchmarks import peers, walks

    start = time.perf_counter()
    record = walks.pushed_walk(name)
    summary = record.summary()
    block = {"push": {"t_s": walks.PUSH_TIME, "velocity_mps": list(walks.PUSH_VELOCITY)},
             "walk": summary["walk"], "ours": summary["ours"],
             "ours_solver_daqp": summary.get("ours_solver_daqp"),
             "daqp_model": peers.run_peer("daqp_model", record)}

    def qp_median(key):
        entry = block.get(key) or {}
        return (entry.get("qp_ticks_only") or {}).get("median_us")

    ours = qp_median("ours")
    block["ratios_qp_ticks"] = {"ours_over_daqp_model": _ratio(ours, qp_median("daqp_model")),
                                "ours_over_ours_solver_daqp": _ratio(ours, qp_median("ours_solver_daqp"))}
    progress(f"{name} pushed: {summary['ours']['qp_ticks']} QP ticks, median on them: ours {ours} us, "
             f"solver daqp {qp_median('ours_solver_daqp')} us, daqp model {qp_median('daqp_model')} us "
             f"({time.perf_counter() - start:.1f} s)")
    return block


def targets(scenarios: dict, scaling: dict | None) -> dict:
    """Issue 5's targets against the measured figures (``met`` is None where a figure is missing)."""
    out: dict = {}

    def add(key: str, value, limit: float, at_least: bool, what: str) -> None:
        met = None if value is None else (value >= limit if at_least else value <= limit)
        out[key] = {"value": value, "target": limit, "met": met, "what": what}

    def med(scenario: str, key: str):
        entry = scenarios.get(scenario, {}).get(key)
        return None if entry is None else entry.get("median_us")

    if "S1" in scenarios:
        s1 = scenarios["S1"]
        add("S1_ours_over_closed_form", s1["ratios"]["ours_over_closed_form"], 2.0, False,
            "ours median / closed-form median on S1, <= 2")
        add("S1_ours_p99_us", s1["ours"]["p99_us"], 200.0, False, "ours p99 on S1, <= 200 us")
    if "S3" in scenarios:
        add("S3_ours_p99_us", scenarios["S3"]["ours"]["p99_us"], 2000.0, False, "ours p99 on S3, <= 2000 us")
    for scenario, factor in (("S1", 20.0), ("S3", 100.0)):
        if scenario not in scenarios:
            continue
        qpmpc = [m for m in (med(scenario, "qpmpc_proxqp"), med(scenario, "qpmpc_daqp")) if m is not None]
        ours = med(scenario, "ours")
        add(f"{scenario}_fastest_qpmpc_over_ours", _ratio(min(qpmpc), ours) if qpmpc else None, factor, True,
            f"fastest qpmpc backend median / ours median on {scenario}, >= {factor:g}")
        add(f"{scenario}_cvxpy_over_ours", _ratio(med(scenario, "cvxpy"), ours), 100.0, True,
            f"cvxpy median / ours median on {scenario}, >= 100")
    other = (scenarios.get("S1") or {}).get("other_kernel")
    if other:  # the same three with the other nominal-tick path (the peers' medians of the same run)
        kernel, r = other["kernel"], other["ratios"]
        qpmpc = [v for v in (r.get("qpmpc_proxqp_over_ours"), r.get("qpmpc_daqp_over_ours")) if v is not None]
        add(f"S1_{kernel}_ours_over_closed_form", r["ours_over_closed_form"], 2.0, False,
            f"the same on S1 with the {kernel} nominal tick")
        add(f"S1_{kernel}_fastest_qpmpc_over_ours", min(qpmpc) if qpmpc else None, 20.0, True,
            f"the same on S1 with the {kernel} nominal tick")
        add(f"S1_{kernel}_cvxpy_over_ours", r.get("cvxpy_over_ours"), 100.0, True,
            f"the same on S1 with the {kernel} nominal tick")
    if scaling is not None:
        add("scaling_exponent", scaling["exponent"], 2.0, False, "fitted exponent of median time vs N, <= 2")
    return out


def run_scenarios(names: Sequence[str], quick: bool, peer_ticks: int | None) -> dict:
    single_thread()
    return {name: scenario_block(name, quick, peer_ticks) for name in names}


def run_scaling(quick: bool) -> dict:
    from ..benchmarks import scaling

    single_thread()
    _say("scaling (N at 1.6 s of horizon)")
    return scaling.measure(quick=quick, progress=_say)


# ----------------------------------------------------------------- realtime
def run_realtime(duration: float, domain: int) -> tuple[dict, list[str]]:
    """The ``realtime`` block (one entry per :data:`REALTIME` configuration) and the errors met."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    errors: list[str] = []
    try:
        realtime = importlib.import_module("lipm_mpc_ros.benchmarks.realtime")
    except ImportError as error:
        return {key: None for key in REALTIME}, [f"realtime: cannot import lipm_mpc_ros.benchmarks.realtime: {error}"]
    out: dict = {}
    for key, (rate, scenario) in REALTIME.items():
        start = time.perf_counter()
        _say(f"realtime {key}: {duration:g} s at {rate:g} Hz with {scenario} on ROS domain {domain}")
        try:
            out[key] = dict(realtime.measure(rate_hz=rate, scenario=scenario, duration_s=duration, domain_id=domain))
        except Exception as error:  # a node that does not start, a timeout: report it, go on
            out[key] = None
            errors.append(f"realtime {key}: {type(error).__name__}: {error}")
            _say(errors[-1])
            continue
        _say(f"realtime {key}: {json.dumps(clean(out[key]))} ({time.perf_counter() - start:.0f} s)")
    return out, errors


# -------------------------------------------------------------------- table
def _fmt(value, digits: int = 0) -> str:
    if value is None:
        return "-"
    return f"{value:,.{digits}f}"


def scenarios_table(scenarios: dict) -> str:
    from ..benchmarks.peers import EXTRA_PEERS, PEERS

    rows = ["ours", "closed_form", "preview", *PEERS, *EXTRA_PEERS]
    lines = []
    for name, block in scenarios.items():
        walk = block["walk"]
        lines.append(f"{name}: T = {walk['T_s']:g} s, N = {walk['N']} ({walk['intervals']} jerks per axis), "
                     f"{walk['ticks']} ticks, {block['ours']['qp_ticks']} needed the QP")
        lines.append(f"  {'':<20}{'median us':>12}{'p99 us':>12}{'max us':>12}{'ticks':>7}{'x ours':>9}  agrees")
        ours = block["ours"]["median_us"]
        for row in rows:
            entry = block.get(row)
            if entry is None:
                lines.append(f"  {row:<20}{'not installed':>12}")
                continue
            agrees = entry.get("agrees")
            lines.append(f"  {row:<20}{_fmt(entry['median_us'], 1):>12}{_fmt(entry['p99_us'], 1):>12}"
                         f"{_fmt(entry['max_us'], 1):>12}{entry['ticks']:>7}{_fmt(_ratio(entry['median_us'], ours), 2):>9}"
                         f"  {'' if agrees is None else ('yes' if agrees else 'NO')}")
        pushed = block.get("pushed")
        if pushed:
            lines.append(f"  pushed {pushed['push']['velocity_mps']} m/s at {pushed['push']['t_s']} s: "
                         f"{pushed['ours']['qp_ticks']} ticks needed the QP; on them (median/p99 us):")
            for row in ("ours", "ours_solver_daqp", "daqp_model"):
                q = (pushed.get(row) or {}).get("qp_ticks_only")
                lines.append(f"    {row:<18}" + ("-" if not q else f"{_fmt(q['median_us'], 1):>10}{_fmt(q['p99_us'], 1):>10}"))
        lines.append("")
    return "\n".join(lines)


def scaling_table(scaling: dict) -> str:
    lines = [f"scaling at {scaling['horizon_s']:g} s of horizon: exponent {scaling['exponent']:.2f} vs N "
             f"({scaling['exponent_vs_intervals']:.2f} vs jerks per axis; p99 {scaling['p99_exponent']:.2f})",
             f"  {'N':>5}{'jerks':>7}{'median us':>12}{'p99 us':>12}"]
    for n, k, m, p in zip(scaling["N"], scaling["intervals"], scaling["median_us"], scaling["p99_us"]):
        lines.append(f"  {n:>5}{k:>7}{_fmt(m, 1):>12}{_fmt(p, 1):>12}")
    return "\n".join(lines)


def realtime_table(realtime: dict) -> str:
    lines = [f"realtime  {'rate Hz':>9}{'miss %':>9}{'latency median us':>19}{'p99 us':>10}"]
    for key, entry in realtime.items():
        if entry is None:
            lines.append(f"  {key:<10} failed")
            continue
        lines.append(f"  {key:<10}{_fmt(entry.get('rate_hz'), 1):>9}{_fmt(entry.get('miss_pct'), 2):>9}"
                     f"{_fmt(entry.get('latency_median_us'), 0):>19}{_fmt(entry.get('latency_p99_us'), 0):>10}")
    return "\n".join(lines)


def targets_table(result: dict) -> str:
    lines = ["targets (issue 5)"]
    for entry in result.values():
        met = {True: "met", False: "NOT met", None: "n/a"}[entry["met"]]
        lines.append(f"  {entry['what']:<62} {_fmt(entry['value'], 2):>10}  {met}")
    return "\n".join(lines)


def text(result: dict) -> str:
    parts = []
    if result.get("scenarios"):
        parts.append(scenarios_table(result["scenarios"]))
    if result.get("scaling"):
        parts.append(scaling_table(result["scaling"]))
    if result.get("realtime"):
        parts.append(realtime_table(result["realtime"]))
    if result.get("targets"):
        parts.append(targets_table(result["targets"]))
    load = result.get("machine", {}).get("loadavg")
    if load:
        parts.append(f"(load average at the start {load[0]:.2f}; at the end {result['machine'].get('loadavg_end', [0])[0]:.2f})")
    for error in result.get("errors", []):
        parts.append(f"error: {error}")
    return "\n\n".join(parts)


# ------------------------------------------------------------------ parsing
def _common(sub: bool) -> argparse.ArgumentParser:
    """``--json``/``--quick`` for the main parser and (default SUPPRESS) for each subparser."""
    parser = argparse.ArgumentParser(add_help=False)
    extra = {"default": argparse.SUPPRESS} if sub else {}
    parser.add_argument("--json", action="store_true", help="print one JSON object", **extra)
    parser.add_argument("--quick", action="store_true",
                        help="reduced run: shorter walks, fewer peer ticks, no realtime (scenarios/scaling); "
                        "10 mm/s bisection (push)", **extra)
    parser.add_argument("--output", metavar="FILE", help="also write the JSON object to FILE", **extra)
    return parser


def build_parser() -> argparse.ArgumentParser:
    from ..benchmarks.walks import SCENARIOS

    parser = argparse.ArgumentParser(prog=PROG, parents=[_common(False)],
                                     description="Benchmarks of the walking MPC (issues 4 and 5).")
    sub = parser.add_subparsers(dest="mode", metavar="MODE")
    scenarios = sub.add_parser("scenarios", parents=[_common(True)], help="per-tick solve times, S1-S3, vs the peers")
    scenarios.add_argument("--scenario", action="append", choices=sorted(SCENARIOS), help="only these (repeatable)")
    scenarios.add_argument("--peer-ticks", type=positive_int, default=None, metavar="K",
                           help=f"ticks the cold peers are timed on (default {PEER_TICKS}, quick {QUICK_PEER_TICKS})")
    sub.add_parser("scaling", parents=[_common(True)], help="median per-tick time vs N at 1.6 s of horizon")
    realtime = sub.add_parser("realtime", parents=[_common(True)], help="both nodes: rate, misses, latency")
    realtime.add_argument("--duration", type=positive_float, default=REALTIME_DURATION, metavar="S",
                          help=f"seconds per configuration (default {REALTIME_DURATION:g})")
    realtime.add_argument("--domain-id", type=int, default=None, metavar="ID",
                          help="ROS domain (default $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    push = sub.add_parser("push", parents=[_common(True)],
                          help="survivable pushes vs the capturability limit, footsteps fixed and with stepping")
    push.add_argument("--both-signs", action="store_true", default=None, help="also the inward lateral push")
    push.add_argument("--directions", type=non_negative_int, default=None, metavar="K",
                      help="stepping_directions: the MPC with stepping in K directions on the straight and turning "
                      "plans against the exact N-step limit (default 8, --quick 0)")
    soak = sub.add_parser("soak", parents=[_common(True)], help="the nodes for a long time: RSS, solve-time drift")
    soak.add_argument("--duration", type=positive_float, default=None, metavar="S", help="walking time in s (default 600)")
    soak.add_argument("--domain-id", type=int, default=None, metavar="ID",
                      help="ROS domain (default $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    trajectory = sub.add_parser("trajectory", parents=[_common(True)],
                                help="the mpc node's tick with and without a walking_trajectory subscriber")
    trajectory.add_argument("--runs", type=positive_int, default=None, metavar="R",
                            help="walks per kind of subscriber (default 3, quick 1)")
    trajectory.add_argument("--ticks", type=positive_int, default=None, metavar="K",
                            help="periods timed per walk (default the whole walk, about 1000; quick 300)")
    trajectory.add_argument("--domain-id", type=int, default=None, metavar="ID",
                            help="ROS domain (default $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    sub.add_parser("bounds", parents=[_common(True)],
                   help="the optional bounds' cases at the default time budget: over-budget ticks, fallbacks")
    sub.add_parser("tick", parents=[_common(True)],
                   help="CPU time of the MPC's tick as ratios to its condensed law's product (nominal, pushed, bounds)")
    long_plan = sub.add_parser("long_plan", parents=[_common(True)],
                               help="jerk_command gaps with a 1000-pose mid-walk plan and a markers subscriber")
    long_plan.add_argument("--steps", type=positive_int, default=None, metavar="N",
                           help="poses of the long mid-walk plan (default 1000)")
    long_plan.add_argument("--window", type=positive_float, default=None, metavar="S",
                           help="seconds measured after the plan (default 4, quick 2)")
    long_plan.add_argument("--domain-id", type=int, default=None, metavar="ID",
                           help="ROS domain (default $ROS_DOMAIN_ID, else 150 + pid mod 50)")
    humanoid = sub.add_parser("humanoid", parents=[_common(True)],
                              help="G1/TALOS bodies in MuJoCo: walks, pushes vs the LIPM robot, real-time factor")
    from ..benchmarks.humanoid import build_parser as humanoid_options  # no MuJoCo: the walks import it

    humanoid_options(humanoid)
    sub.add_parser("cmd_vel", parents=[_common(True)],
                   help="walking on a velocity command: tracking, start/stop, random joystick walks, tick")
    return parser


# --------------------------------------------------------------------- modes
def measure(options: argparse.Namespace) -> tuple[dict, str]:
    """Run the selected mode; the JSON object and its text rendering."""
    from ..benchmarks.walks import SCENARIOS

    mode, quick = options.mode, options.quick
    started = time.perf_counter()
    if mode == "push":
        from ..benchmarks import push

        result = push.measure(quick=quick, both_signs=options.both_signs, directions=options.directions,
                              progress=lambda line: _say(f"push: {line}"))
        return result, push.table(result)
    if mode == "soak":
        from ..benchmarks import soak

        duration = options.duration if options.duration is not None else soak.DURATION
        domain = options.domain_id if options.domain_id is not None else default_domain()
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        result = soak.soak(duration, domain, progress=lambda line: _say(f"soak: {line}"))
        return result, soak._text(result)
    if mode == "trajectory":
        from ..benchmarks import trajectory_cost

        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        runs = options.runs or (trajectory_cost.QUICK_RUNS if quick else trajectory_cost.RUNS)
        ticks = options.ticks or (trajectory_cost.QUICK_TICKS if quick else None)
        domain = options.domain_id if options.domain_id is not None else default_domain()
        info = machine()
        result = trajectory_cost.measure(runs=runs, ticks=ticks, domain=domain,
                                         progress=lambda line: _say(f"trajectory: {line}"))
        result["machine"] = {**info, "loadavg_end": list(os.getloadavg())}
        result["domain_id"] = domain
        return result, trajectory_cost.table(result)
    if mode == "long_plan":
        from ..benchmarks import long_plan

        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        window = options.window or (long_plan.QUICK_WINDOW if quick else long_plan.WINDOW)
        domain = options.domain_id if options.domain_id is not None else default_domain()
        info = machine()
        result = long_plan.measure(domain, options.steps or long_plan.PLAN_STEPS, window,
                                   progress=lambda line: _say(f"long_plan: {line}"))
        result["machine"] = {**info, "loadavg_end": list(os.getloadavg())}
        result["quick"] = bool(quick)
        return result, long_plan.table(result)
    if mode == "humanoid":
        from ..benchmarks import humanoid

        single_thread()  # as the other CPU benchmarks: the real-time factor of one thread, BLAS included
        info = machine()
        result = humanoid.run(options, bool(quick))
        result["machine"] = {**info, "loadavg_end": list(os.getloadavg())}
        return result, humanoid.table(result)
    if mode == "cmd_vel":
        from ..benchmarks import cmd_vel

        single_thread()
        info = machine()
        result = cmd_vel.measure(quick=bool(quick), progress=lambda line: _say(f"cmd_vel: {line}"))
        result["machine"] = {**info, "loadavg_end": list(os.getloadavg())}
        return result, cmd_vel.table(result)
    if mode == "tick":
        from ..benchmarks import tick_cost

        single_thread()
        info = machine()
        cases = tick_cost.measure(quick=bool(quick), progress=_say)
        return {"machine": {**info, "loadavg_end": list(os.getloadavg())}, "quick": bool(quick),
                "cases": cases}, tick_cost.table(cases)
    if mode == "bounds":
        from ..benchmarks import bounds

        single_thread()
        info = machine()
        cases = bounds.measure(quick=bool(quick), progress=_say)
        return {"machine": {**info, "loadavg_end": list(os.getloadavg())}, "quick": bool(quick),
                "cases": cases}, bounds.table(cases)
    single_thread()
    result: dict = {"machine": machine(), "quick": bool(quick)}
    errors: list[str] = []
    if mode in (None, "scenarios"):
        names = getattr(options, "scenario", None) or list(SCENARIOS)
        ticks = getattr(options, "peer_ticks", None) or (QUICK_PEER_TICKS if quick else PEER_TICKS)
        result["scenarios"] = run_scenarios(names, quick, ticks)
    if mode in (None, "scaling"):
        result["scaling"] = run_scaling(quick)
    if mode == "realtime" or (mode is None and not quick):
        duration = getattr(options, "duration", REALTIME_DURATION)
        domain_id = getattr(options, "domain_id", None)
        result["realtime"], errors = run_realtime(duration, domain_id if domain_id is not None else default_domain())
    elif mode is None:
        result["realtime"] = None
        result["realtime_skipped"] = "--quick: no realtime run"
    if "scenarios" in result:
        result["targets"] = targets(result["scenarios"], result.get("scaling"))
    result["machine"]["loadavg_end"] = list(os.getloadavg())
    result["elapsed_s"] = round(time.perf_counter() - started, 1)
    if errors:
        result["errors"] = errors
    return result, text(result)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the ``bench`` console script; returns the exit status."""
    options = build_parser().parse_args(args)
    try:
        result, rendered = measure(options)
    except KeyboardInterrupt:
        _say("interrupted")
        return 130
    except RuntimeError as error:  # soak: a node died or did not start
        _say(f"error: {error}")
        return 1
    result = clean(result)
    if options.output:
        path = Path(options.output)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=1) + "\n")
        _say(f"wrote {path}")
    print(json.dumps(result, allow_nan=False) if options.json else rendered)
    return 1 if result.get("errors") else 0


if __name__ == "__main__":
    sys.exit(main())
