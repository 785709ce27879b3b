"""Closed loop without FMI against the acceptance checks (docs/model.md) acceptance checks and reference
values (S9, S10.1a, S11.3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from softarm.controller.parameters import ControllerParameters, StiffnessSchedule, true_pi_new
from softarm.orchestrator.study.acceptance import (
    AcceptanceError,
    CheckResult,
    format_results,
    load_exchange_csv,
    run_checks,
)
from softarm.orchestrator.study.direct import (
    EXCHANGE_COLUMNS,
    DirectLoopError,
    DirectResult,
    constant_stiffness,
    run_direct,
    write_exchange_csv,
)

CP = ControllerParameters()


def checks(cp: ControllerParameters, loop_delay: int = 0) -> tuple[DirectResult, dict[str, CheckResult]]:
    a = run_direct(cp, loop_delay=loop_delay)
    b = run_direct(constant_stiffness(cp), loop_delay=loop_delay)
    res = run_checks(a.exchange, b.exchange, cp, n_nu_clamped=a.n_nu_clamped, n_saturated=a.n_saturated)
    return a, {r.id: r for r in res}


@pytest.fixture(scope="module")
def default_runs() -> tuple[DirectResult, dict[str, CheckResult]]:
    return checks(CP)


@pytest.mark.slow
def test_exchange_format_and_time_grid(default_runs) -> None:
    a, _ = default_runs
    assert a.exchange.shape == (40001, len(EXCHANGE_COLUMNS)) == (40001, 23)
    assert np.all(a.column("t") == np.arange(40001) * 1e-3)  # t_k = k T from an integer k, exactly
    assert a.n_nu_clamped == 0 and a.n_saturated == 0


@pytest.mark.slow
def test_all_acceptance_checks_pass(default_runs) -> None:
    _, res = default_runs
    failed = [r for r in res.values() if not r.passed]
    assert not failed, format_results(failed)
    assert list(res) == [f"AC{i}" for i in range(1, 11)]


# the acceptance checks (docs/model.md) reference values and how closely we expect to meet them. The loop
# follows the same algorithm
# and the plant is integrated with the same RK4 step, so the differences are rounding-level (AC11 allows
# 5e-5 rad); the tolerances are the rounding of the printed numbers (2-4 significant digits).
REFERENCE = {
    "AC1": ((0.100, 0.137), dict(abs=6e-4)),
    "AC2": ((0.35, 0.23), dict(abs=6e-3)),  # last window, mrad
    "AC3": ((0.90, 0.53), dict(abs=6e-3)),  # mrad
    "AC4": ((0.039, 0.061), dict(abs=6e-4)),  # %
    "AC6": ((0.0039, 0.0073), dict(abs=6e-5)),  # N m/rad
    "AC7": ((4.0e-6, 1.5e-5), dict(rel=0.02)),  # rad
    "AC10": ((0.446, 0.467), dict(abs=6e-4)),  # rad
}


@pytest.mark.slow
@pytest.mark.parametrize("ac", sorted(REFERENCE))
def test_values_match_spec_reference(default_runs, ac: str) -> None:
    _, res = default_runs
    expected, tol = REFERENCE[ac]
    assert res[ac].values == pytest.approx(expected, **tol), format_results([res[ac]])


@pytest.mark.slow
def test_windowed_rms_and_ranges_match_spec(default_runs) -> None:
    a, res = default_runs
    assert res["AC2"].detail == "j1: 3.45, 1.39, 0.611, 0.346 mrad; j2: 1.7, 0.743, 0.402, 0.232 mrad"
    # AC5: 0.597-0.599 s, one-sample (1 ms) resolution
    assert all(
        0.596 <= float(v) <= 0.600 for part in res["AC5"].detail.split(";") for v in part[4:].split(",")
    )
    P = a.exchange[:, 11:15] / 1e5
    assert (P.min(), P.max()) == pytest.approx((0.340, 3.427), abs=6e-4)  # bar, printed to 3 decimals
    ratio = a.exchange[:, 15:] / np.array(true_pi_new())
    assert (ratio.min(), ratio.max()) == pytest.approx((0.837, 1.070), abs=6e-4)
    assert res["AC9"].values == pytest.approx((0.9985, 1.0066), abs=6e-5)


@pytest.mark.slow
def test_exchange_csv_round_trip_is_exact(default_runs, tmp_path) -> None:
    a, _ = default_runs
    path = write_exchange_csv(tmp_path / "exchange.csv", a.exchange)
    assert path.read_text().splitlines()[0] == ",".join(EXCHANGE_COLUMNS)
    back = load_exchange_csv(path)
    assert np.array_equal(back, a.exchange)  # repr() of a float reads back bit-exactly


# AC11, numerics-only variant: RK4 with 10 sub-steps per 1 ms interval against the default single step.
# The reference implementation reports 4e-9 rad, 2.5e-8 N.m/rad, 1e-8 bar and 9e-9 (relative pihat).
AC11_NUMERICS = {"q": 4e-9, "S": 2.5e-8, "P_bar": 1e-8, "pihat_rel": 9e-9}


@pytest.mark.slow
def test_ac11_numerics_variant_differs_like_the_reference(default_runs) -> None:
    a, _ = default_runs
    b = run_direct(CP, substeps=10)
    d = np.abs(a.exchange - b.exchange)

    def worst(*names: str) -> float:
        return float(d[:, [EXCHANGE_COLUMNS.index(n) for n in names]].max())

    pihat = d[:, [EXCHANGE_COLUMNS.index(f"pihat{j}") for j in range(1, 9)]] / np.asarray(true_pi_new())
    measured = {
        "q": worst("q1", "q2"),
        "S": worst("S1", "S2"),
        "P_bar": worst("P1a", "P1b", "P2a", "P2b") / 1e5,
        "pihat_rel": float(pihat.max()),
    }
    # RK4's truncation error at 1 ms is all that differs: the same size as the reference's own variant
    # (within a factor 2 either way: both are single maxima of a rounding-and-truncation signal), and
    # four orders below the AC11 tolerances (5e-5 rad, 0.05 N.m/rad, 0.02 bar, 1e-3)
    for key, reference in AC11_NUMERICS.items():
        assert reference / 2 <= measured[key] <= 2 * reference, (key, measured)


# S10.1a: one-sample loop delay (Jacobi host). Reference: AC7 490/2200, 4.5/20, 4.3/18 urad.
DELAY = {"none": (4.9e-4, 2.2e-3), "euler": (4.5e-6, 2.0e-5), "model": (4.3e-6, 1.8e-5)}


@pytest.mark.slow
@pytest.mark.parametrize("compensation", sorted(DELAY))
def test_one_sample_delay_table(compensation: str) -> None:
    _, res = checks(dataclasses.replace(CP, delay_compensation=compensation), loop_delay=1)
    failed = {r.id for r in res.values() if not r.passed}
    assert failed == ({"AC7"} if compensation == "none" else set()), format_results(list(res.values()))
    assert res["AC7"].values == pytest.approx(DELAY[compensation], rel=0.05)  # printed to 2 digits


@pytest.mark.slow
@pytest.mark.parametrize(
    ("variant", "failing", "ac7"),
    [
        ({"geom_predict": 0}, {"AC7"}, (2.4e-4, 1.10e-3)),  # S7.6 / S11.3: plain sampled law
        ({"stiffness_source": "estimate"}, set(), (4.0e-6, 1.5e-5)),
        ({"stiffness_source": "measured"}, set(), (4.0e-6, 1.5e-5)),
    ],
)
def test_variants(variant: dict, failing: set[str], ac7: tuple[float, float]) -> None:
    _, res = checks(dataclasses.replace(CP, **variant))
    assert {r.id for r in res.values() if not r.passed} == failing, format_results(list(res.values()))
    assert res["AC7"].values == pytest.approx(ac7, rel=0.03)  # printed to 2-3 digits
    if variant.get("stiffness_source") == "measured":
        assert res["AC6"].values == pytest.approx((0.015, 0.016), abs=6e-4)  # S7.4 table


@pytest.mark.slow
def test_null_space_clamp_demo() -> None:
    """S6.4 demo: S_d1 = 1 N m/rad on [30, 35) s is below S_min; the clamp keeps torque and tracking."""
    sched = StiffnessSchedule(8.0, ((10.0, 16.0), (20.0, 8.0), (30.0, 1.0), (35.0, 8.0)))
    a = run_direct(dataclasses.replace(CP, S_ref1=sched))
    t, e = a.column("t"), a.exchange
    assert a.n_nu_clamped > 0 and a.n_saturated == 0
    late = t >= 30.0
    assert np.max(np.abs(e[late, 5:7] - e[late, 1:3])) <= 0.9e-3  # S6.4: tracking stays <= 0.9 mrad
    window = (t >= 30.0) & (t < 35.0)
    assert 1.0 <= e[window, 7].min() <= 1.1  # S rides on S_min ~ 1.0-4 N m/rad, not below the feasible band


def test_direct_loop_argument_errors() -> None:
    with pytest.raises(DirectLoopError, match="loop_delay=2 is invalid"):
        run_direct(loop_delay=2)
    with pytest.raises(DirectLoopError, match="substeps=0 is invalid"):
        run_direct(substeps=0)
    with pytest.raises(DirectLoopError, match=r"t_end=-1\.0 is invalid"):
        run_direct(t_end=-1.0)


def test_short_run_and_acceptance_input_errors(tmp_path) -> None:
    a = run_direct(t_end=0.05)
    assert a.exchange.shape == (51, 23)
    res = {r.id: r for r in run_checks(a.exchange)}
    assert not res["AC7"].passed and res["AC7"].verdict == "N/A" and "no run B" in res["AC7"].not_applicable
    with pytest.raises(AcceptanceError, match="not on run A's time grid"):
        run_checks(a.exchange, a.exchange[:-1])
    with pytest.raises(AcceptanceError, match=r"run A has shape \(51, 22\)"):
        run_checks(a.exchange[:, :22])
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q1\n0,1\n")
    with pytest.raises(AcceptanceError, match="missing exchange columns"):
        load_exchange_csv(bad)
    path = write_exchange_csv(tmp_path / "x.csv", a.exchange)
    path.write_text(path.read_text().replace("0.001,", "nan,", 1))
    with pytest.raises(AcceptanceError, match="non-finite values"):
        load_exchange_csv(path)
    with pytest.raises(DirectLoopError, match=r"exchange array has shape \(51, 4\)"):
        write_exchange_csv(tmp_path / "y.csv", a.exchange[:, :4])


def test_acceptance_detects_a_violation() -> None:
    a = run_direct(t_end=0.05).exchange.copy()
    a[10, 11] = 5e5  # 5 bar: outside the AC8 band
    res = {r.id: r for r in run_checks(a)}
    assert not res["AC8"].passed and res["AC8"].values[2] == pytest.approx(5.0)
