"""The latency of measurements stamped at their arrival, identified online from the jerks the controller commanded.

A robot without measurement stamps (the mpc node's zero stamp; every
measurement of the offline simulator's robot) delivers at ``a`` the CoM state
of ``a - D``: a latency ``D`` nobody told the controller. Taken as fresh, it
puts the controller's state a latency behind the robot: the CoM ``D·c'``
behind (the true ZMP as far off the plan: 21 mm for 50 ms at the 0.42 m/s of
a lateral step, twice ``zmp_margin``) and the acceleration before the jerks
of the last ``D`` (the MPC commands them again: it fights its own past
commands). The example walks fell from 15-25 ms on and diverged at 30 ms.
Taken at ``a - D`` and predicted to the tick through the jerks commanded
since (:class:`~lipm_mpc_ros.state_prediction.StatePredictor`), it is exact.

:class:`LatencyEstimator` finds ``D`` the way visual-inertial odometry finds
the time offset between a camera and an IMU (VINS-Mono's ``estimate_td``):
the measurements must show the motion the commands made. The robot's CoM
acceleration is the integral of the commanded jerk plus what the commands did
not do (over a short window a constant: the acceleration the walk had, a
slowly wrong model), so its velocity is, with ``W`` the commands' own double
integral (from zero at the first command)::

    c'(s) = α + β s + W(s)      ⇒      v_k = α + β (a_k - D) + W(a_k - D)

for the velocities ``v_k`` that arrived at ``a_k`` in the last :data:`WINDOW`
s (at most :data:`MAX_SAMPLES`). A fit tries :data:`CANDIDATES` latencies
``D_c`` around the estimate, :data:`RESOLUTION` apart within ``[0,
max_measurement_delay]``: for each, ``v_k - W(a_k - D_c)`` less its
least-squares line ``α + β a`` (x and y) leaves a sum of squares ``SSR_c``;
the smallest (refined by the parabola through it and its neighbours) is the
latency the window shows. The latencies whose ``SSR`` is within an F test of
it, ``(SSR_c - SSR_best) / (SSR_best / dof) < MIN_SCORE²``, are not ruled
out; when the estimate is ruled out, its target moves to the latency not
ruled out nearest to it (on the way to the best): as far as the window proves
and no farther, so that noise does not make it overshoot (a latency taken 10
ms too long costs more than one 20 ms too short). The estimate moves towards
the target at :data:`RATE` s per s of arrivals (measurement times keep
increasing). A fit moves the target only when the window makes the case:

* the residual at the estimate is above :data:`MIN_RESIDUAL` (a stream the
  commands explain exactly: rounding is not a latency);
* the estimate is ruled out (noise on a stream stamped right fits every
  latency about as badly);
* the commands explain at least :data:`MIN_EXPLAINED` of the velocities'
  variation about their own line (a robot that does not follow the commands,
  not driven by this controller, is not given a latency);
* and a velocity step that no command explains (a push: the residual at the
  estimate jumps by more than :data:`SPIKE` times its median jump) starts the
  window afresh after it.

Fits run every :data:`FIT_INTERVAL` s while the estimate explains the window,
and at every arrival while the fits move it (it converges from 0 to 50 ms in
a few hundred milliseconds of a weight shift, before the first step). The
estimate stays where it is on a stream the commands explain — right stamps,
noise only, standing still, pushes: a walk without latency gets the same
commands, to the bit, as without the identification.

Units: s, m/s, m/s², m/s³; times in the caller's clock. Arrays have a last
axis of 2 (x, y).
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np

#: Length of the window of velocities fitted, in s (a weight shift, a third of a step: the acceleration varies).
WINDOW: float = 0.3
#: Spacing of the latencies tried, in s.
RESOLUTION: float = 0.005
#: Latencies tried per fit, around the estimate (odd).
CANDIDATES: int = 9
#: How fast the estimate moves, in s per s of arrivals (below 1: the measurement times keep increasing).
RATE: float = 0.75
#: Time between two fits while the estimate explains the window, in s (after a fit that moved it: every arrival).
FIT_INTERVAL: float = 0.05
#: Residual velocity at the estimate (RMS over the window, m/s) under which there is nothing to identify.
MIN_RESIDUAL: float = 1e-6
#: Significance (in standard errors) the best latency must have over the estimate for the estimate to move.
MIN_SCORE: float = 4.0
#: Fraction of the velocities' variation about a line the best latency's commands must explain.
MIN_EXPLAINED: float = 0.25
#: A jump of the residual velocity this many times its median jump over the window is a push.
SPIKE: float = 8.0
#: Smallest jump of the residual velocity taken for a push, in m/s (0.1 mm/s: far above rounding).
MIN_SPIKE: float = 1e-4
#: Fewest velocities in the window before a latency is fitted.
MIN_SAMPLES: int = 8
#: Most velocities in the window (a faster stream is thinned to WINDOW / MAX_SAMPLES apart: the cost is bounded).
MAX_SAMPLES: int = 40


def latency_settings(settings) -> tuple[float, float, bool]:
    """The :class:`LatencyEstimator` arguments from :class:`~lipm_mpc_ros.settings.ControllerSettings`."""
    return settings.measurement_delay, settings.max_measurement_delay, settings.estimate_measurement_delay


class LatencyEstimator:
    """The latency ``D`` (s) of measurements stamped at their arrival, from their velocities and the commanded jerks.

    Args:
        delay: Latency assumed at the start, in s (``measurement_delay``).
        max_delay: Largest latency identified, in s (``max_measurement_delay``).
        identify: Whether to identify it (``estimate_measurement_delay``); else ``delay`` is kept.

    Attributes:
        delay: The current estimate, in s.
        updates: Fits that moved the estimate's target.
        fits: Fits run (every :data:`FIT_INTERVAL` of arrivals, or every arrival while they move the target).
    """

    def __init__(self, delay: float = 0.0, max_delay: float = 0.08, identify: bool = True) -> None:
        self._prior = math.nan
        self.updates = 0
        self.fits = 0
        self.configure(delay, max_delay, identify)

    def configure(self, delay: float, max_delay: float, identify: bool) -> None:
        """Take new settings: the estimate restarts from ``delay`` if that changed or identification is off;
        a new ``max_delay`` restarts the window."""
        delay, max_delay = float(delay), max(float(max_delay), float(delay))
        if delay != self._prior or not identify:
            self.delay = self._target = delay
        self._prior, self._identify = delay, bool(identify)
        if getattr(self, "_max", None) != max_delay:
            self._max = max_delay
            self.delay = min(self.delay, max_delay)
            self.reset()

    def reset(self) -> None:
        """Forget the velocities and commands (the estimate is kept: a robot's latency does not change)."""
        self._times: list[float] = []  # command times, increasing
        # and per command its (time, W_x, W_y, A_x, A_y, jerk_x, jerk_y) from it on: the rows
        # [_first, _first + len(_times)) of one array, which a fit reads as a view and gathers from once (a list
        # of tuples was converted to an array at every fit: its command integral 38 → 29 µs in the S1 walk), and
        # the newest as floats; the rows of the latest commands wait in _pending (the last len(_pending) of
        # _times), written at the next fit, or every _PENDING commands (_write: one array write for several, where
        # a write a tick cost the ticks without a fit, the median one, about 1 µs)
        self._commands = np.empty((_COMMANDS, 7))
        self._first = 0
        self._pending: list[tuple[float, ...]] = []
        self._newest: tuple[float, ...] = ()
        self._arrivals: list[float] = []  # the window's arrival times, increasing
        self._velocities: list[tuple[float, float]] = []  # and velocities (x, y)
        # and the residuals (k, candidates, 2) of the oldest k of them at the latencies around _centre (the newer
        # ones' are computed at the next fit): one array, not a row per arrival to stack at every fit
        self._residuals = _NO_RESIDUALS
        self._stale = 0  # rows at the start of _residuals whose arrivals have left the window
        self._centre = math.nan
        self._target = self.delay  # what the estimate moves towards
        self._fitted = -math.inf   # arrival of the latest fit
        self._moving = False       # whether the latest fit moved the target
        self._last = -math.inf     # the latest arrival taken

    # ----------------------------------------------------------------- inputs
    def command(self, t: float, jerk: np.ndarray) -> None:
        """Record that ``jerk`` (2,) m/s³ applies from ``t`` (s) on; an earlier ``t`` than the last is ignored."""
        jerk = _pair(jerk)
        self.command_pair(float(t), jerk)

    def command_pair(self, t: float, jerk: tuple[float, float]) -> None:
        """:meth:`command` of a float ``t`` (s) and a ``jerk`` (m/s³) already read as a pair of floats."""
        jerk_x, jerk_y = jerk
        times, rows = self._times, self._commands
        if times and t <= times[-1]:
            if t == times[-1]:
                self._newest = self._newest[:4] + (jerk_x, jerk_y)
                pending = self._pending
                if pending:
                    pending[-1] = pending[-1][:5] + (jerk_x, jerk_y)
                else:
                    rows[self._first + len(times) - 1, 5:] = jerk_x, jerk_y
            return
        if times:  # (on floats: a tick's command costs the arithmetic, not numpy's calls)
            wx, wy, ax, ay, ux, uy = self._newest
            h = t - times[-1]
            h2 = h * h / 2.0
            newest = (wx + ax * h + ux * h2, wy + ay * h + uy * h2, ax + ux * h, ay + uy * h, jerk_x, jerk_y)
        else:
            newest = (0.0, 0.0, 0.0, 0.0, jerk_x, jerk_y)
        # the window's candidates reach back to the command in effect then: all before it are dropped
        drop = bisect_right(times, t - WINDOW - self._max - RESOLUTION) - 1
        pending = self._pending
        if drop > 0:
            unwritten = drop - (len(times) - len(pending))
            if unwritten > 0:  # (commands dropped before their rows were written)
                del pending[:unwritten]
            del times[:drop]
            self._first += drop
        end = self._first + len(times)
        if end == len(rows):  # the buffer is full: move the commands kept to its start (twice as long if needed)
            self._write()
            if 2 * len(times) >= len(rows):
                rows = np.empty((2 * len(rows), 7))
            rows[:len(times)] = self._commands[self._first:end]
            self._commands, self._first, end = rows, 0, len(times)
        pending.append((t,) + newest)
        self._newest = newest
        times.append(t)
        if len(pending) >= _PENDING:
            self._write()

    def _write(self) -> None:
        """Write the rows of the commands recorded since the latest write into the buffer (their places are kept)."""
        pending = self._pending
        if pending:
            end = self._first + len(self._times)
            self._commands[end - len(pending):end] = pending
            pending.clear()

    def observe(self, arrival: float, velocity: np.ndarray) -> float:
        """Take the CoM velocity (2,) m/s that arrived at ``arrival`` (s); returns when it was measured,
        ``arrival - delay``, with the estimate this arrival updated (one not after the latest: unchanged)."""
        arrival, last = float(arrival), self._last
        if not self._identify or not self._times or arrival <= last:
            return arrival - self.delay
        self._last = arrival
        if self._target != self.delay and math.isfinite(last):
            # towards the target, by less than the time since the previous arrival (at the target: nothing to add)
            limit = RATE * (arrival - last)
            self.delay += min(max(self._target - self.delay, -limit), limit)
        arrivals = self._arrivals
        if arrivals and arrival < arrivals[-1] + WINDOW / MAX_SAMPLES - 1e-9:
            return arrival - self.delay  # a fast stream: the window keeps MAX_SAMPLES of it
        arrivals.append(arrival)
        self._velocities.append(_pair(velocity))
        first = bisect_left(arrivals, arrival - WINDOW)  # those before the window (the arrivals increase)
        if first:
            del arrivals[:first], self._velocities[:first]
            self._stale += first  # the residuals' oldest rows to drop (at the next fit: not a new array a tick)
        if len(arrivals) >= MIN_SAMPLES and (self._moving or arrival >= self._fitted + FIT_INTERVAL - 1e-9):
            self._fitted = arrival
            self.fits += 1
            found = self._fit()
            self._moving = found is not None  # while the window rules the estimate out, fit at every arrival
            if found is not None:
                self._target = min(max(found, 0.0), self._max)
                self.updates += 1
        return arrival - self.delay

    # ---------------------------------------------------------------- helpers
    def _commanded(self, s: np.ndarray) -> np.ndarray:
        """The commands' own velocity ``W`` (s.shape + (2,)) at the times ``s`` (zero jerk before the first kept)."""
        self._write()
        # Only the commands from the one in effect at min(s) on: the same k and h as over all of them.
        first = max(bisect_right(self._times, float(s.min())) - 1, 0)
        commands = self._commands[self._first + first:self._first + len(self._times)]
        flat = s.reshape(-1)
        k = commands[:, 0].searchsorted(flat, "right")
        k -= 1
        np.maximum(k, 0, out=k)
        chosen = commands.take(k, 0)  # (s.size, 7): the command in effect at each s (one gather, not four)
        h = np.maximum(flat - chosen[:, 0], 0.0)[:, None]
        return (chosen[:, 1:3] + h * (chosen[:, 3:5] + (0.5 * h) * chosen[:, 5:7])).reshape(s.shape + (2,))

    def _fit(self) -> float | None:
        """The latency (s) nearest the estimate that the window does not rule out, if it rules the estimate out
        and the commands explain the velocities; else None.

        The latencies tried are :data:`CANDIDATES` around the estimate, :data:`RESOLUTION` apart (within
        ``[0, max_measurement_delay]``): a latency farther off is reached over a few fits.
        """
        arrivals = np.asarray(self._arrivals)
        half = CANDIDATES // 2
        span = min(half * RESOLUTION, self._max / 2.0)
        spacing = span / half if span > 0.0 else RESOLUTION
        centre = min(max(self.delay, span), self._max - span)
        candidates = centre + spacing * _STEPS
        if centre != self._centre:  # other latencies: every residual anew (else only the new arrivals')
            self._centre = centre
            self._residuals = _NO_RESIDUALS
        elif self._stale:
            self._residuals = self._residuals[self._stale:]
        self._stale = 0
        known = len(self._residuals)
        if known < len(arrivals):
            velocities = np.asarray(self._velocities[known:])  # the new arrivals'
            fresh = velocities[:, None, :] - self._commanded(arrivals[known:, None] - candidates[None, :])
            self._residuals = np.concatenate([self._residuals, fresh]) if known else fresh
        residuals = self._residuals  # (n, c, 2)
        at = (self.delay - candidates[0]) / spacing  # the estimate's fractional index
        column = residuals[:, int(round(at))]
        steps = column[1:] - column[:-1]
        jumps = np.einsum("ij,ij->i", steps, steps)  # squared jumps of the residual at the estimate
        middle = len(jumps) // 2
        spikes = np.flatnonzero(jumps > max(SPIKE * SPIKE * float(np.partition(jumps, middle)[middle]),
                                            MIN_SPIKE * MIN_SPIKE))
        if len(spikes):  # a velocity step no command explains (a push): the window starts after it
            first = int(spikes[-1]) + 1
            del self._arrivals[:first], self._velocities[:first]
            self._residuals = residuals = residuals[first:]
            if len(self._arrivals) < MIN_SAMPLES:
                return None
            arrivals = arrivals[first:]
        n = len(arrivals)
        t = arrivals - _add(arrivals) / n  # (the means as ndarray.mean computes them, without its wrapper)
        t /= math.sqrt(float(t @ t))  # centred, unit norm: the direction of a slope
        centred = (residuals - _add(residuals, axis=0) / n).reshape(n, -1)  # (n, 2c): x, y of each candidate
        slope = t @ centred
        ssr = (np.einsum("ij,ij->j", centred, centred) - slope * slope).reshape(-1, 2).sum(axis=1)
        current = _interpolated(ssr, at)
        if current <= MIN_RESIDUAL ** 2 * n:
            return None  # the commands explain the window at the estimate: nothing to identify
        best = int(np.argmin(ssr))
        least, vertex = float(ssr[best]), float(best)
        if 0 < best < len(ssr) - 1:  # the vertex of the parabola through the best and its neighbours
            a, b, c = ssr[best - 1], ssr[best], ssr[best + 1]
            if a - 2.0 * b + c > 0.0:
                vertex += 0.5 * (a - c) / (a - 2.0 * b + c)
                least = min(least, _interpolated(ssr, vertex))
        least = max(least, 0.0)
        dof = max(2 * n - 5, 1)  # α, β per axis and the latency
        level = least * (1.0 + MIN_SCORE ** 2 / dof)  # latencies fitting no worse than this are not ruled out
        if current <= level:  # the estimate is not significantly worse than the best
            return None
        if least > (1.0 - MIN_EXPLAINED) * _detrended_ssr(np.asarray(self._velocities), t):
            return None  # the commands do not explain the velocities (a robot not following them)
        # The latency not ruled out nearest the estimate: where the sum of squares falls to the level, on the
        # way from the estimate to the best (linear between candidates; the vertex if the level is not crossed
        # before it).
        step = 1 if vertex > at else -1
        k = int(math.floor(at)) if step > 0 else int(math.ceil(at))
        x, value = at, current
        while (k - vertex) * step < 0.0:
            k += step
            if ssr[k] <= level:
                return candidates[0] + spacing * (x + (k - x) * (value - level) / (value - ssr[k]))
            x, value = float(k), float(ssr[k])
        return candidates[0] + spacing * vertex


_NO_RESIDUALS = np.empty((0, CANDIDATES, 2))
_COMMANDS = 256  # rows of a new command buffer (it doubles when the commands kept fill half of it)
_PENDING = 16  # most commands whose rows wait to be written (LatencyEstimator._write)
_STEPS = np.arange(-(CANDIDATES // 2), CANDIDATES // 2 + 1)  # the candidates' offsets, in spacings
_add = np.add.reduce


def _pair(values) -> tuple[float, float]:
    """``values`` (2,) as two floats (a float64 array read without building another; a pair of floats as it is)."""
    if type(values) is tuple and len(values) == 2 and type(values[0]) is float and type(values[1]) is float:
        return values
    if type(values) is not np.ndarray or values.dtype.char != "d":
        values = np.asarray(values, dtype=float)
    x, y = values.tolist()
    return x, y


def _detrended_ssr(values: np.ndarray, t: np.ndarray) -> float:
    """Sum of squares of ``values`` (n, 2) about their least-squares line in the centred, unit-norm times ``t``."""
    centred = values - values.mean(axis=0)
    slope = t @ centred
    return float(np.einsum("ij,ij->", centred, centred) - slope @ slope)


def _interpolated(values: np.ndarray, x: float) -> float:
    """``values`` at the fractional index ``x`` (clipped to the ends): the parabola through the nearest three."""
    n = len(values)
    if n < 3:
        return float(values[min(max(int(round(x)), 0), n - 1)])
    x = min(max(x, 0.0), n - 1.0)
    k = min(max(int(round(x)), 1), n - 2)
    d = x - k
    a, b, c = values[k - 1:k + 2].tolist()  # (as floats: the same double arithmetic as numpy's scalars, cheaper)
    return b + 0.5 * d * (c - a) + 0.5 * d * d * (a - 2.0 * b + c)
