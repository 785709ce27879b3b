"""Edges the mutation run of controller/ found untested: error attributes, bounds on both sides, defaults.

Each test pins one behaviour the documentation states (the error names the parameter, its value and the
rule; a range is open or closed as documented; a default is the documented value) with an exact comparison.
"""

from __future__ import annotations

import math
import re

import pytest
from softarm.controller.kernel import clamp_nu, joint_terms, nu_bounds
from softarm.controller.parameters import (
    ControllerParameterError,
    ControllerParameters,
    JointGeometry,
    SinusoidReference,
    StiffnessSchedule,
    default_gamma,
    default_pihat0,
)
from softarm.controller.references import reference_at
from softarm.controller.step import (
    INPUT_LIMIT,
    ControllerInputError,
    Measurement,
    ReferenceInputs,
    controller_step,
    initial_state,
    state_from_vector,
    state_to_vector,
)
from softarm.controller.stiffness import alpha

CP = ControllerParameters()
GOOD = Measurement(0.85, 1.339711, 1.256637, 0.989602, 5.0, 3.0)


@pytest.mark.parametrize(
    ("factory", "name", "value", "allowed"),
    [
        (lambda: ControllerParameters(T="fast"), "T", "fast", "must be a real number"),
        (lambda: ControllerParameters(K_s=5.0), "K_s", 5.0, "must be a sequence of 2 numbers"),
        (lambda: ControllerParameters(joint1="joint"), "joint1", "joint", "must be a JointGeometry"),
        (lambda: ControllerParameters(S_ref2=8.0), "S_ref2", 8.0, "must be a StiffnessSchedule"),
        (lambda: ControllerParameters(t_start=math.inf), "t_start", math.inf, "must be finite"),
        (
            lambda: ControllerParameters(geom_predict=3),
            "geom_predict",
            3,
            "must be 1 (mid-interval geometry) or 0",
        ),
        (lambda: JointGeometry(lmin=-0.2), "lmin", -0.2, "must be > 0"),
        (lambda: JointGeometry(lmax=math.nan), "lmax", math.nan, "must be finite"),
        (lambda: JointGeometry(q_off=math.inf), "q_off", math.inf, "must be finite"),
        (lambda: SinusoidReference(0.8, math.nan, 0.5), "amplitude", math.nan, "must be finite"),
        (
            lambda: StiffnessSchedule(5.0, (1.0, 2.0)),
            "switches",
            (1.0, 2.0),
            "must be a sequence of (t_switch, value) pairs",
        ),
        (
            lambda: StiffnessSchedule(5.0, ((math.nan, 2.0),)),
            "switches[0].t_switch",
            math.nan,
            "must be finite",
        ),
    ],
)
def test_a_parameter_error_carries_name_value_and_rule(
    factory, name: str, value: object, allowed: str
) -> None:
    with pytest.raises(ControllerParameterError) as info:
        factory()
    err = info.value
    assert err.name == name and err.allowed == allowed
    assert err.value == value or (isinstance(value, float) and math.isnan(value) and math.isnan(err.value))


def test_a_reference_touching_the_range_end_is_refused_with_the_reference() -> None:
    g = JointGeometry()
    at_lo = SinusoidReference(0.4, 0.4, 0.5)  # spans [0.0, 0.8]: touches q_lo = 0
    at_hi = SinusoidReference(g.q_hi - 0.4, 0.4, 0.5)
    assert at_hi.offset + at_hi.amplitude == g.q_hi  # precondition: the span ends exactly at q_hi
    for ref in (at_lo, at_hi):
        with pytest.raises(ControllerParameterError) as info:
            ControllerParameters(q_ref1=ref)
        assert info.value.name == "q_ref1" and info.value.value == ref  # open range (S3.2)


def test_accepted_edge_values_and_coercions() -> None:
    assert SinusoidReference(0.8, 0.1, 0.0).frequency == 0.0  # 0 Hz is allowed (>= 0)
    # equal switch times are allowed (non-decreasing), the values need not be ordered; stored as floats
    sched = StiffnessSchedule(5, [[1, 9], [1, 6], [2, 7]])
    assert sched.switches == ((1.0, 9.0), (1.0, 6.0), (2.0, 7.0))
    assert all(type(v) is float for pair in sched.switches for v in pair)
    assert sched.switch_indices(1e-3) == ((1000, 9.0), (1000, 6.0), (2000, 7.0))  # t_start defaults to 0
    cp = ControllerParameters(P_max=600000, T=1, t_start=0, geom_predict=True, pihat0=[-1] * 8)
    assert (type(cp.P_max), type(cp.T), type(cp.t_start), type(cp.geom_predict)) == (float, float, float, int)
    assert cp.pihat0 == (-1.0,) * 8  # pihat0 may be negative: only finite is required
    assert ControllerParameters(geom_predict=0).geom_predict == 0
    p0 = tuple(range(1, 9))
    assert default_gamma(p0) == tuple((3e-3 if j < 5 else 3e-2) * p0[j] ** 2 for j in range(8))
    assert default_gamma() == default_gamma(default_pihat0())


