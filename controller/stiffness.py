"""Stiffness control of one joint: the exact null-space rate alpha, the stiffness estimate, nu(0).

docs/model.md: the stiffness control (exact alpha), the stiffness sources, the initial nu. All functions are
per joint
and scalar; the geometry comes from :func:`controller.kernel.joint_terms` at the predicted posture.
"""

from __future__ import annotations

from .kernel import JointTerms

__all__ = ["alpha", "initial_nu", "stiffness_estimate"]


def alpha(
    jt: JointTerms,
    qdot: float,
    pa: float,
    pb: float,
    tau: float,
    tau_dot: float,
    nu: float,
    s_hat: float,
    s_d: float,
    ks: float,
    k_hat: float,
    sd_dot: float = 0.0,
) -> float:
    """Null-space rate ``alpha_i = dnu_i/dt`` that gives ``Sdot = -ks (S - S_d) [+ Sdot_d]`` (S7.2).

    ``alpha_i = [(-ks (S_hat - S_d) + Sdot_d)/k_hat - Mdot P - M (Phi+dot tau + Phi+ taudot)
    - (M ndot) nu] / A``, with time derivatives ``d(.)/dq * qdot``.

    Parameters
    ----------
    jt : JointTerms
        Geometry at the (predicted) posture.
    qdot : float
        Joint velocity [rad/s].
    pa, pb : float
        Applied pressures of the joint [Pa].
    tau, tau_dot : float
        ``tau_new,i`` [N] and its backward difference [N/s].
    nu : float
        Null-space coordinate in use (after the clamp) [Pa].
    s_hat, s_d : float
        Stiffness estimate and reference [N m/rad].
    ks : float
        Stiffness-loop rate [1/s].
    k_hat : float
        ``k_hat_S`` [m].
    sd_dot : float
        Reference-rate feed-forward [N m/(rad s)], 0 unless enabled.

    Returns
    -------
    float
        ``alpha_i`` [Pa/s].
    """
    r = (-ks * (s_hat - s_d) + sd_dot) / k_hat
    m_dot_p = (jt.dM_a * pa + jt.dM_b * pb) * qdot
    m_base_dot = jt.M_a * (jt.dpinv_a * qdot * tau + jt.pinv_a * tau_dot) + jt.M_b * (
        jt.dpinv_b * qdot * tau + jt.pinv_b * tau_dot
    )
    m_ndot_nu = (jt.M_a * jt.dn_a + jt.M_b * jt.dn_b) * qdot * nu
    return (r - m_dot_p - m_base_dot - m_ndot_nu) / jt.A


def stiffness_estimate(
    source: str,
    jt: JointTerms,
    pa: float,
    pb: float,
    k_hat: float,
    s_meas: float,
    pa_prev: float,
    pb_prev: float,
) -> float:
    """Stiffness ``S_hat_i`` from the chosen source (S7.4), for samples k >= 1.

    Parameters
    ----------
    source : {'estimate', 'measured', 'measured_corrected'}
        Stiffness source.
    jt : JointTerms
        Geometry at the (predicted) posture.
    pa, pb : float
        Pressures applied from now on [Pa].
    k_hat : float
        ``k_hat_S`` [m].
    s_meas : float
        Measured stiffness (plant output: true S at the current posture with the pressures of the
        previous interval) [N m/rad].
    pa_prev, pb_prev : float
        Pressures the measurement was taken with [Pa].

    Returns
    -------
    float
        ``S_hat_i`` [N m/rad].
    """
    if source == "estimate":
        return k_hat * (jt.M_a * pa + jt.M_b * pb)
    if source == "measured":
        return s_meas
    return s_meas + k_hat * (jt.M_a * (pa - pa_prev) + jt.M_b * (pb - pb_prev))


def initial_nu(jt: JointTerms, tau: float, s_init: float, k_hat: float) -> float:
    """``nu_i(0) = (S_init/k_hat - M Phi+ tau_new) / A`` so that ``S_hat(0) = S_init`` (S7.5).

    Parameters
    ----------
    jt : JointTerms
        Geometry at the (predicted) initial posture.
    tau : float
        ``tau_new,i(0)`` [N].
    s_init : float
        Initial stiffness [N m/rad].
    k_hat : float
        ``k_hat_S`` [m].

    Returns
    -------
    float
        ``nu_i(0)`` [Pa].
    """
    return (s_init / k_hat - (jt.M_a * jt.pinv_a + jt.M_b * jt.pinv_b) * tau) / jt.A
