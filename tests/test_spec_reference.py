"""Independent reference implementation of the documented default closed loop, and the AC11 same-spec check.

Everything in the reference part of this module is written from ``docs/model.md`` alone (S2-S8, S10, S13);
it deliberately does not import ``plant`` or ``controller``. Only
:func:`test_reference_matches_run_direct_ac11` calls the project's public entry point
``orchestrator.study.direct.run_direct`` and compares the two exchange logs (S10.2) with the AC11 thresholds
of S9.

Conventions: SI units, pressures in Pa, stiffness in N·m/rad, normalised torque ``tau_new`` in N (S3.5).
The loop is written in scalar Python (``math``) for speed; one controller sample follows S10.1 step by
step, and the plant is one classical RK4 step of h = T with the pressures held (S10.1 item 10, S13).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

# --------------------------------------------------------------------------------------------------
# Parameters (docs/model.md: the default scenario)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SpecParameters:
    """Default plant, controller and scenario parameters of the default scenario (docs/model.md) ("run A").

    Attributes
    ----------
    m1, m2 : float
        Link masses [kg].
    l1, l2 : float
        Link lengths [m]; centres of mass at l_i/2.
    I1, I2 : float
        Link inertias about their own centre of mass [kg·m²].
    g : float
        Gravity acceleration along -y [m/s²].
    K : tuple of float
        Chou-Hannaford muscle constant per joint [-].
    l_max, l_min : float
        Muscle rest (maximum) and zero-force (minimum) lengths [m].
    R : float
        Pulley radius [m].
    q_off : tuple of float
        Joint offset of the muscle geometry per joint [rad].
    P_max : float
        Maximum gauge pressure [Pa].
    T : float
        Sample period = communication step = RK4 step [s].
    t_end : float
        Simulated time [s].
    lam : tuple of float
        Diagonal of Λ [1/s].
    kd : tuple of float
        Diagonal of K_d in tau_new units [N·s/rad].
    gamma_row : tuple of float
        Adaptation scale per regressor row; Γ_j = γ_row(j) Π̂_j(0)² [1/(N·rad)].
    ks : tuple of float
        Diagonal of K_s [1/s].
    pihat0_ratio : float
        Π̂(0) / Π_new,true, element-wise [-].
    kS_hat : tuple of float
        Muscle constant k̂_S = K R used in the stiffness estimate [m].
    S_init : tuple of float
        Initial stiffness estimate used for ν(0) [N·m/rad].
    Sd_base : tuple of float
        S_d outside the step windows [N·m/rad].
    Sd_high : tuple of float
        S_d inside the step windows [N·m/rad].
    Sd_on, Sd_off : tuple of float
        Start (inclusive) and end (exclusive) of the step window per joint [s].
    geom_predict : float
        Factor on the S7.6 prediction, q̄ = q + geom_predict (T/2) q̇ [-]; 1 is the specified law, 0 the
        plain sampled law (used only as a negative control).
    """

    m1: float = 1.2
    m2: float = 0.8
    l1: float = 0.30
    l2: float = 0.25
    I1: float = 1.2 * 0.30**2 / 12.0
    I2: float = 0.8 * 0.25**2 / 12.0
    g: float = 9.81
    K: tuple[float, float] = (0.04, 0.04)
    l_max: float = 0.300
    l_min: float = 0.225
    R: float = 0.04
    q_off: tuple[float, float] = (0.0, 0.0)
    P_max: float = 6.0e5
    T: float = 1.0e-3
    t_end: float = 40.0
    lam: tuple[float, float] = (10.0, 10.0)
    kd: tuple[float, float] = (1250.0, 400.0)
    gamma_row: tuple[float, float] = (3.0e-3, 3.0e-2)
    ks: tuple[float, float] = (5.0, 5.0)
    pihat0_ratio: float = 0.85
    kS_hat: tuple[float, float] = (0.04 * 0.04, 0.04 * 0.04)
    S_init: tuple[float, float] = (5.0, 3.0)
    Sd_base: tuple[float, float] = (8.0, 5.0)
    Sd_high: tuple[float, float] = (16.0, 12.0)
    Sd_on: tuple[float, float] = (10.0, 15.0)
    Sd_off: tuple[float, float] = (20.0, 25.0)
    geom_predict: float = 1.0

    def base_parameters(self) -> tuple[float, float, float, float, float]:
        """Base dynamic parameters a1..a5 of the base parameters (docs/model.md).

        Returns
        -------
        tuple of float
            (a1, a2, a3) [kg·m²] and (a4, a5) [N·m].
        """
        lc1, lc2 = self.l1 / 2.0, self.l2 / 2.0
        a1 = self.I1 + self.m1 * lc1**2 + self.I2 + self.m2 * (self.l1**2 + lc2**2)
        a2 = self.I2 + self.m2 * lc2**2
        a3 = self.m2 * self.l1 * lc2
        a4 = (self.m1 * lc1 + self.m2 * self.l1) * self.g
        a5 = self.m2 * lc2 * self.g
        return a1, a2, a3, a4, a5

    def k_true(self) -> tuple[float, float]:
        """True actuator constants k_i = K_i R (docs/model.md: the muscle torque).

        Returns
        -------
        tuple of float
            k1, k2 [m].
        """
        return self.K[0] * self.R, self.K[1] * self.R

    def pi_new_true(self) -> tuple[float, ...]:
        """True row-block parameter vector Π_new ∈ R⁸ of the row-block parameters (docs/model.md).

        Returns
        -------
        tuple of float
            Entries 1-3, 6-7 in kg·m, entries 4, 5, 8 in N.
        """
        a1, a2, a3, a4, a5 = self.base_parameters()
        k1, k2 = self.k_true()
        return (a1 / k1, a2 / k1, a3 / k1, a4 / k1, a5 / k1, a2 / k2, a3 / k2, a5 / k2)

    def gamma(self) -> tuple[float, ...]:
        """Adaptation gains Γ_j = γ_row(j) Π̂_j(0)² (docs/model.md: the default controller parameters).

        Returns
        -------
        tuple of float
            Γ_1..Γ_8 [units of Π_j² / (N·rad·s) · s, i.e. such that Γ Y_newᵀ σ has units of Π_j/s].
        """
        rows = (0, 0, 0, 0, 0, 1, 1, 1)
        return tuple(
            self.gamma_row[r] * (self.pihat0_ratio * p) ** 2
            for r, p in zip(rows, self.pi_new_true(), strict=True)
        )


DEFAULT = SpecParameters()

#: Exchange columns of the exchange format (docs/model.md), in order.
COLUMNS: tuple[str, ...] = (
    "t", "q1", "q2", "q1dot", "q2dot", "q1d", "q2d", "S1", "S2", "Sd1", "Sd2",
    "P1a", "P1b", "P2a", "P2b",
    "pihat1", "pihat2", "pihat3", "pihat4", "pihat5", "pihat6", "pihat7", "pihat8",
)  # fmt: skip

# --------------------------------------------------------------------------------------------------
# Plant (docs/model.md: the arm model and the muscle model)
# --------------------------------------------------------------------------------------------------


def muscle_lengths(q: float, joint: int, p: SpecParameters) -> tuple[float, float]:
    """Agonist and antagonist muscle lengths (docs/model.md: the muscle lengths and joint range).

    Parameters
    ----------
    q : float
        Joint angle [rad].
    joint : int
        Joint index, 0 or 1.
    p : SpecParameters
        Parameters.

    Returns
    -------
    tuple of float
        (l_a, l_b) [m].
    """
    x = q - p.q_off[joint]
    return p.l_max - p.R * x, p.l_min + p.R * x


def muscle_torque(q: float, Pa: float, Pb: float, joint: int, p: SpecParameters) -> float:
    """Elastic joint torque τ_i = k_i (φ_a P_a − φ_b P_b) (docs/model.md: the muscle torque).

    Parameters
    ----------
    q : float
        Joint angle [rad].
    Pa, Pb : float
        Agonist / antagonist gauge pressures [Pa].
    joint : int
        Joint index, 0 or 1.
    p : SpecParameters
        Parameters (true K).

    Returns
    -------
    float
        Torque [N·m].
    """
    la, lb = muscle_lengths(q, joint, p)
    lmin2 = p.l_min * p.l_min
    phi_a = la * la - lmin2
    phi_b = lb * lb - lmin2
    return p.K[joint] * p.R * (phi_a * Pa - phi_b * Pb)


def true_stiffness(q: float, Pa: float, Pb: float, joint: int, p: SpecParameters) -> float:
    """True passive stiffness S_i = 2 K_i R² (l_a P_a + l_b P_b) (docs/model.md: the passive stiffness).

    Parameters
    ----------
    q : float
        Joint angle [rad].
    Pa, Pb : float
        Agonist / antagonist gauge pressures [Pa].
    joint : int
        Joint index, 0 or 1.
    p : SpecParameters
        Parameters (true K).

    Returns
    -------
    float
        Stiffness [N·m/rad].
    """
    la, lb = muscle_lengths(q, joint, p)
    return 2.0 * p.K[joint] * p.R * p.R * (la * Pa + lb * Pb)


def plant_rhs(
    x: tuple[float, float, float, float], P: tuple[float, float, float, float], p: SpecParameters
) -> tuple[float, float, float, float]:
    """State derivative of the arm, B q̈ + C q̇ + G = τ (the arm's equations (docs/model.md), eq 1).

    Parameters
    ----------
    x : tuple of float
        State (q1, q2 [rad], q̇1, q̇2 [rad/s]).
    P : tuple of float
        Pressures (P1a, P1b, P2a, P2b) [Pa].
    p : SpecParameters
        Parameters.

    Returns
    -------
    tuple of float
        (q̇1, q̇2 [rad/s], q̈1, q̈2 [rad/s²]).
    """
    q1, q2, w1, w2 = x
    a1, a2, a3, a4, a5 = p.base_parameters()
    c1, c2, s2, c12 = math.cos(q1), math.cos(q2), math.sin(q2), math.cos(q1 + q2)
    B11 = a1 + 2.0 * a3 * c2
    B12 = a2 + a3 * c2
    B22 = a2
    h = -a3 * s2
    Cq1 = h * w2 * w1 + h * (w1 + w2) * w2
    Cq2 = -h * w1 * w1
    G1 = a4 * c1 + a5 * c12
    G2 = a5 * c12
    r1 = muscle_torque(q1, P[0], P[1], 0, p) - Cq1 - G1
    r2 = muscle_torque(q2, P[2], P[3], 1, p) - Cq2 - G2
    det = B11 * B22 - B12 * B12
    return w1, w2, (B22 * r1 - B12 * r2) / det, (B11 * r2 - B12 * r1) / det


def rk4_step(
    x: tuple[float, float, float, float],
    P: tuple[float, float, float, float],
    h: float,
    p: SpecParameters,
) -> tuple[float, float, float, float]:
    """One classical RK4 step with the pressures held (one controller sample (docs/model.md) item 10).

    Parameters
    ----------
    x : tuple of float
        State at t (rad, rad/s).
    P : tuple of float
        Pressures held over [t, t + h) [Pa].
    h : float
        Step [s].
    p : SpecParameters
        Parameters.

    Returns
    -------
    tuple of float
        State at t + h.
    """
    k1 = plant_rhs(x, P, p)
    x2 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True))
    k2 = plant_rhs(x2, P, p)
    x3 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True))
    k3 = plant_rhs(x3, P, p)
    x4 = tuple(xi + h * ki for xi, ki in zip(x, k3, strict=True))
    k4 = plant_rhs(x4, P, p)
    return tuple(
        xi + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        for xi, d1, d2, d3, d4 in zip(x, k1, k2, k3, k4, strict=True)
    )


# --------------------------------------------------------------------------------------------------
# References (docs/model.md: the default references)
# --------------------------------------------------------------------------------------------------


def joint_reference(t: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Position reference and its first two derivatives (docs/model.md: the default references).

    Parameters
    ----------
    t : float
        Time [s].

    Returns
    -------
    tuple
        (q_d [rad], q̇_d [rad/s], q̈_d [rad/s²]), each a pair for joints 1, 2.
    """
    w1, w2 = math.pi, 1.4 * math.pi
    ph2 = w2 * t + math.pi / 3.0
    s1, c1 = math.sin(w1 * t), math.cos(w1 * t)
    s2, c2 = math.sin(ph2), math.cos(ph2)
    qd = (0.85 + 0.40 * s1, 0.95 + 0.45 * s2)
    qd_dot = (0.40 * w1 * c1, 0.45 * w2 * c2)
    qd_ddot = (-0.40 * w1 * w1 * s1, -0.45 * w2 * w2 * s2)
    return qd, qd_dot, qd_ddot


def stiffness_reference(k: int, p: SpecParameters) -> tuple[float, float]:
    """Piecewise-constant stiffness reference at sample k (the default references and one controller sample
    (docs/model.md) item 1).

    Parameters
    ----------
    k : int
        Sample index (t_k = k T).
    p : SpecParameters
        Parameters.

    Returns
    -------
    tuple of float
        S_d for joints 1, 2 [N·m/rad]; the switch is taken at k >= round(t_s / T).
    """
    out = []
    for j in range(2):
        on = round(p.Sd_on[j] / p.T)
        off = round(p.Sd_off[j] / p.T)
        out.append(p.Sd_high[j] if on <= k < off else p.Sd_base[j])
    return out[0], out[1]


# --------------------------------------------------------------------------------------------------
# Controller geometry (docs/model.md: the analytic kernel basis and the stiffness control)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JointGeometry:
    """Actuator geometry of one joint and its q-derivatives (docs/model.md: the analytic kernel basis, the
    muscle derivatives and the stiffness control).

    Attributes
    ----------
    pinv : tuple of float
        Φ_i⁺ [1/m²].
    n : tuple of float
        Unit kernel basis n_i [-].
    M : tuple of float
        M_i = 2R [l_a, l_b] [m²/rad].
    A : float
        A_i = M_i n_i [m²/rad].
    dpinv : tuple of float
        dΦ_i⁺/dq [1/(m²·rad)].
    dn : tuple of float
        dn_i/dq [1/rad].
    dM : tuple of float
        dM_i/dq [m²/rad²].
    """

    pinv: tuple[float, float]
    n: tuple[float, float]
    M: tuple[float, float]
    A: float
    dpinv: tuple[float, float]
    dn: tuple[float, float]
    dM: tuple[float, float]


def joint_geometry(q: float, joint: int, p: SpecParameters) -> JointGeometry:
    """Closed-form geometry of the analytic kernel basis and the stiffness control (docs/model.md) at joint
    angle q.

    Parameters
    ----------
    q : float
        Joint angle at which the geometry is evaluated (the mid-interval q̄ of S7.6) [rad].
    joint : int
        Joint index, 0 or 1.
    p : SpecParameters
        Parameters (muscle geometry known to the controller).

    Returns
    -------
    JointGeometry
        Φ⁺, n, M, A and their q-derivatives.
    """
    R = p.R
    la, lb = muscle_lengths(q, joint, p)
    lmin2 = p.l_min * p.l_min
    fa = la * la - lmin2
    fb = lb * lb - lmin2
    dfa = -2.0 * R * la
    dfb = 2.0 * R * lb
    rho2 = fa * fa + fb * fb
    rho = math.sqrt(rho2)
    drho2 = 2.0 * (fa * dfa + fb * dfb)
    drho = drho2 / (2.0 * rho)
    rho4 = rho2 * rho2
    pinv = (fa / rho2, -fb / rho2)
    n = (fb / rho, fa / rho)
    M = (2.0 * R * la, 2.0 * R * lb)
    A = 2.0 * R * (la * fb + lb * fa) / rho
    dpinv = ((dfa * rho2 - fa * drho2) / rho4, (-dfb * rho2 + fb * drho2) / rho4)
    dn = ((dfb * rho - fb * drho) / rho2, (dfa * rho - fa * drho) / rho2)
    dM = (-2.0 * R * R, 2.0 * R * R)
    return JointGeometry(pinv=pinv, n=n, M=M, A=A, dpinv=dpinv, dn=dn, dM=dM)


# --------------------------------------------------------------------------------------------------
# Closed loop (docs/model.md: one controller sample and the controller-first order)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReferenceRun:
    """Result of :func:`run_reference`.

    Attributes
    ----------
    exchange : numpy.ndarray
        (n+1, 23) log in the S10.2 format and SI units (pressures in Pa).
    nu : numpy.ndarray
        (n+1, 2) null-space state ν_k after the clamp, as used for P_k [Pa].
    S_hat : numpy.ndarray
        (n+1, 2) stiffness estimate Ŝ_k used in α_k [N·m/rad].
    n_nu_clamped : int
        Number of (sample, joint) pairs where the ν-clamp changed ν.
    n_saturated : int
        Number of samples where the physical clip changed a pressure by more than 1e-3 Pa.
    """

    exchange: np.ndarray
    nu: np.ndarray
    S_hat: np.ndarray
    n_nu_clamped: int
    n_saturated: int

    def column(self, name: str) -> np.ndarray:
        """One exchange column by its S10.2 name."""
        return self.exchange[:, COLUMNS.index(name)]


def run_reference(p: SpecParameters = DEFAULT) -> ReferenceRun:
    """Run the default closed loop (the default scenario (docs/model.md) run A) sample by sample as in S10.1.

    Controller with ``stiffness_source = measured_corrected``, ``delay_compensation = none``,
    ν-clamp on, Ṡ_d feed-forward off, geometry at q̄_k = q_k + (T/2) q̇_k; plant by one RK4 step per
    sample with P_k held (Gauss-Seidel order, no loop delay).

    Parameters
    ----------
    p : SpecParameters
        Parameters.

    Returns
    -------
    ReferenceRun
        The exchange log (S10.2) and internal signals.
    """
    T = p.T
    n_steps = round(p.t_end / T)
    lam, kd, ks, kS_hat = p.lam, p.kd, p.ks, p.kS_hat
    gam = p.gamma()
    pihat = [p.pihat0_ratio * v for v in p.pi_new_true()]

    qd0, qd_dot0, _ = joint_reference(0.0)
    x = (qd0[0], qd0[1], qd_dot0[0], qd_dot0[1])

    log = np.empty((n_steps + 1, len(COLUMNS)))
    nu_log = np.empty((n_steps + 1, 2))
    shat_log = np.empty((n_steps + 1, 2))
    nu = [0.0, 0.0]
    tau_prev = [0.0, 0.0]
    P_prev: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    n_clamped = 0
    n_saturated = 0

    for k in range(n_steps + 1):
        t = k * T
        # 1. measurements and references at t_k
        q1, q2, w1, w2 = x
        qd, qd_dot, qd_ddot = joint_reference(t)
        Sd = stiffness_reference(k, p)
        # 2. errors, regressor, torque
        e = (qd[0] - q1, qd[1] - q2)
        e_dot = (qd_dot[0] - w1, qd_dot[1] - w2)
        qr_dot = (qd_dot[0] + lam[0] * e[0], qd_dot[1] + lam[1] * e[1])
        qr_ddot = (qd_ddot[0] + lam[0] * e_dot[0], qd_ddot[1] + lam[1] * e_dot[1])
        sigma = (e_dot[0] + lam[0] * e[0], e_dot[1] + lam[1] * e[1])
        c1, c2, s2, c12 = math.cos(q1), math.cos(q2), math.sin(q2), math.cos(q1 + q2)
        row1 = (
            qr_ddot[0],
            qr_ddot[1],
            c2 * (2.0 * qr_ddot[0] + qr_ddot[1]) - s2 * w2 * qr_dot[0] - s2 * (w1 + w2) * qr_dot[1],
            c1,
            c12,
        )
        row2 = (qr_ddot[0] + qr_ddot[1], c2 * qr_ddot[0] + s2 * w1 * qr_dot[0], c12)
        tau_new = (
            sum(y * ph for y, ph in zip(row1, pihat[:5], strict=True)) + kd[0] * sigma[0],
            sum(y * ph for y, ph in zip(row2, pihat[5:], strict=True)) + kd[1] * sigma[1],
        )
        # 3. backward-difference torque rate
        tau_dot = (0.0, 0.0) if k == 0 else ((tau_new[0] - tau_prev[0]) / T, (tau_new[1] - tau_prev[1]) / T)
        # 4. geometry at the mid-interval posture
        qbar = (q1 + p.geom_predict * 0.5 * T * w1, q2 + p.geom_predict * 0.5 * T * w2)
        geo = (joint_geometry(qbar[0], 0, p), joint_geometry(qbar[1], 1, p))
        qdot = (w1, w2)
        # 5. nu initialisation (S7.5)
        if k == 0:
            for i in range(2):
                gi = geo[i]
                m_pinv_tau = (gi.M[0] * gi.pinv[0] + gi.M[1] * gi.pinv[1]) * tau_new[i]
                nu[i] = (p.S_init[i] / kS_hat[i] - m_pinv_tau) / gi.A
        # 6. nu clamp (S6.4) and pressures
        P_list = []
        for i in range(2):
            gi = geo[i]
            base = (gi.pinv[0] * tau_new[i], gi.pinv[1] * tau_new[i])
            nu_lo = max((0.0 - base[0]) / gi.n[0], (0.0 - base[1]) / gi.n[1])
            nu_hi = min((p.P_max - base[0]) / gi.n[0], (p.P_max - base[1]) / gi.n[1])
            if nu_lo <= nu_hi:
                clamped = min(max(nu[i], nu_lo), nu_hi)
                if clamped != nu[i]:
                    n_clamped += 1
                nu[i] = clamped
            P_list.extend((base[0] + gi.n[0] * nu[i], base[1] + gi.n[1] * nu[i]))
        P_applied = tuple(min(max(v, 0.0), p.P_max) for v in P_list)
        if any(abs(a - b) > 1e-3 for a, b in zip(P_applied, P_list, strict=True)):
            n_saturated += 1
        # 7. stiffness estimate (measured_corrected, S7.4) and exact alpha (S7.2)
        alpha = [0.0, 0.0]
        S_hat = [0.0, 0.0]
        for i in range(2):
            gi = geo[i]
            Pi = (P_applied[2 * i], P_applied[2 * i + 1])
            if k == 0:
                S_hat[i] = p.S_init[i]
            else:
                Pp = (P_prev[2 * i], P_prev[2 * i + 1])
                S_meas = true_stiffness(x[i], Pp[0], Pp[1], i, p)
                S_hat[i] = S_meas + kS_hat[i] * (gi.M[0] * (Pi[0] - Pp[0]) + gi.M[1] * (Pi[1] - Pp[1]))
            Mdot_P = (gi.dM[0] * Pi[0] + gi.dM[1] * Pi[1]) * qdot[i]
            M_dpinv = (gi.M[0] * gi.dpinv[0] + gi.M[1] * gi.dpinv[1]) * qdot[i] * tau_new[i]
            M_pinv = (gi.M[0] * gi.pinv[0] + gi.M[1] * gi.pinv[1]) * tau_dot[i]
            M_dn = (gi.M[0] * gi.dn[0] + gi.M[1] * gi.dn[1]) * qdot[i] * nu[i]
            r = -ks[i] * (S_hat[i] - Sd[i]) / kS_hat[i]
            alpha[i] = (r - Mdot_P - (M_dpinv + M_pinv) - M_dn) / gi.A
        # 8. log (S10.2): state at t_k, true S at q_k with P_k, P_k applied, pihat used for P_k
        S_true = (
            true_stiffness(q1, P_applied[0], P_applied[1], 0, p),
            true_stiffness(q2, P_applied[2], P_applied[3], 1, p),
        )
        log[k] = (t, q1, q2, w1, w2, qd[0], qd[1], S_true[0], S_true[1], Sd[0], Sd[1], *P_applied, *pihat)
        nu_log[k] = nu
        shat_log[k] = S_hat
        # 9. forward-Euler controller updates
        grad = (*(y * sigma[0] for y in row1), *(y * sigma[1] for y in row2))
        pihat = [ph + T * gj * gr for ph, gj, gr in zip(pihat, gam, grad, strict=True)]
        nu = [nu[0] + T * alpha[0], nu[1] + T * alpha[1]]
        tau_prev = list(tau_new)
        P_prev = P_applied
        # 10. plant: one RK4 step with P_k held
        if k < n_steps:
            x = rk4_step(x, P_applied, T, p)

    return ReferenceRun(
        exchange=log, nu=nu_log, S_hat=shat_log, n_nu_clamped=n_clamped, n_saturated=n_saturated
    )


# --------------------------------------------------------------------------------------------------
# AC11 (docs/model.md: the acceptance checks)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ac11Differences:
    """AC11 quantities of the acceptance checks (docs/model.md), joint by joint / channel by channel.

    Attributes
    ----------
    dq : tuple of float
        max|Δq_i| [rad].
    dS : tuple of float
        max|ΔS_i| [N·m/rad].
    dP_bar : tuple of float
        max|ΔP| per pressure P1a, P1b, P2a, P2b [bar].
    dpi_rel : tuple of float
        max|ΔΠ̂_j| / Π_j,true, j = 1..8 [-].
    """

    dq: tuple[float, ...]
    dS: tuple[float, ...]
    dP_bar: tuple[float, ...]
    dpi_rel: tuple[float, ...]


def ac11_differences(a: np.ndarray, b: np.ndarray, p: SpecParameters = DEFAULT) -> Ac11Differences:
    """AC11 differences between two exchange logs in S10.2 format (SI, pressures in Pa).

    Parameters
    ----------
    a, b : numpy.ndarray
        (40001, 23) exchange logs.
    p : SpecParameters
        Parameters (for Π_new,true).

    Returns
    -------
    Ac11Differences
        Maximum absolute differences over all samples.
    """

    def maxdiff(names: tuple[str, ...], scale: float = 1.0) -> tuple[float, ...]:
        idx = [COLUMNS.index(n) for n in names]
        return tuple(float(v) for v in np.max(np.abs(a[:, idx] - b[:, idx]), axis=0) / scale)

    pi_true = np.asarray(p.pi_new_true())
    dpi = maxdiff(tuple(f"pihat{j}" for j in range(1, 9)))
    return Ac11Differences(
        dq=maxdiff(("q1", "q2")),
        dS=maxdiff(("S1", "S2")),
        dP_bar=maxdiff(("P1a", "P1b", "P2a", "P2b"), 1.0e5),
        dpi_rel=tuple(float(v) for v in np.asarray(dpi) / pi_true),
    )


def first_exceedance(a: np.ndarray, b: np.ndarray, name: str, threshold: float) -> float | None:
    """Time of the first sample where |a − b| of one column exceeds a threshold.

    Parameters
    ----------
    a, b : numpy.ndarray
        Exchange logs (S10.2).
    name : str
        Column name.
    threshold : float
        Threshold in the column's SI unit.

    Returns
    -------
    float or None
        t [s] of the first exceedance, or None.
    """
    j = COLUMNS.index(name)
    over = np.nonzero(np.abs(a[:, j] - b[:, j]) > threshold)[0]
    return None if over.size == 0 else float(a[over[0], 0])


# --------------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference_run() -> ReferenceRun:
    """The reference default closed loop, computed once for the module."""
    start = time.perf_counter()
    run = run_reference()
    print(f"\nreference loop: {time.perf_counter() - start:.2f} s wall")
    return run


@pytest.mark.slow
def test_reference_reproduces_spec_s9_values(reference_run: ReferenceRun) -> None:
    """The reference itself meets the reference numbers that docs/model.md quotes (AC3, AC8, AC9, AC6)."""
    run = reference_run
    ex = run.exchange
    t = run.column("t")
    assert ex.shape == (40001, 23)
    assert run.n_nu_clamped == 0 and run.n_saturated == 0  # S6.4: never active in the default run
    err = np.abs(np.column_stack([run.column(f"q{i}d") - run.column(f"q{i}") for i in (1, 2)]))
    late = t >= 30.0
    # AC3 quoted 0.90 / 0.53 mrad with 2 digits; 0.05 mrad covers rounding plus RK4-level numerics.
    np.testing.assert_allclose(err[late].max(axis=0) * 1e3, (0.90, 0.53), atol=0.05)
    # AC8 quoted 0.340 ... 3.427 bar; 2e-3 bar is the printed precision.
    P = np.column_stack([run.column(n) for n in ("P1a", "P1b", "P2a", "P2b")]) / 1e5
    np.testing.assert_allclose((P.min(), P.max()), (0.340, 3.427), atol=2e-3)
    # AC9 final gravity ratios quoted 0.9985 / 1.0066 (4 digits): 2e-4 is a rounding half-unit plus margin.
    pi_true = np.asarray(DEFAULT.pi_new_true())
    ratio = np.column_stack([run.column(f"pihat{j}") for j in range(1, 9)]) / pi_true
    np.testing.assert_allclose((ratio[-1, 3], ratio[-1, 7]), (0.9985, 1.0066), atol=2e-4)
    # AC9 range quoted [0.837, 1.070]; 2e-3 is the printed precision.
    np.testing.assert_allclose((ratio.min(), ratio.max()), (0.837, 1.070), atol=2e-3)
    # AC6: filtered reference S_f, quoted 0.0039 / 0.0073 N·m/rad; 5e-4 is a rounding half-unit plus margin.
    Sd = np.column_stack([run.column("Sd1"), run.column("Sd2")])
    Sf = np.empty_like(Sd)
    Sf[0] = DEFAULT.S_init
    for k in range(len(t) - 1):
        Sf[k + 1] = Sf[k] - DEFAULT.T * np.asarray(DEFAULT.ks) * (Sf[k] - Sd[k])
    ac6 = np.abs(np.column_stack([run.column("S1"), run.column("S2")]) - Sf).max(axis=0)
    print(f"AC3 mrad {err[late].max(axis=0) * 1e3}, AC6 {ac6}, P [{P.min():.4f}, {P.max():.4f}] bar")
    np.testing.assert_allclose(ac6, (0.0039, 0.0073), atol=5e-4)


@pytest.fixture(scope="module")
def direct_run() -> Any:
    """The project's ``run_direct`` default 40 s closed loop (the implementation under comparison)."""
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, run_direct

    assert tuple(EXCHANGE_COLUMNS) == COLUMNS
    start = time.perf_counter()
    direct = run_direct(t_end=40.0)
    print(f"\nrun_direct: {time.perf_counter() - start:.2f} s wall")
    return direct


@pytest.mark.slow
def test_reference_matches_run_direct_ac11(reference_run: ReferenceRun, direct_run: Any) -> None:
    """AC11 (docs/model.md: the acceptance checks): the project's ``run_direct`` against this independent
    reference, all 40001 rows."""
    direct = direct_run
    a = np.asarray(direct.exchange, dtype=float)
    b = reference_run.exchange
    assert a.shape == b.shape == (40001, 23)
    assert np.array_equal(a[:, 0], b[:, 0])  # same time grid t_k = k T
    d = ac11_differences(a, b)
    print(f"AC11 max|dq| rad        {d.dq}")
    print(f"AC11 max|dS| N m/rad    {d.dS}")
    print(f"AC11 max|dP| bar        {d.dP_bar}")
    print(f"AC11 max|dpihat|/Pi     {d.dpi_rel}")
    # nu and S_hat are diagnostics only: S10.2 does not define them, so they are printed, not asserted.
    print(f"max|d nu| Pa            {np.abs(np.asarray(direct.nu) - reference_run.nu).max(axis=0)}")
    print(f"max|d S_hat| N m/rad    {np.abs(np.asarray(direct.S_hat) - reference_run.S_hat).max(axis=0)}")
    for name, thr in (("q1", 5e-5), ("q2", 5e-5), ("S1", 0.05), ("S2", 0.05), ("P1a", 2e3), ("P2a", 2e3)):
        print(f"first |d{name}| > {thr}: t = {first_exceedance(a, b, name, thr)}")
    # AC11 thresholds of the acceptance checks (docs/model.md), verbatim: 5e-5 rad, 0.05 N·m/rad, 0.02 bar,
    # 1e-3 relative.
    assert max(d.dq) <= 5e-5
    assert max(d.dS) <= 0.05
    assert max(d.dP_bar) <= 0.02
    assert max(d.dpi_rel) <= 1e-3


@pytest.mark.slow
def test_ac11_comparison_detects_plain_sampled_law(direct_run: Any) -> None:
    """Negative control: the reference without the S7.6 mid-interval posture must fail AC11 on q.

    the variants (docs/model.md) lists the plain sampled law as failing AC7 and AC11 (0.24 / 1.10 mrad), so a
    comparison
    that passes the default but not this variant shows that AC11 resolves the S7.6 discretisation.
    """
    plain = run_reference(SpecParameters(geom_predict=0.0))
    d = ac11_differences(np.asarray(direct_run.exchange, dtype=float), plain.exchange)
    print(f"\nplain sampled law vs run_direct: max|dq| {d.dq} rad, max|dS| {d.dS}")
    # S7.6/S11.3: dropping q̄ shifts the joints by O(1 mrad) (observed 0.5 / 1.9 mrad against the default),
    # far above AC11's 5e-5 rad; the default reference agrees to ~1e-16 rad, so the gap is unambiguous.
    assert max(d.dq) > 5e-5


def integrate_rk4(
    x0: tuple[float, float, float, float],
    P: tuple[float, float, float, float],
    h: float,
    n: int,
    p: SpecParameters = DEFAULT,
) -> np.ndarray:
    """Fixed-step RK4 trajectory of the plant with constant pressures.

    Parameters
    ----------
    x0 : tuple of float
        Initial state (rad, rad/s).
    P : tuple of float
        Constant pressures [Pa].
    h : float
        Step [s].
    n : int
        Number of steps.
    p : SpecParameters
        Parameters.

    Returns
    -------
    numpy.ndarray
        (n+1, 4) states at t = 0, h, ..., n h.
    """
    out = np.empty((n + 1, 4))
    x = x0
    out[0] = x
    for k in range(n):
        x = rk4_step(x, P, h, p)
        out[k + 1] = x
    return out


def test_open_loop_rk4_converged_against_dop853() -> None:
    """Plant only, constant pressures for 3 s: RK4 at 1 ms against DOP853 (rtol 1e-11, atol 1e-12)."""
    P = (2.6e5, 1.4e5, 1.8e5, 1.2e5)  # Pa, all inside [0, P_max]
    x0 = (0.85, 1.2, 0.5, -0.8)
    t_end, h = 3.0, 1.0e-3
    n = round(t_end / h)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return np.asarray(plant_rhs(tuple(y), P, DEFAULT))

    t_eval = np.arange(n + 1) * h
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=t_eval)
    assert sol.success
    x_ref = sol.y.T
    x_h = integrate_rk4(x0, P, h, n)
    x_h2 = integrate_rk4(x0, P, h / 2.0, 2 * n)[::2]
    err_h = np.abs(x_h - x_ref).max(axis=0)
    err_h2 = np.abs(x_h2 - x_ref).max(axis=0)
    q_min, q_max = x_ref[:, :2].min(axis=0), x_ref[:, :2].max(axis=0)
    span = q_max - q_min
    lo = np.asarray(DEFAULT.q_off)
    hi = lo + (DEFAULT.l_max - DEFAULT.l_min) / DEFAULT.R
    print(f"\nopen loop: q range [{q_min}, {q_max}] rad")
    print(f"RK4 h=1 ms   vs DOP853: max|dq| {err_h[:2]} rad, max|dqdot| {err_h[2:]} rad/s")
    print(f"RK4 h=0.5 ms vs DOP853: max|dq| {err_h2[:2]} rad, ratio {err_h[:2] / err_h2[:2]}")
    # The motion is a real oscillation inside the muscle model's validity range (S3.2), not a trivial rest.
    assert np.all(span > 0.05) and np.all(q_min > lo) and np.all(q_max < hi)
    # RK4 global error is O(h⁴): halving h must cut the error by ~16 (>= 10 allows the pre-asymptotic
    # regime); DOP853 at rtol 1e-11 is ~1e-10 accurate, far below the RK4 error, so it is the truth here.
    assert np.all(err_h[:2] / err_h2[:2] >= 10.0)
    # S10.1 item 10 requires "accurate to ~1e-8 rad over one interval"; over 3000 intervals the global
    # error of a converged RK4 stays below 1e-6 rad (observed ~1e-8 .. 1e-7).
    assert np.all(err_h[:2] <= 1e-6)


