"""The offline closed loop of a humanoid body: MPC → stabilizer → IK → servos → MuJoCo → measurements.

Each control tick ``t`` (``control_period``, 10 ms) of :class:`BodyLoop`:

1. **Measure** the body (MuJoCo's state at ``t``): the whole-body CoM and its
   velocity, each sole's vertical force, CoP and pose, the support polygon of
   the loaded soles.
2. **MPC**: :meth:`~lipm_mpc_ros.controller.WalkingController.step` on the
   measurement as a robot's estimator gives it (the whole-body CoM and its
   velocity, the CoP of the contact forces), the mpc node's path: the
   controller plans from its own reference pendulum pulled towards it at the
   preset's ``reference_blend``
   (:meth:`~lipm_mpc_ros.controller.WalkingController.planning_state`); the
   reference of the next tick is that state advanced by the jerk
   (:meth:`~lipm_mpc_ros.controller.WalkingController.reference_at`: the CoM
   the mpc node publishes in ``walking_trajectory``). The feet follow the plan
   as adapted (:class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`, sampled at the
   next tick, as ``walking_trajectory`` carries them).
3. **Stabilizer**: DCM feedback → desired ZMP → each sole's desired CoP, tilt
   and height offset, swing-foot tracking, the landing clearance of a descending swing.
4. **IK** (:class:`~lipm_mpc_ros.body.whole_body.WholeBodyIk`) towards the next
   tick's CoM (at the preset's height) and soles; the joint references go to
   the servos, interpolated linearly over the tick at each physics step (as a
   joint controller at 1 kHz would), with their velocity.
5. **Physics**: ``control_period / timestep`` MuJoCo steps.

The walk is judged on the body: it *fell* when its base dropped below
:data:`FALL_HEIGHT` of its standing height or tilted past :data:`FALL_TILT`
(the loop stops there); each footstep's landing is where the real sole is at
the end of the double support after its touchdown (its sole site: the footstep's point), against the plan as adapted;
the stance soles' tilt and the CoP's distance to the edge of the loaded soles
are recorded every tick. Deterministic (MuJoCo is; give the controller a large
``solver_time_budget`` for a result that does not depend on the machine).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..controller import WalkingController
from ..exceptions import LipmMpcError
from ..footsteps import FootstepPlan
from ..settings import ControllerSettings
from ..simulation import Push, Replan
from ..support_polygon import SupportPolygon, double_support, sole
from ..swing_foot import FeetTrajectory
from .model import Body
from .preset import RobotPreset
from .stabilizer import DcmStabilizer, Measurement, StabilizerSettings, stabilizer_settings
from .whole_body import SoleTarget, WholeBodyIk, WholeBodySettings, standing_configuration, whole_body_settings

#: The body fell when its base is lower than this share of its standing height, ...
FALL_HEIGHT: float = 0.6
#: ... or tilted more than this from upright, in rad.
FALL_TILT: float = 0.6
#: A sole counts as loaded (in the support polygon, for the CoP margin and its tilt) above this force, N.
LOADED_FORCE: float = 20.0
#: Seconds the servos hold the standing pose on the floor before the plan starts (the contacts settle).
SETTLE: float = 0.5


@dataclass(frozen=True)
class Landing:
    """Where a footstep's sole landed: measured at the end of the double support after its touchdown.

    Attributes:
        step: Index in the plan.
        foot: ``left`` or ``right``.
        planned: (x, y) of the footstep as adapted, m.
        landed: (x, y) of the real sole site (the centre of the preset's ``cop_region``, or of the sole), m.
        yaw_error: Real minus planned yaw, rad.
    """

    step: int
    foot: str
    planned: np.ndarray
    landed: np.ndarray
    yaw_error: float

    @property
    def error(self) -> float:
        return float(np.linalg.norm(self.landed - self.planned))


@dataclass
class BodyWalk:
    """One walk of a body (one row per control tick, world frame, SI units).

    Attributes:
        time: (n,) tick times, s (the plan's clock).
        com, com_velocity: (n, 3) measured whole-body CoM and its velocity.
        reference: (n, 2) the reference pendulum's CoM (what the MPC planned for that tick).
        zmp_reference, zmp_desired: (n, 2) the reference's ZMP and the stabilizer's desired ZMP.
        cop: (n, 2) measured CoP of the contact forces (NaN in the air).
        forces: (n, 2) vertical force on the left and right sole, N.
        soles: (n, 2, 4) left and right sole x, y, z (m) and yaw (rad), measured.
        stance_tilt: (n,) largest tilt of a loaded sole that stands (not swinging), rad.
        cop_margin: (n,) distance of the CoP inside the loaded soles' polygon (the real soles, not the controller's
            ``cop_region``), m (negative: outside; NaN: none).
        landings: One per footstep landed.
        fell_at: When it fell, s (None: it did not).
        steps_planned: Footsteps to land after the initial stance, as walked (landed or not; replans included).
        events: One mapping per ``--replan`` applied: ``t``, ``accepted``, ``admission`` and ``shift`` (s), or
            ``reason`` (rejected).
        timing: Wall time spent per stage (``mpc``, ``stabilizer``, ``ik``, ``physics``, ``total``), s, and the
            loop's CPU time (``cpu_total``, s).
    """

    preset: str
    plan: FootstepPlan
    adapted_plan: FootstepPlan
    settings: ControllerSettings
    time: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    reference: np.ndarray
    zmp_reference: np.ndarray
    zmp_desired: np.ndarray
    cop: np.ndarray
    forces: np.ndarray
    soles: np.ndarray
    stance_tilt: np.ndarray
    cop_margin: np.ndarray
    landings: list[Landing]
    fell_at: float | None
    steps_planned: int = 0
    events: list[dict] = field(default_factory=list)
    timing: dict = field(default_factory=dict)

    @property
    def fell(self) -> bool:
        return self.fell_at is not None

    @property
    def steps_walked(self) -> int:
        """Footsteps after the initial stance that landed before any fall."""
        return len(self.landings)

    @property
    def completed(self) -> bool:
        """Every footstep landed and the body did not fall."""
        return not self.fell and self.steps_walked == self.steps_planned

    @property
    def max_landing_error(self) -> float:
        return max((landing.error for landing in self.landings), default=0.0)

    @property
    def com_tracking_rms(self) -> float:
        """RMS of the measured CoM (x, y) minus the MPC's reference, m."""
        return float(np.sqrt(np.mean(np.sum((self.com[:, :2] - self.reference) ** 2, axis=1))))

    @property
    def real_time_factor(self) -> float:
        """Simulated time over the wall time of the loop (MPC + stabilizer + IK + MuJoCo)."""
        return self._simulated_over(self.timing.get("total", 0.0))

    @property
    def real_time_factor_cpu(self) -> float:
        """Simulated time over the CPU time of the loop's process: what the loop costs, without the time other
        processes took from it on a loaded machine (for a single-threaded loop the wall-time factor is at most
        this)."""
        return self._simulated_over(self.timing.get("cpu_total", 0.0))

    def _simulated_over(self, seconds: float) -> float:
        return float(len(self.time) * self.settings.control_period / seconds) if seconds > 0.0 else math.inf

    def summary(self) -> dict:
        """The walk's figures as a JSON-ready mapping."""
        margins = self.cop_margin[np.isfinite(self.cop_margin)]
        final = self.adapted_plan.final_stance_center
        return {
            "robot": self.preset,
            "completed": self.completed,
            "fell": self.fell,
            "fell_at": self.fell_at,
            "steps_walked": self.steps_walked,
            "steps_planned": self.steps_planned,
            "max_landing_error_m": self.max_landing_error,
            "max_stance_tilt_deg": math.degrees(float(np.max(self.stance_tilt, initial=0.0))),
            "cop_margin_min_m": float(margins.min()) if len(margins) else None,
            "cop_margin_median_m": float(np.median(margins)) if len(margins) else None,
            "com_tracking_rms_m": self.com_tracking_rms,
            "cop_minus_zmp_reference_rms_m": _rms(self.cop - self.zmp_reference),
            "final_com_error_m": float(np.linalg.norm(self.com[-1, :2] - final)),
            "ticks": int(len(self.time)),
            "real_time_factor": self.real_time_factor,
            "real_time_factor_cpu": self.real_time_factor_cpu,
            "wall_time_s": {k: round(v, 4) for k, v in self.timing.items() if k != "cpu_total"},
            "cpu_time_s": round(self.timing.get("cpu_total", 0.0), 4),
        }


def _rms(difference: np.ndarray) -> float:
    norms = np.linalg.norm(difference, axis=1)
    norms = norms[np.isfinite(norms)]
    return float(np.sqrt(np.mean(norms ** 2))) if len(norms) else float("nan")


class BodyLoop:
    """The closed loop of one body walking one plan, one :meth:`tick` at a time (see the module docstring).

    Args:
        plan: The footstep plan (its initial stance is where the body stands; the preset's foot spacing).
        preset: The robot.
        settings: Controller settings (default: the preset's, :meth:`RobotPreset.controller_settings`).
        stabilizer: Stabilizer gains (default: the preset's ``stabilizer`` section).
        whole_body: IK settings (default: the preset's ``whole_body`` section).
        pushes: Velocity changes of the whole body (m/s) at given times.
        body: A compiled body to reuse (its state is reset); default: built from the preset.
        replans: New plans arriving during the walk (the mid-walk format on the plan's clock): each admitted and
            spliced at the first tick at or after its time (:meth:`~lipm_mpc_ros.controller.WalkingController.admit`,
            as the mpc node and ``simulate --replan`` do), or rejected with the reason (:attr:`events`).

    Raises:
        PresetError: if the body cannot stand in the plan's initial stance at the preset's CoM height.
        PlanError: if the controller rejects the plan.
    """

    def __init__(self, plan: FootstepPlan, preset: RobotPreset, settings: ControllerSettings | None = None,
                 stabilizer: StabilizerSettings | None = None, whole_body: WholeBodySettings | None = None,
                 pushes: Sequence[Push] = (), body: Body | None = None, replans: Sequence[Replan] = ()) -> None:
        self.preset = preset
        self.plan = plan
        self.settings = settings or preset.controller_settings()
        self.body = body or Body(preset)
        self.controller = WalkingController(self.settings)
        self.controller.set_plan(plan)
        s = self.settings
        self.dt = s.control_period
        self.omega = self.controller.model.omega
        self.stabilizer = DcmStabilizer(stabilizer or stabilizer_settings(preset.stabilizer), self.omega, self.dt,
                                        (s.foot_length, s.foot_width))
        self.feet = FeetTrajectory.from_settings(s)
        self.feet.update(plan.steps[0].t, plan)
        model, data = self.body.model, self.body.data
        self.substeps = max(1, int(round(self.dt / model.opt.timestep)))
        mujoco.mj_resetData(model, data)
        first = self.feet.sample(np.array([plan.steps[0].t]))
        soles = tuple(SoleTarget(np.array([*f.position[0, :2], 0.0]), float(f.yaw[0])) for f in (first.left, first.right))
        q = standing_configuration(self.body, whole_body or whole_body_settings(preset), soles)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        self.ik = WholeBodyIk(self.body, whole_body or whole_body_settings(preset), q)
        self.q_reference = q[self.body.qpos_index].copy()
        self.body.command(self.q_reference, np.zeros(model.nu))
        for _ in range(int(round(SETTLE / model.opt.timestep))):
            mujoco.mj_step(model, data)
        self.standing_height = self.body.base_height()
        self.reference = np.zeros((3, 2))  # the MPC's reference pendulum now: what the stabilizer tracks
        self.reference[0] = (plan.steps[0].position + plan.steps[1].position) / 2.0
        #: The latest CoP of the contact forces (the stance centre before any; kept while in the air), m.
        self.last_cop = self.reference[0].copy()
        self.pushes = sorted(pushes, key=lambda p: p.t)
        self._next_push = 0
        self.t = plan.steps[0].t
        self.controller.take_over(self.t - self.dt, self.reference)  # the MPC's reference starts at the IK's CoM
        self.landings: list[Landing] = []
        self._landed_until = plan.steps[1].t  # touchdown time of the last footstep landed (the initial stance)
        self._replans = sorted(replans, key=lambda r: r.t)  # stable: same time, order given
        self._next_replan = 0
        self.events: list[dict] = []
        self.timing = {"mpc": 0.0, "stabilizer": 0.0, "ik": 0.0, "physics": 0.0}
        self.fell_at: float | None = None
        self.last: dict = {}
        self._sole_polygon: SupportPolygon | None = None  # the loaded real soles, set by measure()

    def measure(self) -> Measurement:
        """The body's measurement now."""
        body = self.body
        contacts = body.contacts()
        poses = [body.sole_pose(k) for k in range(2)]
        soles = np.array([[p[0][0], p[0][1], math.atan2(p[1][1, 0], p[1][0, 0])] for p in poses])
        forces = np.array([c.force for c in contacts])
        loaded = [sole(*soles[k], self.settings.foot_length, self.settings.foot_width)
                  for k in range(2) if forces[k] > LOADED_FORCE]
        support: SupportPolygon | None = (None if not loaded else loaded[0] if len(loaded) == 1
                                          else double_support(*loaded))
        self._sole_polygon = self.real_support(soles, forces)
        com = body.com()
        cop = body.cop(contacts)
        if cop is not None:
            self.last_cop = cop
        return Measurement(com=com[:2], velocity=body.com_velocity()[:2], forces=forces,
                           cops=np.array([c.cop for c in contacts]), soles=soles, support=support)

    def real_support(self, soles: np.ndarray, forces: np.ndarray) -> SupportPolygon | None:
        """The loaded soles' polygon with their real size (the preset's sole, not the controller's
        ``cop_region``), from the sole sites' poses (n, 3: x, y, yaw) and vertical forces (N)."""
        sole_size, offset = self.preset.sole, self.body.sole_offset
        loaded = []
        for k in range(2):
            if forces[k] > LOADED_FORCE:
                x, y, yaw = soles[k]
                c, s_ = math.cos(yaw), math.sin(yaw)
                loaded.append(sole(x + c * offset[0] - s_ * offset[1], y + s_ * offset[0] + c * offset[1], yaw,
                                   sole_size.length, sole_size.width))
        return None if not loaded else loaded[0] if len(loaded) == 1 else double_support(*loaded)

    def tick(self) -> dict:
        """One control tick from ``self.t``; returns what was measured and commanded (also :attr:`last`)."""
        body, model, data, s = self.body, self.body.model, self.body.data, self.settings
        t, dt = self.t, self.dt
        self._apply_replans(t)
        while self._next_push < len(self.pushes) and self.pushes[self._next_push].t <= t + 1e-12:
            push = self.pushes[self._next_push]
            data.qvel[0:2] += [push.vx, push.vy]  # the free joint's linear velocity: every body alike
            mujoco.mj_forward(model, data)
            self._next_push += 1
        measured = self.measure()
        com, velocity = body.com(), body.com_velocity()
        soles_now = np.array([[*body.sole_pose(k)[0], measured.soles[k, 2]] for k in range(2)])
        loaded = measured.forces > LOADED_FORCE
        cop = (loaded * measured.forces) @ np.nan_to_num(measured.cops) / measured.forces[loaded].sum() \
            if loaded.any() else None
        tilts = [body.sole_tilt(k) for k in range(2)]
        clock = time.perf_counter()
        solution = self.controller.step(t, measured.com, measured.velocity, self.last_cop, measured_at=t)
        plan = self.controller.adapted_plan
        self.feet.update(t, plan)
        feet = self.feet.sample(np.array([t, t + dt]))  # now (which foot swings) and the next tick (the targets)
        feet_next = feet.values[:, 1]
        self.timing["mpc"] += time.perf_counter() - clock
        clock = time.perf_counter()
        swinging = np.array([feet.left.swinging[0], feet.right.swinging[0]])
        swing_errors = np.array([self.ik.sole_position(k) - body.sole_pose(k)[0] for k in range(2)])
        reference = self.reference
        command = self.stabilizer.update(reference, measured, double_support=not swinging.any(),
                                         swinging=swinging, swing_errors=swing_errors)
        self.reference = self.controller.reference_at(t + dt)
        targets = tuple(SoleTarget(feet_next[k, 0, :3] + command.foot_offsets[k]
                                   + [0.0, 0.0, self._landing_lift(k, swinging[k], feet_next[k], plan, t)],
                                   float(feet_next[k, 0, 3]), *command.foot_tilts[k]) for k in range(2))
        self.timing["stabilizer"] += time.perf_counter() - clock
        clock = time.perf_counter()
        q_next, v_next = self.ik.solve(np.array([*self.reference[0], self.preset.com_height]), targets, dt)
        self.timing["ik"] += time.perf_counter() - clock
        clock = time.perf_counter()
        step = model.opt.timestep
        for j in range(self.substeps):
            body.command(self.q_reference + v_next * (j + 1) * step, v_next)
            mujoco.mj_step(model, data)
        self.q_reference = q_next
        self.timing["physics"] += time.perf_counter() - clock
        self._record_landings(t, plan)
        stance_tilt = max((tilts[k] for k in range(2) if loaded[k] and not swinging[k]), default=0.0)
        self.last = {
            "t": t, "measured": measured, "com": com, "velocity": velocity, "soles": soles_now,
            "command": command, "reference": reference,
            "zmp_reference": reference[0] - reference[2] / self.omega ** 2, "stance_tilt": stance_tilt,
            "cop": cop, "margin": (-self._sole_polygon.signed_distance(cop)
                                   if cop is not None and self._sole_polygon is not None else math.nan),
        }
        if self.body.base_height() < FALL_HEIGHT * self.standing_height or self.body.base_tilt() > FALL_TILT:
            self.fell_at = t
        self.t = t + dt
        return self.last

    def _landing_lift(self, side: int, swinging: bool, reference: np.ndarray, plan: FootstepPlan, t: float) -> float:
        """The stabilizer's landing clearance of foot ``side`` (0 left, 1 right) for its reference (3, 4) at the
        next tick, towards its next footstep in ``plan`` (as adapted), m."""
        if not swinging:
            return 0.0
        foot = "left" if side == 0 else "right"
        landing = next((step for step in plan.steps if step.foot == foot and step.t > t + 1e-9), None)
        if landing is None:
            return 0.0
        return self.stabilizer.landing_lift(float(reference[0, 2]), float(reference[1, 2]),
                                            float(np.linalg.norm(landing.position - reference[0, :2])))

    def _apply_replans(self, t: float) -> None:
        """Admit the replans due by ``t`` against the plan walked as adapted and the feet's swings."""
        while self._next_replan < len(self._replans) and self._replans[self._next_replan].t <= t + 1e-12:
            replan = self._replans[self._next_replan]
            self._next_replan += 1
            entry: dict = {"t": float(replan.t)}
            try:
                admission = self.controller.admit(replan.plan, t, None, self.feet)
                self.controller.set_plan(admission.plan, admission.timeline)
                entry.update(accepted=True, admission=admission.kind, shift=admission.shift)
            except LipmMpcError as error:
                entry.update(accepted=False, reason=" ".join(str(error).split()))
            self.events.append(entry)

    def steps_to_land(self) -> int:
        """Footsteps of the plan walked (as adapted) that have not landed yet."""
        plan = self.controller.adapted_plan
        return sum(1 for i, step in enumerate(plan.steps) if i >= 2 and step.t > self._landed_until + 1e-9)

    def _record_landings(self, t: float, plan: FootstepPlan) -> None:
        """A footstep's landing once its double support ends (the sole then bears weight); footsteps are
        identified by their touchdown time, so that a spliced plan's history is not landed twice."""
        ds = self.settings.double_support_duration
        for i, step in enumerate(plan.steps):
            if i < 2 or step.t <= self._landed_until + 1e-9:
                continue
            if step.t + ds > t + 1e-9:
                break
            self._landed_until = step.t
            side = 0 if step.foot == "left" else 1
            position, rotation = self.body.sole_pose(side)
            yaw = math.atan2(rotation[1, 0], rotation[0, 0])
            self.landings.append(Landing(step=i, foot=step.foot, planned=step.position.copy(),
                                         landed=position[:2].copy(),
                                         yaw_error=float(np.angle(np.exp(1j * (yaw - step.yaw))))))


def walk_body(plan: FootstepPlan, preset: RobotPreset, settings: ControllerSettings | None = None,
              stabilizer: StabilizerSettings | None = None, whole_body: WholeBodySettings | None = None,
              pushes: Sequence[Push] = (), duration: float | None = None, body: Body | None = None,
              on_tick: Callable[[BodyLoop], None] | None = None, replans: Sequence[Replan] = ()) -> BodyWalk:
    """Walk ``plan`` with ``preset``'s body, closed loop (:class:`BodyLoop`), until ``duration`` s after the plan's
    start (default: 2 s after its last touchdown, the replans' included) or a fall.

    Args:
        on_tick: Called after each tick with the loop (e.g. to render a frame of ``loop.body``).
    """
    clock = time.perf_counter()
    loop = BodyLoop(plan, preset, settings, stabilizer, whole_body, pushes, body, replans)
    start_up = time.perf_counter() - clock
    t0 = plan.steps[0].t
    last = max([plan.last_touchdown, *(r.plan.last_touchdown for r in replans)])
    end = t0 + (duration if duration is not None else last - t0 + 2.0)
    n = int(math.floor((end - t0) / loop.dt + 1e-9)) + 1
    rows: dict[str, list] = {k: [] for k in ("time", "com", "vel", "ref", "zref", "zd", "cop", "forces", "soles",
                                              "tilt", "margin")}
    clock, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        last = loop.tick()
        m = last["measured"]
        rows["time"].append(last["t"])
        rows["com"].append(last["com"])
        rows["vel"].append(last["velocity"])
        rows["ref"].append(last["reference"][0].copy())
        rows["zref"].append(last["zmp_reference"])
        rows["zd"].append(last["command"].zmp)
        rows["cop"].append(last["cop"] if last["cop"] is not None else np.full(2, np.nan))
        rows["forces"].append(m.forces)
        rows["soles"].append(last["soles"])
        rows["tilt"].append(last["stance_tilt"])
        rows["margin"].append(last["margin"])
        if on_tick is not None:
            on_tick(loop)
        if loop.fell_at is not None:
            break
    loop.timing["total"] = time.perf_counter() - clock
    loop.timing["cpu_total"] = time.process_time() - cpu
    loop.timing["start_up"] = start_up
    a = {k: np.array(v, dtype=float) for k, v in rows.items()}
    return BodyWalk(preset=preset.name, plan=plan, adapted_plan=loop.controller.adapted_plan, settings=loop.settings,
                    time=a["time"], com=a["com"], com_velocity=a["vel"], reference=a["ref"], zmp_reference=a["zref"],
                    zmp_desired=a["zd"], cop=a["cop"], forces=a["forces"], soles=a["soles"], stance_tilt=a["tilt"],
                    cop_margin=a["margin"], landings=loop.landings, fell_at=loop.fell_at,
                    steps_planned=len(loop.landings) + loop.steps_to_land(), events=loop.events, timing=loop.timing)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lipm_mpc_ros.body.walk --robot g1 --plan PLAN.yaml [--push T:VX:VY] [--set NAME=VALUE]``: one
    walk, its summary as JSON on stdout (exit 0; 2 on bad input)."""
    import argparse
    import json
    import sys

    import yaml

    from ..exceptions import LipmMpcError
    from ..footsteps import load_plan
    from ..simulation import parse_push
    from .preset import load_preset

    parser = argparse.ArgumentParser(prog="python -m lipm_mpc_ros.body.walk",
                                     description="Walk a footstep plan with a humanoid body in MuJoCo, closed loop.")
    parser.add_argument("--robot", required=True, help="robot preset: a name in config/robots/ or a YAML file")
    parser.add_argument("--plan", required=True, metavar="PLAN.yaml")
    parser.add_argument("--push", action="append", default=[], metavar="T:VX:VY",
                        help="add VX, VY m/s to the whole body's velocity at plan time T s (repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a controller setting (repeatable)")
    parser.add_argument("--stabilizer", action="append", default=[], metavar="NAME=VALUE",
                        help="a stabilizer setting (repeatable)")
    parser.add_argument("--duration", type=float, default=None, help="simulated time from the plan's start, s")
    args = parser.parse_args(argv)

    def values(items: list[str]) -> dict:
        out = {}
        for item in items:
            name, sep, value = item.partition("=")
            if not sep:
                raise LipmMpcError(f"{item!r}: expected NAME=VALUE")
            out[name] = yaml.safe_load(value)
        return out

    try:
        preset = load_preset(args.robot)
        plan = load_plan(args.plan)
        settings = preset.controller_settings(values=values(args.set))
        stabilizer = stabilizer_settings({**preset.stabilizer, **values(args.stabilizer)})
        pushes = [parse_push(p) for p in args.push]
        result = walk_body(plan, preset, settings, stabilizer, pushes=pushes, duration=args.duration)
    except (LipmMpcError, ValueError) as error:
        print(f"walk: error: {error}", file=sys.stderr)
        return 2
    summary = result.summary()
    summary["landings"] = [{"step": x.step, "foot": x.foot, "error_m": x.error} for x in result.landings]
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
