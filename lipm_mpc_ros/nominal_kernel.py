"""The nominal tick's plan in one compiled call: references, unconstrained optimum, worst polygon excess.

On most ticks the MPC's answer is the unconstrained optimum
(:meth:`WalkingMpc.solve <lipm_mpc_ros.mpc.WalkingMpc.solve>`): the
references at the horizon's samples
(:meth:`Timeline.reference_values <lipm_mpc_ros.timeline.Timeline.reference_values>`),
one product of the condensed law with them and the state (the whitened
optimum, its jerks, its ZMP at the interval ends, its states at the samples),
and the worst excess of that ZMP over the support polygons there. With numpy
that is about twenty calls, each cheap but each one more piece of code to
bring back into the caches at every tick, since a control loop sleeps
between ticks: 20 µs a tick in a tight loop, 36 µs with 0.5 ms of sleep
between ticks, against 10 µs and 14 µs compiled (2 shared cores, S1: T =
0.1 s, N = 16). :func:`plan` is that compiled loop.

It is loaded on request only (``LIPM_MPC_NUMBA=1``, :mod:`~lipm_mpc_ros.compiled`),
by the first :class:`~lipm_mpc_ros.mpc.WalkingMpc` built (a node builds its
controller before its loop). It sums in another order than numpy's BLAS, so
its plan equals the numpy path's to rounding (relative 1e-12, tested), not to
the bit; the same process always takes the same path.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator

import numpy as np

from .compiled import Kernel

#: Columns of the reference tables' weights: ``[1, τ - t_a, e^{ω(τ - t_b)}, e^{min(ω(t_a - τ), 0)}]``.
_WEIGHTS: int = 4


def _plan_loops(times, state, knot_times, segment_terms, rates, table, law, inputs, out, normals, offsets,
                first_point):  # pragma: no cover (compiled)
    """The compiled kernel's source (see :func:`plan`)."""
    for axis in range(2):
        for row in range(3):
            inputs[row, axis] = state[row, axis]
    weights = np.empty(_WEIGHTS)
    for k in range(times.shape[0]):
        tau = times[k]
        segment = np.searchsorted(knot_times, tau, side="right")
        for j in range(_WEIGHTS):
            weights[j] = tau * rates[j] - segment_terms[segment, j]
        weights[2] = math.exp(weights[2])
        weights[3] = math.exp(min(weights[3], 0.0))
        for c in range(6):  # ZMP, CoM, CoM velocity × (x, y)
            value = 0.0
            for j in range(_WEIGHTS):
                value += weights[j] * table[segment, j, c]
            inputs[3 + 3 * k + c // 2, c % 2] = value
    for i in range(law.shape[0]):
        x = 0.0
        y = 0.0
        for j in range(law.shape[1]):
            x += law[i, j] * inputs[j, 0]
            y += law[i, j] * inputs[j, 1]
        out[i, 0] = x
        out[i, 1] = y
    worst = -math.inf
    for p in range(offsets.shape[0]):
        zx = out[first_point + p, 0]
        zy = out[first_point + p, 1]
        for e in range(offsets.shape[1]):
            excess = normals[p, e, 0] * zx + normals[p, e, 1] * zy - offsets[p, e]
            if excess > worst:
                worst = excess
    return worst


def _signature(numba):
    f8 = numba.float64
    a = numba.types.Array
    return f8(a(f8, 1, "A"), a(f8, 2, "A"),                     # times, state
              a(f8, 1, "A"), a(f8, 2, "A"), a(f8, 1, "A"), a(f8, 3, "A"),  # the timeline's reference tables
              a(f8, 2, "A"), a(f8, 2, "A"), a(f8, 2, "A"),       # law, inputs, out
              a(f8, 3, "A"), a(f8, 2, "A"), numba.int64)         # normals, offsets, first point row


_KERNEL = Kernel(_plan_loops, _signature)


def load() -> Callable[..., float] | None:
    """Load the compiled kernel now, in this thread (:meth:`~lipm_mpc_ros.compiled.Kernel.load`); None on failure.
    Loaded is not used: :func:`enable` makes it the default, :func:`using` picks a path for a while."""
    return _KERNEL.load()


def enable() -> Callable[..., float] | None:
    """Load the kernel and make it the path of every tick from now on (what ``LIPM_MPC_NUMBA=1`` asks: the first
    :class:`~lipm_mpc_ros.mpc.WalkingMpc` built calls it); None, and numpy, where it cannot load."""
    global _default
    _default = load()
    return _default


def compiled() -> Callable[..., float] | None:
    """The kernel a tick runs: the compiled one once enabled (:func:`enable`) or within :func:`using` it, else
    None: the caller's numpy path."""
    if _override is None:
        return _default
    return _KERNEL.compiled if _override else None


_default: Callable[..., float] | None = None  # (enable)
_override: bool | None = None  # (using)


def status() -> str:
    """``not loaded``, ``compiled (loaded in ... s)`` or ``failed: <why>``."""
    return _KERNEL.status


@contextlib.contextmanager
def using(kernel: bool) -> Iterator[None]:
    """Within it, the compiled kernel (``kernel`` True: loaded first, where numba can) or the numpy path (False),
    whatever the environment asks: to time or compare both in one process."""
    global _override
    previous, _override = _override, kernel
    if kernel:
        load()  # (where it cannot load, compiled() stays None: numpy)
    try:
        yield
    finally:
        _override = previous


def plan(kernel: Callable[..., float], times: np.ndarray, state: np.ndarray,
         reference_tables: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], law: np.ndarray,
         inputs: np.ndarray, out: np.ndarray, normals: np.ndarray, offsets: np.ndarray, first_point: int) -> float:
    """The nominal tick's plan through the compiled ``kernel``; returns the worst polygon excess, in m.

    Args:
        times: (N,) the samples' times, s.
        state: (3, 2) the CoM state planned from: position m, velocity m/s, acceleration m/s² × (x, y).
        reference_tables: :attr:`Timeline.reference_tables <lipm_mpc_ros.timeline.Timeline.reference_tables>`.
        law: (R, 3 + 3N) the law from ``inputs`` to the plan (:meth:`WalkingMpc._build_unconstrained_map
            <lipm_mpc_ros.mpc.WalkingMpc._build_unconstrained_map>`).
        inputs: (3 + 3N, 2) written: the state, then ZMP, CoM and CoM velocity references per sample.
        out: (R, 2) written: ``law @ inputs``.
        normals, offsets: (P, E, 2) and (P, E) the support polygons' half-planes at the P points whose ZMP is
            ``out[first_point:first_point + P]``.
    """
    return kernel(times, state, *reference_tables, law, inputs, out, normals, offsets, first_point)
