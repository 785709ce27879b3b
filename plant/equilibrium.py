"""Pressures that hold the arm at rest at a given posture (static equilibrium against gravity).

At rest (``q' = 0``, no external torque) the arm stays put when each joint's elastic muscle torque equals
the gravity torque, ``k_i Phi_i(q_i) P_i = G_i(q)``. Each joint has two pressures, so one more condition
picks a unique pair: the passive stiffness ``S_i = k_i M_i(q_i) P_i`` takes a stated value. Per joint
this is the 2 x 2 system of eq (7)::

    [ phi_a   -phi_b  ] [P_a]   [ G_i / k_i ]
    [ 2R l_a  2R l_b  ] [P_b] = [ S_i / k_i ]      det = 2R (phi_a l_b + phi_b l_a) > 0 inside the range

Writing ``c_a = 2R l_a``, ``c_b = 2R l_b``, ``tau = G_i / k_i`` and ``s = S_i / k_i``, it is solved in
closed form (Cramer's rule, :func:`solve_holding_pair`)::

    det = phi_a c_b + phi_b c_a
    P_a = (tau c_b + phi_b s) / det
    P_b = (phi_a s - c_a tau) / det

in plain Python floats, each operation rounded once in the order written (no library kernel, no fused
multiply-add), so the C plant repeats it bit for bit. Inside the joint range ``phi_a, phi_b >= 0`` and
``c_a, c_b > 0`` with at least one ``phi`` positive: ``det`` is a sum of non-negative terms, computed to
a relative error of a few units in the last place, without cancellation.

The equilibrium is stable when ``diag(S) + dG/dq`` is positive definite (the muscles are stiffer than
gravity's negative stiffness); with the default stiffness it is at the default initial posture.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .actuator import check_joint_range, muscle_lengths, muscle_phi
from .dynamics import gravity
from .parameters import ArmParameters

__all__ = ["HOLD_STIFFNESS", "HoldingStiffnessError", "holding_pressures", "solve_holding_pair"]

#: passive joint stiffness [N m/rad] the plant FMU holds its initial posture with, joints 1 and 2
#: (the controller's initial stiffness estimate of the default study)
HOLD_STIFFNESS = (5.0, 3.0)


class HoldingStiffnessError(ValueError):
    """A holding stiffness is not finite and positive (the message names the joint and the value)."""


def solve_holding_pair(
    phi_a: float, phi_b: float, c_a: float, c_b: float, tau: float, s: float
) -> tuple[float, float]:
    """The pressures ``(P_a, P_b)`` [Pa] of one joint: the solution of ``[[phi_a, -phi_b], [c_a, c_b]] P =
    [tau, s]``.

    Evaluated exactly as written below, one rounding per operation in Python's order of evaluation
    (products, then the sum or difference, then the quotient; the order the C plant repeats)::

        det = phi_a * c_b + phi_b * c_a
        P_a = (tau * c_b + phi_b * s) / det
        P_b = (phi_a * s - c_a * tau) / det

    Parameters
    ----------
    phi_a, phi_b : float
        The muscles' ``l^2 - lmin^2`` [m^2] at the joint angle.
    c_a, c_b : float
        ``2 R l_a``, ``2 R l_b`` [m^2/rad]: the stiffness row of the system.
    tau : float
        Gravity torque over the torque constant, ``G_i / k_i`` [N].
    s : float
        Wanted stiffness over the torque constant, ``S_i / k_i`` [N/rad].

    Returns
    -------
    tuple of float
        ``(P_a, P_b)`` [Pa]. ``det > 0`` inside the joint range (checked by the caller, not here).
    """
    det = phi_a * c_b + phi_b * c_a
    return (tau * c_b + phi_b * s) / det, (phi_a * s - c_a * tau) / det


def holding_pressures(q: ArrayLike, p: ArmParameters, stiffness: ArrayLike = HOLD_STIFFNESS) -> np.ndarray:
    """Pressures ``[P1a, P1b, P2a, P2b]`` [Pa] that hold the arm at rest at the angles ``q``.

    Parameters
    ----------
    q : array_like, shape (2,)
        Joint angles [rad], inside each joint's range ``[q_lo, q_hi]``.
    p : ArmParameters
        Arm and muscle parameters (gravity ``g``, masses, lengths, muscle geometry).
    stiffness : array_like, shape (2,)
        Passive stiffness [N m/rad] wanted at each joint, finite and > 0 (default :data:`HOLD_STIFFNESS`).

    Returns
    -------
    numpy.ndarray, shape (4,)
        The unique pressures [Pa] with ``k_i Phi_i P_i = G_i(q)`` and ``k_i M_i P_i = S_i``. They are not
        clipped: a value below 0 or above ``P_max`` means the posture cannot be held with that stiffness
        (the caller decides what to do).

    Raises
    ------
    JointRangeError
        An angle is outside its joint's range.
    HoldingStiffnessError
        A stiffness is not finite and positive.
    """
    angles = np.asarray(q, dtype=float)
    wanted = np.asarray(stiffness, dtype=float)
    for i, s in enumerate(wanted, start=1):
        if not (math.isfinite(s) and s > 0.0):
            raise HoldingStiffnessError(
                f"holding stiffness of joint {i} = {float(s)!r} N.m/rad is not allowed: "
                "it must be finite and > 0"
            )
    check_joint_range(angles, p)
    torque = gravity(angles, p)
    pressures = np.empty(4)
    for i, m in enumerate(p.muscles):
        phi_a, phi_b = muscle_phi(float(angles[i]), m)
        l_a, l_b = muscle_lengths(float(angles[i]), m)
        k = float(m.k)
        pressures[2 * i : 2 * i + 2] = solve_holding_pair(
            float(phi_a), float(phi_b), 2.0 * m.R * float(l_a), 2.0 * m.R * float(l_b),
            float(torque[i]) / k, float(wanted[i]) / k,
        )  # fmt: skip
    return pressures
