"""controller_step: algorithm invariants, state serialisation, input errors (docs/model.md: one controller
sample and the delay compensation)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from softarm.controller.kernel import actuator_matrix
from softarm.controller.parameters import ControllerParameters
from softarm.controller.references import reference_at
from softarm.controller.step import (
    STATE_VECTOR_LENGTH,
    ControllerInputError,
    ControllerState,
    Measurement,
    ReferenceInputs,
    controller_step,
    initial_state,
    state_from_vector,
    state_to_vector,
)
from softarm.plant.actuator import pair_stiffness
from softarm.plant.parameters import ArmParameters
from softarm.plant.simulate import rk4_step

CP = ControllerParameters()
ARM = ArmParameters()


def x0(cp: ControllerParameters = CP) -> tuple[float, float, float, float]:
    (q1, q2), (v1, v2), _, _ = reference_at(cp, 0)
    return (q1, q2, v1, v2)


def closed_loop(cp: ControllerParameters, n: int, state: ControllerState | None = None, x=None, p_last=None):
    """n samples of the undelayed loop; returns the per-sample outputs and the final (state, x, p_last)."""
    state = initial_state(cp) if state is None else state
    x = np.array(x0(cp) if x is None else x)
    outs = []
    for _ in range(n):
        s = (
            (0.0, 0.0)
            if p_last is None
            else (
                pair_stiffness(x[0], p_last[0], p_last[1], ARM.joint1),
                pair_stiffness(x[1], p_last[2], p_last[3], ARM.joint2),
            )
        )
        P, diag, state = controller_step(state, Measurement(*x, *s), None, cp)
        outs.append((P, diag))
        x = rk4_step(x, P, (0.0, 0.0), cp.T, ARM)
        p_last = P
    return outs, (state, x, p_last)


def test_first_sample_sets_s_init_and_keeps_torque() -> None:
    P, diag, state = controller_step(initial_state(CP), Measurement(*x0()), None, CP)
    assert diag.S_hat == CP.S_init
    q, qd = np.array(x0()[:2]), np.array(x0()[2:])
    qbar = q + 0.5 * CP.T * qd
    # k Phi(qbar) P = k tau_new to machine precision (S7.6: 3.6e-15 N m); tau_new is O(1e3) N
    np.testing.assert_allclose(actuator_matrix(qbar, CP.geometry) @ np.array(P), diag.tau_new, rtol=1e-13)
    assert diag.pihat == CP.pihat0 and diag.q_d == reference_at(CP, 0)[0] and diag.t_ref == 0.0
    assert state.k == 1 and state.nu_initialised and state.p_prev == P == state.p_prev2
    s_model = [pair_stiffness(qbar[i], P[2 * i], P[2 * i + 1], ARM.muscles[i]) for i in range(2)]
    np.testing.assert_allclose(s_model, CP.S_init, rtol=1e-13)  # S7.5: S_hat(0) = S_init, same model


def test_state_vector_round_trip_is_bit_exact_and_resumes_identically() -> None:
    _, (state, x, p_last) = closed_loop(CP, 300)
    vec = state_to_vector(state)
    assert len(vec) == STATE_VECTOR_LENGTH and all(type(v) is float for v in vec)
    back = state_from_vector(np.array(vec))
    assert back == state  # NamedTuple equality of every float: bit-exact
    a, _ = closed_loop(CP, 50, state, x, p_last)
    b, _ = closed_loop(CP, 50, back, x, p_last)
    assert [o[0] for o in a] == [o[0] for o in b]


def test_state_vector_errors() -> None:
    with pytest.raises(ControllerInputError, match="has 3 entries, expected 26"):
        state_from_vector([0.0, 1.0, 2.0])
    v = state_to_vector(initial_state(CP))
    v[5] = math.inf
    with pytest.raises(ControllerInputError, match="entry 5 = inf is not finite"):
        state_from_vector(v)
    v = state_to_vector(initial_state(CP))
    v[0] = 1.5
    with pytest.raises(ControllerInputError, match=r"entry 0 = 1\.5 must be a non-negative integer"):
        state_from_vector(v)


@pytest.mark.parametrize("index", range(4))
def test_non_finite_measurement_is_named(index: int) -> None:
    m = list(x0())
    m[index] = math.nan
    name = Measurement._fields[index]
    with pytest.raises(ControllerInputError, match=rf"controller input {name} = nan is not finite"):
        controller_step(initial_state(CP), Measurement(*m), None, CP)


def test_stiffness_input_checked_only_when_used() -> None:
    _, (state, x, _) = closed_loop(CP, 3)
    bad = Measurement(*x, 5.0, math.inf)
    with pytest.raises(ControllerInputError, match=r"controller input S2 = inf is not finite"):
        controller_step(state, bad, None, CP)
    est = dataclasses.replace(CP, stiffness_source="estimate")
    controller_step(state, bad, None, est)  # estimate does not read S


def test_input_references_reproduce_internal_ones() -> None:
    cp_in = dataclasses.replace(CP, reference_source="input")
    st_a = st_b = initial_state(CP)
    x = x0()
    for k in range(20):
        (qd1, qd2), (vd1, vd2), (ad1, ad2), (sd1, sd2) = reference_at(CP, k)
        refs = ReferenceInputs(qd1, qd2, vd1, vd2, ad1, ad2, sd1, sd2)
        pa, _, st_a = controller_step(st_a, Measurement(*x, 5.0, 3.0), None, CP)
        pb, _, st_b = controller_step(st_b, Measurement(*x, 5.0, 3.0), refs, cp_in)
        assert pa == pb  # same operations: bit-identical
        x = tuple(rk4_step(x, pa, (0.0, 0.0), CP.T, ARM))
    with pytest.raises(ControllerInputError, match="references are required"):
        controller_step(st_b, Measurement(*x), None, cp_in)
    with pytest.raises(ControllerInputError, match=r"controller input Sd1 = nan is not finite"):
        controller_step(st_b, Measurement(*x), ReferenceInputs(0.8, 1.0, Sd1=math.nan), cp_in)


def test_clamp_and_saturation_flags_fire_once() -> None:
    _, (state, x, _) = closed_loop(CP, 5)
    wound = state._replace(nu=(-1e7, state.nu[1]))  # far below the feasible band
    _, d1, s1 = controller_step(wound, Measurement(*x, 5.0, 3.0), None, CP)
    assert d1.nu_clamped and d1.clamp_first_active and d1.n_nu_clamped == 1 and not d1.saturated
    _, d2, _ = controller_step(s1._replace(nu=(-1e7, s1.nu[1])), Measurement(*x, 5.0, 3.0), None, CP)
    assert d2.nu_clamped and not d2.clamp_first_active and d2.n_nu_clamped == 2
    # a velocity error of 50 rad/s asks for an infeasible torque: clipping, counted and flagged
    P, d3, _ = controller_step(state, Measurement(x[0], x[1], -50.0, x[3], 5.0, 3.0), None, CP)
    assert d3.saturated and d3.saturation_first_active and d3.n_saturated == 1
    assert min(P) >= 0.0 and max(P) <= CP.P_max
    no_clamp = dataclasses.replace(CP, nu_clamp=False)
    _, d4, _ = controller_step(wound, Measurement(*x, 5.0, 3.0), None, no_clamp)
    assert not d4.nu_clamped and d4.saturated  # plain clipping only


def test_delay_compensation_predicts_one_sample_ahead() -> None:
    _, (state, x, _) = closed_loop(CP, 10)
    m = Measurement(*x, 5.0, 3.0)
    _, d_none, _ = controller_step(state, m, None, CP)
    _, d_euler, _ = controller_step(state, m, None, dataclasses.replace(CP, delay_compensation="euler"))
    _, d_model, _ = controller_step(state, m, None, dataclasses.replace(CP, delay_compensation="model"))
    assert d_euler.t_ref == pytest.approx(d_none.t_ref + CP.T, abs=1e-15)  # references at t_k + T
    assert d_euler.q_d == reference_at(CP, state.k + 1)[0]
    assert d_model.tau_new != d_euler.tau_new  # the model adds T qddot to the predicted velocity
    # at k = 0 the model has no held pressure: qddot_model = 0, identical to euler (S10.1a)
    s0, m0 = initial_state(CP), Measurement(*x0())
    e0 = controller_step(s0, m0, None, dataclasses.replace(CP, delay_compensation="euler"))[0]
    assert controller_step(s0, m0, None, dataclasses.replace(CP, delay_compensation="model"))[0] == e0


def test_feedforward_is_inactive_for_constant_reference() -> None:
    a, _ = closed_loop(CP, 30)
    b, _ = closed_loop(dataclasses.replace(CP, sd_feedforward=True), 30)
    assert [o[0] for o in a] == [o[0] for o in b]  # Sdot_d = 0 exactly between switches
