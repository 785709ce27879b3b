"""Actuator geometry and the analytic kernel decoupling of one antagonistic joint (docs/model.md: the muscle
torque, the muscle derivatives, the kernel-based decoupling and the stiffness control).

Per joint, with ``x = q - q_off``, ``l_a = l_max - R x``, ``l_b = l_min + R x``:

* ``phi_a = l_a^2 - l_min^2``, ``phi_b = l_b^2 - l_min^2`` [m^2], ``Phi_i = [phi_a, -phi_b]``;
* ``Phi_i^+ = [phi_a, -phi_b]^T / rho^2`` [1/m^2] with ``rho^2 = phi_a^2 + phi_b^2``;
* ``n_i = [phi_b, phi_a]^T / rho`` (unit, positively oriented kernel basis);
* ``M_i = 2 R [l_a, l_b]`` [m^2], so that ``S_i = k_i M_i P_i``;
* ``A_i = M_i n_i = 2 R (l_a phi_b + l_b phi_a) / rho`` [m^2];

and their closed-form derivatives with respect to ``q_i``. :func:`joint_terms` is the scalar hot-path
form; the ``*_matrix`` functions assemble the 2-joint block-diagonal matrices for tests and tools.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .parameters import JointGeometry

__all__ = [
    "JointTerms",
    "actuator_matrix",
    "clamp_nu",
    "joint_terms",
    "kernel_basis",
    "nu_bounds",
    "pseudo_inverse",
    "stiffness_map",
]


class JointTerms(NamedTuple):
    """Geometry of one joint at one posture and its derivatives with respect to ``q_i``.

    Attributes
    ----------
    la, lb : float
        Muscle lengths [m].
    phi_a, phi_b : float
        ``l^2 - l_min^2`` [m^2] (``Phi_i = [phi_a, -phi_b]``).
    pinv_a, pinv_b : float
        Entries of ``Phi_i^+`` [1/m^2].
    n_a, n_b : float
        Entries of the unit kernel vector ``n_i`` [-].
    M_a, M_b : float
        Entries of ``M_i = 2 R [l_a, l_b]`` [m^2].
    A : float
        ``M_i n_i`` [m^2].
    dpinv_a, dpinv_b : float
        ``dPhi_i^+/dq_i`` [1/(m^2 rad)].
    dn_a, dn_b : float
        ``dn_i/dq_i`` [1/rad].
    dM_a, dM_b : float
        ``dM_i/dq_i = 2 R^2 [-1, 1]`` [m^2/rad].
    """

    la: float
    lb: float
    phi_a: float
    phi_b: float
    pinv_a: float
    pinv_b: float
    n_a: float
    n_b: float
    M_a: float
    M_b: float
    A: float
    dpinv_a: float
    dpinv_b: float
    dn_a: float
    dn_b: float
    dM_a: float
    dM_b: float


def joint_terms(q: float, g: JointGeometry) -> JointTerms:
    """Evaluate the per-joint geometry and its closed-form q-derivatives (S6.2, S7.3).

    Parameters
    ----------
    q : float
        Joint angle [rad] (the controller passes the predicted mid-interval posture, S7.6).
    g : JointGeometry
        Muscle geometry known to the controller.

    Returns
    -------
    JointTerms
    """
    R = g.R
    lmin = g.lmin
    lmin2 = lmin * lmin
    x = q - g.q_off
    la = g.lmax - R * x
    lb = lmin + R * x
    phi_a = la * la - lmin2
    phi_b = lb * lb - lmin2
    two_r = 2.0 * R
    dphi_a = -two_r * la
    dphi_b = two_r * lb
    rho2 = phi_a * phi_a + phi_b * phi_b
    rho = math.sqrt(rho2)
    drho2 = 2.0 * (phi_a * dphi_a + phi_b * dphi_b)
    drho = drho2 / (2.0 * rho)
    rho4 = rho2 * rho2
    return JointTerms(
        la,
        lb,
        phi_a,
        phi_b,
        phi_a / rho2,  # pinv_a
        -phi_b / rho2,  # pinv_b
        phi_b / rho,  # n_a
        phi_a / rho,  # n_b
        two_r * la,  # M_a
        two_r * lb,  # M_b
        two_r * (la * phi_b + lb * phi_a) / rho,  # A
        (dphi_a * rho2 - phi_a * drho2) / rho4,  # dpinv_a
        (phi_b * drho2 - dphi_b * rho2) / rho4,  # dpinv_b
        (dphi_b * rho - phi_b * drho) / rho2,  # dn_a
        (dphi_a * rho - phi_a * drho) / rho2,  # dn_b
        -two_r * R,  # dM_a
        two_r * R,  # dM_b
    )


def nu_bounds(
    base_a: float, base_b: float, n_a: float, n_b: float, p_lo: float, p_hi: float
) -> tuple[float, float]:
    """Null-space coordinate band keeping both pressures of a joint in ``[p_lo, p_hi]`` (S6.4).

    Parameters
    ----------
    base_a, base_b : float
        ``Phi_i^+ tau_new,i`` [Pa].
    n_a, n_b : float
        Kernel vector entries (> 0 inside the joint range) [-].
    p_lo, p_hi : float
        Pressure limits [Pa].

    Returns
    -------
    nu_lo, nu_hi : float
        Bounds [Pa]; the band is empty when ``nu_lo > nu_hi`` (torque infeasible).
    """
    lo = max((p_lo - base_a) / n_a, (p_lo - base_b) / n_b)
    hi = min((p_hi - base_a) / n_a, (p_hi - base_b) / n_b)
    return lo, hi


def clamp_nu(nu: float, lo: float, hi: float) -> tuple[float, bool]:
    """Clamp the null-space state into ``[lo, hi]`` if the band is non-empty (S6.4, anti-windup).

    Parameters
    ----------
    nu : float
        Null-space coordinate [Pa].
    lo, hi : float
        Bounds from :func:`nu_bounds` [Pa].

    Returns
    -------
    nu : float
        Clamped value [Pa] (unchanged if the band is empty).
    clamped : bool
        Whether the value was changed.
    """
    if lo > hi:
        return nu, False
    if nu < lo:
        return lo, True
    if nu > hi:
        return hi, True
    return nu, False


def _blocks(
    q: np.ndarray, geometry: tuple[JointGeometry, JointGeometry], names: tuple[str, str]
) -> np.ndarray:
    out = np.zeros((2, 4))
    for i in range(2):
        t = joint_terms(float(q[i]), geometry[i])
        out[i, 2 * i] = getattr(t, names[0])
        out[i, 2 * i + 1] = getattr(t, names[1])
    return out


def actuator_matrix(q: np.ndarray, geometry: tuple[JointGeometry, JointGeometry]) -> np.ndarray:
    """``Phi(q)`` (2x4), block-diagonal ``[phi_a, -phi_b]`` per joint [m^2] (S3.3)."""
    out = _blocks(q, geometry, ("phi_a", "phi_b"))
    out[0, 1] *= -1.0
    out[1, 3] *= -1.0
    return out


def stiffness_map(q: np.ndarray, geometry: tuple[JointGeometry, JointGeometry]) -> np.ndarray:
    """``M(q)`` (2x4), block-diagonal ``2 R [l_a, l_b]`` [m^2]; ``S = K M P`` (S3.6)."""
    return _blocks(q, geometry, ("M_a", "M_b"))


def pseudo_inverse(q: np.ndarray, geometry: tuple[JointGeometry, JointGeometry]) -> np.ndarray:
    """``Phi^+(q)`` (4x2), block-diagonal closed form [1/m^2] (S6.2)."""
    return _blocks(q, geometry, ("pinv_a", "pinv_b")).T.copy()


def kernel_basis(q: np.ndarray, geometry: tuple[JointGeometry, JointGeometry]) -> np.ndarray:
    """Analytic, positively oriented kernel basis ``N(q)`` (4x2), ``Phi N = 0``, ``N^T N = I`` (S6.2)."""
    return _blocks(q, geometry, ("n_a", "n_b")).T.copy()
