"""``bench tick``: the CPU time of the fixed-footstep MPC's tick, as ratios to its condensed law's product (issue 20).

Per case (the straight example plan, :func:`~lipm_mpc_ros.footsteps.walking_plan`,
the default settings, i.e. scenario S1):

* ``nominal``: the unpushed walk (most ticks need no QP);
* ``pushed``: a lateral push of :data:`PUSH` (as ``bench scenarios``' pushed walk);
* ``jerk_limit 10``, ``com_acceleration_limit 0.8``: the unpushed walk with that bound (most ticks need the QP);
* ``stepping``: ``step_adjustment`` on, an inward push of :data:`STEPPING_PUSH` (the stepping MPC,
  :class:`~lipm_mpc_ros.stepping_mpc.SteppingMpc`: its QP ticks are the fixed MPC's and the stepping QP's).

Each walk is first recorded (:func:`~lipm_mpc_ros.simulation.simulate_walk`)
with a ``solver_time_budget`` of :data:`RECORD_BUDGET` s, so that no solve is
cut short: the states the MPC was given are the same on every machine and
load. They are then replayed on a fresh :class:`~lipm_mpc_ros.mpc.WalkingMpc` (the ``stepping`` case: a
:class:`~lipm_mpc_ros.stepping_mpc.SteppingMpc`) (same budget, so the same warm starts and paths), and once
more with the ProxQP working sets alone (``hot_daqp=False``: the comparison in the same run, ``working_sets``
and ``qp_p99_vs_working_sets``), each tick timed with
:func:`time.process_time_ns` (CPU time of this process: what the machine's load
steals is not counted), from ``solve``'s call to its return (constraint points,
references, the unconstrained plan and its check, the QP where needed, the
candidate checks, the :class:`~lipm_mpc_ros.solution.Solution`; not the state
estimator nor ROS). Before each tick the bare product of the condensed law,
``U* = K v`` (:attr:`~lipm_mpc_ros.mpc.WalkingMpc.condensed_law`, (n, 3 + 3N)
times (3 + 3N, 2)), is timed :data:`PRODUCT_REPEATS` times in a row (their mean),
so that both share the moment's load; ``product_us`` is the median of those.
The walk is replayed :data:`REPEATS` times (each on a fresh MPC: the same
solves) and each tick counts with its least time over them (the product too):
that leaves out most of what other processes cost it (caches, the other
hyperthread), not what the tick itself costs.

Per case: ``ticks``, ``qp_ticks``, ``fallbacks`` (of the replay),
``nominal_us`` (ticks without QP) and ``qp_us`` (ticks with it): median, p99,
max in µs of CPU; ``ratios``: ``nominal_median``, ``qp_median``, ``qp_p99``
over ``product_us``. Issue 20's targets: ``nominal`` median ≤ 30×, ``pushed``
QP p99 ≤ 350× (1 ms), the bounded cases' QP p99 ≤ 2 ms, ``stepping`` QP p99 ≤ 550× (1.5 ms). Nothing
asserts on them.

Run: ``bench [--json] [--quick] tick`` (``--quick``: the first :data:`QUICK_DURATION` s of each walk
after the plan's start, the push included, replayed once).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..controller import WalkingController
from ..footsteps import walking_plan
from ..mpc import WalkingMpc
from ..settings import ControllerSettings
from ..simulation import Push, RobotOptions, simulate_walk
from ..stepping_mpc import SteppingMpc

#: The lateral push of the ``pushed`` case: CoM velocity change (m/s) at 5.45 s, mid single support of
#: step 5 (``bench scenarios``' pushed walk).
PUSH: Push = Push(5.45, 0.0, -0.12)
#: The inward push of the ``stepping`` case (issue 20 item 1: 0.3 m/s at 5.45 s; the fixed footsteps lose it).
STEPPING_PUSH: Push = Push(5.45, 0.0, 0.3)
#: Case name → (settings changed from the defaults, pushes).
CASES: dict[str, tuple[dict, tuple[Push, ...]]] = {
    "nominal": ({}, ()),
    "pushed": ({}, (PUSH,)),
    "jerk_limit 10": ({"jerk_limit": 10.0}, ()),
    "com_acceleration_limit 0.8": ({"com_acceleration_limit": 0.8}, ()),
    "stepping": ({"step_adjustment": True}, (STEPPING_PUSH,)),
}
#: ``solver_time_budget`` of the recording and the replay, in s: no solve is cut short.
RECORD_BUDGET: float = 1.0
#: Bare products timed before each tick (their mean is that tick's product time).
PRODUCT_REPEATS: int = 8
#: Replays of each walk (each tick's least time counts; --quick: 1).
REPEATS: int = 3
#: Simulated time of a walk (s from the plan's start): the whole walk, or --quick.
DURATION: float | None = None
QUICK_DURATION: float = 6.5


def record(settings: ControllerSettings, pushes: tuple[Push, ...] = (), duration: float | None = None):
    """The walk's MPC inputs: ``(timeline, [(t, state (3, 2)), ...])`` of every tick (closed loop)."""
    controller = WalkingController(settings)
    mpc, ticks = controller.solver, []
    solve = mpc.solve

    def recorded(t, state, timeline):
        ticks.append((t, np.array(state, dtype=float)))
        return solve(t, state, timeline)

    mpc.solve = recorded
    simulate_walk(walking_plan(), robot=RobotOptions(pushes=pushes), duration=duration, controller=controller)
    return controller.timeline, ticks


