"""Kernel decoupling identities and closed-form derivatives (docs/model.md: the muscle torque, the passive
stiffness, the kernel-based decoupling and the stiffness control)."""

from __future__ import annotations

import numpy as np
import pytest
from softarm.controller.kernel import (
    actuator_matrix,
    clamp_nu,
    joint_terms,
    kernel_basis,
    nu_bounds,
    pseudo_inverse,
    stiffness_map,
)
from softarm.controller.parameters import JointGeometry
from softarm.plant.actuator import actuator_matrix as plant_actuator_matrix
from softarm.plant.actuator import joint_stiffness
from softarm.plant.parameters import ArmParameters, MuscleParameters

GEOM = (JointGeometry(), JointGeometry())
ODD = (JointGeometry(R=0.03, lmin=0.2, lmax=0.31, q_off=-1.0), JointGeometry(R=0.05, q_off=0.3))
RNG = np.random.default_rng(11)


def inner_postures(geometry: tuple[JointGeometry, JointGeometry], n: int = 40) -> list[np.ndarray]:
    """Random postures at least 2 % of the range away from both ends."""
    out = []
    for _ in range(n):
        out.append(np.array([RNG.uniform(g.q_lo + 0.02 * (g.q_hi - g.q_lo), g.q_hi - 0.02 * (g.q_hi - g.q_lo))
                             for g in geometry]))  # fmt: skip
    return out


@pytest.mark.parametrize("geometry", [GEOM, ODD])
def test_kernel_basis_identities(geometry: tuple[JointGeometry, JointGeometry]) -> None:
    for q in inner_postures(geometry):
        Phi = actuator_matrix(q, geometry)
        N = kernel_basis(q, geometry)
        # entries of Phi are O(0.04) m^2, N is O(1): 1e-16-level rounding
        np.testing.assert_allclose(Phi @ N, 0.0, atol=1e-17)
        np.testing.assert_allclose(N.T @ N, np.eye(2), atol=1e-15)
        assert np.all(N[[0, 1], 0] > 0) and np.all(N[[2, 3], 1] > 0)  # positively oriented (S6.2)
        np.testing.assert_allclose(Phi @ pseudo_inverse(q, geometry), np.eye(2), atol=1e-14)


def test_phi_p_equals_tau_new_for_any_nu() -> None:
    for q in inner_postures(GEOM):
        tau = RNG.uniform(-2e4, 2e4, size=2)
        for nu in RNG.uniform(-1e6, 1e6, size=(5, 2)):
            P = pseudo_inverse(q, GEOM) @ tau + kernel_basis(q, GEOM) @ nu
            # |P| up to 1e6 Pa times phi ~ 0.04 m^2: rounding ~ 1e-11 N
            np.testing.assert_allclose(actuator_matrix(q, GEOM) @ P, tau, rtol=0, atol=1e-9)


def test_kernel_basis_continuous_along_trajectory() -> None:
    t = np.arange(0, 10.0, 1e-3)
    qs = np.stack([0.85 + 0.4 * np.sin(np.pi * t), 0.95 + 0.45 * np.sin(1.4 * np.pi * t + np.pi / 3)], axis=1)
    N = np.array([kernel_basis(q, GEOM) for q in qs[::10]])
    jumps = np.max(np.abs(np.diff(N, axis=0)))
    # |dn/dq| <= ~1 /rad and q moves <= 2 rad/s * 10 ms = 0.02 rad per sample: no jump above that
    assert jumps < 0.03
    assert np.all(N[:, [0, 1], 0] > 0) and np.all(N[:, [2, 3], 1] > 0)


def test_kernel_equals_sign_fixed_per_joint_svd() -> None:
    for q in inner_postures(GEOM, 10):
        Phi = actuator_matrix(q, GEOM)
        N = kernel_basis(q, GEOM)
        for i in range(2):
            _, _, vt = np.linalg.svd(Phi[i : i + 1, 2 * i : 2 * i + 2])
            n = vt[1] * np.sign(vt[1].sum())  # S6.3: sign so that the entries sum > 0
            np.testing.assert_allclose(N[2 * i : 2 * i + 2, i], n, atol=1e-15)