def test_project_plant_open_loop_matches_the_reference_plant() -> None:
    """The project's plant (``plant.simulate``, the math inside SoftArmPlant.fmu) against this module's
    plant, both RK4 at 1 ms with constant pressures for 3 s (the issue-2 review check, 1e-9 rad)."""
    from softarm.plant.parameters import ArmParameters
    from softarm.plant.simulate import advance_state

    P = (2.6e5, 1.4e5, 1.8e5, 1.2e5)  # Pa, inside [0, P_max]
    x0 = (0.85, 1.2, 0.5, -0.8)
    h, n = 1.0e-3, 3000
    reference = integrate_rk4(x0, P, h, n)
    arm = ArmParameters()
    ours = np.empty_like(reference)
    ours[0] = x = x0
    for k in range(n):
        x = advance_state(x, P, (0.0, 0.0), h, h, arm)
        ours[k + 1] = x
    assert np.ptp(reference[:, :2], axis=0).min() > 0.05  # the arm swings: not a comparison of constants
    # two independent codings of the same equations and the same RK4: they differ only by the order of
    # float operations, far below the 1e-9 rad the review asks for
    np.testing.assert_allclose(ours[:, :2], reference[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours[:, 2:], reference[:, 2:], rtol=0, atol=1e-8)  # rad/s
