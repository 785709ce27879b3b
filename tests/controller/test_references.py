"""Built-in references (docs/model.md: the default references)."""

from __future__ import annotations

import math

import pytest
from softarm.controller.parameters import ControllerParameters, SinusoidReference, StiffnessSchedule
from softarm.controller.references import position_reference, reference_at, stiffness_reference


def test_initial_values_match_spec() -> None:
    q_d, qdot_d, _, s_d = reference_at(ControllerParameters(), 0)
    # S8.3 prints q(0), qdot(0) to 7 significant digits
    assert q_d == pytest.approx((0.85, 1.339711), abs=5e-7)
    assert qdot_d == pytest.approx((1.256637, 0.989602), abs=5e-7)
    assert s_d == (8.0, 5.0)


def test_derivatives_match_central_differences() -> None:
    ref = SinusoidReference(0.95, 0.45, 0.7, math.pi / 3)
    h = 1e-5  # s; error ~ h^2 w^3 A ~ 1e-9 rad/s
    for t in (0.0, 0.37, 4.2, 9.9):
        _, v, a = position_reference(ref, t)
        up, dn = position_reference(ref, t + h), position_reference(ref, t - h)
        assert v == pytest.approx((up[0] - dn[0]) / (2 * h), abs=1e-8)
        assert a == pytest.approx((up[1] - dn[1]) / (2 * h), abs=1e-7)


def test_stiffness_switching_is_right_continuous_on_the_sample_grid() -> None:
    sched = StiffnessSchedule(8.0, ((10.0, 16.0), (20.0, 8.0)))
    T = 1e-3
    assert stiffness_reference(sched, 9999, T) == 8.0
    assert stiffness_reference(sched, 10000, T) == 16.0  # the sample at t = t_s has the new value
    assert stiffness_reference(sched, 19999, T) == 16.0
    assert stiffness_reference(sched, 20000, T) == 8.0
    # t_start shifts the grid: the switch is at index round((t_s - t_start)/T)
    assert stiffness_reference(sched, 9000, T, t_start=1.0) == 16.0
    assert stiffness_reference(sched, 8999, T, t_start=1.0) == 8.0
    # a different T on the same schedule object recomputes the indices
    assert stiffness_reference(sched, 5000, 2e-3) == 16.0
    assert stiffness_reference(sched, 4999, 2e-3) == 8.0