def test_default_references_are_the_spec_s83_values() -> None:
    cp = ControllerParameters()  # built here, not at import: the defaults' factories run inside the test
    assert cp.q_ref1 == SinusoidReference(offset=0.85, amplitude=0.40, frequency=0.5, phase=0.0)
    assert cp.S_ref1 == StiffnessSchedule(8.0, ((10.0, 16.0), (20.0, 8.0)))
    assert cp.S_ref2 == StiffnessSchedule(5.0, ((15.0, 12.0), (25.0, 5.0)))


def test_reference_at_uses_t_start_plus_j_times_t() -> None:
    cp = ControllerParameters(t_start=2.5)
    j = 7500  # t = 10.0 s: joint 1's switch to 16 N.m/rad is at index round((10 - 2.5)/1e-3) = 7500
    (q1, q2), (v1, _), (a1, _), (s1, s2) = reference_at(cp, j)
    t = 2.5 + j * 1e-3
    w1 = 2 * math.pi * 0.5
    # the same formula evaluated here: equal to a few ulps of the O(1) arguments
    assert q1 == pytest.approx(0.85 + 0.4 * math.sin(w1 * t), abs=1e-14)
    assert v1 == pytest.approx(0.4 * w1 * math.cos(w1 * t), abs=1e-13)
    assert a1 == pytest.approx(-0.4 * w1 * w1 * math.sin(w1 * t), abs=1e-12)
    assert q2 == pytest.approx(0.95 + 0.45 * math.sin(2 * math.pi * 0.7 * t + math.pi / 3), abs=1e-14)
    assert (s1, s2) == (16.0, 5.0)
    assert reference_at(cp, j - 1)[3] == (8.0, 5.0)
    assert reference_at(cp, 12500)[3] == (16.0, 12.0)  # joint 2's switch at 15 s: index 12500


def test_joint_terms_lengths_and_nu_bounds_reach_the_limits() -> None:
    g = JointGeometry(R=0.03, lmin=0.2, lmax=0.31, q_off=-1.0)
    q = 0.4
    jt = joint_terms(q, g)
    assert jt.la == pytest.approx(0.31 - 0.03 * 1.4, rel=1e-15)  # l_a = lmax - R (q - q_off)
    assert jt.lb == pytest.approx(0.2 + 0.03 * 1.4, rel=1e-15)
    tau, p_hi = 1.5e3, 6e5
    ba, bb = jt.pinv_a * tau, jt.pinv_b * tau
    lo, hi = nu_bounds(ba, bb, jt.n_a, jt.n_b, 0.0, p_hi)
    # the band is tight: at each end one pressure sits on its limit (to the rounding of O(1e5) Pa)
    at_lo = (ba + jt.n_a * lo, bb + jt.n_b * lo)
    at_hi = (ba + jt.n_a * hi, bb + jt.n_b * hi)
    assert min(at_lo) == pytest.approx(0.0, abs=1e-9) and min(at_lo) >= -1e-9
    assert max(at_hi) == pytest.approx(p_hi, abs=1e-9) and max(at_hi) <= p_hi + 1e-9


def test_clamp_nu_edges() -> None:
    assert clamp_nu(5.0, 1.0, 1.0) == (1.0, True)  # a one-point band is not empty
    assert clamp_nu(1.0, 1.0, 2.0) == (1.0, False)  # on the bound: inside, not clamped
    assert clamp_nu(2.0, 1.0, 2.0) == (2.0, False)


def test_alpha_feedforward_defaults_to_zero() -> None:
    jt = joint_terms(0.9, JointGeometry())
    args = (jt, 0.7, 2e5, 1.5e5, 800.0, 3e3, 2.5e5, 9.0, 8.0, 5.0, 1.6e-3)
    assert alpha(*args) == alpha(*args, 0.0)


