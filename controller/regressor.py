"""Dynamic regressor of the 2-DoF arm and the row-block actuator parameterisation (docs/model.md: the base
parameters, the adaptive position control and the row-block parameters).

``Y(q, qdot, qdot_r, qddot_r) a = B(q) qddot_r + C(q, qdot) qdot_r + G(q)`` with the five base parameters
``a`` of S2.3, and ``K^-1 Y a = Y_new Pi_new`` with the eight row-scaled parameters ``Pi_new`` of S5.3.
The scalar function :func:`regressor_rows` is the hot-path form used by the controller; the matrix
functions are for tests and tools.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "base_parameters",
    "model_acceleration",
    "pi_new",
    "regressor",
    "regressor_new",
    "regressor_rows",
]


def base_parameters(
    m1: float, m2: float, l1: float, l2: float, I1: float, I2: float, g: float
) -> tuple[float, float, float, float, float]:
    """Base dynamic parameters a1..a5 of S2.3 from the physical link data (CoM at mid-link).

    Parameters
    ----------
    m1, m2 : float
        Link masses [kg].
    l1, l2 : float
        Link lengths [m].
    I1, I2 : float
        Link inertias about their own centre of mass [kg m^2].
    g : float
        Gravity acceleration [m/s^2].

    Returns
    -------
    tuple of float
        ``(a1, a2, a3, a4, a5)`` in [kg m^2] (a1-a3) and [N m] (a4, a5).
    """
    lc1, lc2 = 0.5 * l1, 0.5 * l2
    return (
        I1 + m1 * lc1**2 + I2 + m2 * (l1**2 + lc2**2),
        I2 + m2 * lc2**2,
        m2 * l1 * lc2,
        (m1 * lc1 + m2 * l1) * g,
        m2 * lc2 * g,
    )


def pi_new(a: tuple[float, ...] | np.ndarray, k1: float, k2: float) -> tuple[float, ...]:
    """Row-block parameter vector ``Pi_new`` (S5.3).

    Parameters
    ----------
    a : sequence of 5 float
        Base parameters a1..a5 (S2.3).
    k1, k2 : float
        Actuator constants ``k_i = K_i R_i`` [m].

    Returns
    -------
    tuple of 8 float
        ``(a1/k1, a2/k1, a3/k1, a4/k1, a5/k1, a2/k2, a3/k2, a5/k2)``; [kg m] for entries 1-3, 6, 7 and
        [N] for entries 4, 5, 8.
    """
    a1, a2, a3, a4, a5 = (float(v) for v in a)
    return (a1 / k1, a2 / k1, a3 / k1, a4 / k1, a5 / k1, a2 / k2, a3 / k2, a5 / k2)


def regressor_rows(
    q1: float, q2: float, qd1: float, qd2: float, vr1: float, vr2: float, ar1: float, ar2: float
) -> tuple[tuple[float, float, float, float, float], tuple[float, float, float]]:
    """Non-zero entries of ``Y_new`` as scalars (hot path).

    Parameters
    ----------
    q1, q2 : float
        Joint angles [rad].
    qd1, qd2 : float
        Joint velocities [rad/s] (inside C).
    vr1, vr2 : float
        Reference velocity ``qdot_r`` [rad/s] (the vector C multiplies).
    ar1, ar2 : float
        Reference acceleration ``qddot_r`` [rad/s^2].

    Returns
    -------
    row1 : tuple of 5 float
        ``(Y11, Y12, Y13, Y14, Y15)``.
    row2 : tuple of 3 float
        ``(Y22, Y23, Y25)`` (Y21 = Y24 = 0).
    """
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    c12 = math.cos(q1 + q2)
    row1 = (
        ar1,
        ar2,
        c2 * (2.0 * ar1 + ar2) - s2 * qd2 * vr1 - s2 * (qd1 + qd2) * vr2,
        math.cos(q1),
        c12,
    )
    row2 = (ar1 + ar2, c2 * ar1 + s2 * qd1 * vr1, c12)
    return row1, row2


def regressor(q: np.ndarray, qdot: np.ndarray, qdot_r: np.ndarray, qddot_r: np.ndarray) -> np.ndarray:
    """Regressor ``Y`` (2x5) of S5.2, ``Y a = B qddot_r + C(q, qdot) qdot_r + G``.

    Parameters
    ----------
    q, qdot, qdot_r, qddot_r : array_like, shape (2,)
        Joint angles [rad], velocities [rad/s], reference velocity [rad/s], reference acceleration
        [rad/s^2].

    Returns
    -------
    numpy.ndarray, shape (2, 5)
    """
    r1, r2 = regressor_rows(*q, *qdot, *qdot_r, *qddot_r)
    return np.array([r1, (0.0, r2[0], r2[1], 0.0, r2[2])])


def regressor_new(q: np.ndarray, qdot: np.ndarray, qdot_r: np.ndarray, qddot_r: np.ndarray) -> np.ndarray:
    """Row-block regressor ``Y_new`` (2x8) of S5.3, ``Y_new Pi_new = K^-1 Y a``.

    Parameters
    ----------
    q, qdot, qdot_r, qddot_r : array_like, shape (2,)
        As for :func:`regressor`.

    Returns
    -------
    numpy.ndarray, shape (2, 8)
    """
    r1, r2 = regressor_rows(*q, *qdot, *qdot_r, *qddot_r)
    return np.array([(*r1, 0.0, 0.0, 0.0), (0.0,) * 5 + r2])


def model_acceleration(
    q1: float, q2: float, qd1: float, qd2: float, tau1: float, tau2: float, pihat: tuple[float, ...]
) -> tuple[float, float]:
    """Joint acceleration predicted by the ``Pi_hat`` model for a normalised torque (S10.1a, ``model``).

    Solves ``K^-1 (B qddot + C qdot + G) = tau_new`` with ``K^-1 B``, ``K^-1 C`` and ``K^-1 G`` built
    from ``Pi_hat`` (row 1 scaled by 1/k1, row 2 by 1/k2), by Cramer's rule.

    Parameters
    ----------
    q1, q2 : float
        Joint angles [rad].
    qd1, qd2 : float
        Joint velocities [rad/s].
    tau1, tau2 : float
        Normalised torque ``tau_new = Phi P`` [N].
    pihat : sequence of 8 float
        Parameter estimate (S5.3 units).

    Returns
    -------
    tuple of 2 float
        ``qddot`` [rad/s^2].

    Raises
    ------
    ZeroDivisionError
        If the model mass matrix is singular (not reachable for positive inertia estimates).
    """
    p1, p2, p3, p4, p5, p6, p7, p8 = pihat
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    c12 = math.cos(q1 + q2)
    b11 = p1 + 2.0 * p3 * c2
    b12 = p2 + p3 * c2
    b21 = p6 + p7 * c2
    b22 = p6
    r1 = tau1 - (-p3 * s2 * (qd2 * qd1 + (qd1 + qd2) * qd2) + p4 * math.cos(q1) + p5 * c12)
    r2 = tau2 - (p7 * s2 * qd1 * qd1 + p8 * c12)
    det = b11 * b22 - b12 * b21
    return (r1 * b22 - b12 * r2) / det, (b11 * r2 - b21 * r1) / det