def test_geometry_matches_plant_actuator() -> None:
    arm = ArmParameters(
        joint1=MuscleParameters(R=0.03, lmin=0.2, lmax=0.31, q_off=-1.0),
        joint2=MuscleParameters(R=0.05, q_off=0.3),
    )
    k = np.array([arm.joint1.k, arm.joint2.k])
    for q in inner_postures(ODD, 10):
        P = RNG.uniform(0, 6e5, size=4)
        np.testing.assert_allclose(actuator_matrix(q, ODD), plant_actuator_matrix(q, arm), atol=1e-17)
        # S = K M P, O(10) N m/rad
        np.testing.assert_allclose(k * (stiffness_map(q, ODD) @ P), joint_stiffness(q, P, arm), rtol=1e-13)


@pytest.mark.parametrize("g", [GEOM[0], ODD[0], ODD[1]])
def test_closed_form_derivatives_match_central_differences(g: JointGeometry) -> None:
    h = 1e-6  # rad; central-difference truncation ~h^2 * |f'''| ~ 1e-12 relative, rounding ~ eps/h ~ 1e-10
    names = ("pinv_a", "pinv_b", "n_a", "n_b", "M_a", "M_b")
    for q in np.linspace(g.q_lo + 0.05, g.q_hi - 0.05, 25):
        jt = joint_terms(q, g)
        up, dn = joint_terms(q + h, g), joint_terms(q - h, g)
        for name in names:
            fd = (getattr(up, name) - getattr(dn, name)) / (2 * h)
            scale = max(abs(getattr(jt, name)), 1.0)  # value scale, since a derivative can cross zero
            assert abs(getattr(jt, "d" + name) - fd) <= 1e-7 * scale, (name, q)


def test_stiffness_is_minus_torque_slope() -> None:
    g = GEOM[0]
    pa, pb, h = 2.5e5, 1.5e5, 1e-6
    for q in np.linspace(0.2, 1.7, 10):
        tau = lambda x: joint_terms(x, g).phi_a * pa - joint_terms(x, g).phi_b * pb  # noqa: E731
        jt = joint_terms(q, g)
        # S/k = M P = -d(Phi P)/dq; relative FD error ~1e-9 (S11.2: 7.2e-10)
        assert jt.M_a * pa + jt.M_b * pb == pytest.approx(-(tau(q + h) - tau(q - h)) / (2 * h), rel=1e-8)


def test_nu_bounds_keep_pressures_inside_limits() -> None:
    g = GEOM[0]
    for q in np.linspace(0.6, 1.3, 12):
        jt = joint_terms(q, g)
        for tau in (-3e3, -1e3, 0.0, 2e3, 3e3):  # |k tau| <= 4.8 N m: feasible on [0.6, 1.3]
            ba, bb = jt.pinv_a * tau, jt.pinv_b * tau
            lo, hi = nu_bounds(ba, bb, jt.n_a, jt.n_b, 0.0, 6e5)
            assert lo <= hi
            for nu in (lo, hi, 0.5 * (lo + hi)):
                pa, pb = ba + jt.n_a * nu, bb + jt.n_b * nu
                # 1e-6 Pa: rounding of O(1e5) Pa sums
                assert -1e-6 <= min(pa, pb) and max(pa, pb) <= 6e5 + 1e-6
    assert clamp_nu(5.0, 0.0, 1.0) == (1.0, True)
    assert clamp_nu(-5.0, 0.0, 1.0) == (0.0, True)
    assert clamp_nu(0.5, 0.0, 1.0) == (0.5, False)
    assert clamp_nu(0.5, 2.0, 1.0) == (0.5, False)  # empty band: torque infeasible, no clamp