def test_state_vector_keeps_counters_and_the_initialised_flag() -> None:
    s0 = initial_state(CP)
    assert state_to_vector(s0)[25] == 0.0
    s1 = controller_step(s0, GOOD, None, CP)[2]
    assert state_to_vector(s1)[25] == 1.0
    state = s1._replace(n_nu_clamped=3, n_saturated=5)
    back = state_from_vector(state_to_vector(state))
    assert (back.n_nu_clamped, back.n_saturated, back.nu_initialised) == (3, 5, True)
    assert back == state
    for index, bad in ((23, 1.5), (24, -1.0), (25, 0.5)):
        v = state_to_vector(state)
        v[index] = bad
        with pytest.raises(
            ControllerInputError, match=rf"entry {index} = {re.escape(repr(bad))} must be a non"
        ):
            state_from_vector(v)


def test_the_slow_input_check_allows_exactly_the_limit() -> None:
    # one NaN sends the check through its per-input loop: q1dot at exactly the limit must pass it
    m = GOOD._replace(q1dot=INPUT_LIMIT, q2dot=math.nan)
    with pytest.raises(ControllerInputError, match=r"^controller input q2dot = nan is not finite$"):
        controller_step(initial_state(CP), m, None, CP)
    m = GOOD._replace(q1dot=-INPUT_LIMIT, q2dot=math.inf)
    with pytest.raises(ControllerInputError, match=r"^controller input q2dot = inf is not finite$"):
        controller_step(initial_state(CP), m, None, CP)


def test_a_diverged_law_names_the_four_measured_values() -> None:
    state = initial_state(CP)._replace(pihat=(1e308,) * 8)
    with pytest.raises(ControllerInputError) as info:
        controller_step(state, GOOD, None, CP)
    assert str(info.value).endswith(f"q1, q2, q1dot, q2dot = {tuple(GOOD[:4])}; the adaptation has diverged")


@pytest.mark.parametrize(("name", "index", "end"), [("q1", 0, "q_lo"), ("q2", 1, "q_hi")])
def test_a_measured_angle_on_the_range_end_is_refused(name: str, index: int, end: str) -> None:
    value = getattr(CP.joint1 if index == 0 else CP.joint2, end)
    m = list(GOOD)
    m[index] = value
    with pytest.raises(
        ControllerInputError,
        match=re.escape(
            f"controller input {name} = {value!r} rad is not inside the joint's admissible range "
            f"(0, 1.875) rad, where the muscle model and its kernel hold"
        ),
    ):
        controller_step(initial_state(CP), Measurement(*m), None, CP)


CP_IN = ControllerParameters(reference_source="input")


@pytest.mark.parametrize(
    ("refs", "message"),
    [
        (
            ReferenceInputs(0.0, 1.0),
            "controller input reference q1d = 0.0 rad is outside the joint's admissible range (0, 1.875) rad",
        ),
        (
            ReferenceInputs(0.9, CP.joint2.q_hi),
            f"controller input reference q2d = {CP.joint2.q_hi!r} rad is outside the joint's admissible "
            "range (0, 1.875) rad",
        ),
        (ReferenceInputs(0.9, 1.0, Sd1=0.0), "controller input reference Sd1 = 0.0 N.m/rad must be > 0"),
        (ReferenceInputs(0.9, 1.0, Sd2=-2.0), "controller input reference Sd2 = -2.0 N.m/rad must be > 0"),
    ],
)
def test_bad_input_references_are_refused_by_name(refs: ReferenceInputs, message: str) -> None:
    with pytest.raises(ControllerInputError, match="^" + re.escape(message) + "$"):
        controller_step(initial_state(CP_IN), GOOD, refs, CP_IN)


def test_small_positive_stiffness_references_are_accepted() -> None:
    P, diag, _ = controller_step(
        initial_state(CP_IN), GOOD, ReferenceInputs(0.9, 1.0, Sd1=0.5, Sd2=0.25), CP_IN
    )
    assert diag.S_d == (0.5, 0.25) and all(0.0 <= p <= CP.P_max for p in P)


def test_missing_references_and_a_bad_measured_s1_are_named() -> None:
    with pytest.raises(
        ControllerInputError,
        match=r"^controller input references are required with reference_source='input'$",
    ):
        controller_step(initial_state(CP_IN), GOOD, None, CP_IN)
    state = controller_step(initial_state(CP), GOOD, None, CP)[2]
    with pytest.raises(ControllerInputError, match=r"^controller input S1 = inf is not finite$"):
        controller_step(state, GOOD._replace(S1=math.inf), None, CP)


def test_state_vector_layout_starts_with_k_and_pihat() -> None:
    # the FMU's get/set state relies on this layout (state_to_vector's docstring)
    v = state_to_vector(initial_state(CP)._replace(k=12))
    assert v[0] == 12.0 and tuple(v[1:9]) == CP.pihat0
