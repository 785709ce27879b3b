"""Stiffness law: exact alpha, estimate sources, initialisation (docs/model.md: the stiffness control, the
stiffness sources and the initial nu)."""

from __future__ import annotations

import numpy as np
import pytest
from softarm.controller.kernel import joint_terms
from softarm.controller.parameters import JointGeometry
from softarm.controller.stiffness import alpha, initial_nu, stiffness_estimate

G = JointGeometry()
K = 1.6e-3  # K R [m]
RNG = np.random.default_rng(3)


def stiffness_along(q, qd, tau, taud, nu, al, t):
    """True S(t) = k M(q(t)) P(t), P = Phi+ tau + n nu, all moving linearly in t (no derivative code)."""
    jt = joint_terms(q + qd * t, G)
    ta, nn = tau + taud * t, nu + al * t
    pa, pb = jt.pinv_a * ta + jt.n_a * nn, jt.pinv_b * ta + jt.n_b * nn
    return K * (jt.M_a * pa + jt.M_b * pb)


@pytest.mark.parametrize("sd_dot", [0.0, 3.0])
def test_alpha_gives_first_order_stiffness_dynamics(sd_dot: float) -> None:
    h = 1e-6  # s; central difference of a smooth S(t): error ~ h^2 S''' and eps*S/h ~ 1e-9 N m/(rad s)
    for _ in range(50):
        q, qd = RNG.uniform(0.3, 1.5), RNG.uniform(-3.0, 3.0)
        tau, taud, nu = RNG.uniform(-3e3, 3e3), RNG.uniform(-5e4, 5e4), RNG.uniform(1e5, 4e5)
        s_d, ks = RNG.uniform(3.0, 20.0), RNG.uniform(1.0, 10.0)
        jt = joint_terms(q, G)
        pa, pb = jt.pinv_a * tau + jt.n_a * nu, jt.pinv_b * tau + jt.n_b * nu
        s = K * (jt.M_a * pa + jt.M_b * pb)
        al = alpha(jt, qd, pa, pb, tau, taud, nu, s, s_d, ks, K, sd_dot)
        s_dot = (
            stiffness_along(q, qd, tau, taud, nu, al, h) - stiffness_along(q, qd, tau, taud, nu, al, -h)
        ) / (2 * h)
        assert s_dot == pytest.approx(-ks * (s - s_d) + sd_dot, abs=1e-6)


def test_initial_nu_sets_stiffness_to_s_init() -> None:
    for q, tau, s_init in [(0.85, 500.0, 5.0), (1.34, -800.0, 3.0), (0.5, 2000.0, 12.0)]:
        jt = joint_terms(q, G)
        nu = initial_nu(jt, tau, s_init, K)
        pa, pb = jt.pinv_a * tau + jt.n_a * nu, jt.pinv_b * tau + jt.n_b * nu
        # S = k M P, O(10) N m/rad: rounding only
        assert stiffness_estimate("estimate", jt, pa, pb, K, 0.0, 0.0, 0.0) == pytest.approx(
            s_init, rel=1e-13
        )


def test_stiffness_sources() -> None:
    jt = joint_terms(0.9, G)
    p_prev, p_now = (2.0e5, 1.5e5), (2.2e5, 1.4e5)
    s_meas = K * (jt.M_a * p_prev[0] + jt.M_b * p_prev[1])  # plant stiffness at the same posture
    est = stiffness_estimate("estimate", jt, *p_now, K, s_meas, *p_prev)
    assert stiffness_estimate("measured", jt, *p_now, K, s_meas, *p_prev) == s_meas
    # with an exact model the corrected measurement equals the estimate (S7.4), up to rounding
    assert stiffness_estimate("measured_corrected", jt, *p_now, K, s_meas, *p_prev) == pytest.approx(
        est, rel=1e-14
    )
