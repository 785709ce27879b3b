"""Plant math against identities, finite differences, hand values and conservation laws (docs/model.md: the
arm model and the muscle model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from softarm.plant.actuator import (
    JointRangeError,
    actuator_matrix,
    check_joint_range,
    clip_pressures,
    joint_stiffness,
    joint_torque,
)
from softarm.plant.dynamics import coriolis_matrix, gravity, gravity_potential, mass_matrix
from softarm.plant.parameters import ArmParameters, MuscleParameters, PlantParameterError
from softarm.plant.simulate import advance, rk4_step, state_derivative, substep_count, total_energy

ARM = ArmParameters()
RNG_SEED = 20261212


def random_states(n: int = 20) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Random (q, qdot, P) inside the joint range and the pressure range."""
    rng = np.random.default_rng(RNG_SEED)
    out = []
    for _ in range(n):
        q = rng.uniform(0.1, 1.75, 2)
        qdot = rng.uniform(-3.0, 3.0, 2)
        P = rng.uniform(0.0, ARM.P_max, 4)
        out.append((q, qdot, P))
    return out


def test_base_parameters_match_spec_table() -> None:
    # the default arm parameters (docs/model.md) prints a1..a5 rounded to 7 decimals: half a unit of the last
    # printed digit
    np.testing.assert_allclose(ARM.base_parameters(), [0.1246667, 0.0166667, 0.03, 4.1202, 0.981], atol=5e-8)


def test_mass_matrix_symmetric_positive_definite() -> None:
    for q, _, _ in random_states():
        B = mass_matrix(q, ARM)
        assert B[0, 1] == B[1, 0]  # identity: both entries are the same float expression
        assert np.all(np.linalg.eigvalsh(B) > 0.0)


def test_mass_matrix_corrected_b22() -> None:
    # the corrections to the paper (docs/model.md): B22 = I2 + m2 (l2/2)^2 (parallel axis), exact up to
    # rounding (1e-15 relative)
    B = mass_matrix([0.3, 0.7], ARM)
    assert B[1, 1] == pytest.approx(ARM.I2 + ARM.m2 * (ARM.l2 / 2) ** 2, rel=1e-15)


def test_bdot_minus_2c_is_skew_symmetric() -> None:
    eps = 1e-6
    for q, qdot, _ in random_states():
        # central difference of B along the motion; its error O(eps^2 * B''') ~ 1e-13
        Bdot = (mass_matrix(q + eps * qdot, ARM) - mass_matrix(q - eps * qdot, ARM)) / (2 * eps)
        W = Bdot - 2.0 * coriolis_matrix(q, qdot, ARM)
        # skew-symmetry up to the finite-difference error (the self-test values (docs/model.md) saw 2.7e-11)
        np.testing.assert_allclose(W + W.T, 0.0, atol=1e-8)


def test_gravity_is_gradient_of_potential() -> None:
    eps = 1e-6
    for q, _, _ in random_states():
        fd = [
            (gravity_potential(q + eps * e, ARM) - gravity_potential(q - eps * e, ARM)) / (2 * eps)
            for e in np.eye(2)
        ]
        # central difference: truncation ~ eps^2 * |U'''| ~ 1e-11 N m, rounding ~ 1e-16/eps ~ 1e-10
        np.testing.assert_allclose(gravity(q, ARM), fd, atol=1e-8)


def test_stiffness_is_minus_torque_derivative() -> None:
    eps = 1e-6
    for q, _, P in random_states():
        fd = np.array(
            [
                -(joint_torque(q + eps * e, P, ARM)[i] - joint_torque(q - eps * e, P, ARM)[i]) / (2 * eps)
                for i, e in enumerate(np.eye(2))
            ]
        )
        # tau is quadratic in q, so the central difference is exact up to rounding (1e-9 relative)
        np.testing.assert_allclose(joint_stiffness(q, P, ARM), fd, rtol=1e-7)


def test_torque_and_stiffness_at_hand_computed_states() -> None:
    # at q = 0 muscle a is at lmax = 0.3 m, b at lmin = 0.225 m: phi_a = 0.039375 m^2, phi_b = 0
    tau = joint_torque([0.0, 0.0], [2e5, 1e5, 0.0, 0.0], ARM)
    S = joint_stiffness([0.0, 0.0], [2e5, 1e5, 0.0, 0.0], ARM)
    # 1.6e-3 m * 0.039375 m^2 * 2e5 Pa = 12.6 N m; 2*1.6e-3*0.04*(0.3*2e5 + 0.225*1e5) = 10.56 N m/rad
    assert tau[0] == pytest.approx(12.6, rel=1e-12)  # rounding only
    assert S[0] == pytest.approx(10.56, rel=1e-12)
    assert tau[1] == 0.0 and S[1] == 0.0  # no pressure, exactly zero
    # mid-range, both muscles at 6 bar: the default muscle parameters (docs/model.md) quotes tau_max = 17.55 N
    # m (one muscle) and S = 40.3
    mid = 0.075 / 0.04 / 2
    assert joint_torque([mid, mid], [6e5, 0.0, 0.0, 6e5], ARM) == pytest.approx([17.55, -17.55], rel=1e-12)
    assert joint_stiffness([mid, mid], [6e5] * 4, ARM) == pytest.approx([40.32, 40.32], rel=1e-12)


