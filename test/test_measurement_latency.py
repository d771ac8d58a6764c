"""The latency identification's cheap tick (issue 20, "the tick is Python around small calculations"): the same
estimates, to the bit, as the formulas it was written with before (numpy on every command and arrival, the
window's residuals stacked anew at every fit), on streams with and without latency, noise, pushes and a fast
stream. ``ReferenceLatency`` below is that earlier implementation, kept as the oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lipm_mpc_ros import measurement_latency as ml
from lipm_mpc_ros.measurement_latency import LatencyEstimator
from test_delay_margin import DT, commanded_walk, smooth_jerks


class ReferenceLatency:
    """:class:`LatencyEstimator` as it was before its tick was made cheap (identification on, constants of ml)."""

    def __init__(self, delay: float = 0.0, max_delay: float = 0.08) -> None:
        self.delay = self._target = delay
        self._max = max(max_delay, delay)
        self.updates = 0
        self._times, self._kinematics, self._arrivals, self._velocities, self._rows = [], [], [], [], []
        self._centre, self._fitted, self._moving, self._last = math.nan, -math.inf, False, -math.inf

    def command(self, t: float, jerk) -> None:
        jerk = np.asarray(jerk, dtype=float)
        times, kinematics = self._times, self._kinematics
        if times and t <= times[-1]:
            if t == times[-1]:
                kinematics[-1] = np.vstack([kinematics[-1][:2], jerk])
            return
        if times:
            w, a, u = kinematics[-1]
            h = t - times[-1]
            kinematics.append(np.vstack([w + a * h + u * (h * h / 2.0), a + u * h, jerk]))
        else:
            kinematics.append(np.vstack([np.zeros((2, 2)), jerk]))
        times.append(float(t))
        oldest = t - ml.WINDOW - self._max - ml.RESOLUTION
        drop = 0
        while drop + 1 < len(times) and times[drop + 1] <= oldest:
            drop += 1
        del times[:drop], kinematics[:drop]

    def observe(self, arrival: float, velocity) -> float:
        arrival, last = float(arrival), self._last
        if not self._times or arrival <= last:
            return arrival - self.delay
        self._last = arrival
        if math.isfinite(last):
            limit = ml.RATE * (arrival - last)
            self.delay += min(max(self._target - self.delay, -limit), limit)
        arrivals = self._arrivals
        if arrivals and arrival < arrivals[-1] + ml.WINDOW / ml.MAX_SAMPLES - 1e-9:
            return arrival - self.delay
        arrivals.append(arrival)
        self._velocities.append(np.asarray(velocity, dtype=float))
        self._rows.append(None)
        first = 0
        while arrivals[first] < arrival - ml.WINDOW:
            first += 1
        del arrivals[:first], self._velocities[:first], self._rows[:first]
        if len(arrivals) >= ml.MIN_SAMPLES and (self._moving or arrival >= self._fitted + ml.FIT_INTERVAL - 1e-9):
            self._fitted = arrival
            found = self._fit()
            self._moving = found is not None
            if found is not None:
                self._target = min(max(found, 0.0), self._max)
                self.updates += 1
        return arrival - self.delay

    def _commanded(self, s: np.ndarray) -> np.ndarray:
        times = np.asarray(self._times)
        w, a, u = np.asarray(self._kinematics).transpose(1, 0, 2)
        k = np.maximum(np.searchsorted(times, s, side="right") - 1, 0)
        h = np.maximum(s - times[k], 0.0)[..., None]
        return w[k] + h * (a[k] + (0.5 * h) * u[k])

    def _fit(self) -> float | None:
        arrivals, velocities = np.asarray(self._arrivals), np.asarray(self._velocities)
        half = ml.CANDIDATES // 2
        span = min(half * ml.RESOLUTION, self._max / 2.0)
        spacing = span / half if span > 0.0 else ml.RESOLUTION
        centre = min(max(self.delay, span), self._max - span)
        candidates = centre + spacing * np.arange(-half, half + 1)
        rows = self._rows
        if centre != self._centre:
            self._centre = centre
            rows[:] = [None] * len(rows)
        new = [i for i, row in enumerate(rows) if row is None]
        if new:
            fresh = velocities[new, None, :] - self._commanded(arrivals[new, None] - candidates[None, :])
            for i, row in zip(new, fresh):
                rows[i] = row
        residuals = np.asarray(rows)
        at = (self.delay - candidates[0]) / spacing
        steps = np.diff(residuals[:, int(round(at))], axis=0)
        jumps = np.einsum("ij,ij->i", steps, steps)
        middle = len(jumps) // 2
        spikes = np.flatnonzero(jumps > max(ml.SPIKE ** 2 * float(np.partition(jumps, middle)[middle]),
                                            ml.MIN_SPIKE ** 2))
        if len(spikes):
            first = int(spikes[-1]) + 1
            del self._arrivals[:first], self._velocities[:first], self._rows[:first]
            if len(self._arrivals) < ml.MIN_SAMPLES:
                return None
            arrivals, velocities, residuals = arrivals[first:], velocities[first:], residuals[first:]
        n = len(arrivals)
        t = arrivals - arrivals.mean()
        t /= math.sqrt(float(t @ t))
        centred = (residuals - residuals.mean(axis=0)).reshape(n, -1)
        slope = t @ centred
        ssr = (np.einsum("ij,ij->j", centred, centred) - slope * slope).reshape(-1, 2).sum(axis=1)
        current = ml._interpolated(ssr, at)
        if current <= ml.MIN_RESIDUAL ** 2 * n:
            return None
        best = int(np.argmin(ssr))
        least, vertex = float(ssr[best]), float(best)
        if 0 < best < len(ssr) - 1:
            a, b, c = ssr[best - 1], ssr[best], ssr[best + 1]
            if a - 2.0 * b + c > 0.0:
                vertex += 0.5 * (a - c) / (a - 2.0 * b + c)
                least = min(least, ml._interpolated(ssr, vertex))
        least = max(least, 0.0)
        level = least * (1.0 + ml.MIN_SCORE ** 2 / max(2 * n - 5, 1))
        if current <= level:
            return None
        if least > (1.0 - ml.MIN_EXPLAINED) * ml._detrended_ssr(velocities, t):
            return None
        step = 1 if vertex > at else -1
        k = int(math.floor(at)) if step > 0 else int(math.ceil(at))
        x, value = at, current
        while (k - vertex) * step < 0.0:
            k += step
            if ssr[k] <= level:
                return candidates[0] + spacing * (x + (k - x) * (value - level) / (value - ssr[k]))
            x, value = float(k), float(ssr[k])
        return candidates[0] + spacing * vertex


def replay(estimator, velocities: np.ndarray, jerks: np.ndarray, delay_ticks: int, noise: float, seed: int,
           period: float = DT) -> list[float]:
    """Arrivals every ``period`` of the velocity ``delay_ticks`` ticks old (with noise), then the command:
    what :meth:`observe` returned at each."""
    rng = np.random.default_rng(seed)
    times = []
    for k, jerk in enumerate(jerks):
        times.append(estimator.observe(k * period, velocities[max(k - delay_ticks, 0)] + rng.normal(0.0, noise, 2)))
        estimator.command(k * period, jerk)
    return times


def pushed(velocities: np.ndarray) -> np.ndarray:
    return velocities + np.where(np.arange(len(velocities))[:, None] >= 150, [0.2, -0.1], 0.0)


STREAMS = {  # name: (velocities from the jerks, delay in ticks, noise m/s, estimator's start and bound)
    "no latency": (lambda v: v, 0, 0.0, (0.0, 0.08)),
    "30 ms": (lambda v: v, 3, 0.0, (0.0, 0.08)),
    "50 ms, noise": (lambda v: v, 5, 0.005, (0.0, 0.08)),
    "70 ms, from a wrong 20 ms": (lambda v: v, 7, 0.001, (0.02, 0.08)),
    "beyond the bound": (lambda v: v, 8, 0.0, (0.0, 0.04)),
    "pushed, 30 ms": (pushed, 3, 0.0, (0.03, 0.08)),
    "noise only": (lambda v: v, 0, 0.005, (0.0, 0.08)),
    "not following": (np.zeros_like, 0, 0.005, (0.0, 0.08)),
}


@pytest.mark.parametrize("name", sorted(STREAMS))
def test_the_estimates_are_those_of_the_earlier_formulas_to_the_bit(name):
    make, delay_ticks, noise, (start, bound) = STREAMS[name]
    jerks = smooth_jerks(400, seed=len(name))
    velocities = make(commanded_walk(jerks))
    fast, reference = LatencyEstimator(start, bound), ReferenceLatency(start, bound)
    got = replay(fast, velocities, jerks, delay_ticks, noise, seed=7)
    assert got == replay(reference, velocities, jerks, delay_ticks, noise, seed=7)
    assert (fast.delay, fast.updates) == (reference.delay, reference.updates)
    if delay_ticks and name != "beyond the bound":  # the streams with a latency identify it
        assert fast.delay == pytest.approx(delay_ticks * DT, abs=0.005)
        assert fast.updates > 0 or start == delay_ticks * DT


def test_a_fast_stream_is_thinned_alike():
    """500 Hz arrivals, 3 ms apart from the window's thinning: the same estimates as the earlier formulas."""
    jerks = smooth_jerks(1500, seed=3)
    velocities = commanded_walk(jerks, dt=0.002)
    fast, reference = LatencyEstimator(), ReferenceLatency()
    assert replay(fast, velocities, jerks, 20, 0.001, 1, 0.002) == replay(reference, velocities, jerks, 20, 0.001,
                                                                          1, 0.002)
    assert fast.delay == pytest.approx(0.04, abs=0.005)


