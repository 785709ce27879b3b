"""controller_step against an independent matrix-form implementation of one controller sample and the delay
compensation (docs/model.md).

The reference below is written from the matrix equations of docs/model.md (sections 4-8) with the 2x4 / 4x2
matrices of ``controller.kernel``, the 2x8 regressor ``Y_new`` and
*central differences* for every time derivative of the geometry, i.e. without the closed-form
derivatives, the scalar hot path, ``model_acceleration`` or ``stiffness.alpha`` that controller_step
uses. Every output, diagnostic and state field of controller_step is compared with it, sample by sample,
along short closed loops through the plant for each controller option. The parameters are chosen
asymmetric between the joints (Lambda, K_d, K_s, k_hat_S, S_init, the second joint's geometry) so that a
swapped joint index changes the numbers.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from softarm.controller.kernel import actuator_matrix, kernel_basis, pseudo_inverse, stiffness_map
from softarm.controller.parameters import ControllerParameters, JointGeometry, StiffnessSchedule
from softarm.controller.references import reference_at
from softarm.controller.regressor import regressor_new
from softarm.controller.step import (
    ControllerState,
    Measurement,
    ReferenceInputs,
    controller_step,
    initial_state,
)
from softarm.plant.actuator import pair_stiffness
from softarm.plant.parameters import ArmParameters, MuscleParameters
from softarm.plant.simulate import rk4_step

#: the controller knows the plant's geometry exactly (joint 2 differs from joint 1 on purpose)
GEOMETRY2 = {"R": 0.045, "lmin": 0.225, "lmax": 0.300, "q_off": 0.1}
ARM = ArmParameters(joint2=MuscleParameters(K=0.035, **GEOMETRY2))
BASE = ControllerParameters(
    joint2=JointGeometry(**GEOMETRY2),
    k_hat_S=(ARM.joint1.k, ARM.joint2.k),
    Lambda=(9.0, 12.0),
    K_d=(1250.0, 380.0),
    K_s=(5.0, 7.0),
    S_init=(5.0, 3.5),
    # switches inside the short runs, so that S_d and its backward difference change
    S_ref1=StiffnessSchedule(8.0, ((0.012, 11.0), (0.03, 9.0))),
    S_ref2=StiffnessSchedule(5.0, ((0.02, 7.0),)),
)
H_FD = 1e-6  # rad; central differences of the smooth geometry: truncation ~1e-12, rounding ~1e-10 relative


def _fd(fun, q: np.ndarray, cp: ControllerParameters) -> np.ndarray:
    """d/dq of a block-diagonal geometry matrix, per joint (block i depends on q_i only)."""
    return (fun(q + H_FD, cp.geometry) - fun(q - H_FD, cp.geometry)) / (2.0 * H_FD)


def _model_acceleration(q, qd, tau, pihat) -> np.ndarray:
    """qddot of the Pi_hat model, K^-1 (B qddot + C qdot + G) = tau, from Y_new (linear in qddot_r)."""
    zero = np.zeros(2)
    free = regressor_new(q, qd, qd, zero) @ pihat  # K^-1 (C qdot + G)
    mass = np.column_stack([regressor_new(q, qd, qd, e) @ pihat - free for e in np.eye(2)])  # K^-1 B
    return np.linalg.solve(mass, tau - free)


def reference_step(
    state: ControllerState, m: Measurement, refs: ReferenceInputs | None, cp: ControllerParameters
):
    """One controller sample (docs/model.md, with the delay compensation) in matrix form; returns (P,
    diagnostics dict, state dict)."""
    T, k = cp.T, state.k
    q, qd = np.array(m[:2], dtype=float), np.array(m[2:4], dtype=float)
    pihat = np.array(state.pihat)
    half = 0.5 * T if cp.geom_predict else 0.0
    j = k
    if cp.delay_compensation != "none":  # S10.1a: predict t_k + T
        acc = np.zeros(2)
        if cp.delay_compensation == "model" and k > 0:
            tau_held = actuator_matrix(q + half * qd, cp.geometry) @ np.array(state.p_prev)
            acc = _model_acceleration(q, qd, tau_held, pihat)
        q, qd, j = q + T * qd, qd + T * acc, k + 1
    if cp.reference_source == "internal":
        q_d, v_d, a_d, s_d = (np.array(v) for v in reference_at(cp, j))
    else:
        q_d = np.array(refs[0:2])
        v_d, a_d, s_d = np.array(refs[2:4]), np.array(refs[4:6]), np.array(refs[6:8])
    lam, kd, ks, khat = (np.array(v) for v in (cp.Lambda, cp.K_d, cp.K_s, cp.k_hat_S))
    e, de = q_d - q, v_d - qd  # S5.1
    sigma = de + lam * e
    Y = regressor_new(q, qd, v_d + lam * e, a_d + lam * de)
    tau = Y @ pihat + kd * sigma  # S5.4
    tau_dot = (tau - np.array(state.tau_prev)) / T if k > 0 else np.zeros(2)  # S7.3
    qbar = q + half * qd  # S7.6
    Pinv, N, M = (f(qbar, cp.geometry) for f in (pseudo_inverse, kernel_basis, stiffness_map))
    A = np.diag(M @ N)
    if state.nu_initialised:
        nu = np.array(state.nu)
    else:  # S7.5
        nu = (np.array(cp.S_init) / khat - np.diag(M @ Pinv) * tau) / A
    base = Pinv @ tau
    clamped = False
    if cp.nu_clamp:  # S6.4 step 2
        for i in range(2):
            rows = slice(2 * i, 2 * i + 2)
            lo = np.max((0.0 - base[rows]) / N[rows, i])
            hi = np.min((cp.P_max - base[rows]) / N[rows, i])
            if lo <= hi and not lo <= nu[i] <= hi:
                nu[i] = min(max(nu[i], lo), hi)
                clamped = True
    raw = base + N @ nu  # S6.1
    P = np.clip(raw, 0.0, cp.P_max)
    saturated = bool(np.any(np.abs(raw - P) > 1e-3))
    src = cp.stiffness_source  # S7.4
    if src != "estimate" and k == 0:
        s_hat = np.array(cp.S_init)
    elif src == "estimate":
        s_hat = khat * (M @ P)
    else:
        s_meas = np.array(m[4:6], dtype=float)
        p_before = np.array(state.p_prev if cp.delay_compensation == "none" else state.p_prev2)
        s_hat = s_meas if src == "measured" else s_meas + khat * (M @ (P - p_before))
    sd_dot = (s_d - np.array(state.sd_prev)) / T if cp.sd_feedforward and k > 0 else np.zeros(2)
    # S7.2 / S7.3: time derivatives = d/dq (central differences) times qdot of the joint of each block
    M_dot = _fd(stiffness_map, qbar, cp) * qd[:, None]
    Pinv_dot = _fd(pseudo_inverse, qbar, cp) * qd[None, :]
    N_dot = _fd(kernel_basis, qbar, cp) * qd[None, :]
    r = (-ks * (s_hat - s_d) + sd_dot) / khat
    alpha = (r - M_dot @ P - M @ (Pinv_dot @ tau + Pinv @ tau_dot) - M @ N_dot @ nu) / A
    new_pihat = pihat + T * np.array(cp.Gamma) * (Y.T @ sigma)  # S10.1 step 9
    diag = {
        "t_ref": cp.t_start + j * T,
        "q_d": q_d,
        "qdot_d": v_d,
        "S_d": s_d,
        "nu": nu,
        "S_hat": s_hat,
        "tau_new": tau,
        "nu_clamped": clamped,
        "saturated": saturated,
        "clamp_first_active": clamped and state.n_nu_clamped == 0,
        "saturation_first_active": saturated and state.n_saturated == 0,
        "n_nu_clamped": state.n_nu_clamped + clamped,
        "n_saturated": state.n_saturated + saturated,
    }
    new = {
        "k": k + 1,
        "pihat": new_pihat,
        "alpha": alpha,
        "tau_prev": tau,
        "p_prev": P,
        "p_prev2": np.array(state.p_prev) if k > 0 else P,
        "sd_prev": s_d,
    }
    return P, diag, new


# tolerances, each against the scale of the quantity: the reference sums the same terms in another order
# (matrix products), so P, tau_new, S_hat, nu and Pi_hat agree to rounding (1e-12 relative, 1e-6 Pa on
# pressures of O(1e5) Pa); alpha uses central differences instead of the closed forms (1e-7 relative)
RTOL_ROUNDING = 1e-11
ATOL_PA = 1e-6
RTOL_ALPHA = 1e-7


def compare(P, diag, new_state: ControllerState, ref, T: float) -> None:
    """Every field of controller_step's result against the reference, each with its tolerance."""
    P_ref, d_ref, s_ref = ref
    np.testing.assert_allclose(P, P_ref, rtol=RTOL_ROUNDING, atol=ATOL_PA)
    assert diag.t_ref == pytest.approx(d_ref["t_ref"], abs=1e-15)  # the same product t_start + j T
    for name in ("q_d", "qdot_d", "S_d"):
        np.testing.assert_array_equal(getattr(diag, name), d_ref[name])  # the same values, passed through
    np.testing.assert_allclose(diag.tau_new, d_ref["tau_new"], rtol=RTOL_ROUNDING, atol=1e-9)  # O(1e3) N
    np.testing.assert_allclose(diag.S_hat, d_ref["S_hat"], rtol=RTOL_ROUNDING, atol=1e-12)  # O(10) N m/rad
    np.testing.assert_allclose(diag.nu, d_ref["nu"], rtol=RTOL_ROUNDING, atol=ATOL_PA)
    for name in (
        "nu_clamped",
        "saturated",
        "clamp_first_active",
        "saturation_first_active",
        "n_nu_clamped",
        "n_saturated",
    ):
        assert getattr(diag, name) == d_ref[name], name
    assert new_state.k == s_ref["k"] and new_state.nu_initialised
    np.testing.assert_allclose(new_state.pihat, s_ref["pihat"], rtol=RTOL_ROUNDING)
    alpha = (np.array(new_state.nu) - np.array(diag.nu)) / T
    # alpha is O(1e4-1e6) Pa/s; the nu difference itself carries ~1e-10 Pa of rounding
    np.testing.assert_allclose(alpha, s_ref["alpha"], rtol=RTOL_ALPHA, atol=1e-3)
    np.testing.assert_allclose(new_state.tau_prev, s_ref["tau_prev"], rtol=RTOL_ROUNDING, atol=1e-9)
    np.testing.assert_array_equal(new_state.p_prev, P)
    np.testing.assert_allclose(new_state.p_prev2, s_ref["p_prev2"], rtol=RTOL_ROUNDING, atol=ATOL_PA)
    np.testing.assert_array_equal(new_state.sd_prev, diag.S_d)
    assert (new_state.n_nu_clamped, new_state.n_saturated) == (diag.n_nu_clamped, diag.n_saturated)


