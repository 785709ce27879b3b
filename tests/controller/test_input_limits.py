"""Input limits in the pure controller step: an infeasible input is refused with its name, never NaN
pressures."""

from __future__ import annotations

import math
import re

import pytest
from softarm.controller.parameters import ControllerParameters
from softarm.controller.step import (
    INPUT_LIMIT,
    ControllerInputError,
    Measurement,
    controller_step,
    initial_state,
)

CP = ControllerParameters()
GOOD = Measurement(0.85, 1.339711, 1.256637, 0.989602, 5.0, 3.0)


@pytest.mark.parametrize("name", ["q1dot", "q2dot"])
@pytest.mark.parametrize("value", [1e300, -1e300, 2 * INPUT_LIMIT])
def test_a_velocity_beyond_the_limit_is_refused_naming_it(name: str, value: float) -> None:
    measurement = GOOD._replace(**{name: value})
    with pytest.raises(
        ControllerInputError,
        match=re.escape(
            f"controller input {name} = {value!r} is not allowed: its magnitude must be <= 1e+06"
        ),
    ):
        controller_step(initial_state(CP), measurement, None, CP)


def test_at_the_limit_the_law_is_computed_and_the_pressures_stay_in_range() -> None:
    # the largest allowed velocity: the regressor terms reach 1e12, still finite, and the clip holds
    measurement = GOOD._replace(q1dot=INPUT_LIMIT, q2dot=-INPUT_LIMIT)
    pressures, diag, state = controller_step(initial_state(CP), measurement, None, CP)
    assert all(0.0 <= p <= CP.P_max for p in pressures)
    assert all(math.isfinite(v) for v in (*diag.nu, *diag.S_hat, *diag.tau_new, *state.pihat, *state.nu))


def test_a_measured_stiffness_beyond_the_limit_is_refused() -> None:
    state = controller_step(initial_state(CP), GOOD, None, CP)[2]  # S is read from sample 1 on
    with pytest.raises(ControllerInputError, match=r"controller input S2 = 1e\+300 is not allowed"):
        controller_step(state, GOOD._replace(S2=1e300), None, CP)


def test_a_diverged_adaptation_is_refused_instead_of_nan_pressures() -> None:
    # estimates near the float limit (as after a long divergence): the torque overflows to inf
    state = initial_state(CP)._replace(pihat=(1e308,) * 8)
    with pytest.raises(ControllerInputError, match=r"the control law is not finite at sample 0"):
        controller_step(state, GOOD, None, CP)
