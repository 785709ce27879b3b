"""Rigid-body dynamics of the 2-DoF planar arm: ``B(q) q'' + C(q, q') q' + G(q) = tau`` (docs/model.md: the
arm model).

q1 is measured from the horizontal +x axis, q2 relative to link 1; gravity acts along -y.
The matrices carry the corrections to the paper (docs/model.md) (``B22 = I2 + m2 (l2/2)^2``, ``h = -m2 l1 l2
s2 / 2``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .parameters import ArmParameters


def mass_matrix(q: ArrayLike, p: ArmParameters) -> np.ndarray:
    """Inertia matrix ``B(q)`` [kg m^2], eq (18)."""
    a1, a2, a3, _, _ = p.base_tuple
    c2 = math.cos(float(q[1]))
    b12 = a2 + a3 * c2
    return np.array([[a1 + 2.0 * a3 * c2, b12], [b12, a2]])


def coriolis_matrix(q: ArrayLike, qdot: ArrayLike, p: ArmParameters) -> np.ndarray:
    """Christoffel-symbol Coriolis/centrifugal matrix ``C(q, q')`` [kg m^2/s], eq (19).

    With this choice ``B' - 2C`` is skew-symmetric.
    """
    a3 = p.base_tuple[2]
    h = -a3 * math.sin(float(q[1]))
    v1, v2 = float(qdot[0]), float(qdot[1])
    return np.array([[h * v2, h * (v1 + v2)], [-h * v1, 0.0]])


def gravity(q: ArrayLike, p: ArmParameters) -> np.ndarray:
    """Gravity torque ``G(q) = dU_g/dq`` [N m], eq (20)."""
    a4, a5 = p.base_tuple[3:]
    c12 = math.cos(float(q[0]) + float(q[1]))
    return np.array([a4 * math.cos(float(q[0])) + a5 * c12, a5 * c12])


def gravity_potential(q: ArrayLike, p: ArmParameters) -> float:
    """Gravity potential energy ``U_g(q)`` [J], zero with both links horizontal at the base height."""
    a4, a5 = p.base_tuple[3:]
    return a4 * math.sin(float(q[0])) + a5 * math.sin(float(q[0]) + float(q[1]))


def kinetic_energy(q: ArrayLike, qdot: ArrayLike, p: ArmParameters) -> float:
    """Kinetic energy ``q'^T B(q) q' / 2`` [J]."""
    v = np.asarray(qdot, dtype=float)
    return 0.5 * float(v @ mass_matrix(q, p) @ v)


def joint_acceleration(
    q1: float, q2: float, v1: float, v2: float, tau1: float, tau2: float, p: ArmParameters
) -> tuple[float, float]:
    """Solve eq (1) for ``q''`` [rad/s^2] given the total joint torque (scalar hot path).

    Parameters
    ----------
    q1, q2 : float
        Joint angles [rad].
    v1, v2 : float
        Joint velocities [rad/s].
    tau1, tau2 : float
        Total joint torques (muscles plus external) [N m].
    p : ArmParameters
        Arm parameters.
    """
    a1, a2, a3, a4, a5 = p.base_tuple
    c2, s2 = math.cos(q2), math.sin(q2)
    c12 = math.cos(q1 + q2)
    b11 = a1 + 2.0 * a3 * c2
    b12 = a2 + a3 * c2
    h = -a3 * s2
    # right-hand side tau - C q' - G
    r1 = tau1 - (h * v2 * v1 + h * (v1 + v2) * v2) - (a4 * math.cos(q1) + a5 * c12)
    r2 = tau2 + h * v1 * v1 - a5 * c12
    det = b11 * a2 - b12 * b12
    return ((a2 * r1 - b12 * r2) / det, (b11 * r2 - b12 * r1) / det)