def run_and_compare(cp: ControllerParameters, n: int, x=None, state=None, refs_of=None) -> ControllerState:
    """n samples of controller + plant (RK4, one step of T), each controller sample checked."""
    (q1, q2), (v1, v2), _, _ = reference_at(cp, 0)
    # start off the reference, so that the errors, sigma and the adaptation are not zero
    x = np.array([q1 + 0.02, q2 - 0.03, v1 + 0.3, v2 - 0.2] if x is None else x)
    state = initial_state(cp) if state is None else state
    p_last = None
    for k in range(n):
        s_meas = (
            (0.0, 0.0)
            if p_last is None
            else (
                pair_stiffness(x[0], p_last[0], p_last[1], ARM.joint1),
                pair_stiffness(x[1], p_last[2], p_last[3], ARM.joint2),
            )
        )
        m = Measurement(*x, *s_meas)
        refs = None if refs_of is None else refs_of(k)
        ref = reference_step(state, m, refs, cp)
        P, diag, new_state = controller_step(state, m, refs, cp)
        compare(P, diag, new_state, ref, cp.T)
        state = new_state
        x = rk4_step(x, P, (0.0, 0.0), cp.T, ARM)
        p_last = P
    return state


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"stiffness_source": "estimate"},
        {"stiffness_source": "measured"},
        {"geom_predict": 0},
        {"sd_feedforward": True},
        {"delay_compensation": "euler"},
        {"delay_compensation": "model"},
        {"delay_compensation": "model", "geom_predict": 0},
        {"delay_compensation": "model", "stiffness_source": "estimate"},
        {"nu_clamp": False},
        # S_init beyond S_max (>= 25.8 N.m/rad, S6.4): nu(0) is clamped, so S_hat(0) != S_init for the
        # estimate, while the measured sources still start from S_init
        {"S_init": (60.0, 3.5)},
        {"S_init": (60.0, 3.5), "stiffness_source": "estimate"},
        # a switch at t = T: the feed-forward's first backward difference (k = 1) is not zero
        {"sd_feedforward": True, "S_ref2": StiffnessSchedule(5.0, ((1e-3, 6.0),))},
    ],
    ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "default",
)
def test_controller_step_equals_the_matrix_form_of_the_spec(options: dict) -> None:
    # 32 samples cover k = 0, 1, 2 (first differences, p_prev2) and the S_d switches at 12, 20 and 30 ms
    run_and_compare(dataclasses.replace(BASE, **options), 32)


