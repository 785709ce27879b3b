"""Regressor identities against the plant's independent dynamics code (docs/model.md: the base parameters, the
adaptive position control and the row-block parameters)."""

from __future__ import annotations

import numpy as np
import pytest
from softarm.controller.parameters import true_pi_new
from softarm.controller.regressor import base_parameters, model_acceleration, pi_new, regressor, regressor_new
from softarm.plant.dynamics import coriolis_matrix, gravity, mass_matrix
from softarm.plant.parameters import ArmParameters, MuscleParameters

RNG = np.random.default_rng(7)
STATES = [RNG.uniform(-3.0, 3.0, size=(4, 2)) for _ in range(50)]  # q, qdot, qdot_r, qddot_r


@pytest.mark.parametrize(
    "arm", [ArmParameters(), ArmParameters(m1=2.0, m2=0.3, l1=0.5, l2=0.2, I1=0.05, g=3.0)]
)
def test_y_a_equals_rigid_body_dynamics(arm: ArmParameters) -> None:
    a = base_parameters(arm.m1, arm.m2, arm.l1, arm.l2, arm.I1, arm.I2, arm.g)
    np.testing.assert_allclose(a, arm.base_parameters(), rtol=1e-15)  # same formula, two codes
    for q, qd, vr, ar in STATES:
        lhs = regressor(q, qd, vr, ar) @ np.array(a)
        rhs = mass_matrix(q, arm) @ ar + coriolis_matrix(q, qd, arm) @ vr + gravity(q, arm)
        # terms are O(10) N m; 1e-13 is a few hundred ulps of rounding in two summation orders
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-13)


def test_k_ynew_pinew_equals_y_a() -> None:
    arm = ArmParameters(joint1=MuscleParameters(K=0.05, R=0.03), joint2=MuscleParameters(K=0.03))
    a = arm.base_parameters()
    k = np.array([arm.joint1.k, arm.joint2.k])  # k1 != k2: the row-block structure matters (S5.3)
    p_new = np.array(pi_new(a, *k))
    for q, qd, vr, ar in STATES:
        lhs = k * (regressor_new(q, qd, vr, ar) @ p_new)
        rhs = regressor(q, qd, vr, ar) @ a
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-13)  # O(10) N m, rounding only


def test_default_true_pi_new_matches_spec_table() -> None:
    # S8.4 prints Pi_new,true to 6 significant digits
    expected = (77.9167, 10.4167, 18.75, 2575.125, 613.125, 10.4167, 18.75, 613.125)
    np.testing.assert_allclose(true_pi_new(), expected, rtol=5e-6)


def test_model_acceleration_inverts_the_pihat_model() -> None:
    pihat = tuple(0.9 * p for p in true_pi_new())
    for q, qd, _, _ in STATES[:20]:
        tau = RNG.uniform(-500.0, 500.0, size=2)
        acc = np.array(model_acceleration(*q, *qd, *tau, pihat))
        # Y_new(q, qdot, qdot, qddot) Pi_hat is the model's normalised torque (S5.3 with qdot_r = qdot)
        back = regressor_new(q, qd, qd, acc) @ np.array(pihat)
        np.testing.assert_allclose(back, tau, rtol=1e-11, atol=1e-9)  # 2x2 solve, condition ~10
