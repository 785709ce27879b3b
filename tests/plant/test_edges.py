"""Plant edges the mutation run of plant/ found untested: the joint offset, forces, clipping, messages."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from softarm.plant.actuator import actuator_matrix as plant_actuator_matrix
from softarm.plant.actuator import clip_pressures, joint_torque, muscle_forces, muscle_lengths, pair_potential
from softarm.plant.parameters import ArmParameters, MuscleParameters, PlantParameterError, scalar_field_names
from softarm.plant.simulate import WorkLimitError, check_substeps

#: offsets of opposite sign, so that q - q_off and q + q_off differ on both joints
ARM = ArmParameters(
    joint1=MuscleParameters(R=0.03, lmin=0.2, lmax=0.31, q_off=-1.0),
    joint2=MuscleParameters(K=0.05, R=0.05, q_off=0.3),
)


def test_torque_with_a_joint_offset_equals_k_phi_p() -> None:
    rng = np.random.default_rng(5)
    k = np.array([m.k for m in ARM.muscles])
    for _ in range(10):
        q = np.array([rng.uniform(m.q_lo, m.q_hi) for m in ARM.muscles])
        P = rng.uniform(0.0, ARM.P_max, 4)
        # two codes for eq (5): pair_torque's inlined lengths and muscle_phi's; rounding only
        np.testing.assert_allclose(
            joint_torque(q, P, ARM), k * (plant_actuator_matrix(q, ARM) @ P), rtol=1e-12
        )


def test_torque_is_minus_the_potential_slope_with_a_joint_offset() -> None:
    h = 1e-6  # rad; U is cubic in q: the central difference is exact up to rounding (~1e-9 relative)
    pa, pb = 2.5e5, 1.2e5
    for i, m in enumerate(ARM.muscles):
        for q in np.linspace(m.q_lo + 0.1, m.q_hi - 0.1, 7):
            tau = joint_torque([q, q], [pa, pb, pa, pb], ARM)[i]
            fd = -(pair_potential(q + h, pa, pb, m) - pair_potential(q - h, pa, pb, m)) / (2 * h)
            assert tau == pytest.approx(fd, rel=1e-7)


def test_muscle_forces_are_k_phi_p_and_give_the_torque() -> None:
    m = ARM.joint2
    q, pa, pb = 0.9, 3e5, 1e5
    la, lb = muscle_lengths(q, m)
    fa, fb = muscle_forces(q, pa, pb, m)
    # eq (2) written out: F = K (l^2 - lmin^2) P; rounding only
    assert fa == pytest.approx(0.05 * (la**2 - 0.225**2) * 3e5, rel=1e-14)
    assert fb == pytest.approx(0.05 * (lb**2 - 0.225**2) * 1e5, rel=1e-14)
    # a pulley of radius R: tau = R (F_a - F_b) (eq 4)
    assert m.R * (fa - fb) == pytest.approx(joint_torque([0.5, q], [0.0, 0.0, pa, pb], ARM)[1], rel=1e-13)


def test_clipping_keeps_pressures_inside_the_range() -> None:
    applied, clipped = clip_pressures([0.5, 0.0, 6e5, 6e5 + 1e-6], ArmParameters())
    assert applied == (0.5, 0.0, 6e5, 6e5)  # 0.5 Pa is inside [0, P_max]
    assert clipped == (False, False, False, True)


def test_scalar_field_names_are_the_arms_own_fields() -> None:
    assert scalar_field_names() == ("m1", "m2", "l1", "l2", "I1", "I2", "g", "P_max")


def test_parameter_messages_name_the_value() -> None:
    with pytest.raises(PlantParameterError, match=r"^K = 0\.0 is not allowed: it must be finite and > 0$"):
        MuscleParameters(K=0.0).validate()  # no joint suffix by default
    with pytest.raises(PlantParameterError, match=r"^q_off2 = nan is not allowed: it must be finite$"):
        ArmParameters(joint2=MuscleParameters(q_off=math.nan))
    for g in (-1.0, math.nan, math.inf):
        with pytest.raises(
            PlantParameterError, match=rf"^g = {re.escape(repr(g))} is not allowed: it must be finite"
        ):
            ArmParameters(g=g)
    assert ArmParameters(g=0.0).g == 0.0  # a horizontal plane is allowed


def test_the_sub_step_message_states_the_longest_allowed_step() -> None:
    with pytest.raises(WorkLimitError, match=r"\(h <= 100 s\)$"):
        check_substeps(200.0, 1e-3)
