"""Per-tick solve time over a closed-loop walk: this package's MPC, the closed-form law, preview control.

One walk per scenario (issue 5): the straight 10-step example plan
(:func:`~lipm_mpc_ros.footsteps.walking_plan`, the same footsteps and times as
``config/plans/straight.yaml``) in closed loop on the simulated robot of
:func:`~lipm_mpc_ros.simulation.simulate_walk` (exact LIPM, true ZMP measured,
no noise), driven by this package's MPC. Scenarios share the plan, the cost and
the constraints (the :class:`~lipm_mpc_ros.settings.ControllerSettings`
defaults, i.e. ``config/lipm_mpc.yaml``) and differ only in the horizon grid:

* S1: T = 0.1 s, N = 16; S2: T = 0.05 s, N = 32; S3: T = 0.01 s, N = 160
  (1.6 s each), control period 0.01 s.

At every control tick the three controllers below are called one after the
other on the same measurement (CoM position, velocity, true ZMP), each timed
with :func:`time.perf_counter` around its own call, so the three timings share
the process, the load of the moment and the tick's inputs. Ours and the closed
form take turns going first (the first call after the simulator meets colder
caches: 2.5-3.2× against 2.2-2.5× swapped, in one run). Only the MPC's
command drives the robot.

What is inside each timing:

* ``ours``: :meth:`WalkingController.step <lipm_mpc_ros.controller.WalkingController.step>`
  with ``method = proxqp``, as the node calls it: the state estimate (CoM
  acceleration from the ZMP), reference sampling, polygon half-planes, the
  cost gradient, the unconstrained optimum and its constraint check, and on
  the ticks where it violates a constraint the warm-started ProxQP solve and
  the candidate comparison; then the predicted states and ZMP over the
  horizon and the :class:`~lipm_mpc_ros.solution.Solution`. (Not inside: ROS
  message conversion, publishing.) Its part in
  :meth:`WalkingController.solve <lipm_mpc_ros.controller.WalkingController.solve>`
  (the MPC on the estimated state) is timed too (``ours.solve_only``): the
  rest of ``ours`` is the state estimate and the latency identification.
  The ticks that ran a fit of the latency (every fifth at 100 Hz, see
  :mod:`~lipm_mpc_ros.measurement_latency`) are reported apart too
  (``ours.latency_fit_ticks_only``, ``ours.ticks_without_fit``).
* ``closed_form``: :class:`ClosedFormLaw`, the unconstrained optimum's first
  jerk as one precomputed gain, ``jerk = K_x X0 + K_z z* + K_v c'* + K_c c* +
  K_ξ ξ*_N``: the same state estimate, the same reference sampling
  (:func:`~lipm_mpc_ros.horizon.sample_references`) and the gain products.
  Nothing else: no constraint check, no prediction. It is the lower bound of
  any controller that tracks these references with this cost.
* ``preview``: :class:`~lipm_mpc_ros.controller.WalkingController` with
  ``method = preview`` (Kajita 2003): the state estimate, the ZMP reference
  over the preview window (N T), the integral and gain products.

The states of the walk are recorded for the peers of :mod:`.peers`, which are
timed afterwards on the same ticks.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..controller import WalkingController
from ..footsteps import FootstepPlan, walking_plan
from ..horizon import sample_references, walking_horizon
from ..model import LipmModel
from ..mpc import condensed_cost
from ..settings import ControllerSettings
from ..simulation import Push, RobotOptions, WalkResult, simulate_walk
from ..solution import Solution
from ..timeline import Timeline

#: Scenario name → (sampling period T in s, horizon steps N).
SCENARIOS: dict[str, tuple[float, int]] = {"S1": (0.1, 16), "S2": (0.05, 32), "S3": (0.01, 160)}
#: Control period of the scenarios, in s (the node's default).
CONTROL_PERIOD: float = 0.01
#: Simulated time of a quick walk, in s from the plan's start (the full walk lasts until 3 s
#: after the last touchdown: 12 s, 1201 ticks). 5 s cover the weight shift and five steps.
QUICK_DURATION: float = 5.0


def benchmark_plan() -> FootstepPlan:
    """The plan of every scenario: the straight 10-step example (``config/plans/straight.yaml``)."""
    return walking_plan()


def scenario_settings(sampling_period: float, horizon_steps: int, control_period: float = CONTROL_PERIOD,
                      base: ControllerSettings | None = None) -> ControllerSettings:
    """The default settings with the horizon grid of a scenario (``method = proxqp``)."""
    base = base or ControllerSettings()
    return dataclasses.replace(base, sampling_period=sampling_period, horizon_steps=horizon_steps,
                               control_period=control_period, method="proxqp")


def time_stats(seconds: np.ndarray | list[float]) -> dict:
    """Median, p99 and max of per-tick times given in s, as µs, with the tick count."""
    values = np.asarray(seconds, dtype=float) * 1e6
    if len(values) == 0:
        return {"median_us": None, "p99_us": None, "max_us": None, "ticks": 0}
    return {"median_us": round(float(np.median(values)), 2), "p99_us": round(float(np.percentile(values, 99)), 2),
            "max_us": round(float(values.max()), 2), "ticks": int(len(values))}


class ClosedFormLaw:
    """The unconstrained MPC optimum's first jerk as one precomputed linear law.

    With the condensed cost ``½ Uᵀ H U + gᵀ U`` and ``g = G_x X0 - G_z z* -
    G_v c'* - G_c c* - g_ξ ξ*_N`` (:func:`~lipm_mpc_ros.mpc.condensed_cost`, the
    cost of :class:`~lipm_mpc_ros.mpc.WalkingMpc`), the optimum is ``U = -H⁻¹ g``
    and its first jerk ``r·g`` with ``r`` the first row of ``-H⁻¹``: one gain
    per input, computed once. Per tick (:meth:`step`, what is timed): the state
    estimate, the references at the horizon's samples and five small products.
    It equals the MPC's command whenever the unconstrained optimum meets every
    constraint (checked by :func:`walk`).
    """

    def __init__(self, settings: ControllerSettings, timeline: Timeline) -> None:
        s = settings
        self.model = LipmModel(s.com_height, s.gravity)
        self.horizon = walking_horizon(s.sampling_period, s.horizon_steps, s.control_period)
        cost = condensed_cost(self.horizon, self.model, s)
        row = -np.linalg.solve(cost.hessian, np.eye(len(cost.hessian))[0])  # first row of -H⁻¹ (H symmetric)
        self.k_state = row @ cost.state_gradient        # (3,)
        self.k_zmp = -row @ cost.zmp_gradient           # (N,)
        self.k_velocity = -row @ cost.velocity_gradient
        self.k_position = -row @ cost.position_gradient
        self.k_dcm = -float(row @ cost.dcm_gradient)
        self.sample_offsets = self.horizon.offsets[self.horizon.samples]
        self.timeline = timeline

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray, zmp: np.ndarray) -> np.ndarray:
        """The jerk (2,) to apply at ``t`` for the measured CoM, velocity and ZMP."""
        acceleration = self.model.acceleration_from_zmp(com, zmp)
        state = np.vstack([com, velocity, acceleration])
        refs = sample_references(self.timeline, t + self.sample_offsets)
        return (self.k_state @ state + self.k_zmp @ refs.zmp + self.k_velocity @ refs.com_velocity
                + self.k_position @ refs.com + self.k_dcm * refs.dcm_final)


@dataclass
class Tick:
    """What the MPC saw and did at one tick (for the peers)."""

    t: float
    state: np.ndarray      # (3, 2) the state the controller used
    jerks: np.ndarray      # (n, 2) the applied plan
    source: str
    margin: float          # ZMP margin the plan keeps (the MPC may relieve zmp_margin on infeasible ticks)


@dataclass
class WalkTimes:
    """Per-tick times (s) of one walk and what the peers need to replay it."""

    settings: ControllerSettings
    plan: FootstepPlan
    timeline: Timeline
    ours: list[float] = field(default_factory=list)
    ours_solve: list[float] = field(default_factory=list)  # the part of ours in WalkingController.solve
    ours_fitted: list[bool] = field(default_factory=list)  # whether ours' tick ran a fit of the latency
    closed_form: list[float] = field(default_factory=list)
    preview: list[float] = field(default_factory=list)
    ticks: list[Tick] = field(default_factory=list)
    closed_form_mismatch: float = 0.0  # worst |closed-form jerk - MPC jerk| on unconstrained ticks, m/s³
    result: WalkResult | None = None
    extra: dict[str, list[float]] = field(default_factory=dict)  # other controllers timed on the same inputs
    extra_sources: dict[str, list[str]] = field(default_factory=dict)

    @property
    def qp_mask(self) -> np.ndarray:
        return np.array([tick.source != "unconstrained" for tick in self.ticks])

    def summary(self) -> dict:
        """The scenario's own entries: ``ours``, ``closed_form``, ``preview`` (µs) and walk facts."""
        qp = self.qp_mask
        ours = time_stats(self.ours)
        ours["qp_ticks"] = int(qp.sum())
        ours["fallbacks"] = int(sum(tick.source.startswith("fallback") for tick in self.ticks))
        ours["qp_ticks_only"] = time_stats(np.asarray(self.ours)[qp]) if qp.any() else None
        ours["unconstrained_ticks_only"] = time_stats(np.asarray(self.ours)[~qp])
        # What the median tick holds: the ticks that ran a fit of the measurement latency (every fifth) and the others.
        fitted = np.asarray(self.ours_fitted, dtype=bool)
        if len(fitted) == len(self.ours):
            ours["latency_fit_ticks_only"] = time_stats(np.asarray(self.ours)[fitted]) if fitted.any() else None
            ours["ticks_without_fit"] = time_stats(np.asarray(self.ours)[~fitted])
        closed = time_stats(self.closed_form)
        # The MPC's own part of ours (WalkingController.solve: the solver on the estimated state), the rest being
        # the state estimate and the latency identification: both against the closed form of the same run.
        solve = ours["solve_only"] = time_stats(self.ours_solve)
        if solve["ticks"] and closed["median_us"]:
            solve["over_closed_form"] = round(solve["median_us"] / closed["median_us"], 3)
            solve["rest_over_closed_form"] = round((ours["median_us"] - solve["median_us"]) / closed["median_us"], 3)
        closed["max_jerk_mismatch_vs_ours"] = float(self.closed_form_mismatch)
        s = self.settings
        walk = {"T_s": s.sampling_period, "N": s.horizon_steps, "control_period_s": s.control_period,
                "intervals": int(walking_horizon(s.sampling_period, s.horizon_steps, s.control_period).steps),
                "ticks": len(self.ticks)}
        if self.result is not None:
            # completed: ended standing on the final stance (only a whole walk can).
            walk.update(completed=self.result.completed, max_zmp_violation_m=self.result.max_zmp_violation,
                        simulated_s=round(float(self.result.time[-1] - self.result.time[0]), 3))
        out = {"ours": ours, "closed_form": closed, "preview": time_stats(self.preview), "walk": walk}
        for name, times in self.extra.items():
            entry = time_stats(times)
            entry["qp_ticks_only"] = time_stats(np.asarray(times)[qp]) if qp.any() else None
            sources = self.extra_sources[name]
            entry["fallbacks"] = int(sum(source.startswith("fallback") for source in sources))
            out[name] = entry
        return out


