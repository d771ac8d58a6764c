"""The stabilizer between the MPC and the whole-body IK: DCM feedback on the measured body.

The MPC plans for a pendulum whose ZMP is whatever it commands. A body's is
not: its servos lag, its legs have mass, its soles carry forces the pendulum
does not know. Feeding the measured body straight into the MPC makes a loop
the body's lag destabilizes (issue 21's trial fell within 2 s every way; here
G1 falls at 2.7-2.8 s on config/plans/g1/straight.yaml with the controller's
``reference_blend`` at 50-1000 1/s, 1000 being the measured state itself).
As the controllers of real robots do (Caron et al.'s
lipm_walking_controller on HRP-4, after Kajita et al. 2010 and Morisawa et al.
2014; IHMC's ICP feedback), the MPC's pendulum stays a *reference* and the
loop is closed around it, each control tick:

1. **DCM feedback.** With the measured DCM ``ξ = c + ċ/ω`` (low-passed over
   ``dcm_filter``: the body's vibration modes, excited at each touchdown, stay
   out of the loop) and the reference's ``ξ_r``, the desired ZMP is
   ``z_d = z_r + k_p e + k_i ∫e``, ``e = ξ - ξ_r`` (the integral leaks). On a body
   that realizes ``z_d`` the error decays as ``exp(-ω (k_p - 1) t)``. The step
   ``z_d - z_r`` is shortened along its direction until ``z_d`` lies
   ``zmp_margin`` inside the soles on the ground.
2. **The desired ZMP on the soles** (Kajita et al.'s distributor): each loaded
   sole's desired CoP is its point nearest ``z_d``; in double support the
   weight is split so that their mean is ``z_d``.
3. **Ankle torque control** (damping control): a loaded sole tilts at
   ``ankle_admittance × F × (CoP - CoP_d)`` in its own frame: a position-
   controlled ankle yields until the sole's CoP is where it is wanted. This is
   what moves the body's ZMP; the IK's CoM target stays the MPC's reference
   (moving it instead, by an offset following the pendulum of the ZMP step,
   made G1 fall at 3.1-3.7 s for every k_p in [0.5, 3]: the servo chain rings).
4. **Foot force difference control** (Kajita et al. 2010): in double support
   the soles' heights differ by ``δ``, ``δ̇ = k_f ((F_l - F_r) - (F_l - F_r)_d)
   - δ/τ``: the swing foot is unloaded before it lifts off.
5. **Swing-foot tracking**: while a foot swings, its IK target is offset by the
   low-passed difference between where the IK puts it and where it really is
   (the stance leg's compliance lowers it by millimetres, and it would strike
   the floor early): G1's footsteps land within 1.5 mm instead of 14 mm.
   **Landing clearance** (:meth:`DcmStabilizer.landing_lift`): while a swing
   descends, its target stays ``landing_clearance`` × the horizontal distance
   still to go above the floor. A footstep moved late by a push (the MPC sees
   the push through ``reference_blend``) is otherwise reached sliding on the
   floor after an early touchdown: G1 pushed sideways at 0.35 m/s with
   stepping struck the floor 80 ms early and landed 90 mm short of the moved
   footstep; with a clearance of 0.5 the largest push towards the swing foot
   it survives with stepping goes from 0.188 to 0.338 m/s, but a 0.15 m/s
   push the other way on a 4-step walk, walked without it, then falls on the
   closing step: off by default until that is understood.
6. **The MPC's state** is not the stabilizer's: the controller plans from its
   own reference, pulled towards the measured CoM and velocity at its
   ``reference_blend`` (1/s, :meth:`~lipm_mpc_ros.controller.WalkingController.planning_state`;
   a body's preset sets it in its ``controller`` section), and the stabilizer
   tracks that reference (the CoM of ``walking_trajectory``). That is how the
   measured body feeds the MPC (a push reaches it, and reactive stepping with
   it) without closing the fast loop through it.

Measured on G1, config/plans/g1/straight.yaml (10 steps of 0.15 m): with the
defaults the CoP stays at least 4.9 mm inside the loaded soles (0 without
the stabilizer: it reaches the edge), its RMS distance to the reference ZMP
is 20 mm (55 mm without), the stance soles tilt at most 0.3° (1.0°).

With the LIPM robot (a body that realizes its ZMP at once), ``e`` decays at
``ω (k_p - 1)`` (test/test_body_stabilizer.py).

ROS-free and MuJoCo-free: vectors in the world frame, in m, m/s, N; time in s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..settings import checked_replace, setting
from ..support_polygon import SupportPolygon


@dataclass(frozen=True)
class StabilizerSettings:
    """Gains of :class:`DcmStabilizer` (a preset's ``stabilizer`` section overrides them)."""

    dcm_gain: float = setting(
        2.0, "k_p: the desired ZMP moves k_p × the DCM error from the reference ZMP. Above 1 the error decays at"
        " omega (k_p - 1) on a body that realizes its ZMP (pushed at mid single support, G1 fell with 0 and not with 2)", "", 0.0, 20.0)
    dcm_filter: float = setting(
        0.05, "Time constant of the low-pass on the measured DCM error: the body's own vibration modes (a few Hz,"
        " excited at each touchdown) stay out of the loop (0: unfiltered)", "s", 0.0, 1.0)
    dcm_integral_gain: float = setting(
        0.0, "k_i: the desired ZMP also moves k_i × the leaky time integral of the DCM error: it removes a steady"
        " DCM offset (a body whose ZMP is biased)", "1/s", 0.0, 100.0)
    dcm_integral_leak: float = setting(
        1.0, "Time constant of the integral's leak (it forgets older errors)", "s", 0.01, 100.0)
    zmp_margin: float = setting(
        0.01, "The desired ZMP, and each sole's desired CoP, stay this far inside the soles", "m", 0.0, 0.1)
    ankle_admittance: float = setting(
        0.002, "Ankle torque control: rate of a loaded sole's tilt per N·m of ankle torque error (force times CoP"
        " minus desired CoP); with ankle servos of stiffness K it closes at about K × this rad/s (G1: 16 rad/s;"
        " 0: off)", "rad/(N m s)", 0.0, 1.0)
    ankle_leak: float = setting(
        0.5, "Time constant with which a sole's tilt returns to flat", "s", 0.01, 100.0)
    max_foot_tilt: float = setting(
        0.1, "Bound on each sole's tilt (roll and pitch) of the ankle torque control", "rad", 0.0, 0.5)
    force_difference_gain: float = setting(
        1e-4, "k_f: rate of the soles' height difference per N of force-difference error in double support"
        " (0: off). Stiff legs (~1e5 N/m) need millimetres; much above 2e-4 the loop rings", "m/(N s)", 0.0, 0.01)
    force_difference_leak: float = setting(
        0.1, "Time constant with which the soles' height difference returns to 0", "s", 0.01, 10.0)
    max_foot_offset: float = setting(
        0.01, "Bound on each sole's height offset of the force difference control", "m", 0.0, 0.1)
    swing_tracking: float = setting(
        0.03, "Time constant of the swing-foot tracking: a swinging foot's IK target is offset by the low-passed"
        " difference between the IK's foot and the real one (0: off)", "s", 0.0, 1.0)
    swing_release: float = setting(
        0.2, "Time constant with which a landed foot's swing offset returns to 0", "s", 0.01, 10.0)
    swing_release_height: float = setting(
        0.0, "Time constant with which a landed foot's swing offset returns to 0 in height (0: swing_release). The"
        " floor now sets the sole's height: an offset left above it holds the landed sole off its load (G1's catch"
        " step, walking backward pushed 0.49 m/s against the walk, bore 0 N for 60 ms of its double support and the"
        " DCM ran 6 cm sideways; G1's preset: 0.1). Horizontally the offset keeps swing_release: released within"
        " 0.05 s there too, the loaded sole slid (3 cm landing errors, fixed footsteps pushed 0.42 m/s forward)",
        "s", 0.0, 10.0)
    landing_clearance: float = setting(
        0.0, "While a swing foot descends, its IK target stays at least this many m above the floor per m of"
        " horizontal distance still to go to its landing (a footstep moved late, by a push, is reached in the air,"
        " not dragged along the floor after an early touchdown). Off by default: at 0.5, G1 pushed towards its"
        " swing foot with stepping survives 0.338 m/s (0.188 without), but falls on the closing step of a 4-step"
        " walk pushed 0.15 m/s the other way, which it walks without (0: off)", "", 0.0, 10.0)
    max_landing_clearance: float = setting(
        0.03, "The landing clearance's largest height above the floor", "m", 0.0, 0.2)


def stabilizer_settings(values: Mapping[str, Any]) -> StabilizerSettings:
    """:class:`StabilizerSettings` with ``values`` over the defaults.

    Raises:
        SettingsError: on an unknown name or a rejected value.
    """
    return checked_replace(StabilizerSettings(), values)


@dataclass(frozen=True)
class Measurement:
    """What the body measured at a tick (world frame).

    Attributes:
        com: CoM position (2,), m.
        velocity: CoM velocity (2,), m/s.
        forces: Vertical force on the left and right sole (2,), N.
        cops: (2, 2) centre of pressure of each sole's forces, m (NaN where unloaded).
        soles: (2, 3) each sole's centre x, y (m) and yaw (rad).
        support: Polygon of the soles on the ground (None in the air).
    """

    com: np.ndarray
    velocity: np.ndarray
    forces: np.ndarray
    cops: np.ndarray
    soles: np.ndarray
    support: SupportPolygon | None


@dataclass(frozen=True)
class Command:
    """The stabilizer's output for the tick.

    Attributes:
        zmp: Desired ZMP (2,), m.
        dcm_error: Measured (filtered) minus reference DCM (2,), m.
        cops: (2, 2) each sole's desired CoP, m.
        foot_offsets: (2, 3) offsets of the left and right soles' IK targets, m (force difference control in z,
            swing-foot tracking).
        foot_tilts: (2, 2) roll and pitch of the left and right soles about their own axes, rad.
    """

    zmp: np.ndarray
    dcm_error: np.ndarray
    cops: np.ndarray
    foot_offsets: np.ndarray
    foot_tilts: np.ndarray


#: A sole bears weight above this vertical force, N.
LOADED: float = 5.0


class DcmStabilizer:
    """The stabilizer (see the module docstring).

    Args:
        settings: The gains.
        omega: The pendulum's ``sqrt(g / h)``, in 1/s.
        dt: The control period, in s.
        sole_size: Length and width of a sole, m.
    """

    def __init__(self, settings: StabilizerSettings, omega: float, dt: float,
                 sole_size: tuple[float, float]) -> None:
        self.settings = settings
        self.omega = float(omega)
        self.dt = float(dt)
        self.half_sole = np.array(sole_size, dtype=float) / 2.0
        self.reset()

    def reset(self) -> None:
        """Forget the filter, the integral, the offsets and the tilts."""
        self.error = np.zeros(2)            # filtered DCM error, m
        self.integral = np.zeros(2)         # leaky integral of the DCM error, m·s
        self.height_difference = 0.0        # left minus right sole height offset, m
        self.tilts = np.zeros((2, 2))       # roll, pitch of each sole, rad
        self.swing_offsets = np.zeros((2, 3))

    def update(self, reference: np.ndarray, measured: Measurement, double_support: bool,
               swinging: np.ndarray | None = None, swing_errors: np.ndarray | None = None) -> Command:
        """One tick from the reference state ``[c, ċ, c̈]`` (3, 2) and the measurement at the tick's start.

        Args:
            reference: The reference pendulum's state (3, 2) now.
            measured: The body's measurement now.
            double_support: Whether both soles are planned on the ground now.
            swinging: (2,) whether each foot is in a swing (the feet's references).
            swing_errors: (2, 3) where the IK puts each sole minus where it really is, m.
        """
        s, w, dt = self.settings, self.omega, self.dt
        reference_zmp = reference[0] - reference[2] / (w * w)
        raw = (measured.com + measured.velocity / w) - (reference[0] + reference[1] / w)
        self.error = self.error + _blend(dt, s.dcm_filter) * (raw - self.error)
        self.integral = math.exp(-dt / s.dcm_integral_leak) * self.integral + dt * self.error
        zmp = self.desired_zmp(reference_zmp, self.error, measured.support)
        cops, share = self.distribute(zmp, measured.soles)
        loaded = measured.forces > LOADED
        self._force_difference(measured, share, double_support and bool(loaded.all()))
        self._ankles(measured, cops, loaded)
        self._swing(swinging, swing_errors, loaded)
        offsets = self.swing_offsets.copy()
        offsets[:, 2] += np.array([0.5, -0.5]) * self.height_difference
        return Command(zmp=zmp, dcm_error=self.error.copy(), cops=cops, foot_offsets=offsets,
                       foot_tilts=self.tilts.copy())

    def desired_zmp(self, reference_zmp: np.ndarray, error: np.ndarray, support: SupportPolygon | None) -> np.ndarray:
        """``z_r + k_p e + k_i ∫e``, shortened along its step to stay ``zmp_margin`` inside ``support``."""
        s = self.settings
        step = s.dcm_gain * error + s.dcm_integral_gain * self.integral
        if support is None:
            return reference_zmp + step
        normals = support.normals  # (a property computed on each access)
        room = support.offsets - s.zmp_margin - normals @ reference_zmp  # >= 0 where z_r is inside
        rate = normals @ step
        scale = 1.0
        for r, q in zip(room, rate):
            if q > 1e-12:
                scale = min(scale, max(r, 0.0) / q)
        return reference_zmp + scale * step

    def distribute(self, zmp: np.ndarray, soles: np.ndarray) -> tuple[np.ndarray, float]:
        """Each sole's desired CoP (2, 2), its point nearest ``zmp`` (the sole shrunk by ``zmp_margin``), and the
        left sole's share of the weight that puts their weighted mean on ``zmp`` (projected on the line between
        them), in [0, 1]."""
        half = np.maximum(self.half_sole - self.settings.zmp_margin, 0.0)
        cops = np.empty((2, 2))
        for k in range(2):
            rotation = _rotation(soles[k, 2])
            cops[k] = soles[k, :2] + rotation @ np.clip(rotation.T @ (zmp - soles[k, :2]), -half, half)
        across = cops[0] - cops[1]
        share = float(np.clip((zmp - cops[1]) @ across / max(float(across @ across), 1e-12), 0.0, 1.0))
        return cops, share

    def landing_lift(self, height: float, vertical_speed: float, distance: float) -> float:
        """How much to raise a swinging foot's IK target above its reference, m: while the reference descends
        (``vertical_speed`` < 0, m/s), to ``min(landing_clearance × distance, max_landing_clearance)`` above the
        floor where the reference (at ``height``, m) is lower (``distance``: m horizontally from the reference to
        the foot's landing); 0 otherwise."""
        s = self.settings
        if s.landing_clearance <= 0.0 or vertical_speed >= 0.0:
            return 0.0
        return float(max(min(s.landing_clearance * distance, s.max_landing_clearance) - height, 0.0))

    def _force_difference(self, measured: Measurement, share: float, active: bool) -> None:
        """``δ̇ = k_f ((F_l - F_r) - (F_l - F_r)_d) - δ/τ_f`` while both soles bear weight in double support."""
        s, dt = self.settings, self.dt
        rate = 0.0
        if active and s.force_difference_gain > 0.0:
            desired = (2.0 * share - 1.0) * float(measured.forces.sum())
            rate = s.force_difference_gain * (float(measured.forces[0] - measured.forces[1]) - desired)
        bound = 2.0 * s.max_foot_offset
        self.height_difference = float(np.clip(
            math.exp(-dt / s.force_difference_leak) * self.height_difference + dt * rate, -bound, bound))

    def _ankles(self, measured: Measurement, cops: np.ndarray, loaded: np.ndarray) -> None:
        """Each loaded sole tilts at ``ankle_admittance × F × (CoP - CoP_d)`` (its own frame): roll lifts the side
        the CoP is too far towards, pitch the toe or the heel; every tilt leaks back to flat."""
        s, dt = self.settings, self.dt
        self.tilts *= math.exp(-dt / s.ankle_leak)
        for k in range(2):
            if s.ankle_admittance <= 0.0 or not loaded[k] or not np.all(np.isfinite(measured.cops[k])):
                continue
            ex, ey = _rotation(measured.soles[k, 2]).T @ (measured.cops[k] - cops[k])
            self.tilts[k] += s.ankle_admittance * float(measured.forces[k]) * dt * np.array([ey, -ex])
        self.tilts = np.clip(self.tilts, -s.max_foot_tilt, s.max_foot_tilt)

    def _swing(self, swinging: np.ndarray | None, errors: np.ndarray | None, loaded: np.ndarray) -> None:
        """A swinging, unloaded foot's offset follows ``errors`` (low-passed); a landed one's decays to 0 (in height
        at ``swing_release_height``)."""
        s, dt = self.settings, self.dt
        for k in range(2):
            if (s.swing_tracking > 0.0 and swinging is not None and errors is not None and swinging[k]
                    and not loaded[k]):
                self.swing_offsets[k] += _blend(dt, s.swing_tracking) * (errors[k] - self.swing_offsets[k])
            else:  # landed (or loaded): horizontally at swing_release, in height at swing_release_height
                self.swing_offsets[k, :2] *= math.exp(-dt / s.swing_release)
                self.swing_offsets[k, 2] *= math.exp(-dt / (s.swing_release_height or s.swing_release))


def _blend(dt: float, time_constant: float) -> float:
    """The share of a step a first-order low-pass of ``time_constant`` (s) takes in ``dt`` (1 when 0)."""
    return 1.0 - math.exp(-dt / time_constant) if time_constant > 0.0 else 1.0


def _rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])
