"""State derivative and fixed-step RK4 integration of the arm with pressures held constant (ZOH).

The state is ``x = [q1, q2, q1dot, q2dot]`` [rad, rad, rad/s, rad/s].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from .actuator import pair_potential, pair_torque
from .dynamics import gravity_potential, joint_acceleration, kinetic_energy
from .parameters import ArmParameters

State = tuple[float, float, float, float]


def _derivative(
    x: State, P: tuple[float, float, float, float], tau_ext: tuple[float, float], p: ArmParameters
) -> State:
    q1, q2, v1, v2 = x
    tau1 = pair_torque(q1, P[0], P[1], p.joint1) + tau_ext[0]
    tau2 = pair_torque(q2, P[2], P[3], p.joint2) + tau_ext[1]
    acc1, acc2 = joint_acceleration(q1, q2, v1, v2, tau1, tau2, p)
    return (v1, v2, acc1, acc2)


def state_derivative(x: ArrayLike, P: ArrayLike, tau_ext: ArrayLike, p: ArmParameters) -> np.ndarray:
    """``x' = [q', B^-1 (tau(q, P) + tau_ext - C q' - G)]``.

    Parameters
    ----------
    x : array_like, shape (4,)
        State ``[q1, q2, q1dot, q2dot]`` [rad, rad/s].
    P : array_like, shape (4,)
        Applied pressures ``[P1a, P1b, P2a, P2b]`` [Pa].
    tau_ext : array_like, shape (2,)
        External joint torques [N m].
    p : ArmParameters
        Arm parameters.
    """
    return np.array(_derivative(_as_state(x), _as4(P), _as2(tau_ext), p))


def _as_state(x: ArrayLike) -> State:
    return (float(x[0]), float(x[1]), float(x[2]), float(x[3]))


def _as4(P: ArrayLike) -> tuple[float, float, float, float]:
    return (float(P[0]), float(P[1]), float(P[2]), float(P[3]))


def _as2(v: ArrayLike) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))


def _rk4(x: State, P: tuple, tau_ext: tuple, h: float, p: ArmParameters) -> State:
    # unrolled classical RK4 (the per-step hot path of the plant FMU)
    q1, q2, v1, v2 = x
    hh = 0.5 * h
    a = _derivative(x, P, tau_ext, p)
    b = _derivative((q1 + hh * a[0], q2 + hh * a[1], v1 + hh * a[2], v2 + hh * a[3]), P, tau_ext, p)
    c = _derivative((q1 + hh * b[0], q2 + hh * b[1], v1 + hh * b[2], v2 + hh * b[3]), P, tau_ext, p)
    d = _derivative((q1 + h * c[0], q2 + h * c[1], v1 + h * c[2], v2 + h * c[3]), P, tau_ext, p)
    h6 = h / 6.0
    return (
        q1 + h6 * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0]),
        q2 + h6 * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1]),
        v1 + h6 * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2]),
        v2 + h6 * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3]),
    )


def rk4_step(x: ArrayLike, P: ArrayLike, tau_ext: ArrayLike, h: float, p: ArmParameters) -> np.ndarray:
    """One classical RK4 step of length ``h`` [s] with ``P`` and ``tau_ext`` held constant."""
    return np.array(_rk4(_as_state(x), _as4(P), _as2(tau_ext), h, p))


#: most RK4 sub-steps one call may take (bounded work per communication step: about a second of CPU)
MAX_SUBSTEPS = 100_000
#: allowed range of the longest sub-step ``h_max`` [s]: positive, finite, and not absurdly small
H_MAX_RANGE = (1e-7, 1.0)


class WorkLimitError(ValueError):
    """An interval or sub-step length that would make one call's work unbounded (the message says why)."""


def check_h_max(h_max: float) -> None:
    """Raise :class:`WorkLimitError` unless ``h_max`` [s] lies in :data:`H_MAX_RANGE` (NaN and inf do not)."""
    lo, hi = H_MAX_RANGE
    if not lo <= h_max <= hi:
        raise WorkLimitError(f"h_max = {h_max!r} s is not allowed: it must lie in [{lo:g}, {hi:g}] s")


def check_substeps(dt: float, h_max: float) -> None:
    """Raise :class:`WorkLimitError` if covering ``dt`` [s] takes more than :data:`MAX_SUBSTEPS` sub-steps."""
    if dt > MAX_SUBSTEPS * h_max:  # also catches dt = inf; n = ceil(dt/h_max) itself could overflow
        raise WorkLimitError(
            f"step size h = {dt!r} s needs ceil(h/h_max) = {dt / h_max:.6g} sub-steps of "
            f"h_max = {h_max!r} s, more than the limit {MAX_SUBSTEPS} per doStep "
            f"(h <= {MAX_SUBSTEPS * h_max:g} s)"
        )


def substep_count(dt: float, h_max: float) -> int:
    """Number of equal RK4 sub-steps, each no longer than ``h_max``, that cover ``dt`` [s]."""
    # the relative slack keeps dt = n * h_max at n sub-steps, not n + 1, also when a host passes the
    # step as a difference of time points (libcosim: 0.0010000000000012221 at t = 8.001 s)
    return max(1, math.ceil(dt / h_max * (1.0 - 1e-9)))


def advance_state(
    x: State,
    P: tuple[float, float, float, float],
    tau_ext: tuple[float, float],
    dt: float,
    h_max: float,
    p: ArmParameters,
) -> State:
    """:func:`advance` on plain float tuples (the FMU's per-step path, no array conversions)."""
    n = substep_count(dt, h_max)
    h = dt / n
    for _ in range(n):
        x = _rk4(x, P, tau_ext, h, p)
    return x


def advance(
    x: ArrayLike, P: ArrayLike, tau_ext: ArrayLike, dt: float, h_max: float, p: ArmParameters
) -> np.ndarray:
    """Integrate over ``dt`` [s] with ``ceil(dt/h_max)`` equal RK4 sub-steps, inputs held (ZOH).

    Parameters
    ----------
    x : array_like, shape (4,)
        State at the start of the interval [rad, rad/s].
    P : array_like, shape (4,)
        Applied pressures [Pa], already inside ``[0, P_max]``.
    tau_ext : array_like, shape (2,)
        External joint torques [N m].
    dt : float
        Interval length [s], > 0.
    h_max : float
        Longest allowed sub-step [s], > 0.
    p : ArmParameters
        Arm parameters.

    Returns
    -------
    numpy.ndarray
        State at the end of the interval.
    """
    return np.array(advance_state(_as_state(x), _as4(P), _as2(tau_ext), dt, h_max, p))


def total_energy(x: ArrayLike, P: ArrayLike, p: ArmParameters) -> float:
    """Kinetic + gravity + muscle elastic energy [J] at constant pressures ``P`` [Pa] (no external torque)."""
    q, v = (float(x[0]), float(x[1])), (float(x[2]), float(x[3]))
    muscles = sum(
        pair_potential(q[i], float(P[2 * i]), float(P[2 * i + 1]), m) for i, m in enumerate(p.muscles)
    )
    return kinetic_energy(q, v, p) + gravity_potential(q, p) + muscles
