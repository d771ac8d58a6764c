"""Dead reckoning of the CoM between (and without) measurements, and what to do when it lasts too long.

:class:`StatePredictor` keeps the latest measured CoM state and the jerks the
controller commanded since, and predicts the state ``[c, c', c'']`` × (x, y)
at any later time by integrating those jerks exactly
(:func:`lipm_mpc_ros.model.integrate`: the jerk is piecewise constant, held
from each command's time to the next one's). It is the prediction inside
:class:`~lipm_mpc_ros.state_estimation.CoMEstimator` (which also estimates
the acceleration); through it the mpc node uses it

* every tick, to bring the newest measurement from its stamp (the time it
  was measured) to the tick's time: the command is computed for the state
  the robot is in when it starts to apply, not the state it was in up to a
  tick ago;
* while the state is stale, to go on controlling on the prediction — open
  loop on its own plan — instead of commanding a zero jerk, which holds the
  CoM acceleration and throws a walking LIPM out of reach within a few
  tenths of a second.

The prediction is exact for the controller's model; what it cannot know is
whatever the robot did that the model does not (a push, a wrong CoM height,
noise at the last measurement). Such an unobserved error in the divergent
component of motion ``ξ = c + c'/ω`` grows like ``e^{ω t}`` (ω = √(g/h) ≈
3.5 /s at h = 0.8 m: ×6 in 0.5 s, ×33 in 1 s, ×47 in 1.1 s), and the MPC can
absorb a DCM error of the order of its survivable push divided by ω (0.168
m/s lateral → 48 mm). So dead reckoning is worth a limited time only:
:func:`stopping_plan` is the node's answer once it has lasted
``max_open_loop`` past ``state_timeout`` (default 1 s + 0.1 s: a 1 mm error
at the last measurement is then 47 mm, the recoverable order). Neither
alternative at that point is safe: zero jerk loses the robot for sure, and
walking on blind puts every further step on a prediction that is no longer
worth anything. The node stops walking instead: it keeps the footsteps up
to the one in progress (the swing foot lands where it was going to), drops
the rest, and brings its predicted CoM to rest over that final stance —
the shortest blind motion that ends standing; the commands then decay to
zero. The stop holds the plan's remaining footsteps back rather than
forgetting them: if the state returns before the first dropped footstep
would have lifted off (a robot that was standing in its initial stance,
say), the walk resumes where it was; otherwise it stays stopped until a
new plan comes.

Units: s, m, m/s, m/s², m/s³; positions in the world frame; times in the
node clock's seconds. x and y share everything (arrays have a last axis of
2).
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np

from .footsteps import FootstepPlan

#: Commands kept, at most (at 500 Hz: 2 s of them); past it the oldest are folded into the state they start from.
DEFAULT_CAPACITY: int = 1000
#: How far before the latest measurement commands are kept, in s (for an estimate stamped a little earlier).
DEFAULT_LOOKBACK: float = 0.2

#: A CoM state as six floats ``(c_x, c_y, c'_x, c'_y, c''_x, c''_y)``: the (3, 2) state array in row order.
Six = tuple[float, float, float, float, float, float]

_ZERO_SIX: Six = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_NO_JERK: tuple[float, float] = (0.0, 0.0)


def advance(state: Six, jerk_x: float, jerk_y: float, dt: float) -> Six:
    """``state`` (six floats, :data:`Six`) advanced by ``dt`` s (either sign) under a constant jerk (m/s³).

    :func:`lipm_mpc_ros.model.integrate` written out on floats (``c + dt c' + dt²/2 c'' + dt³/6 u``, ...): the
    estimator and the predictor run it several times a tick, where numpy's call overhead on a (3, 2) array made
    it ten times dearer than the arithmetic. Equal to ``integrate`` to rounding (a few ulp: its matrix product
    may fuse multiply-adds; ``test_state_prediction`` checks it).
    """
    px, py, vx, vy, ax, ay = state
    h2 = dt * dt / 2.0
    h3 = dt ** 3 / 6.0
    return (px + dt * vx + h2 * ax + h3 * jerk_x, py + dt * vy + h2 * ay + h3 * jerk_y,
            vx + dt * ax + h2 * jerk_x, vy + dt * ay + h2 * jerk_y, ax + dt * jerk_x, ay + dt * jerk_y)


def six(state: np.ndarray) -> Six:
    """The (3, 2) state array as six floats (row order)."""
    return tuple(np.asarray(state, dtype=float).ravel().tolist())


def as_array(state: Six) -> np.ndarray:
    """Six floats as the (3, 2) state array: position, velocity, acceleration × (x, y)."""
    return np.array(state, dtype=float).reshape(3, 2)


def _finite(values: np.ndarray, what: str, shape: tuple[int, ...] = (2,)) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be finite, got {array.tolist()}")
    return array


def finite_pair(values: np.ndarray, what: str) -> tuple[float, float]:
    """``values`` (2,) as two floats; ValueError (as :func:`_finite`) if not (2,) or not finite.

    The usual inputs, a float array of shape (2,) or a pair of floats already read (the controller's loop reads
    each measurement once for all its parts), are read without building another array.
    """
    if type(values) is np.ndarray:
        if values.shape == (2,):
            x, y = values.tolist()
            if type(x) is float and type(y) is float and math.isfinite(x) and math.isfinite(y):
                return x, y
    elif type(values) is tuple and len(values) == 2:
        x, y = values
        if type(x) is float and type(y) is float and math.isfinite(x) and math.isfinite(y):
            return values
    x, y = _finite(values, what).tolist()  # (raises if not finite)
    return x, y


def _finite_time(t: float, what: str) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"{what} must be finite, got {t!r}")
    return t


class StatePredictor:
    """The CoM state predicted from the latest measurement and the jerks commanded around it.

    The jerk is piecewise constant: each command holds from its time to the
    next command's; before the oldest command kept, zero (what a robot at
    rest holds). Predictions integrate it exactly, forwards or backwards
    (:func:`advance`, on floats: the per-tick cost is the arithmetic, not
    numpy's calls).

    Args:
        capacity: Most commands kept. Past it the oldest is dropped if it
            lies before the anchor state (the measurement), else the anchor
            is first integrated past it (exact): memory is bounded whatever
            the gap in measurements.
        lookback: Commands older than this before the latest measurement
            are dropped (the one in effect then is kept), in s.

    Attributes:
        measured_at: Time of the latest measurement, in s (None before the
            first, or after :meth:`reset`): what the state's age counts from.
        latest: Time of the latest input, measurement or command, in s (-inf
            without any): kept as each comes (the controller reads it every
            tick; it was a property of two reads).
    """

    def __init__(self, capacity: int = DEFAULT_CAPACITY, lookback: float = DEFAULT_LOOKBACK) -> None:
        if capacity < 2:
            raise ValueError(f"capacity must be at least 2, got {capacity}")
        self._capacity, self._lookback = capacity, float(lookback)
        self._times: list[float] = []  # command times, non-decreasing
        self._jerks: list[tuple[float, float]] = []
        self.measured_at: float | None = None
        self.latest = -math.inf
        self._anchor_time = math.nan  # the anchor: the measurement, or a later state it was integrated to
        self._anchor: Six = _ZERO_SIX
        self._cursor: tuple[float, Six] | None = None  # prediction at the latest command, if after the anchor

    # ----------------------------------------------------------------- inputs
    def reset(self) -> None:
        """Forget the measurement and the commands: nothing is predicted until the next measurement."""
        self.measured_at, self._cursor, self.latest = None, None, -math.inf
        self._times.clear()
        self._jerks.clear()

    @property
    def has_measurement(self) -> bool:
        return self.measured_at is not None

    def measure(self, t: float, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        """Take the CoM state measured at ``t``: position (2,) m, velocity (2,) m/s, acceleration estimate (2,) m/s².

        A measurement at the time of the latest one replaces it.

        Raises:
            ValueError: if a value is not finite or not (2,), or ``t`` is older than the latest measurement.
        """
        t = _finite_time(t, "measurement time")
        state = (finite_pair(position, "position") + finite_pair(velocity, "velocity")
                 + finite_pair(acceleration, "acceleration"))
        if self.measured_at is not None and t < self.measured_at:
            raise ValueError(f"measurement at {t:.6f} s is older than the latest one ({self.measured_at:.6f} s)")
        self.take_six(t, state)

    def take(self, t: float, state: np.ndarray) -> None:
        """:meth:`measure` for a caller that checked its inputs: ``state`` (3, 2) finite, ``t`` not older."""
        self.take_six(t, six(state))

    def take_six(self, t: float, state: Six) -> None:
        """:meth:`take` with the state as six floats (:data:`Six`)."""
        self.measured_at, self._anchor_time, self._anchor = t, t, state
        times = self._times
        drop = bisect_right(times, t - self._lookback) - 1  # all before the one in effect lookback before t
        if drop > 0:
            del times[:drop], self._jerks[:drop]
        if times and times[-1] > t:
            self.latest = times[-1]
            self._update_cursor()
        else:  # no command after the anchor (every tick's case): no cursor, as _update_cursor finds, without its call
            self.latest, self._cursor = t, None

    def set_acceleration(self, t: float, acceleration: np.ndarray) -> None:
        """Replace the acceleration estimate by ``acceleration`` (2,) m/s², valid at ``t`` (e.g. from a measured ZMP).

        It is carried to the measurement's time through the commanded jerks
        (the acceleration is their integral), so ``t`` may lie a little
        before or after the measurement. Does nothing without one.

        Raises:
            ValueError: if a value is not finite.
        """
        t = _finite_time(t, "acceleration time")
        ax, ay = finite_pair(acceleration, "acceleration")
        if self.measured_at is None:
            return
        free = self._between(_ZERO_SIX, t, self._anchor_time)
        self._anchor = self._anchor[:4] + (ax + free[4], ay + free[5])
        self._update_cursor()

    def command(self, t: float, jerk: np.ndarray) -> None:
        """Record that ``jerk`` (2,) m/s³ is applied from ``t`` on, until the next command.

        A command at the time of the previous one replaces it.

        Raises:
            ValueError: if a value is not finite or ``t`` is before the previous command.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"command time must be finite, got {t!r}")
        self.command_pair(t, finite_pair(jerk, "jerk"))

    def command_pair(self, t: float, jerk: tuple[float, float]) -> None:
        """:meth:`command` of a finite float ``t`` (s) and a ``jerk`` (m/s³) already read as a pair of finite floats
        (:func:`finite_pair`'s: the controller's tick reads it once for its parts).

        Raises:
            ValueError: if ``t`` is before the previous command.
        """
        times = self._times
        if times and t < times[-1]:
            raise ValueError(f"command at {t:.6f} s is before the previous one ({times[-1]:.6f} s)")
        start = None
        if self.measured_at is not None and t >= self._anchor_time:
            # at the anchor (the tick's command, at its measurement's time): the anchor, as predict_six gives it
            start = self._anchor if t == self._anchor_time else self.predict_six(t)
        if times and times[-1] == t:
            self._jerks[-1] = jerk
        else:
            times.append(t)
            self._jerks.append(jerk)
        measured = self.measured_at
        self.latest = t if measured is None or measured <= t else measured  # (the max, without max()'s call)
        while len(times) > self._capacity:
            if times[1] > self._anchor_time:  # the anchor moves to the second command: exact, frees the first
                self._anchor = self._between(self._anchor, self._anchor_time, times[1])
                self._anchor_time = times[1]
            del times[0], self._jerks[0]
        if start is not None:
            self._cursor = (t, start)
        elif self.measured_at is not None:
            self._update_cursor()

    # ------------------------------------------------------------- prediction
    def predict(self, t: float) -> np.ndarray:
        """The state (3, 2) — position, velocity, acceleration × (x, y) — predicted at ``t`` (s).

        Exact integration of the commanded jerks from the measurement to
        ``t``; backwards for a ``t`` before it (commands are kept
        ``lookback`` s back).

        Raises:
            ValueError: without a measurement, or for a non-finite ``t``.
        """
        return as_array(self.predict_six(_finite_time(t, "prediction time")))

    def predict_six(self, t: float) -> Six:
        """:meth:`predict` as six floats (:data:`Six`), for a finite ``t`` (ValueError without a measurement)."""
        if self.measured_at is None:
            raise ValueError("no measurement to predict from")
        cursor = self._cursor
        if cursor is not None and t >= cursor[0]:
            jerk_x, jerk_y = self._jerks[-1]
            return advance(cursor[1], jerk_x, jerk_y, t - cursor[0])
        if t == self._anchor_time:  # (what _between gives: the anchor)
            return self._anchor
        return self._between(self._anchor, self._anchor_time, t)

    def predict_velocity(self, t: float) -> tuple[float, float]:
        """The velocity (x, y), m/s, of :meth:`predict_six` at a finite ``t``, to the bit: after the latest command,
        only :func:`advance`'s velocity rows (the estimator checks every state's velocity against it: the position
        and acceleration it does not need cost as much again). ValueError without a measurement."""
        cursor = self._cursor
        if cursor is not None and t >= cursor[0]:  # (a cursor is kept only with a measurement)
            dt = t - cursor[0]
            _, _, vx, vy, ax, ay = cursor[1]
            jerk_x, jerk_y = self._jerks[-1]
            h2 = dt * dt / 2.0
            return vx + dt * ax + h2 * jerk_x, vy + dt * ay + h2 * jerk_y  # as advance writes them
        _, _, vx, vy, _, _ = self.predict_six(t)
        return vx, vy

    def age(self, t: float) -> float:
        """Time from the latest measurement to ``t``, in s (inf without one)."""
        return math.inf if self.measured_at is None else t - self.measured_at

    def __len__(self) -> int:
        """Commands kept (at most ``capacity``)."""
        return len(self._times)

    def carry(self, state: np.ndarray, t_from: float, t_to: float) -> np.ndarray:
        """Any ``state`` (3, 2) at ``t_from`` integrated to ``t_to`` (either direction) under the commanded jerks."""
        return as_array(self.carry_six(six(state), _finite_time(t_from, "time"), _finite_time(t_to, "time")))

    def carry_six(self, state: Six, t_from: float, t_to: float) -> Six:
        """:meth:`carry` on six floats (:data:`Six`), for finite times."""
        return self._between(state, t_from, t_to)

    # ---------------------------------------------------------------- helpers
    def _between(self, state: Six, t_from: float, t_to: float) -> Six:
        """``state`` at ``t_from`` integrated to ``t_to`` (either direction) under the commanded jerks."""
        times, jerks = self._times, self._jerks
        if t_to >= t_from:
            k = bisect_right(times, t_from) - 1  # the command in effect at t_from
            a = t_from
            for m in range(k + 1, len(times)):
                if times[m] >= t_to:
                    break
                state = advance(state, *(jerks[k] if k >= 0 else _NO_JERK), times[m] - a)
                a, k = times[m], m
            return advance(state, *(jerks[k] if k >= 0 else _NO_JERK), t_to - a) if t_to > a else state
        k = bisect_left(times, t_from) - 1  # the command in effect just before t_from
        b = t_from
        while k >= 0 and times[k] > t_to:
            state = advance(state, *jerks[k], times[k] - b)
            b, k = times[k], k - 1
        return advance(state, *(jerks[k] if k >= 0 else _NO_JERK), t_to - b)

    def _update_cursor(self) -> None:
        if self._times and self._times[-1] > self._anchor_time:
            self._cursor = (self._times[-1], self._between(self._anchor, self._anchor_time, self._times[-1]))
        else:
            self._cursor = None


