"""Built-in references of the default scenario (docs/model.md: the default references): sinusoidal positions,
stepped stiffness.

Time is always ``t = t_start + j T`` from an integer sample index ``j``; the stiffness switch of a
schedule is the integer index ``round((t_switch - t_start)/T)``, so switching is exact and
right-continuous (the sample at ``t_switch`` already has the new value).
"""

from __future__ import annotations

import math

from .parameters import ControllerParameters, SinusoidReference, StiffnessSchedule

__all__ = ["position_reference", "reference_at", "stiffness_reference"]


def position_reference(ref: SinusoidReference, t: float) -> tuple[float, float, float]:
    """Sinusoidal position reference and its derivatives.

    Parameters
    ----------
    ref : SinusoidReference
        Reference definition.
    t : float
        Time [s].

    Returns
    -------
    q_d, qdot_d, qddot_d : float
        [rad], [rad/s], [rad/s^2].
    """
    w = 2.0 * math.pi * ref.frequency
    arg = w * t + ref.phase
    s = math.sin(arg)
    return ref.offset + ref.amplitude * s, ref.amplitude * w * math.cos(arg), -ref.amplitude * w * w * s


def stiffness_reference(sched: StiffnessSchedule, j: int, T: float, t_start: float = 0.0) -> float:
    """Piecewise-constant stiffness reference at sample ``j``.

    Parameters
    ----------
    sched : StiffnessSchedule
        Initial value and ``(t_switch, value)`` switches.
    j : int
        Sample index (``t_j = t_start + j T``).
    T : float
        Sample period [s].
    t_start : float
        Time of sample 0 [s].

    Returns
    -------
    float
        ``S_d`` [N m/rad]: the value of the last switch with ``j >= round((t_switch - t_start)/T)``.
    """
    value = sched.initial
    for j_s, v in sched.switch_indices(T, t_start):
        if j < j_s:
            break
        value = v
    return value


def reference_at(
    params: ControllerParameters, j: int
) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[float, float]]:
    """All built-in references at sample ``j``.

    Parameters
    ----------
    params : ControllerParameters
        Provides the references, ``T`` and ``t_start``.
    j : int
        Sample index.

    Returns
    -------
    q_d, qdot_d, qddot_d, S_d : (float, float)
        Per joint: [rad], [rad/s], [rad/s^2], [N m/rad].
    """
    t = params.t_start + j * params.T
    a1, v1, c1 = position_reference(params.q_ref1, t)
    a2, v2, c2 = position_reference(params.q_ref2, t)
    s1 = stiffness_reference(params.S_ref1, j, params.T, params.t_start)
    s2 = stiffness_reference(params.S_ref2, j, params.T, params.t_start)
    return (a1, a2), (v1, v2), (c1, c2), (s1, s2)