class _TimedController(WalkingController):
    """The MPC driving the walk; at each tick it also times the closed form and preview on the same inputs."""

    def __init__(self, settings: ControllerSettings, record: WalkTimes, closed_form: ClosedFormLaw,
                 preview: WalkingController, others: bool, extra: dict[str, WalkingController]) -> None:
        super().__init__(settings)
        self._record, self._closed_form, self._preview, self._others = record, closed_form, preview, others
        self._extra = extra
        for name in extra:
            record.extra[name], record.extra_sources[name] = [], []

    def solve(self, t: float, state: np.ndarray) -> Solution:
        start = time.perf_counter()  # (inside ours' timing: two clock reads and an append, about 0.3 µs)
        solution = WalkingController.solve(self, t, state)  # (without super()'s lookup inside the timing)
        self._record.ours_solve.append(time.perf_counter() - start)
        return solution

    def step(self, t: float, com: np.ndarray, velocity: np.ndarray, zmp: np.ndarray | None = None,
             **stamps) -> Solution:
        record = self._record
        if zmp is None:  # the benchmark robot always measures its ZMP
            raise RuntimeError("benchmark walk without a measured ZMP")

        def closed_form() -> np.ndarray:
            start = time.perf_counter()
            jerk = self._closed_form.step(t, com, velocity, zmp)
            record.closed_form.append(time.perf_counter() - start)
            return jerk

        # Every other tick the closed form goes first: the first call after the simulator meets colder caches.
        closed_first = self._others and len(record.ours) % 2 == 1
        if closed_first:
            jerk = closed_form()
        fits = self.latency.fits
        start = time.perf_counter()
        # (the measurements' stamp, as simulate_walk gives it; no super() lookup inside the timing)
        solution = WalkingController.step(self, t, com, velocity, zmp, **stamps)
        record.ours.append(time.perf_counter() - start)
        record.ours_fitted.append(self.latency.fits != fits)
        state = np.vstack([com, velocity, self.model.acceleration_from_zmp(com, zmp)])
        margin = float(getattr(solution, "margin", np.nan))
        if not np.isfinite(margin):
            margin = self.settings.zmp_margin
        record.ticks.append(Tick(t, state, np.array(solution.jerks, dtype=float), solution.source, margin))
        if self._others:
            if not closed_first:
                jerk = closed_form()
            if solution.source == "unconstrained":
                record.closed_form_mismatch = max(record.closed_form_mismatch,
                                                  float(np.abs(jerk - solution.jerk).max()))
            start = time.perf_counter()
            self._preview.step(t, com, velocity, zmp)
            record.preview.append(time.perf_counter() - start)
        for name, controller in self._extra.items():
            start = time.perf_counter()
            other = controller.step(t, com, velocity, zmp)
            record.extra[name].append(time.perf_counter() - start)
            record.extra_sources[name].append(other.source)
        return solution