def test_a_command_at_the_same_time_replaces_the_jerk():
    """The node may command twice at one time: the later jerk holds, as before."""
    jerks = smooth_jerks(200, seed=5)
    velocities = commanded_walk(jerks)
    fast, reference = LatencyEstimator(), ReferenceLatency()
    for estimator in (fast, reference):
        for k, jerk in enumerate(jerks):
            estimator.observe(k * DT, velocities[max(k - 4, 0)])
            estimator.command(k * DT, -jerk)  # replaced at once
            estimator.command(k * DT, jerk)
    assert (fast.delay, fast.updates) == (reference.delay, reference.updates) and fast.updates > 0


def test_the_command_buffer_moves_and_grows_without_changing_an_estimate():
    """The commands are kept as rows of one array (a fit reads them as a view): at 1 kHz about 385 of them are kept,
    so the buffer of 256 rows doubles (twice) and then moves its rows to its start again and again; numpy-scalar
    times (a simulator's time grid) are kept as floats. The estimates are the earlier formulas', to the bit."""
    period = 0.001
    jerks = smooth_jerks(3000, seed=11)
    velocities = commanded_walk(jerks, dt=period)
    fast, reference = LatencyEstimator(), ReferenceLatency()
    times = np.arange(len(jerks)) * period  # np.float64 times
    got, expected = [], []
    for estimator, out in ((fast, got), (reference, expected)):
        for k, (t, jerk) in enumerate(zip(times, jerks)):
            out.append(estimator.observe(t, velocities[max(k - 25, 0)]))
            estimator.command(t, jerk)
    assert got == expected and (fast.delay, fast.updates) == (reference.delay, reference.updates)
    assert fast.delay == pytest.approx(0.025, abs=0.005)
    assert len(fast._commands) == 1024 and len(fast._times) > 256  # grown, and moved (3000 commands through it)
    assert all(type(value) is float for value in fast._newest) and type(fast._times[-1]) is float
    assert len(fast._pending) < 16  # the newest rows wait for the next fit (or the 16th command) to be written
    fast._write()
    newest = fast._commands[fast._first + len(fast._times) - 1]
    assert newest.tolist() == [fast._times[-1], *fast._newest] and not fast._pending


