"""Bounded work in the pure plant integrator: the h_max range and the sub-step limit."""

from __future__ import annotations

import math

import pytest
from softarm.plant.simulate import (
    H_MAX_RANGE,
    MAX_SUBSTEPS,
    WorkLimitError,
    check_h_max,
    check_substeps,
    substep_count,
)


@pytest.mark.parametrize("h_max", [1e-300, 0.0, -1e-3, math.nan, math.inf, -math.inf, 1.5, 9.9e-8])
def test_h_max_outside_the_range_is_refused_with_the_range(h_max: float) -> None:
    with pytest.raises(WorkLimitError, match=r"it must lie in \[1e-07, 1\] s"):
        check_h_max(h_max)


@pytest.mark.parametrize("h_max", [H_MAX_RANGE[0], 1e-3, H_MAX_RANGE[1]])
def test_h_max_inside_the_range_is_accepted(h_max: float) -> None:
    check_h_max(h_max)  # no exception: the ends are included


def test_the_sub_step_limit_is_exact_at_the_boundary() -> None:
    h_max = 1e-3
    check_substeps(MAX_SUBSTEPS * h_max, h_max)  # exactly the limit: allowed
    assert substep_count(MAX_SUBSTEPS * h_max, h_max) == MAX_SUBSTEPS
    with pytest.raises(WorkLimitError, match=r"h = 100\.00000000000001 s needs .* limit 100000 per doStep"):
        check_substeps(math.nextafter(MAX_SUBSTEPS * h_max, math.inf), h_max)
    with pytest.raises(WorkLimitError, match=r"h = 10000000\.0 s needs ceil\(h/h_max\) = 1e\+10 sub-steps"):
        check_substeps(1e7, h_max)
