"""Antagonistic McKibben muscle pairs (Chou–Hannaford; docs/model.md): torque and passive stiffness.

Muscle a is the agonist for positive q: ``l_a = lmax - R (q - q_off)``, ``l_b = lmin + R (q - q_off)``,
``F = K (l^2 - lmin^2) P``, ``tau = K R (phi_a P_a - phi_b P_b)``,
``S = -dtau/dq = 2 K R^2 (l_a P_a + l_b P_b)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .parameters import ArmParameters, MuscleParameters


class JointRangeError(ValueError):
    """A joint left the range ``[q_lo, q_hi]`` where both muscle lengths are inside ``[lmin, lmax]``."""

    def __init__(self, joint: int, angle: float, q_lo: float, q_hi: float) -> None:
        self.joint, self.angle, self.q_lo, self.q_hi = joint, angle, q_lo, q_hi
        super().__init__(
            f"joint {joint} angle q{joint} = {angle:.6g} rad left its admissible range "
            f"[{q_lo:.6g}, {q_hi:.6g}] rad (muscle lengths outside [lmin, lmax])"
        )


def muscle_lengths(q: float, m: MuscleParameters) -> tuple[float, float]:
    """Lengths ``(l_a, l_b)`` [m] of a joint's muscle pair, eq (3)."""
    x = q - m.q_off
    return (m.lmax - m.R * x, m.lmin + m.R * x)


def muscle_phi(q: float, m: MuscleParameters) -> tuple[float, float]:
    """Force shape factors ``(phi_a, phi_b) = (l_a^2 - lmin^2, l_b^2 - lmin^2)`` [m^2]."""
    la, lb = muscle_lengths(q, m)
    lmin2 = m.lmin * m.lmin
    return (la * la - lmin2, lb * lb - lmin2)


def muscle_forces(q: float, pa: float, pb: float, m: MuscleParameters) -> tuple[float, float]:
    """Chou–Hannaford muscle forces ``(F_a, F_b)`` [N] at gauge pressures ``pa, pb`` [Pa], eq (2)."""
    phi_a, phi_b = muscle_phi(q, m)
    return (m.K * phi_a * pa, m.K * phi_b * pb)


def pair_torque(q: float, pa: float, pb: float, m: MuscleParameters) -> float:
    """Elastic torque ``k (phi_a P_a - phi_b P_b)`` [N m] of one muscle pair, eq (5)."""
    # lengths and phi written out: this runs four times per RK4 step
    x = q - m.q_off
    la = m.lmax - m.R * x
    lb = m.lmin + m.R * x
    lmin2 = m.lmin * m.lmin
    return m.k * ((la * la - lmin2) * pa - (lb * lb - lmin2) * pb)


def pair_stiffness(q: float, pa: float, pb: float, m: MuscleParameters) -> float:
    """Passive stiffness ``2 K R^2 (l_a P_a + l_b P_b)`` [N m/rad] at constant pressure, eq (6)."""
    la, lb = muscle_lengths(q, m)
    return 2.0 * m.k * m.R * (la * pa + lb * pb)


def pair_potential(q: float, pa: float, pb: float, m: MuscleParameters) -> float:
    """Elastic energy [J] of one pair at constant pressure, so that ``tau = -dU/dq``."""
    x = q - m.q_off
    la, lb = muscle_lengths(q, m)
    lmin2 = m.lmin * m.lmin
    return m.k * (pa * (la**3 / (3.0 * m.R) + lmin2 * x) + pb * (lb**3 / (3.0 * m.R) - lmin2 * x))


def actuator_matrix(q: ArrayLike, p: ArmParameters) -> np.ndarray:
    """``Phi(q) = blockdiag([phi_a1, -phi_b1], [phi_a2, -phi_b2])`` [m^2], shape (2, 4), eq (7)."""
    phi = np.zeros((2, 4))
    for i, m in enumerate(p.muscles):
        phi_a, phi_b = muscle_phi(float(q[i]), m)
        phi[i, 2 * i : 2 * i + 2] = (phi_a, -phi_b)
    return phi


def joint_torque(q: ArrayLike, P: ArrayLike, p: ArmParameters) -> np.ndarray:
    """Elastic joint torques ``K Phi(q) P`` [N m] for pressures ``P = [P1a, P1b, P2a, P2b]`` [Pa]."""
    return np.array(
        [pair_torque(float(q[i]), float(P[2 * i]), float(P[2 * i + 1]), m) for i, m in enumerate(p.muscles)]
    )


def joint_stiffness(q: ArrayLike, P: ArrayLike, p: ArmParameters) -> np.ndarray:
    """Passive joint stiffnesses ``S = K M(q) P`` [N m/rad] for pressures ``P`` [Pa]."""
    return np.array(
        [
            pair_stiffness(float(q[i]), float(P[2 * i]), float(P[2 * i + 1]), m)
            for i, m in enumerate(p.muscles)
        ]
    )


def check_joint_range(q: ArrayLike, p: ArmParameters) -> None:
    """Raise :class:`JointRangeError` if a joint is outside ``[q_lo, q_hi]``."""
    for i, m in enumerate(p.muscles):
        angle = float(q[i])
        if not (m.q_lo <= angle <= m.q_hi):
            raise JointRangeError(i + 1, angle, m.q_lo, m.q_hi)


def clip_pressure(value: float, p_max: float) -> float:
    """Clip one pressure into ``[0, p_max]`` [Pa]: a vented muscle cannot push, a relief valve caps it."""
    return 0.0 if value < 0.0 else (p_max if value > p_max else value)


def clip_pressures(P: ArrayLike, p: ArmParameters) -> tuple[tuple[float, ...], tuple[bool, ...]]:
    """Clip pressures into ``[0, P_max]`` [Pa].

    Returns
    -------
    clipped : tuple of float
        The applied pressures [Pa].
    was_clipped : tuple of bool
        Which inputs were outside the range.
    """
    clipped = tuple(clip_pressure(float(v), p.P_max) for v in P)
    return clipped, tuple(c != float(v) for c, v in zip(clipped, P, strict=True))