def stopping_plan(plan: FootstepPlan, t: float, double_support_duration: float) -> tuple[FootstepPlan, float] | None:
    """The plan cut after the footstep in progress at ``t``, and until when the cut can be undone.

    The timing model is :mod:`lipm_mpc_ros.timeline`'s: step ``i`` touches
    down at ``t_i``, double support lasts ``double_support_duration`` (ds),
    then the next foot swings until ``t_{i+1}``. At ``t``:

    * in a double support (after touchdown ``i``, or on the initial stance
      before ``t_1 + ds``): the plan ends with step ``i``; the robot stands
      on the two soles it stands on;
    * in single support on step ``i``: the plan ends with step ``i + 1`` —
      the swing foot lands where it was going to, at its time.

    Returns:
        ``(stopped plan, resume_before)``: the plan that ends standing, and
        the lift-off time of the first footstep it drops (before it, the
        original plan can still be taken up again); None if nothing is left
        to drop (the last footstep is in progress or done).
    """
    steps, ds = plan.steps, double_support_duration
    touched = [i for i in range(1, len(steps)) if steps[i].t <= t]
    i = touched[-1] if touched else 1
    keep = i + 1 if t < steps[i].t + ds else i + 2
    if keep >= len(steps):
        return None
    return FootstepPlan(steps[:keep]), steps[keep - 1].t + ds