def test_actuator_matrix_reproduces_torque() -> None:
    for q, _, P in random_states():
        k = np.array([m.k for m in ARM.muscles])
        # identity: the same products in another order, so rounding only (1e-12 relative)
        np.testing.assert_allclose(k * (actuator_matrix(q, ARM) @ P), joint_torque(q, P, ARM), rtol=1e-12)


def test_energy_conserved_at_constant_pressure() -> None:
    # muscles are conservative springs at constant P; the self-test values (docs/model.md) reports 5.0e-9 J
    # drift over 5 s at 1 ms
    P = np.array([2.0e5, 1.5e5, 2.2e5, 1.0e5])
    x = np.array([0.85, 1.339711, 1.256637, 0.989602])
    e0 = total_energy(x, P, ARM)
    drift = 0.0
    for _ in range(5000):
        x = rk4_step(x, P, (0.0, 0.0), 1e-3, ARM)
        drift = max(drift, abs(total_energy(x, P, ARM) - e0))
    assert drift < 1e-7  # 20x the reference drift: RK4 at 1 ms, not a conservation failure


def test_unpowered_arm_in_horizontal_plane_conserves_energy() -> None:
    arm = ArmParameters(g=0.0)
    x = np.array([0.5, 0.8, 2.0, -1.5])
    e0 = total_energy(x, np.zeros(4), arm)
    for _ in range(2000):
        x = rk4_step(x, np.zeros(4), (0.0, 0.0), 1e-3, arm)
    # pure inertial motion, RK4 local error O(h^5): drift far below 1e-9 J
    assert total_energy(x, np.zeros(4), arm) == pytest.approx(e0, abs=1e-9)


def test_rk4_is_fourth_order() -> None:
    P = np.array([2.0e5, 1.5e5, 2.2e5, 1.0e5])
    x0 = np.array([0.85, 1.339711, 1.256637, 0.989602])
    T = 1.0

    def solve(h: float) -> np.ndarray:
        return advance(x0, P, (0.0, 0.0), T, h, ARM)

    reference = solve(T / 12800)
    e1 = np.max(np.abs(solve(T / 200) - reference))
    e2 = np.max(np.abs(solve(T / 400) - reference))
    # fourth order: the global error drops 2^4 = 16x when h halves (15.9 measured at h = 5 ms -> 2.5 ms);
    # the band allows the pre-asymptotic spread, a third-order bug would give 8
    assert 14.0 < e1 / e2 < 18.0


def test_derivative_solves_equation_of_motion() -> None:
    for q, qdot, P in random_states():
        tau_ext = np.array([0.3, -0.2])
        xdot = state_derivative(np.concatenate([q, qdot]), P, tau_ext, ARM)
        lhs = mass_matrix(q, ARM) @ xdot[2:] + coriolis_matrix(q, qdot, ARM) @ qdot + gravity(q, ARM)
        # identity up to rounding of a 2x2 solve with cond(B) ~ 50 (1e-12 N m)
        np.testing.assert_allclose(lhs, joint_torque(q, P, ARM) + tau_ext, atol=1e-10)


def test_substeps_cover_step_with_at_most_h_max() -> None:
    assert substep_count(1e-3, 1e-3) == 1
    assert substep_count(3 * 1e-3, 1e-3) == 3  # 3e-3/1e-3 = 3.0000000000000004 in floats
    assert substep_count(2.5e-3, 1e-3) == 3
    assert substep_count(1e-4, 1e-3) == 1


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"m1": -1.0}, "m1 = -1.0"),
        ({"l2": 0.0}, "l2 = 0.0"),
        ({"I1": float("nan")}, "I1 = nan"),
        ({"P_max": -5.0}, "P_max = -5.0"),
        ({"joint1": MuscleParameters(K=0.0)}, "K1 = 0.0"),
        ({"joint2": MuscleParameters(R=-0.04)}, "R2 = -0.04"),
        (
            {"joint1": MuscleParameters(lmin=0.3, lmax=0.3)},
            "lmin1 = 0.3 m is not allowed: it must be < lmax1",
        ),
    ],
)
def test_non_physical_parameters_are_rejected(kwargs: dict, needle: str) -> None:
    with pytest.raises(PlantParameterError, match=".*".join(map(_escape, needle.split()))):
        ArmParameters(**kwargs)


def _escape(text: str) -> str:
    import re

    return re.escape(text)


def test_joint_range_and_clipping() -> None:
    m = ARM.joint1
    assert m.q_lo == 0.0 and m.q_hi == pytest.approx(1.875, rel=1e-15)  # (lmax - lmin)/R, rounding only
    check_joint_range([m.q_lo, m.q_hi], ARM)  # both ends are admissible
    with pytest.raises(JointRangeError, match=r"joint 2 angle q2 = 1\.9 rad left .* \[0, 1\.875\]"):
        check_joint_range([0.5, 1.9], ARM)
    applied, clipped = clip_pressures([-1.0, 3e5, 7e5, 6e5], ARM)
    assert applied == (0.0, 3e5, 6e5, 6e5)
    assert clipped == (True, False, True, False)
    assert math.isclose(ARM.joint2.k, 1.6e-3, rel_tol=1e-15)


def test_a_host_rounded_step_takes_one_substep() -> None:
    # libcosim passes h as a difference of time points: 1 ms plus ~1e-15 must not become 2 sub-steps
    assert substep_count(0.0010000000000012221, 1e-3) == 1
    assert substep_count(1e-3 * (1.0 + 2e-9), 1e-3) == 2  # a genuinely longer step still splits
