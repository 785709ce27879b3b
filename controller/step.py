"""One controller sample (docs/model.md), with the delay compensation, as a pure function.

:func:`controller_step` maps ``(state, measurement, references, parameters)`` to the applied pressures,
diagnostics and the next state. It has no side effects, so the FMU wrapper, the direct loop and the
tests call the same code. The state is a frozen dataclass that round-trips bit-exactly through a flat
float vector (:func:`state_to_vector`, :func:`state_from_vector`) for FMU get/set state.

The hot path is scalar ``math`` arithmetic per joint (a 2-element numpy operation costs about as much
as a dozen scalar ones).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .kernel import clamp_nu, joint_terms, nu_bounds
from .parameters import ControllerParameters
from .references import reference_at
from .regressor import model_acceleration, regressor_rows
from .stiffness import alpha, initial_nu, stiffness_estimate

__all__ = [
    "STATE_VECTOR_LENGTH",
    "ControllerInputError",
    "ControllerState",
    "Diagnostics",
    "Measurement",
    "ReferenceInputs",
    "controller_step",
    "initial_state",
    "state_from_vector",
    "state_to_vector",
]

#: |P - P_applied| above which a sample counts as saturated (S6.4) [Pa].
_SATURATION_TOL = 1e-3
#: Lower pressure limit (gauge) [Pa].
_P_LO = 0.0


class ControllerInputError(ValueError):
    """A non-finite or missing controller input (the message names the input)."""


class Measurement(NamedTuple):
    """Controller inputs from the plant at ``t_k``.

    Attributes
    ----------
    q1, q2 : float
        Joint angles [rad].
    q1dot, q2dot : float
        Joint velocities [rad/s].
    S1, S2 : float
        Measured stiffness [N m/rad] (plant: true S at ``q_k`` with the previous interval's pressures);
        read only by the ``measured*`` stiffness sources.
    """

    q1: float
    q2: float
    q1dot: float
    q2dot: float
    S1: float = 0.0
    S2: float = 0.0


class ReferenceInputs(NamedTuple):
    """References supplied by the caller (``reference_source='input'``).

    With a delay compensation they must be the references for the time the output takes effect.

    Attributes
    ----------
    q1d, q2d : float
        Position references [rad].
    q1d_dot, q2d_dot : float
        Their rates [rad/s].
    q1d_ddot, q2d_ddot : float
        Their accelerations [rad/s^2].
    Sd1, Sd2 : float
        Stiffness references [N m/rad].
    """

    q1d: float
    q2d: float
    q1d_dot: float = 0.0
    q2d_dot: float = 0.0
    q1d_ddot: float = 0.0
    q2d_ddot: float = 0.0
    Sd1: float = 1.0
    Sd2: float = 1.0


class ControllerState(NamedTuple):
    """Controller memory between samples (immutable; a NamedTuple because it is rebuilt every sample).

    Attributes
    ----------
    k : int
        Index of the next sample.
    pihat : tuple of 8 float
        Parameter estimate ``Pi_hat_k`` (S5.3 units).
    nu : tuple of 2 float
        Null-space coordinates ``nu_k`` [Pa] (meaningful once ``nu_initialised``).
    tau_prev : tuple of 2 float
        ``tau_new,k-1`` [N].
    p_prev : tuple of 4 float
        Applied output of sample k-1 [Pa]: with no delay, the pressures behind the stiffness measured at
        ``t_k``; with a one-sample delay, the pressures the plant holds on ``[t_k, t_k+1)``.
    p_prev2 : tuple of 4 float
        Applied output of sample k-2 [Pa] (behind the stiffness measured at ``t_k`` with a one-sample
        delay; equal to the sample-0 output at k = 1, because a delayed host holds the controller's
        initial output, which is the sample-0 result, on ``[t_0, t_1)``).
    sd_prev : tuple of 2 float
        ``S_d`` used at sample k-1 [N m/rad] (for the optional feed-forward).
    n_nu_clamped : int
        Samples in which the null-space clamp changed nu.
    n_saturated : int
        Samples in which a pressure was clipped by more than 1e-3 Pa.
    nu_initialised : bool
        Whether nu has been set by S7.5.
    """

    k: int
    pihat: tuple[float, ...]
    nu: tuple[float, float] = (0.0, 0.0)
    tau_prev: tuple[float, float] = (0.0, 0.0)
    p_prev: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    p_prev2: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    sd_prev: tuple[float, float] = (0.0, 0.0)
    n_nu_clamped: int = 0
    n_saturated: int = 0
    nu_initialised: bool = False


class Diagnostics(NamedTuple):
    """Per-sample diagnostics of :func:`controller_step`.

    Attributes
    ----------
    t_ref : float
        Time the references were taken at [s] (``t_k``, or ``t_k + T`` with a delay compensation).
    q_d, qdot_d : (float, float)
        Position reference [rad] and its rate [rad/s] in use.
    S_d : (float, float)
        Stiffness reference in use [N m/rad].
    pihat : tuple of 8 float
        ``Pi_hat_k`` used to compute the pressures.
    nu : (float, float)
        Null-space coordinates in use (after the clamp) [Pa].
    S_hat : (float, float)
        Stiffness estimate [N m/rad].
    tau_new : (float, float)
        Normalised torque command [N].
    nu_clamped, saturated : bool
        Whether the clamp / the clipping acted in this sample.
    clamp_first_active, saturation_first_active : bool
        True in the first sample of the run where the clamp / the clipping acted (log once).
    n_nu_clamped, n_saturated : int
        Counters including this sample.
    """

    t_ref: float
    q_d: tuple[float, float]
    qdot_d: tuple[float, float]
    S_d: tuple[float, float]
    pihat: tuple[float, ...]
    nu: tuple[float, float]
    S_hat: tuple[float, float]
    tau_new: tuple[float, float]
    nu_clamped: bool
    saturated: bool
    clamp_first_active: bool
    saturation_first_active: bool
    n_nu_clamped: int
    n_saturated: int


STATE_VECTOR_LENGTH = 26


def initial_state(params: ControllerParameters) -> ControllerState:
    """State before sample 0: ``Pi_hat(0) = params.pihat0``, nu set at sample 0 by S7.5.

    Parameters
    ----------
    params : ControllerParameters

    Returns
    -------
    ControllerState
    """
    return ControllerState(k=0, pihat=tuple(params.pihat0))


def state_to_vector(state: ControllerState) -> list[float]:
    """Flatten a state into ``STATE_VECTOR_LENGTH`` floats (bit-exact inverse: :func:`state_from_vector`).

    Layout: ``k, pihat[8], nu[2], tau_prev[2], p_prev[4], p_prev2[4], sd_prev[2], n_nu_clamped,
    n_saturated, nu_initialised``. Integers are exact as floats up to 2**53.
    """
    return [
        float(state.k),
        *state.pihat,
        *state.nu,
        *state.tau_prev,
        *state.p_prev,
        *state.p_prev2,
        *state.sd_prev,
        float(state.n_nu_clamped),
        float(state.n_saturated),
        1.0 if state.nu_initialised else 0.0,
    ]


def state_from_vector(vector: object) -> ControllerState:
    """Rebuild a state from :func:`state_to_vector` output.

    Parameters
    ----------
    vector : sequence of float
        ``STATE_VECTOR_LENGTH`` numbers.

    Returns
    -------
    ControllerState

    Raises
    ------
    ControllerInputError
        Wrong length, non-finite entries or non-integral counters.
    """
    v = [float(x) for x in vector]  # type: ignore[attr-defined]
    if len(v) != STATE_VECTOR_LENGTH:
        raise ControllerInputError(
            f"controller state vector has {len(v)} entries, expected {STATE_VECTOR_LENGTH}"
        )
    for i, x in enumerate(v):
        if not math.isfinite(x):
            raise ControllerInputError(f"controller state vector entry {i} = {x!r} is not finite")
    for i in (0, 23, 24, 25):
        if v[i] != int(v[i]) or v[i] < 0:
            raise ControllerInputError(
                f"controller state vector entry {i} = {v[i]!r} must be a non-negative integer"
            )
    return ControllerState(
        k=int(v[0]),
        pihat=tuple(v[1:9]),
        nu=(v[9], v[10]),
        tau_prev=(v[11], v[12]),
        p_prev=(v[13], v[14], v[15], v[16]),
        p_prev2=(v[17], v[18], v[19], v[20]),
        sd_prev=(v[21], v[22]),
        n_nu_clamped=int(v[23]),
        n_saturated=int(v[24]),
        nu_initialised=v[25] != 0.0,
    )


#: largest magnitude of any measurement or reference input, in its SI unit (rad, rad/s, rad/s2, N.m/rad):
#: far beyond any physical arm state, and small enough that every term of the law stays finite
INPUT_LIMIT = 1e6


def _check_finite(names: tuple[str, ...], values: tuple[float, ...]) -> None:
    # fast path: a NaN or inf anywhere makes the sum non-finite
    if math.isfinite(sum(values)) and max(values) <= INPUT_LIMIT and min(values) >= -INPUT_LIMIT:
        return
    for name, value in zip(names, values, strict=True):
        if not math.isfinite(value):
            raise ControllerInputError(f"controller input {name} = {value!r} is not finite")
        if abs(value) > INPUT_LIMIT:
            raise ControllerInputError(
                f"controller input {name} = {value!r} is not allowed: its magnitude must be <= "
                f"{INPUT_LIMIT:g} (SI units)"
            )


def _check_result(values: tuple[float, ...], measurement: Measurement, k: int) -> None:
    # the last guard of "finite outputs or an error": a law that overflowed (e.g. an adaptation that
    # diverged over many samples) is refused instead of returning NaN pressures
    if math.isfinite(sum(values)):
        return
    raise ControllerInputError(
        f"the control law is not finite at sample {k} (an estimate or the torque overflowed) for the "
        f"measurement q1, q2, q1dot, q2dot = {tuple(measurement[:4])}; the adaptation has diverged"
    )


def _check_inside(q1: float, q2: float, params: ControllerParameters) -> None:
    # at either end of [q_lo, q_hi] one muscle has no force lever (phi = 0) and the kernel degenerates
    for name, value, g in (("q1", q1, params.joint1), ("q2", q2, params.joint2)):
        if not g.q_lo < value < g.q_hi:
            raise ControllerInputError(
                f"controller input {name} = {value!r} rad is not inside the joint's admissible range "
                f"({g.q_lo:.6g}, {g.q_hi:.6g}) rad, where the muscle model and its kernel hold"
            )


def _check_reference_inputs(
    qd1: float, qd2: float, sd1: float, sd2: float, params: ControllerParameters
) -> None:
    # the same admissible ranges the built-in references are held to (S3.2), and S_d > 0
    for name, value, g in (("q1d", qd1, params.joint1), ("q2d", qd2, params.joint2)):
        if not g.q_lo < value < g.q_hi:
            raise ControllerInputError(
                f"controller input reference {name} = {value!r} rad is outside the joint's admissible "
                f"range ({g.q_lo:.6g}, {g.q_hi:.6g}) rad"
            )
    for name, value in (("Sd1", sd1), ("Sd2", sd2)):
        if not value > 0.0:
            raise ControllerInputError(f"controller input reference {name} = {value!r} N.m/rad must be > 0")


def _clip(p: float, p_max: float) -> float:
    return _P_LO if p < _P_LO else (p_max if p > p_max else p)


def controller_step(
    state: ControllerState,
    measurement: Measurement,
    reference_inputs: ReferenceInputs | None,
    params: ControllerParameters,
) -> tuple[tuple[float, float, float, float], Diagnostics, ControllerState]:
    """Compute the pressures of sample k and advance the controller (docs/model.md: one sample, steps 1-9).

    Parameters
    ----------
    state : ControllerState
        State before sample k (:func:`initial_state` for k = 0).
    measurement : Measurement
        Plant outputs at ``t_k``: q [rad], qdot [rad/s], S [N m/rad] (S is read, and checked, only by the
        ``measured*`` sources, from k >= 1).
    reference_inputs : ReferenceInputs or None
        References when ``params.reference_source == 'input'``; ignored (may be None) otherwise.
    params : ControllerParameters

    Returns
    -------
    pressures : (float, float, float, float)
        ``(P1a, P1b, P2a, P2b)`` applied [Pa], clipped to ``[0, P_max]``, to be held over one sample.
    diagnostics : Diagnostics
    new_state : ControllerState

    Raises
    ------
    ControllerInputError
        A non-finite measurement or reference, or missing references for ``reference_source='input'``.
    """
    q1, q2 = float(measurement[0]), float(measurement[1])  # plain floats: fast, and the state stays float
    w1, w2 = float(measurement[2]), float(measurement[3])
    _check_finite(("q1", "q2", "q1dot", "q2dot"), (q1, q2, w1, w2))
    _check_inside(q1, q2, params)
    k = state.k
    T = params.T
    pihat = state.pihat
    g1, g2 = params.joint1, params.joint2
    delay = params.delay_compensation
    source = params.stiffness_source

    # 1. (S10.1a) predict the state at t_k + T; references at the same time.
    j = k
    if delay != "none":
        a1 = a2 = 0.0
        if delay == "model" and k > 0:
            p = state.p_prev  # held by the plant on [t_k, t_k+1)
            # torque of the held pressures at the mid-interval posture (interval average, as S7.6);
            # Phi(q_k) instead gives 4x the documented AC7 values of the delay compensation (18/76 instead of
            # 4.3/18 urad)
            hm = 0.5 * T if params.geom_predict else 0.0
            t1 = joint_terms(q1 + hm * w1, g1)
            t2 = joint_terms(q2 + hm * w2, g2)
            a1, a2 = model_acceleration(
                q1, q2, w1, w2, t1.phi_a * p[0] - t1.phi_b * p[1], t2.phi_a * p[2] - t2.phi_b * p[3], pihat
            )
        q1 += T * w1
        q2 += T * w2
        w1 += T * a1
        w2 += T * a2
        j = k + 1
    if params.reference_source == "internal":
        (qd1, qd2), (vd1, vd2), (ad1, ad2), (sd1, sd2) = reference_at(params, j)
    else:
        if reference_inputs is None:
            raise ControllerInputError(
                "controller input references are required with reference_source='input'"
            )
        qd1, qd2, vd1, vd2, ad1, ad2, sd1, sd2 = (float(v) for v in reference_inputs)
        _check_finite(ReferenceInputs._fields, (qd1, qd2, vd1, vd2, ad1, ad2, sd1, sd2))
        _check_reference_inputs(qd1, qd2, sd1, sd2, params)
    t_ref = params.t_start + j * T

    # 2. errors, reference velocity/acceleration, regressor, normalised torque.
    lam1, lam2 = params.Lambda
    e1, e2 = qd1 - q1, qd2 - q2
    de1, de2 = vd1 - w1, vd2 - w2
    sig1, sig2 = de1 + lam1 * e1, de2 + lam2 * e2
    row1, row2 = regressor_rows(
        q1, q2, w1, w2, vd1 + lam1 * e1, vd2 + lam2 * e2, ad1 + lam1 * de1, ad2 + lam2 * de2
    )
    kd1, kd2 = params.K_d
    tau1 = (
        row1[0] * pihat[0]
        + row1[1] * pihat[1]
        + row1[2] * pihat[2]
        + row1[3] * pihat[3]
        + row1[4] * pihat[4]
        + kd1 * sig1
    )
    tau2 = row2[0] * pihat[5] + row2[1] * pihat[6] + row2[2] * pihat[7] + kd2 * sig2

    # 3. backward difference of tau_new.
    if k > 0:
        taud1 = (tau1 - state.tau_prev[0]) / T
        taud2 = (tau2 - state.tau_prev[1]) / T
    else:
        taud1 = taud2 = 0.0

    # 4. geometry at the predicted mid-interval posture (S7.6).
    h = 0.5 * T if params.geom_predict else 0.0
    jt1 = joint_terms(q1 + h * w1, g1)
    jt2 = joint_terms(q2 + h * w2, g2)
    khat1, khat2 = params.k_hat_S

    # 5. nu(0) (S7.5).
    if state.nu_initialised:
        nu1, nu2 = state.nu
    else:
        nu1 = initial_nu(jt1, tau1, params.S_init[0], khat1)
        nu2 = initial_nu(jt2, tau2, params.S_init[1], khat2)

    # 6. null-space clamp, pressures, physical clipping (S6.4).
    p_max = params.P_max
    b1a, b1b = jt1.pinv_a * tau1, jt1.pinv_b * tau1
    b2a, b2b = jt2.pinv_a * tau2, jt2.pinv_b * tau2
    clamped = False
    if params.nu_clamp:
        nu1, c1 = clamp_nu(nu1, *nu_bounds(b1a, b1b, jt1.n_a, jt1.n_b, _P_LO, p_max))
        nu2, c2 = clamp_nu(nu2, *nu_bounds(b2a, b2b, jt2.n_a, jt2.n_b, _P_LO, p_max))
        clamped = c1 or c2
    raw = (b1a + jt1.n_a * nu1, b1b + jt1.n_b * nu1, b2a + jt2.n_a * nu2, b2b + jt2.n_b * nu2)
    P = (_clip(raw[0], p_max), _clip(raw[1], p_max), _clip(raw[2], p_max), _clip(raw[3], p_max))
    saturated = (
        abs(raw[0] - P[0]) > _SATURATION_TOL
        or abs(raw[1] - P[1]) > _SATURATION_TOL
        or abs(raw[2] - P[2]) > _SATURATION_TOL
        or abs(raw[3] - P[3]) > _SATURATION_TOL
    )

    # 7. stiffness estimate (S7.4) and exact alpha (S7.2).
    if source != "estimate" and k == 0:
        sh1, sh2 = params.S_init
    else:
        sm1 = sm2 = 0.0
        if source != "estimate":
            sm1, sm2 = float(measurement[4]), float(measurement[5])
            _check_finite(("S1", "S2"), (sm1, sm2))
        pp = state.p_prev if delay == "none" else state.p_prev2
        sh1 = stiffness_estimate(source, jt1, P[0], P[1], khat1, sm1, pp[0], pp[1])
        sh2 = stiffness_estimate(source, jt2, P[2], P[3], khat2, sm2, pp[2], pp[3])
    if params.sd_feedforward and k > 0:
        sdd1 = (sd1 - state.sd_prev[0]) / T
        sdd2 = (sd2 - state.sd_prev[1]) / T
    else:
        sdd1 = sdd2 = 0.0
    ks1, ks2 = params.K_s
    al1 = alpha(jt1, w1, P[0], P[1], tau1, taud1, nu1, sh1, sd1, ks1, khat1, sdd1)
    al2 = alpha(jt2, w2, P[2], P[3], tau2, taud2, nu2, sh2, sd2, ks2, khat2, sdd2)

    # 9. forward-Euler state updates.
    G = params.Gamma
    ts1, ts2 = T * sig1, T * sig2
    new_pihat = (
        pihat[0] + G[0] * row1[0] * ts1,
        pihat[1] + G[1] * row1[1] * ts1,
        pihat[2] + G[2] * row1[2] * ts1,
        pihat[3] + G[3] * row1[3] * ts1,
        pihat[4] + G[4] * row1[4] * ts1,
        pihat[5] + G[5] * row2[0] * ts2,
        pihat[6] + G[6] * row2[1] * ts2,
        pihat[7] + G[7] * row2[2] * ts2,
    )
    _check_result((*P, tau1, tau2, nu1, nu2, sh1, sh2, al1, al2, *new_pihat), measurement, k)
    n_cl = state.n_nu_clamped + (1 if clamped else 0)
    n_sat = state.n_saturated + (1 if saturated else 0)
    new_state = ControllerState(
        k=k + 1,
        pihat=new_pihat,
        nu=(nu1 + T * al1, nu2 + T * al2),
        tau_prev=(tau1, tau2),
        p_prev=P,
        p_prev2=state.p_prev if k > 0 else P,
        sd_prev=(sd1, sd2),
        n_nu_clamped=n_cl,
        n_saturated=n_sat,
        nu_initialised=True,
    )
    diag = Diagnostics(
        t_ref=t_ref,
        q_d=(qd1, qd2),
        qdot_d=(vd1, vd2),
        S_d=(sd1, sd2),
        pihat=pihat,
        nu=(nu1, nu2),
        S_hat=(sh1, sh2),
        tau_new=(tau1, tau2),
        nu_clamped=clamped,
        saturated=saturated,
        clamp_first_active=clamped and state.n_nu_clamped == 0,
        saturation_first_active=saturated and state.n_saturated == 0,
        n_nu_clamped=n_cl,
        n_saturated=n_sat,
    )
    return P, diag, new_state
