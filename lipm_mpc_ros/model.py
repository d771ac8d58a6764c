"""The linear inverted pendulum (cart-table model), one horizontal axis.

State ``X = [c, c', c'']`` (CoM position in m, velocity in m/s, acceleration
in m/s²), input the CoM jerk ``u`` in m/s³, output the ZMP
``z = c - (h/g) c''`` in m. x and y share the model.

With the jerk held constant over a period ``dt`` the integration is exact::

    A = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]],  B = [dt³/6, dt²/2, dt]
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

GRAVITY: float = 9.81  # m/s²


def transition(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization of the triple integrator over ``dt`` seconds.

    Returns:
        ``(A, B)``: the 3×3 state matrix and the length-3 input vector.
    """
    A = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    B = np.array([dt**3 / 6.0, dt * dt / 2.0, dt])
    return A, B


def integrate(state: np.ndarray, jerk: np.ndarray | float, dt: float) -> np.ndarray:
    """Advance ``state`` (3,) or (3, k) by ``dt`` seconds under a constant jerk."""
    A, B = transition(dt)
    return A @ state + np.multiply.outer(B, jerk)


class ExactRobot:
    """A LIPM robot that integrates the jerk it was last commanded, exactly (:func:`integrate`).

    The robot of the tests and benchmarks that drive a controller on a clock
    set by hand: no measurement noise, no latency, no clock-jump handling. Axes
    x, y of the world frame the plan is given in.

    Attributes:
        state: (3, 2) CoM position (m), velocity (m/s), acceleration (m/s²) per axis x, y, at ``t``.
        t: Time of ``state``, in s.
        jerk: (2,) held jerk, in m/s³.
    """

    def __init__(self, com: np.ndarray, t: float) -> None:
        """At rest at CoM position ``com`` (2,) m at time ``t`` s."""
        self.state = np.zeros((3, 2))
        self.state[0] = com
        self.t, self.jerk = t, np.zeros(2)

    def advance(self, t: float) -> None:
        """Integrate the held jerk up to ``t`` (s)."""
        self.state = integrate(self.state, self.jerk, t - self.t)
        self.t = t

    def command(self, t: float, jerk: np.ndarray) -> None:
        """Hold ``jerk`` (2,) m/s³ from ``t`` (s) on."""
        self.advance(t)
        self.jerk = np.array(jerk, dtype=float)


@dataclass(frozen=True)
class LipmModel:
    """Cart-table model of a biped's CoM.

    Attributes:
        com_height: Height ``h`` of the CoM above the ground, in m.
        gravity: Gravity ``g``, in m/s².
    """

    com_height: float = 0.8
    gravity: float = GRAVITY

    @cached_property
    def omega(self) -> float:
        """Natural frequency ``ω = √(g/h)`` of the pendulum, in 1/s."""
        return float(np.sqrt(self.gravity / self.com_height))

    @cached_property
    def zmp_row(self) -> np.ndarray:
        """Output row ``C = [1, 0, -h/g]``: ``z = C X``."""
        return np.array([1.0, 0.0, -self.com_height / self.gravity])

    @cached_property
    def dcm_row(self) -> np.ndarray:
        """Row ``[1, 1/ω, 0]``: the DCM (capture point) ``ξ = c + c'/ω``."""
        return np.array([1.0, 1.0 / self.omega, 0.0])

    def zmp(self, state: np.ndarray) -> np.ndarray:
        """ZMP of ``state`` with shape (3, ...) → (...), in m."""
        return np.tensordot(self.zmp_row, state, axes=1)

    def dcm(self, state: np.ndarray) -> np.ndarray:
        """Divergent component of motion of ``state`` (3, ...) → (...), in m."""
        return np.tensordot(self.dcm_row, state, axes=1)

    def acceleration_from_zmp(self, com: np.ndarray, zmp: np.ndarray) -> np.ndarray:
        """CoM acceleration ``c'' = (g/h)(c - z)`` implied by a measured ZMP."""
        return (self.gravity / self.com_height) * (np.asarray(com) - np.asarray(zmp))
