"""The CoM state estimate ``[c, c', c'']`` × (x, y): measured states and ZMPs fused with the commanded jerks.

:class:`CoMEstimator` is the one owner of the CoM state the controller is
solved from, in the mpc node and in the offline loop
(:meth:`~lipm_mpc_ros.controller.WalkingController.step`) alike. It keeps
the newest measured state and the jerks commanded around it
(:class:`~lipm_mpc_ros.state_prediction.StatePredictor`, exact for the LIPM)
and estimates the acceleration, which no sensor gives directly:

* **from a measured ZMP** when there is one no farther than
  ``zmp_timeout`` from the state (``c'' = (g/h)(c - z)``). A ZMP stamped
  within ``zmp_pairing_tolerance`` of the state is taken as measured at the
  same instant (two pipelines of one robot stamping one sample differently)
  if that state is the nearest one to it in time; otherwise, the ZMP is taken at its own time and the acceleration it
  implies is brought to the state's time through the commanded jerks
  (solved exactly: with the state's position and velocity, ``c''(t_z) =
  (g/h)(c(t_z) - z)`` is linear in the unknown ``c''(t)``);
* **otherwise from an observer**: the prediction of the newest state from
  the previous one (its acceleration and the jerks commanded between) is
  compared with the measured velocity; an acceleration error ``e`` held over
  the interval ``Δt`` shows as a velocity error ``e Δt``, so the
  acceleration is corrected by ``l (v - v̂) / Δt`` with ``l = 1 - exp(-Δt/τ)``,
  ``τ = acceleration_time_constant``. Position and velocity are taken as
  measured. The acceleration error then decays as ``exp(-t/τ)`` whatever the
  measurement rate (default τ = 0.05 s: 5 control periods at 100 Hz, an
  error down to 1/e in 0.05 s and to 2 % in 0.2 s, while velocity noise of
  σ_v reaches the acceleration as about ``σ_v/Δt · √(2l/(2-l))``, 0.044 m/s²
  — 3.6 mm of ZMP — for 1 mm/s at 100 Hz). This is a Luenberger observer
  on ``[c, c', c'']`` driven by the commanded jerk, with unit gain on the
  measured position and velocity. Before any acceleration has been observed
  (the first state, or after :meth:`CoMEstimator.reset`) it is 0 — a robot
  at rest — and the first correction is deadbeat (``l = 1``): a node
  restarted mid-walk has the acceleration right from its second state on.
  After that, a velocity error that would need an acceleration error of more
  than ``ω² · foot_length`` (2.45 m/s² at the defaults: the model's ZMP a
  sole away from the robot's, which no robot standing on its soles has) is a
  velocity step — a push — and corrects nothing: the velocity is taken as
  measured, the acceleration is kept (read as an acceleration, a 0.15 m/s
  push became 2.7 m/s² and the robot without force sensors fell, its ZMP
  211 mm outside; counted in ``velocity_steps``).

Measurements out of order are dropped and counted, never raised: a state not
newer than the newest one (a duplicate, or one overtaken by a later state)
cannot make the estimate fresher; likewise a ZMP not newer than the newest
ZMP.

Every input carries the time it was *measured*: its stamp, or, for a
measurement stamped at its arrival (a robot without measurement stamps), the
arrival minus its latency, which
:class:`~lipm_mpc_ros.measurement_latency.LatencyEstimator` identifies (taken
as fresh, a 25 ms old state made the walk diverge: the MPC fought its own
past commands).

Units: s, m, m/s, m/s², m/s³; positions in the world frame; times in the
caller's clock (the node clock). Arrays have a last axis of 2 (x, y).
"""

from __future__ import annotations

import math

import numpy as np

from .model import LipmModel
from .settings import ControllerSettings
from .state_prediction import StatePredictor, _finite_time, as_array, finite_pair

#: Shortest interval (s) between two states over which a first acceleration is observed (deadbeat):
#: shorter ones would divide velocity noise by almost nothing.
MIN_OBSERVATION_INTERVAL: float = 1e-3
#: Acceleration sources, as :attr:`CoMEstimator.acceleration_source` reports them.
SOURCES: tuple[str, ...] = ("none", "observer", "zmp")



