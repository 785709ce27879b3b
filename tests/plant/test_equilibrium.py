"""Holding pressures (:mod:`plant.equilibrium`) against the forward actuator and gravity maps."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from softarm.plant.actuator import JointRangeError, joint_stiffness, joint_torque, muscle_lengths, muscle_phi
from softarm.plant.dynamics import gravity
from softarm.plant.equilibrium import (
    HOLD_STIFFNESS,
    HoldingStiffnessError,
    holding_pressures,
    solve_holding_pair,
)
from softarm.plant.parameters import ArmParameters, MuscleParameters
from softarm.plant.simulate import advance_state

POSTURES = [(0.85, 0.95 + 0.45 * math.sin(math.pi / 3.0)), (0.6, 1.0), (1.2, 0.4)]
ARMS = [
    ArmParameters(),
    ArmParameters(m2=1.1, g=9.0, joint2=MuscleParameters(K=0.05, R=0.035, q_off=-0.2)),
]


@pytest.mark.parametrize("arm", ARMS)
@pytest.mark.parametrize("q", POSTURES)
def test_torque_equals_gravity_and_stiffness_is_the_one_asked(q, arm) -> None:
    P = holding_pressures(q, arm, (6.0, 4.0))
    # the forward maps, evaluated independently of the 2x2 solve: equal to rounding of the
    # solve (condition number ~1e2 for these postures), so rtol 1e-12 of the torque scale is margin
    np.testing.assert_allclose(joint_torque(q, P, arm), gravity(q, arm), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(joint_stiffness(q, P, arm), (6.0, 4.0), rtol=1e-12, atol=0.0)


@pytest.mark.parametrize("arm", ARMS)
def test_the_closed_form_solve_solves_the_2x2_system(arm) -> None:
    # 2000 joint angles over each joint's whole range (its ends included, where one phi is 0) and
    # right-hand sides of either sign. The residual of each row, evaluated in floats, relative to the
    # row's scale |a x0| + |b x1| + |r|: the solve rounds 3 times per unknown with no cancellation in
    # det (a sum of non-negative terms), the residual twice more, so 8 eps bounds it with margin
    # (observed: below 1 eps)
    rng = random.Random(20)
    eps = float(np.finfo(float).eps)
    worst = 0.0
    for m in arm.muscles:
        angles = [m.q_lo, m.q_hi] + [rng.uniform(m.q_lo, m.q_hi) for _ in range(998)]
        for q in angles:
            phi_a, phi_b = muscle_phi(q, m)
            l_a, l_b = muscle_lengths(q, m)
            c_a, c_b = 2.0 * m.R * l_a, 2.0 * m.R * l_b
            tau, s = rng.uniform(-50.0, 50.0), rng.uniform(0.1, 20.0)
            x0, x1 = solve_holding_pair(phi_a, phi_b, c_a, c_b, tau, s)
            rows = ((phi_a * x0 - phi_b * x1 - tau, abs(phi_a * x0) + abs(phi_b * x1) + abs(tau)),
                    (c_a * x0 + c_b * x1 - s, abs(c_a * x0) + abs(c_b * x1) + abs(s)))  # fmt: skip
            worst = max(worst, *(abs(r) / scale for r, scale in rows))
    assert worst <= 8.0 * eps


def test_default_stiffness_and_feasible_pressures_at_the_default_posture() -> None:
    arm = ArmParameters()
    P = holding_pressures(POSTURES[0], arm)
    np.testing.assert_allclose(joint_stiffness(POSTURES[0], P, arm), HOLD_STIFFNESS, rtol=1e-12, atol=0.0)
    assert np.all(P > 0.0) and np.all(P < arm.P_max)  # a posture the FMU can hold without clipping


def test_the_pressures_are_unique() -> None:
    # any other pair with the same torque differs by a kernel direction of Phi_i, which changes S_i
    arm = ArmParameters()
    q = POSTURES[1]
    P = holding_pressures(q, arm)
    for i, m in enumerate(arm.muscles):
        la, lb = m.lmax - m.R * (q[i] - m.q_off), m.lmin + m.R * (q[i] - m.q_off)
        kernel = np.zeros(4)
        kernel[2 * i : 2 * i + 2] = (lb * lb - m.lmin**2, la * la - m.lmin**2)  # Phi_i @ kernel_i = 0
        other = P + 1e3 * kernel / np.linalg.norm(kernel)
        # the torque is unchanged to rounding (1e-9 N.m is far below the 1e-3 N.m/rad the stiffness moves)
        np.testing.assert_allclose(joint_torque(q, other, arm), joint_torque(q, P, arm), atol=1e-9)
        assert abs(joint_stiffness(q, other, arm)[i] - HOLD_STIFFNESS[i]) > 1e-3


@pytest.mark.parametrize("q", POSTURES)
def test_the_arm_stays_at_rest_under_the_holding_pressures(q) -> None:
    # an independent check through the dynamics: 10 s of RK4 from rest under the held pressures
    arm = ArmParameters()
    P = tuple(float(v) for v in holding_pressures(q, arm))
    x = advance_state((q[0], q[1], 0.0, 0.0), P, (0.0, 0.0), 10.0, 1e-3, arm)
    # the residual torque is rounding (~1e-15 N.m); over 10 s it moves the arm by far less than 1e-9 rad
    assert max(abs(x[0] - q[0]), abs(x[1] - q[1])) < 1e-9
    assert max(abs(x[2]), abs(x[3])) < 1e-9
    # and without gravity compensation (zero pressures) it falls: the check above can fail
    y = advance_state((q[0], q[1], 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0), 0.05, 1e-3, arm)
    assert abs(y[0] - q[0]) > 1e-3


def test_bad_input_is_refused_with_its_name() -> None:
    arm = ArmParameters()
    with pytest.raises(JointRangeError, match="q2 = 2"):
        holding_pressures((0.85, 2.0), arm)
    with pytest.raises(HoldingStiffnessError, match=r"joint 2 = 0\.0 N\.m/rad"):
        holding_pressures((0.85, 1.0), arm, (5.0, 0.0))
    with pytest.raises(HoldingStiffnessError, match="joint 1 = nan"):
        holding_pressures((0.85, 1.0), arm, (math.nan, 3.0))
