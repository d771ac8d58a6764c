"""The feet's sampling kernel: both feet's piecewise polynomials evaluated at many times in one call.

:func:`evaluate` is what :class:`~lipm_mpc_ros.swing_foot.FeetTrajectory`
samples with (its tables are :class:`~lipm_mpc_ros.swing_foot._SegmentGrid`'s).
By default it is numpy (:func:`evaluate_numpy`: a tick's whole
``walking_trajectory`` took 70-105 µs to encode with it, 9-12 µs compiled, on
2 shared cores at load 3.6); with numba it is a compiled loop doing the same
operations in the same order: the two give the same bits.

numba is opt-in (``LIPM_MPC_NUMBA=1`` in the environment, :mod:`~lipm_mpc_ros.compiled`), because it
costs a node's start what it saves per tick (about a second, seconds where it compiles); it is loaded in the
caller's thread, before the control loop: by :func:`lipm_mpc_ros.ros.runtime.run` before a node spins, or by
the first :func:`evaluate` elsewhere. Importing this module imports neither numba nor compiles anything.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .compiled import Kernel, wanted

#: Channels per foot (x, y, z, yaw) and derivatives per channel (position, velocity, acceleration).
CHANNELS: int = 4
DERIVATIVES: int = 3
#: Index of the yaw among the 12 values of a foot at a time (position's yaw).
_YAW: int = 3

def evaluate(out: np.ndarray, slots: np.ndarray, rotation_slots: np.ndarray, times: np.ndarray,
             starts: np.ndarray, origins: np.ndarray, derivatives: np.ndarray) -> float:
    """Both feet at ``times`` (n,) written to ``out[slots[f, i, d, c]]``; returns the sum of what was written.

    ``slots`` (2, n, 3, 4) int64: foot, time, derivative, channel;
    ``rotation_slots`` (2, 2, n) int64 or empty (0, 2, 0): where ``sin(yaw/2)``,
    ``cos(yaw/2)`` of each foot go (a quaternion about z). Tables:
    ``starts`` (G,) merged segment starts in s, ``origins`` (2, G + 1) in s,
    ``derivatives`` (2, G + 1, D + 1, 12) coefficients per power of the time
    since the origin. The sum (sequential, per time foot 0 then foot 1) is
    finite exactly when every value is. ``out`` may be unaligned.
    """
    kernel = _KERNEL.compiled
    if kernel is None:
        kernel = (wanted() and load()) or evaluate_numpy
    return kernel(out, slots, rotation_slots, times, starts, origins, derivatives)


def evaluate_numpy(out: np.ndarray, slots: np.ndarray, rotation_slots: np.ndarray, times: np.ndarray,
                   starts: np.ndarray, origins: np.ndarray, derivatives: np.ndarray) -> float:
    """:func:`evaluate` with numpy: the compiled kernel's operations, in its order (the same results)."""
    times = np.asarray(times, dtype=float)
    n = times.shape[0]
    g = np.searchsorted(starts, times, side="right")
    terms = derivatives.transpose(2, 0, 1, 3)[:, :, g]  # (D + 1, 2, n, 12): the coefficients, power first
    # tau^k as the kernel makes it: 1, then one product by tau per power (a sequential cumulative product).
    powers = np.empty(terms.shape[:3])
    powers[0] = 1.0
    powers[1:] = times[None, :] - origins[:, g]
    np.multiply.accumulate(powers, axis=0, out=powers)
    np.multiply(powers[:, :, :, None], terms, out=terms)
    # The kernel's sum over the powers, from 0.0 and in order: a sequential accumulation (+ 0.0: from +0.0).
    values = np.add.accumulate(terms, axis=0)[-1] + 0.0  # (2, n, 12)
    out[slots] = values.reshape(2, n, DERIVATIVES, CHANNELS)
    # The kernel's total: per time, foot 0 then foot 1, their 12 values in order, one after the other.
    total = float(np.add.accumulate(values.transpose(1, 0, 2).ravel())[-1]) if n else 0.0
    if rotation_slots.shape[0] > 0:
        half = (0.5 * values[:, :, _YAW]).ravel().tolist()  # libm's sin and cos, as the kernel's
        out[rotation_slots[0].ravel()] = list(map(math.sin, half))
        out[rotation_slots[1].ravel()] = list(map(math.cos, half))
    return total


def _evaluate_loops(out, slots, rotation_slots, times, starts, origins, derivatives):  # pragma: no cover (compiled)
    """The compiled kernel's source (numba compiles it; see :func:`evaluate`)."""
    total = 0.0
    rotations = rotation_slots.shape[0] > 0
    values = np.empty(DERIVATIVES * CHANNELS)
    for i in range(times.shape[0]):
        t = times[i]
        g = np.searchsorted(starts, t, side="right")
        for f in range(2):
            tau = t - origins[f, g]
            values[:] = 0.0
            power = 1.0
            for k in range(derivatives.shape[2]):
                for c in range(DERIVATIVES * CHANNELS):
                    values[c] += power * derivatives[f, g, k, c]
                power *= tau
            for d in range(DERIVATIVES):
                for c in range(CHANNELS):
                    out[slots[f, i, d, c]] = values[CHANNELS * d + c]
                    total += values[CHANNELS * d + c]
            if rotations:
                out[rotation_slots[0, f, i]] = math.sin(0.5 * values[_YAW])
                out[rotation_slots[1, f, i]] = math.cos(0.5 * values[_YAW])
    return total


def _signature(numba):
    a = numba.types.Array
    return numba.float64(
        a(numba.float64, 1, "A", aligned=False),  # out: e.g. a view of a CDR buffer from byte 4
        a(numba.int64, 4, "A"), a(numba.int64, 3, "A"),  # slots, rotation_slots
        a(numba.float64, 1, "A"), a(numba.float64, 1, "A"),  # times, starts
        a(numba.float64, 2, "A"), a(numba.float64, 4, "A"))  # origins, derivatives


_KERNEL = Kernel(_evaluate_loops, _signature)


def load() -> Callable[..., float] | None:
    """Import numba and compile the kernel (or load it from numba's cache), in this thread; None on failure
    (no numba, or it cannot compile here: the numpy path stays, :func:`status` says why).

    From then on :func:`evaluate` runs compiled. A second call returns the same kernel; a failure is not retried.
    """
    return _KERNEL.load()


def status() -> str:
    """What happened to the compiled kernel: ``not loaded``, ``compiled (loaded in ... s)`` or ``failed: <why>``."""
    return _KERNEL.status