def _stats(values: np.ndarray) -> dict | None:
    if len(values) == 0:
        return None
    return {"median": round(float(np.median(values)), 2), "p99": round(float(np.percentile(values, 99)), 2),
            "max": round(float(values.max()), 2), "ticks": int(len(values))}


def replay(settings: ControllerSettings, timeline, ticks, repeats: int = 1, hot_daqp: bool = True) -> dict:
    """Time every tick of a recorded walk on a fresh MPC, interleaved with the bare law product (see module doc).

    ``hot_daqp``: the MPCs' default (daqp hot-started first, where installed); False: the ProxQP working sets
    alone (the solver of session 6), for the comparison in the same run.

    ``repeats``: replays of the whole walk (each on a fresh MPC: the same solves); each tick's figure is its
    least time over them (the product's too), which leaves out most of what other processes cost it (caches,
    the other hyperthread).
    """
    clock = time.process_time_ns
    tick_ns = np.full(len(ticks), np.inf)
    product_ns = np.full(len(ticks), np.inf)
    for _ in range(repeats):
        mpc = (SteppingMpc if settings.step_adjustment else WalkingMpc)(settings, hot_daqp=hot_daqp)
        law = getattr(mpc, "fixed", mpc).condensed_law  # the stepping MPC's fixed-footstep one
        inputs = np.random.default_rng(0).standard_normal((law.shape[1], 2))
        qp, fallbacks = [], 0
        for k, (t, state) in enumerate(ticks):
            start = clock()
            for _ in range(PRODUCT_REPEATS):
                law @ inputs
            middle = clock()
            solution = mpc.solve(t, state, timeline)
            end = clock()
            product_ns[k] = min(product_ns[k], (middle - start) / PRODUCT_REPEATS)
            tick_ns[k] = min(tick_ns[k], end - middle)
            qp.append(solution.source != "unconstrained")
            fallbacks += solution.fallback
    tick_us, qp = tick_ns * 1e-3, np.array(qp, dtype=bool)
    product = float(np.median(product_ns)) * 1e-3
    nominal, solved = _stats(tick_us[~qp]), _stats(tick_us[qp])

    def ratio(entry, key):
        return None if entry is None else round(entry[key] / product, 1)

    return {"ticks": len(ticks), "qp_ticks": int(qp.sum()), "fallbacks": int(fallbacks), "repeats": repeats,
            "product_us": round(product, 3), "law_shape": list(law.shape), "nominal_us": nominal, "qp_us": solved,
            "ratios": {"nominal_median": ratio(nominal, "median"), "qp_median": ratio(solved, "median"),
                       "qp_p99": ratio(solved, "p99")}}


def measure(quick: bool = False, cases: dict | None = None, repeats: int | None = None,
            progress=lambda line: None, compare: bool = True) -> dict:
    """Every case of :data:`CASES` (or ``cases``): recorded, then replayed ``repeats`` times (default
    :data:`REPEATS`, quick 1; see :func:`replay`). ``compare``: also replayed with the ProxQP working sets
    alone (``working_sets``: their product, QP times and ratios; ``qp_p99_vs_working_sets``: the QP p99 with
    daqp first over theirs, both in this run)."""
    repeats = repeats or (1 if quick else REPEATS)
    out = {}
    for name, (changes, pushes) in (cases or CASES).items():
        settings = dataclasses.replace(ControllerSettings(), solver_time_budget=RECORD_BUDGET, **changes)
        started = time.perf_counter()
        timeline, ticks = record(settings, pushes, QUICK_DURATION if quick else DURATION)
        out[name] = replay(settings, timeline, ticks, repeats)
        r = out[name]
        if compare:
            alone = replay(settings, timeline, ticks, repeats, hot_daqp=False)
            r["working_sets"] = {key: alone[key] for key in ("product_us", "qp_us", "ratios", "fallbacks")}
            r["qp_p99_vs_working_sets"] = (None if not (r["qp_us"] and alone["qp_us"])
                                           else round(r["qp_us"]["p99"] / alone["qp_us"]["p99"], 3))
        progress(f"tick {name}: {r['ticks']} ticks ({r['qp_ticks']} QP), product {r['product_us']} us, "
                 f"ratios {r['ratios']} ({time.perf_counter() - started:.1f} s)")
    return out


def table(result: dict) -> str:
    """Text table of :func:`measure`'s result."""
    lines = ["case                          ticks  QP   product us  nominal us med/p99   QP us med/p99/max"
             "        ratios nominal/QP med/QP p99   working sets alone: QP us med/p99, p99 ratio"]
    for name, r in result.items():
        n, q, k = r["nominal_us"] or {}, r["qp_us"] or {}, r["ratios"]
        lines.append(f"{name:29s} {r['ticks']:5d} {r['qp_ticks']:4d} {r['product_us']:10.2f}  "
                     f"{n.get('median', 0):8.1f}/{n.get('p99', 0):7.1f}  "
                     f"{q.get('median', 0):7.0f}/{q.get('p99', 0):6.0f}"
                     f"/{q.get('max', 0):6.0f}   {k['nominal_median']}/{k['qp_median']}/{k['qp_p99']}"
                     + ("" if "working_sets" not in r else
                        f"   {(r['working_sets']['qp_us'] or {}).get('median', 0):.0f}"
                        f"/{(r['working_sets']['qp_us'] or {}).get('p99', 0):.0f}"
                        f", {r['working_sets']['ratios']['qp_p99']}"))
    return "\n".join(lines)
