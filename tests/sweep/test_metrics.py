"""The named metrics come from the same evaluation as ``softarm verify``'s checks, not from a copy."""

from __future__ import annotations

import math

import pytest
from softarm.orchestrator.study.acceptance import run_checks
from softarm.orchestrator.study.direct import run_direct
from softarm.orchestrator.study.metrics import METRICS, evaluate, metric_names


@pytest.fixture(scope="module")
def run_a():
    """Run A of the paper (40 s) by the no-FMI loop, which equals the co-simulation bit for bit."""
    return run_direct().exchange


def test_metrics_are_the_values_of_the_checks(run_a) -> None:
    ev = evaluate(run_a, counters=(0, 0))
    assert ev.checks == run_checks(run_a, n_nu_clamped=0, n_saturated=0)  # the same checks
    checks = {c.id: c for c in ev.checks}
    m = ev.metrics
    assert set(m) == set(metric_names([(30.0, 40.0)])) and METRICS[-1] == "AC_all"
    # AC3 is max|q~| on [30, 40] in mrad: the metric is the same number in rad (exact: same operations)
    assert (m["q1_err_max_30_40"] * 1e3, m["q2_err_max_30_40"] * 1e3) == checks["AC3"].values
    # AC4 in %: one division by 100 apart, so equal to 2 ulp
    for i in (0, 1):
        assert m[f"S{i + 1}_err_settled"] == pytest.approx(checks["AC4"].values[i] / 100.0, rel=4e-16)
    for name in ("AC1", "AC2", "AC3", "AC4", "AC5", "AC6", "AC8", "AC9", "AC10"):
        assert m[name] == float(checks[name].passed)
    assert m["AC_all"] == 1.0  # the default study passes every check but AC7 (needs run B)
    assert m["n_saturated"] == 0.0 and m["saturated"] == 0.0
    assert 0.0 < m["q1_err_rms_30_40"] <= m["q1_err_max_30_40"]


def test_checks_that_do_not_apply_are_nan(run_a) -> None:
    short = run_a[:1501]  # 1.5 s: no 40 s window, all inside AC4's 2 s settling, no stiffness step yet
    m = evaluate(short, windows=[(0.0, 1.5)]).metrics
    # AC9 too: its end ratios are specified at t = 40 s (the estimates stay in [0.8, 1.2] meanwhile)
    assert all(math.isnan(m[name]) for name in ("AC1", "AC2", "AC3", "AC4", "AC5", "AC9"))
    assert math.isnan(m["n_saturated"])  # counters unknown
    assert m["AC6"] in (0.0, 1.0) and m["AC_all"] == float(all(m[n] == 1.0 for n in ("AC6", "AC8", "AC10")))