def test_input_references_enter_every_term() -> None:
    # references with non-zero accelerations and different values per joint, through reference_source='input'
    cp = dataclasses.replace(BASE, reference_source="input")

    def refs_of(k: int) -> ReferenceInputs:
        t = k * cp.T
        return ReferenceInputs(
            0.9 + 0.3 * t, 1.0 - 0.2 * t, 0.3 + 2.0 * t, -0.2 - 1.5 * t, 2.0, -1.5, 8.0 + (k > 10), 5.5
        )

    run_and_compare(cp, 25, refs_of=refs_of)
    run_and_compare(dataclasses.replace(cp, delay_compensation="model"), 25, refs_of=refs_of)


def test_clamp_and_clipping_paths_equal_the_reference() -> None:
    # a wound-up nu (far below the feasible band) makes the clamp act; without the clamp the pressures clip
    cp = BASE
    state = run_and_compare(cp, 5)
    (q1, q2), (v1, v2), _, _ = reference_at(cp, 5)
    x = np.array([q1, q2, v1, v2])
    for nu in ((-1e7, state.nu[1]), (state.nu[0], -1e7), (state.nu[0], 5e7)):
        wound = state._replace(nu=nu)
        run_and_compare(cp, 3, x=x, state=wound)
        run_and_compare(dataclasses.replace(cp, nu_clamp=False), 1, x=x, state=wound)
    # without the clamp, a nu just outside the band clips one pressure only (each of the four in turn)
    no_clamp = dataclasses.replace(cp, nu_clamp=False)
    for i in range(2):
        for nu_i in np.linspace(-4e5, 1.2e6, 33):
            nu = (nu_i, state.nu[1]) if i == 0 else (state.nu[0], nu_i)
            run_and_compare(no_clamp, 1, x=x, state=state._replace(nu=nu))
    # a velocity error of 50 rad/s asks for an infeasible torque: the clip acts on the clamped law too
    run_and_compare(cp, 2, x=np.array([q1, q2, v1 - 50.0, v2]), state=state)
    run_and_compare(cp, 2, x=np.array([q1, q2, v1, v2 + 80.0]), state=state)


def test_reference_is_not_trivially_equal() -> None:
    # the comparison is meaningful only if the compared quantities move: sigma, tau_dot, alpha, the
    # adaptation and the stiffness all change within the first samples of the runs above
    cp = BASE
    state = run_and_compare(cp, 15)
    assert max(abs(a - b) for a, b in zip(state.pihat, cp.pihat0, strict=True)) > 0.0
    assert all(math.isfinite(v) for v in state.nu) and state.nu != (0.0, 0.0)
    assert state.sd_prev == (11.0, 5.0)  # joint 1 switched at 12 ms, joint 2 not yet