def walk(settings: ControllerSettings, duration: float | None = None, others: bool = True,
         plan: FootstepPlan | None = None, pushes: tuple[Push, ...] = (),
         extra: dict[str, ControllerSettings] | None = None) -> WalkTimes:
    """Walk :func:`benchmark_plan` in closed loop with the MPC, timing it (and the baselines if ``others``).

    Args:
        settings: The MPC's settings (``method = proxqp``).
        duration: Simulated time from the plan's start (default: the whole walk and 3 s standing).
        others: Also time :class:`ClosedFormLaw` and preview control at every tick.
        pushes: CoM velocity changes of the simulated robot.
        extra: More controllers (name → settings) timed at every tick on the same inputs
            (they do not drive the robot).
    """
    plan = plan or benchmark_plan()
    if settings.method != "proxqp":
        raise ValueError("the benchmark walk is driven by the MPC (method proxqp)")
    timeline = WalkingController(settings).check_plan(plan)
    record = WalkTimes(settings, plan, timeline)
    preview = WalkingController(dataclasses.replace(settings, method="preview"))
    preview.set_plan(plan)
    controllers = {}
    for name, other in (extra or {}).items():
        controllers[name] = WalkingController(other)
        controllers[name].set_plan(plan)
    controller = _TimedController(settings, record, ClosedFormLaw(settings, timeline), preview, others, controllers)
    record.result = simulate_walk(plan, settings, RobotOptions(pushes=tuple(pushes)), duration=duration,
                                  controller=controller)
    return record