class CoMEstimator:
    """The CoM state ``[c, c', c'']`` × (x, y) at any time, from measured states, ZMPs and commanded jerks.

    Args:
        settings: Read for ``com_height``, ``gravity``, ``zmp_timeout``,
            ``zmp_pairing_tolerance`` and ``acceleration_time_constant``
            (:meth:`configure` takes new ones).

    Attributes:
        dropped_states: States dropped for not being newer than the newest one.
        dropped_zmps: ZMPs dropped for not being newer than the newest one.
        velocity_steps: States whose velocity error the observer took for a velocity step, not an
            acceleration error (see the module docstring).
        acceleration_source: Where the current acceleration comes from:
            ``zmp``, ``observer`` or ``none`` (not observed yet: 0, or the
            prediction).
    """

    def __init__(self, settings: ControllerSettings | None = None) -> None:
        self.predictor = StatePredictor()
        self.configure(settings or ControllerSettings())
        self.dropped_states = 0
        self.dropped_zmps = 0
        self.velocity_steps = 0
        self.reset()

    def configure(self, settings: ControllerSettings) -> None:
        """Take new settings (the estimate is kept)."""
        self._model = LipmModel(settings.com_height, settings.gravity)
        self._zmp_gain = self._model.gravity / self._model.com_height  # 1/s²: c'' = (g/h)(c - z), as the model's
        self._omega2 = self._model.omega ** 2
        self._time_constant = settings.acceleration_time_constant
        self._tolerance = settings.zmp_pairing_tolerance
        self._zmp_timeout = settings.zmp_timeout
        self._largest_error = self._model.omega ** 2 * settings.foot_length  # m/s²: the model ZMP a sole away

    def reset(self) -> None:
        """Forget everything measured and commanded (counters are kept): nothing to predict from."""
        self.predictor.reset()
        # newest (t, position, velocity), the pairs as floats (x, y)
        self._state: tuple[float, tuple[float, float], tuple[float, float]] | None = None
        self._previous_time = -math.inf  # of the state before the newest
        self._zmp: tuple[float, tuple[float, float]] | None = None  # newest (t, ZMP (x, y))
        self.acceleration_source = "none"

    # ----------------------------------------------------------------- inputs
    def measure(self, t: float, position: np.ndarray, velocity: np.ndarray, zmp: np.ndarray | None = None) -> bool:
        """:meth:`measure_state` then, with a ``zmp`` (2,) m, :meth:`measure_zmp`, all measured at ``t``: the same
        estimate, counters and source, in one pass (the older ZMP's acceleration, which this ZMP replaces, is not
        computed). False if the state is dropped.

        Raises:
            ValueError: if a value is not finite or not (2,); a bad ZMP before anything is taken.
        """
        if zmp is None:
            return self.measure_state(t, position, velocity)
        zmp = finite_pair(zmp, "ZMP")
        return self._measure_with_zmp(float(t), finite_pair(position, "position"), finite_pair(velocity, "velocity"),
                                      zmp)

    def estimate(self, at: float, t: float, position: np.ndarray, velocity: tuple[float, float],
                 zmp: np.ndarray | None = None) -> np.ndarray:
        """:meth:`measure` of the state measured at ``at`` (s), then :meth:`predict` at ``t`` (s), in one call: the
        controller's tick (:meth:`~lipm_mpc_ros.controller.WalkingController.step`), with ``at`` a float and
        ``velocity`` (m/s) a pair of finite floats already read (:func:`~lipm_mpc_ros.state_prediction.finite_pair`'s:
        not read again). The same estimate, counters, source and errors as the two calls."""
        if zmp is None:
            self._take_state(at, finite_pair(position, "position"), velocity)
        else:
            zmp = finite_pair(zmp, "ZMP")
            self._measure_with_zmp(at, finite_pair(position, "position"), velocity, zmp)
        return self.predict(t)

    def _measure_with_zmp(self, t: float, position: tuple[float, float], velocity: tuple[float, float],
                          zmp: tuple[float, float]) -> bool:
        """:meth:`measure` with a ZMP, of a float ``t`` and the pairs read (:func:`finite_pair`)."""
        if self._zmp is not None and not t > self._zmp[0]:  # the ZMP is dropped (or t is not finite: raises)
            taken = self._take_state(t, position, velocity)
            self.measure_zmp(t, zmp)
            return taken
        if self._take_state(t, position, velocity, zmp):
            return True
        self.measure_zmp(t, zmp)  # the state dropped: the ZMP goes with the newest state
        return False

    def measure_state(self, t: float, position: np.ndarray, velocity: np.ndarray) -> bool:
        """Take the CoM position (2,) m and velocity (2,) m/s measured at ``t``; False if dropped (not newer).

        Raises:
            ValueError: if a value is not finite or not (2,).
        """
        t = float(t)
        return self._take_state(t, finite_pair(position, "position"), finite_pair(velocity, "velocity"))

    def _take_state(self, t: float, position: tuple[float, float], velocity: tuple[float, float],
                    zmp: tuple[float, float] | None = None) -> bool:
        """:meth:`measure_state` of a float ``t`` and pairs read (:func:`finite_pair`); with ``zmp`` (x, y), checked
        finite and newer than the newest ZMP, also :meth:`measure_zmp` of it at ``t`` (paired with this state: its
        acceleration is the state's)."""
        if not math.isfinite(t):
            raise ValueError(f"measurement time must be finite, got {t!r}")
        if self._state is not None and t <= self._state[0]:
            self.dropped_states += 1
            return False
        if zmp is not None:  # paired with this state (same time, nearest): _zmp_acceleration's first case
            # What _observed_acceleration at t counts (velocity_steps), without its acceleration, which the ZMP's
            # replaces (the source is then zmp whatever the observer's): written here, its one use (a call a tick).
            previous = self._state
            if previous is not None and self.acceleration_source != "none" and self.predictor.measured_at is not None:
                prior_vx, prior_vy = self.predictor.predict_velocity(t)
                largest = self._largest_error * (t - previous[0])
                if abs(velocity[0] - prior_vx) > largest or abs(velocity[1] - prior_vy) > largest:
                    self.velocity_steps += 1
            if previous is not None:
                self._previous_time = previous[0]
            self._state, self._zmp = (t, position, velocity), (t, zmp)
            gain = self._zmp_gain
            acceleration = gain * (position[0] - zmp[0]), gain * (position[1] - zmp[1])
            self.acceleration_source = "zmp"
        else:
            acceleration = self._observed_acceleration(t, velocity)
            if self._state is not None:
                self._previous_time = self._state[0]
            self._state = (t, position, velocity)
            from_zmp = self._zmp_acceleration()
            if from_zmp is not None:
                acceleration = from_zmp
                self.acceleration_source = "zmp"
        self.predictor.take_six(t, position + velocity + acceleration)
        return True

    def measure_zmp(self, t: float, zmp: np.ndarray) -> bool:
        """Take the ZMP (2,) m measured at ``t``; False if dropped (not newer than the newest ZMP).

        Raises:
            ValueError: if a value is not finite or not (2,).
        """
        t = float(t)
        zmp = finite_pair(zmp, "ZMP")
        if not math.isfinite(t):
            raise ValueError(f"ZMP time must be finite, got {t!r}")
        if self._zmp is not None and t <= self._zmp[0]:
            self.dropped_zmps += 1
            return False
        self._zmp = (t, zmp)
        acceleration = self._zmp_acceleration()
        if acceleration is not None:
            t_state, position, velocity = self._state
            self.predictor.take_six(t_state, position + velocity + acceleration)
            self.acceleration_source = "zmp"
        return True

    def command(self, t: float, jerk: np.ndarray) -> None:
        """Record that ``jerk`` (2,) m/s³ applies from ``t`` on (see :meth:`StatePredictor.command`)."""
        self.predictor.command(t, jerk)

    # ----------------------------------------------------------------- output
    def predict(self, t: float) -> np.ndarray:
        """The state (3, 2) — position, velocity, acceleration × (x, y) — at ``t`` (ValueError without a state)."""
        return as_array(self.predictor.predict_six(_finite_time(t, "prediction time")))  # (StatePredictor.predict)

    @property
    def has_state(self) -> bool:
        return self._state is not None

    @property
    def measured_at(self) -> float | None:
        """Time of the newest state taken, in s (None without one)."""
        return None if self._state is None else self._state[0]

    @property
    def zmp_measured_at(self) -> float | None:
        """Time of the newest ZMP taken, in s (None without one)."""
        return None if self._zmp is None else self._zmp[0]

    @property
    def latest(self) -> float:
        """Time of the latest input (state, ZMP or command), in s (-inf without any)."""
        latest, zmp = self.predictor.latest, self._zmp
        return latest if zmp is None or zmp[0] <= latest else zmp[0]  # (the max, without max()'s call)

    def age(self, t: float) -> float:
        """Time from the newest state to ``t``, in s (inf without one)."""
        return math.inf if self._state is None else t - self._state[0]

    def zmp_offset(self) -> float | None:
        """Newest ZMP's time minus the newest state's, in s (None without both)."""
        if self._state is None or self._zmp is None:
            return None
        return self._zmp[0] - self._state[0]

    def zmp_paired(self) -> bool:
        """Whether the newest ZMP counts as measured with the newest state.

        It does when that state is the one nearest to it in time (of the
        newest two; the newer one on a tie) and no farther than
        ``zmp_pairing_tolerance``.
        """
        offset = self.zmp_offset()
        if offset is None or abs(offset) > self._tolerance:
            return False
        return self._zmp[0] >= (self._previous_time + self._state[0]) / 2.0

    # ---------------------------------------------------------------- helpers
    def _observed_acceleration(self, t: float, velocity: tuple[float, float]) -> tuple[float, float]:
        """The acceleration (x, y) at ``t`` from the prediction of the previous state, corrected by the velocity
        error (``velocity`` (x, y) measured at ``t``)."""
        if self._state is None or not self.predictor.has_measurement:
            return 0.0, 0.0
        _, _, prior_vx, prior_vy, prior_ax, prior_ay = self.predictor.predict_six(t)
        error_x, error_y = velocity[0] - prior_vx, velocity[1] - prior_vy
        dt = t - self._state[0]
        if self.acceleration_source == "none":
            if dt < MIN_OBSERVATION_INTERVAL:
                return prior_ax, prior_ay
            gain = 1.0  # nothing observed yet: deadbeat
        else:
            gain = -math.expm1(-dt / self._time_constant)
            if max(abs(error_x), abs(error_y)) > self._largest_error * dt:
                self.acceleration_source = "observer"
                self.velocity_steps += 1
                return prior_ax, prior_ay  # a velocity step (a push): the velocity is taken as measured
        self.acceleration_source = "observer"
        return prior_ax + gain * error_x / dt, prior_ay + gain * error_y / dt

    def _zmp_acceleration(self) -> tuple[float, float] | None:
        """The newest state's acceleration (x, y) from the newest ZMP; None if there are not both within
        ``zmp_timeout``."""
        if self._state is None or self._zmp is None:
            return None
        (t, position, velocity), (t_zmp, zmp) = self._state, self._zmp
        offset = t_zmp - t
        if self.zmp_paired():  # the model's acceleration_from_zmp, (g/h)(c - z), on floats
            gain = self._zmp_gain
            return gain * (position[0] - zmp[0]), gain * (position[1] - zmp[1])
        if abs(offset) > self._zmp_timeout:
            return None
        # c''(t_z) = ω² (c(t_z) - z), with c(t_z) = free_c + c''(t) offset²/2 and c''(t_z) = free_a + c''(t).
        w2 = self._omega2
        denominator = 1.0 - w2 * offset * offset / 2.0
        if denominator < 0.5:  # over 0.28 s apart: not worth it
            return None
        free = self.predictor.carry_six(position + velocity + (0.0, 0.0), t, t_zmp)
        return (w2 * (free[0] - zmp[0]) - free[4]) / denominator, (w2 * (free[1] - zmp[1]) - free[5]) / denominator
