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


def test_windows_by_bisection_give_the_checks_of_the_masks(run_a, monkeypatch) -> None:
    """Ascending times: each window is found by bisection (a slice of rows) instead of a mask over all
    rows; the checks and metrics are the same bit for bit (the same rows in the same order)."""
    from softarm.orchestrator.study import acceptance, metrics

    fast = evaluate(run_a, counters=(0, 0))
    monkeypatch.setattr(acceptance, "_ordered", lambda t: False)
    monkeypatch.setattr(metrics, "_ordered", lambda t: False)
    masked = evaluate(run_a, counters=(0, 0))
    assert fast.checks == masked.checks  # every value exact
    assert fast.metrics == masked.metrics


def test_times_out_of_order_take_the_masks(run_a) -> None:
    """A table whose times do not ascend (here two rows swapped) is windowed by masks, as before."""
    from softarm.orchestrator.study.acceptance import _ordered, _window

    t = run_a[:, 0].copy()
    assert _ordered(t)
    t[[100, 101]] = t[[101, 100]]
    assert not _ordered(t)
    mask = _window(t, 0.05, 0.2, 1e-3)
    assert mask.dtype == bool and int(mask.sum()) == 150  # [0.05, 0.2) s at 1 ms, whatever the order


def test_the_ideal_first_order_response_is_the_plain_recurrence(run_a) -> None:
    """AC6's ideal response, stepped until it holds still at each stiffness reference and remembered,
    equals the plain recurrence S_f[k+1] = S_f[k] - T K_s (S_f[k] - S_d[k]) bit for bit."""
    import numpy as np
    from softarm.orchestrator.study.acceptance import _first_order, _ideal_response, _steps_of, _switches
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS

    column = run_a[:, EXCHANGE_COLUMNS.index("Sd1")]
    sd = column[:-1]
    for gain in (5e-3, 0.5, 1.0, 1.9, 1e-12):
        plain = [5.0]
        for target in sd.tolist():
            plain.append(plain[-1] - gain * (plain[-1] - target))
        fast = _first_order(gain, 5.0, sd)
        assert np.array_equal(fast.view(np.int64), np.array(plain).view(np.int64)), gain
        # keyed by the stretches of the target, those of the whole column cut to its length
        assert _steps_of(sd, _switches(column)) == _steps_of(sd)
        assert np.array_equal(_ideal_response(gain, 5.0, _steps_of(sd)), fast)


def test_the_ideal_response_is_remembered_per_reference(run_a) -> None:
    """The remembered ideal response belongs to its stiffness reference: a reference that changes
    anywhere (its value in one stretch, or the row of one step) is another key, with its own response."""
    import numpy as np
    from softarm.orchestrator.study.acceptance import _first_order, _ideal_response, _steps_of, _switches
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS

    sd = run_a[:-1, EXCHANGE_COLUMNS.index("Sd1")].copy()
    step = _switches(sd)[0]
    later = sd.copy()
    later[step : step + 7] = sd[step - 1]  # the first step 7 rows later
    higher = sd.copy()
    higher[step:] += 0.5 * (sd[step] - sd[step - 1])  # a higher value after the first step
    keys = {_steps_of(x) for x in (sd, later, higher)}
    assert len(keys) == 3
    for x in (sd, later, higher):
        remembered = _ideal_response(5e-3, 5.0, _steps_of(x))
        assert np.array_equal(remembered, _first_order(5e-3, 5.0, x))  # exact: the same recurrence
    assert not np.array_equal(
        _ideal_response(5e-3, 5.0, _steps_of(later)), _ideal_response(5e-3, 5.0, _steps_of(sd))
    )


def test_the_checks_do_not_depend_on_the_tables_layout(run_a) -> None:
    """A column-major exchange table (as a sweep's sample makes it) gives every check and metric of the
    row-major one bit for bit; the windowed RMS is numpy's mean over axis 0 of the row-major (rows, 2)
    block of the window (a running sum), as the checks were specified, not the pairwise sum of one
    column."""
    import numpy as np
    from softarm.orchestrator.study.acceptance import _rms, _window
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS

    noisy = run_a * (1.0 + 1e-3 * np.random.default_rng(7).standard_normal(run_a.shape))
    noisy[:, 0] = run_a[:, 0]
    for table in (run_a, noisy):
        rows = evaluate(np.ascontiguousarray(table), counters=(0, 0))
        columns = evaluate(np.asfortranarray(table), counters=(0, 0))
        assert _bits(rows) == _bits(columns)  # every value exact, NaN where NaN
    j = [EXCHANGE_COLUMNS.index(n) for n in ("q1d", "q2d", "q1", "q2")]
    err = np.ascontiguousarray(noisy[:, j[:2]] - noisy[:, j[2:]])  # row-major (rows, 2)
    window = _window(noisy[:, 0], 0.0, 10.0, 1e-3, ordered=True)
    x = np.ascontiguousarray(err[window])
    block = np.sqrt(np.mean(x * x, axis=0))
    assert block.tolist() != np.sqrt([np.mean(x[:, i] * x[:, i]) for i in range(2)]).tolist()  # pairwise
    assert [_rms(np.asfortranarray(err)[:, i][window]) for i in range(2)] == block.tolist()


def _bits(evaluation):
    """Every check and metric of ``evaluation`` with its floats as their bit patterns (NaN included)."""
    import dataclasses

    import numpy as np

    def bits(v: float) -> int:
        return int(np.float64(v).view(np.int64))

    checks = (
        [dataclasses.replace(c, values=()) for c in evaluation.checks],
        [tuple(bits(v) for v in c.values) for c in evaluation.checks],
    )
    return checks, {k: bits(v) for k, v in evaluation.metrics.items()}