def scenario_walk(name: str, quick: bool = False) -> WalkTimes:
    """The walk of scenario ``name`` (``S1``, ``S2``, ``S3``)."""
    T, N = SCENARIOS[name]
    return walk(scenario_settings(T, N), duration=QUICK_DURATION if quick else None)


#: The pushed walk: a lateral (outwards, -y) CoM velocity change at mid single support of
#: step 5 (5.45 s, as ``bench push``), within what the MPC survives (0.168 m/s measured).
PUSH_TIME: float = 5.45
PUSH_VELOCITY: tuple[float, float] = (0.0, -0.12)
#: Simulated time of the pushed walk: until the walk has settled after the push.
PUSHED_DURATION: float = 8.0


def pushed_walk(name: str) -> WalkTimes:
    """Scenario ``name`` with :data:`PUSH_VELOCITY` at :data:`PUSH_TIME`: ticks that need the QP.

    The MPC drives the robot; the same MPC with ``solver = daqp`` (cold daqp
    inside the same tick logic) is timed on the same inputs as ``ours_solver_daqp``.
    """
    from ..qp_solvers import daqp_available

    T, N = SCENARIOS[name]
    settings = scenario_settings(T, N)
    extra = {"ours_solver_daqp": dataclasses.replace(settings, solver="daqp")} if daqp_available() else {}
    return walk(settings, duration=PUSHED_DURATION, others=False,
                pushes=(Push(PUSH_TIME, *PUSH_VELOCITY),), extra=extra)