def test_the_rows_written_late_are_the_commands_rows_through_gaps_and_replacements():
    """The latest commands' rows wait to be written (at the next fit, or every 16th command: the ticks without a fit
    write none): through gaps that drop commands before their rows were written, a command replaced at its time
    while its row waits, and stretches without arrivals, the rows are the earlier formulas' (the same times and
    kinematics, to the bit) and so are the estimates."""
    jerks = smooth_jerks(900, seed=7)
    velocities = commanded_walk(jerks)
    fast, reference = LatencyEstimator(), ReferenceLatency()
    rng = np.random.default_rng(4)
    times = np.cumsum(np.where(rng.random(len(jerks)) < 0.02, 0.5, DT))  # gaps of 0.5 s: longer than those kept
    replaced = rng.random(len(jerks)) < 0.1
    silent = (np.arange(len(jerks)) // 40) % 3 == 2  # stretches of 40 commands without an arrival
    waited = dropped = 0
    for k, (t, jerk) in enumerate(zip(times, jerks)):
        for estimator in (fast, reference):
            if not silent[k]:
                assert estimator is reference or fast.observe(t, velocities[max(k - 3, 0)]) == reference.observe(
                    t, velocities[max(k - 3, 0)])
            before = len(fast._pending)
            if replaced[k]:
                estimator.command(t, -jerk)  # replaced at once, its row perhaps not written yet
            estimator.command(t, jerk)
            if estimator is fast:
                dropped += 0 < len(fast._pending) < before + 1  # a gap dropped rows not written yet
        waited = max(waited, len(fast._pending))
        if k % 23 == 3 or k == len(jerks) - 1:
            fast._write()
            rows = fast._commands[fast._first:fast._first + len(fast._times)]
            kinematics = np.array([[t_k, *m.ravel()] for t_k, m in zip(reference._times, reference._kinematics)])
            assert fast._times == reference._times and np.array_equal(rows, kinematics)
    assert (fast.delay, fast.updates) == (reference.delay, reference.updates) and fast.updates > 0
    assert waited == 15 and dropped > 0  # rows waited up to the 16th command; some were dropped unwritten


def test_a_reset_starts_a_new_command_buffer():
    """After :meth:`reset` the commands before it are gone: the estimates are those of a new estimator (started
    at the estimate kept)."""
    jerks = smooth_jerks(600, seed=2)
    velocities = commanded_walk(jerks)
    used = LatencyEstimator()
    replay(used, velocities, jerks, 3, 0.0, seed=1)
    used.reset()
    fresh = LatencyEstimator(used.delay)
    assert replay(used, velocities, jerks, 3, 0.0, seed=4) == replay(fresh, velocities, jerks, 3, 0.0, seed=4)
    assert used.delay == fresh.delay


def _interpolated_on_numpy_scalars(values: np.ndarray, x: float) -> float:
    """ml._interpolated as it was written before it read its three values as floats (numpy scalars)."""
    n = len(values)
    x = min(max(x, 0.0), n - 1.0)
    k = min(max(int(round(x)), 1), n - 2)
    d = x - k
    a, b, c = values[k - 1], values[k], values[k + 1]
    return float(b + 0.5 * d * (c - a) + 0.5 * d * d * (a - 2.0 * b + c))


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.floats(0.0, 1e3), min_size=3, max_size=9), x=st.floats(-1.0, 10.0))
def test_the_interpolation_on_floats_is_the_numpy_scalars_to_the_bit(values, x):
    """The fit's parabola through three sums of squares, on floats, is what numpy's scalars gave (the same double
    arithmetic), to the bit (the oracle above calls ml._interpolated itself, so this is checked here)."""
    array = np.array(values) * np.array([1e-12, 1.0, 1e-30] * 3)[:len(values)]  # the scales of a fit's sums
    got = ml._interpolated(array, x)
    assert type(got) is float and got == _interpolated_on_numpy_scalars(array, x)
