"""Negative controls for every acceptance verdict AC1-AC10 (docs/model.md: the acceptance checks): data that
must fail exactly that check.

Two kinds of failing data:

- the failing variants (docs/model.md) that the controller can express (no adaptation, the stiffness
  estimate with 0.85 K, a slower stiffness loop), run through the no-FMI loop; each must fail exactly
  the checks S11.3 lists;
- the default runs A and B with a minimal edit of the exchange table (one sample, one window), placed
  so that it can affect only the check under test; each asserts the exact set of failing checks, i.e.
  FAIL for the check under test and PASS for all the others.

Where an edit sits on a boundary (a window edge, a threshold reached exactly) it pins which side of the
boundary the check counts, so that ``<=`` turned into ``<`` or a closed window made half-open fails a test.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
from softarm.controller.parameters import ControllerParameters, true_pi_new
from softarm.orchestrator.study.acceptance import CheckResult, format_results, run_checks
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, DirectResult, constant_stiffness, run_direct

CP = ControllerParameters()
COL = {name: j for j, name in enumerate(EXCHANGE_COLUMNS)}

N_WINDOW = 10_000  # samples per 10 s window at T = 1 ms; row k is t = k T exactly


@dataclasses.dataclass(frozen=True)
class Pair:
    """Runs A and B of one parameter set."""

    a: DirectResult
    b: DirectResult
    params: ControllerParameters


def run_pair(cp: ControllerParameters) -> Pair:
    if os.environ.get("MUTANT_UNDER_TEST", "").startswith("softarm.orchestrator.study.acceptance."):
        return _cached_pair(cp)
    return Pair(run_direct(cp), run_direct(constant_stiffness(cp)), cp)


def _cached_pair(cp: ControllerParameters) -> Pair:
    """Mutation testing of orchestrator/study/acceptance.py only (mutmut sets MUTANT_UNDER_TEST): the loop is
    not mutated, so its runs are computed once and reused by every mutant, keyed by the parameters and
    the loop's source. Never used in a normal test run."""
    import hashlib
    import tempfile

    from softarm.orchestrator.study import direct

    from softarm import controller, plant

    digest = hashlib.sha256(repr(cp).encode())
    for folder in (Path(controller.__file__).parent, Path(plant.__file__).parent):
        for source in sorted(folder.glob("*.py")):
            digest.update(source.read_bytes())
    digest.update(Path(direct.__file__).read_bytes())
    cache = Path(tempfile.gettempdir()) / "softarm-mutation-cache" / f"{digest.hexdigest()}.npz"
    if not cache.is_file():
        a, b = run_direct(cp), run_direct(constant_stiffness(cp))
        cache.parent.mkdir(parents=True, exist_ok=True)
        partial = cache.with_name(f"{cache.stem}.{os.getpid()}.npz")
        fields = ("exchange", "nu", "S_hat", "S_meas", "n_nu_clamped", "n_saturated")
        np.savez(partial, **{f"{tag}_{f}": getattr(r, f) for tag, r in (("a", a), ("b", b)) for f in fields})
        partial.replace(cache)  # atomic: parallel mutants never read half a file
    with np.load(cache) as data:

        def result(tag: str) -> DirectResult:
            arrays = [data[f"{tag}_{f}"] for f in ("exchange", "nu", "S_hat", "S_meas")]
            return DirectResult(*arrays, int(data[f"{tag}_n_nu_clamped"]), int(data[f"{tag}_n_saturated"]))

        return Pair(result("a"), result("b"), cp)


def checks(
    a: np.ndarray, b: np.ndarray | None, cp: ControllerParameters = CP, **counters: int
) -> dict[str, CheckResult]:
    return {r.id: r for r in run_checks(a, b, cp, **counters)}


def failing(res: dict[str, CheckResult]) -> set[str]:
    return {k for k, r in res.items() if not r.passed}


@pytest.fixture(scope="module")
def default_pair() -> Pair:
    return run_pair(CP)


@pytest.fixture
def tables(default_pair: Pair) -> tuple[np.ndarray, np.ndarray]:
    """Fresh copies of the default runs' exchange tables (A, B), to be edited by one test."""
    return default_pair.a.exchange.copy(), default_pair.b.exchange.copy()


def set_tracking_error(a: np.ndarray, rows: slice | int, joint: int, error: np.ndarray | float) -> None:
    """Make q~ = q_d - q of ``joint`` (1, 2) equal ``error`` on ``rows`` by moving q_d only (q untouched,
    so AC7 and AC10 see the same positions)."""
    q = a[rows, COL[f"q{joint}"]]
    a[rows, COL[f"q{joint}d"]] = q + error


# ---------------------------------------------------------------------------------------- baseline
@pytest.mark.slow
def test_default_runs_pass_every_check(default_pair: Pair) -> None:
    res = checks(default_pair.a.exchange, default_pair.b.exchange, n_nu_clamped=0, n_saturated=0)
    assert failing(res) == set(), format_results(list(res.values()))
    assert "FAIL" not in format_results(list(res.values()))
    # AC2's value: RMS(q~) on [30, 40) in mrad, recomputed here (same operations up to summation order)
    a = default_pair.a.exchange[3 * N_WINDOW : 4 * N_WINDOW]
    rms = np.sqrt(np.mean((a[:, [COL["q1d"], COL["q2d"]]] - a[:, [COL["q1"], COL["q2"]]]) ** 2, axis=0))
    assert res["AC2"].values == pytest.approx(tuple(rms * 1e3), rel=1e-12)
    # the details `softarm verify` prints (the reference values of docs/model.md, to the digits printed)
    assert {k: r.detail for k, r in res.items() if r.detail} == {
        "AC2": "j1: 3.45, 1.39, 0.611, 0.346 mrad; j2: 1.7, 0.743, 0.402, 0.232 mrad",
        "AC4": "switch times [10.0, 15.0, 20.0, 25.0] s",
        "AC5": "j1: 0.5970, 0.5980; j2: 0.5990, 0.5980",
        "AC8": "range 0.340 .. 3.426 bar; 0 clamped, 0 clipped",
        "AC9": "range [0.8373, 1.0699] at all t; end t = 40 s",
    }


# ------------------------------------------------------------------------ S11.3 failing variants
S11_3 = {
    # no adaptation: Gamma -> 1e-30 (must stay > 0), the estimates stay at 0.85 of true
    "no adaptation": ({"Gamma": (1e-30,) * 8}, {"AC1", "AC2", "AC3", "AC9"}),
    # the stiffness estimate with 0.85 K: S settles 17.6 % high, pressures above 4 bar
    "0.85 K": (
        {"k_hat_S": (0.85 * 1.6e-3,) * 2, "stiffness_source": "estimate"},
        {"AC4", "AC5", "AC6", "AC8"},
    ),
    # a slower stiffness loop, judged with its own K_s in AC6: the 5 % band is entered after 0.75 s
    "K_s = 4/s": ({"K_s": (4.0, 4.0)}, {"AC5"}),
}


@pytest.mark.slow
@pytest.mark.parametrize("variant", sorted(S11_3))
def test_failing_variant_fails_exactly_its_checks(variant: str) -> None:
    changes, expected = S11_3[variant]
    pair = run_pair(dataclasses.replace(CP, **changes))
    res = checks(
        pair.a.exchange, pair.b.exchange, pair.params, n_nu_clamped=pair.a.n_nu_clamped, n_saturated=0
    )
    assert failing(res) == expected, format_results(list(res.values()))
    if variant == "no adaptation":
        # S11.3: error ratio 1.0, max|q~| 39 mrad (2 digits printed); the estimates never move
        assert res["AC1"].values == pytest.approx((1.0, 1.0), abs=0.02)
        assert res["AC3"].values[0] == pytest.approx(39.0, abs=0.5)
        assert res["AC9"].values == pytest.approx((0.85, 0.85), abs=1e-9)  # 1e-30 gain: no change at all
    if variant == "K_s = 4/s":
        # discrete first-order step: (1 - 4 T)^k <= 0.05 at k = 748 samples -> 0.749 s (one-sample resolution)
        assert max(res["AC5"].values) == pytest.approx(0.749, abs=1.5e-3)


# ---------------------------------------------------------------------- AC1-AC3: tracking error
@pytest.mark.slow
def test_ac1_fails_when_the_error_does_not_shrink_enough(tables) -> None:
    a, b = tables
    for j in (1, 2):
        qt = a[:, COL[f"q{j}d"]] - a[:, COL[f"q{j}"]]
        rms = [np.sqrt(np.mean(qt[w * N_WINDOW : (w + 1) * N_WINDOW] ** 2)) for w in range(4)]
        # windows 0 and 1 scaled down: still strictly decreasing, last/first = 0.45 > 0.40
        targets = (rms[3] / 0.45, 0.5 * (rms[3] / 0.45 + rms[2]))
        for w, target in enumerate(targets):
            rows = slice(w * N_WINDOW, (w + 1) * N_WINDOW)
            set_tracking_error(a, rows, j, qt[rows] * (target / rms[w]))
    res = checks(a, b)
    assert failing(res) == {"AC1"}, format_results(list(res.values()))
    # the ratio is computed from the edited error; q_d + (q_d - q) rounding is ~1e-16 rad on 1e-3 rad
    assert res["AC1"].values == pytest.approx((0.45, 0.45), rel=1e-9)


@pytest.mark.slow
def test_ac1_threshold_is_inclusive(tables) -> None:
    """A ratio of exactly 0.40 passes. Dyadic errors make every RMS exact: q rounded to a multiple of
    2^-20 rad (in A and B, moved by < 1e-6 rad), q~ constant per window: 2.5 c, 2 c, 1.5 c, c (c = 2^-10)."""
    a, b = tables
    c = 2.0**-10
    for table in (a, b):
        for j in (1, 2):
            table[:, COL[f"q{j}"]] = np.round(table[:, COL[f"q{j}"]] * 2**20) / 2**20
    for j in (1, 2):
        for w, factor in enumerate((2.5, 2.0, 1.5, 1.0)):
            rows = slice(w * N_WINDOW, (w + 1) * N_WINDOW)
            set_tracking_error(a, rows, j, factor * c)
        set_tracking_error(a, 40_000, j, c)
    res = checks(a, b)
    assert res["AC1"].values == (0.4, 0.4)
    assert failing(res) == set(), format_results(list(res.values()))
    set_tracking_error(a, 35_000, 1, 1.01 * c)  # window 3 of joint 1 a little larger: ratio > 0.40
    assert failing(checks(a, b)) == {"AC1"}


@pytest.mark.slow
def test_ac2_fails_when_two_windows_are_equal(tables) -> None:
    """Window [20, 30) given exactly the samples of [30, 40): equal RMS is not strictly decreasing."""
    a, b = tables
    w2, w3 = slice(2 * N_WINDOW, 3 * N_WINDOW), slice(3 * N_WINDOW, 4 * N_WINDOW)
    cols = [COL[n] for n in ("q1", "q2", "q1dot", "q2dot", "q1d", "q2d")]
    a[w2, cols] = a[w3, cols]
    b[w2, COL["q1"] : COL["q2"] + 1] = b[w3, COL["q1"] : COL["q2"] + 1]  # AC7 sees window 3's difference
    res = checks(a, b)
    assert failing(res) == {"AC2"}, format_results(list(res.values()))


@pytest.mark.slow
def test_ac2_fails_when_a_later_window_is_larger(tables) -> None:
    a, b = tables
    rows = slice(1 * N_WINDOW, 2 * N_WINDOW)
    qt = a[rows, COL["q2d"]] - a[rows, COL["q2"]]
    set_tracking_error(a, rows, 2, 0.4 * qt)  # j2: 0.743 -> 0.30 mrad, below [20, 30)'s 0.40 mrad
    res = checks(a, b)
    assert failing(res) == {"AC2"}, format_results(list(res.values()))


@pytest.mark.slow
@pytest.mark.parametrize(("row", "fails"), [(29_999, set()), (30_000, {"AC3"}), (40_000, {"AC3"})])
def test_ac3_window_is_closed_30_to_40(tables, row: int, fails: set[str]) -> None:
    """One sample with |q~| = 2.6 mrad: counted at t = 30 and t = 40 (closed window), not at 29.999."""
    a, b = tables
    set_tracking_error(a, row, 1, 2.6e-3)
    res = checks(a, b)
    assert failing(res) == fails, format_results(list(res.values()))  # AC1/AC2 RMS hardly move (1 sample)
    if fails:
        assert res["AC3"].values[0] == pytest.approx(2.6, rel=1e-9)  # mrad


@pytest.mark.slow
def test_ac3_threshold_is_inclusive(tables) -> None:
    """|q~| of exactly 2.5 mrad passes, one float above fails. Exact only at q = 0 (q_d - q is then q_d
    itself), which also breaks AC10's margin: AC10 is expected to fail in both cases."""
    a, b = tables
    a[40_000, COL["q1"]] = b[40_000, COL["q1"]] = 0.0  # the same in B: AC7 unaffected
    a[40_000, COL["q1d"]] = 2.5e-3
    assert failing(checks(a, b)) == {"AC10"}
    a[40_000, COL["q1d"]] = np.nextafter(2.5e-3, 1.0)
    assert failing(checks(a, b)) == {"AC3", "AC10"}


# ------------------------------------------------------------------ AC4-AC6: stiffness response
@pytest.mark.slow
@pytest.mark.parametrize(("t", "fails"), [(11.999, {"AC6"}), (12.0, {"AC4", "AC6"}), (5.0, {"AC4", "AC6"})])
def test_ac4_excludes_two_seconds_after_each_switch(tables, t: float, fails: set[str]) -> None:
    """S1 2 % off S_d1 at one sample. AC4 ignores [10, 12) after the switch at 10 s; AC6 has no such
    window, and 2 % of S_d >= 5 N.m/rad is always beyond AC6's 0.05 N.m/rad, so AC6 fails too."""
    a, b = tables
    k = round(t / CP.T)
    a[k, COL["S1"]] = 1.02 * a[k, COL["Sd1"]]
    res = checks(a, b)
    assert failing(res) == fails, format_results(list(res.values()))
    if "AC4" in fails:
        assert res["AC4"].values[0] == pytest.approx(2.0, rel=1e-9)  # %


@pytest.mark.slow
def test_ac4_excludes_the_start(tables) -> None:
    a, b = tables
    k = round(1.999 / CP.T)  # inside [0, 2): the convergence from S_init is not judged by AC4
    a[k, COL["S1"]] = 1.02 * a[k, COL["Sd1"]]
    assert failing(checks(a, b)) == {"AC6"}


@pytest.mark.slow
def test_ac5_fails_on_a_step_the_stiffness_does_not_follow(tables) -> None:
    """A one-sample S_d1 glitch 8 -> 9 -> 8 at t = 5 s: the step to 9 is never reached within its
    1 ms (inf), the step back is 'reached' at once (0 s). AC4 skips 2 s after both; AC6's filter moves
    by T K_s * 1 = 5e-3 N.m/rad only."""
    a, b = tables
    k = round(5.0 / CP.T)
    a[k, COL["Sd1"]] = 9.0
    res = checks(a, b)
    assert failing(res) == {"AC5"}, format_results(list(res.values()))
    assert res["AC5"].values[0] == np.inf
    assert "0.0000" in res["AC5"].detail.split(";")[0]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("switch", "after", "passes"),
    [
        (10_000, 500, True),  # 0.500 s (t_k - t_s exactly 0.5): the lower bound is inclusive
        (10_000, 499, False),  # 0.499 s
        (20_000, 700, True),  # 0.700 s (t_k - t_s = 0.6999999999999993 on this grid)
        (20_000, 701, False),  # 0.701 s
    ],
)
def test_ac5_band_entry_bounds(tables, switch: int, after: int, passes: bool) -> None:
    """Joint 1's steps at 10 s (8 -> 16 N.m/rad) and 20 s (16 -> 8) made to enter their 5 % band
    (|S - S_d,new| <= 0.4) exactly ``after`` samples after the step. Only AC5's verdict is asserted (AC6
    sees the edit too). No sample difference on this grid equals 0.70 exactly, so a ``<`` instead of the
    upper ``<=`` cannot be told apart here (tests/README.md, mutation survivors)."""
    a, b = tables
    new = a[switch, COL["Sd1"]]
    a[switch : switch + after, COL["S1"]] = new + 0.5 * np.sign(a[switch - 1, COL["Sd1"]] - new)
    a[switch + after, COL["S1"]] = new
    res = checks(a, b)
    entries = res["AC5"].detail.split(";")[0].split(":")[1].split(",")
    entry = float(entries[0 if switch == 10_000 else 1])
    assert entry == pytest.approx(after * 1e-3, abs=1e-9), res["AC5"].detail
    assert res["AC5"].passed is passes, format_results([res["AC5"]])


@pytest.mark.slow
def test_ac7_threshold_is_inclusive(tables) -> None:
    """|q^A - q^B| of exactly 1e-4 rad passes (exact only next to q = 0; AC1-AC3 and AC10 see that too)."""
    a, b = tables
    a[20_000, COL["q2"]], b[20_000, COL["q2"]] = 0.0, 1e-4
    assert checks(a, b)["AC7"].passed
    b[20_000, COL["q2"]] = np.nextafter(1e-4, 1.0)
    assert not checks(a, b)["AC7"].passed


@pytest.mark.slow
@pytest.mark.parametrize(("ratio", "passes"), [(0.8, True), (np.nextafter(0.8, 0.0), False), (1.2, True)])
def test_ac9_range_bounds_are_inclusive(tables, ratio: float, passes: bool) -> None:
    """Judged against true values of 1, every estimate is its own ratio, exactly."""
    a, b = tables
    a[:, COL["pihat1"] :] = 1.0
    a[20_000, COL["pihat2"]] = ratio
    res = {r.id: r for r in run_checks(a, b, CP, pi_true=(1.0,) * 8)}
    assert res["AC9"].passed is passes, format_results([res["AC9"]])
    bound = "0.8000" if ratio < 1 else "1.2000"
    assert bound in res["AC9"].detail or not passes, res["AC9"].detail


@pytest.mark.slow
def test_ac5_searches_each_step_only_until_the_next(tables) -> None:
    """A glitch 8 -> 9 -> 8 at 39 s, S1 = 9 at 39.5 s: the step to 9 is not reached before the step back
    (inf), although a later sample lies in its band."""
    a, b = tables
    a[39_000, COL["Sd1"]] = 9.0
    a[39_500, COL["S1"]] = 9.0
    res = checks(a, b)
    assert res["AC5"].values[0] == np.inf and not res["AC5"].passed, res["AC5"].detail


@pytest.mark.slow
def test_ac3_window_ends_at_40_s_on_a_longer_table(tables) -> None:
    """A table longer than 40 s: samples after t0 + 40 s are not AC3's (nor any window's)."""
    a, b = tables
    extra = a[-500:].copy()
    extra[:, 0] += 0.5
    extra[:, COL["q1d"]] = extra[:, COL["q1"]] + 5e-3  # 5 mrad, but after t = 40 s
    res = checks(np.vstack([a, extra]), np.vstack([b, extra]))
    assert res["AC3"].passed and res["AC3"].values == checks(a, b)["AC3"].values


@pytest.mark.slow
def test_ac6_fails_inside_the_ac4_window(tables) -> None:
    a, b = tables
    k = round(11.0 / CP.T)  # after the 5 % band was entered (10.6 s), inside AC4's [10, 12)
    a[k, COL["S1"]] += 0.06
    res = checks(a, b)
    assert failing(res) == {"AC6"}, format_results(list(res.values()))
    assert res["AC6"].values[0] == pytest.approx(0.06, abs=0.004)  # + the run's own 0.0039 at most


@pytest.mark.slow
def test_ac6_uses_the_given_k_s(default_pair: Pair) -> None:
    """Run A judged as if K_s were 4/s: its S is then far from that first-order response."""
    res = checks(default_pair.a.exchange, default_pair.b.exchange, dataclasses.replace(CP, K_s=(4.0, 4.0)))
    assert "AC6" in failing(res) and "AC5" not in failing(res)


# --------------------------------------------------------------------------- AC7: decoupling
@pytest.mark.slow
@pytest.mark.parametrize(("delta", "fails"), [(2e-4, {"AC7"}), (-2e-4, {"AC7"}), (5e-5, set())])
def test_ac7_compares_positions_of_a_and_b(tables, delta: float, fails: set[str]) -> None:
    a, b = tables
    b[20_000, COL["q2"]] += delta  # run B is used by AC7 only
    res = checks(a, b)
    assert failing(res) == fails, format_results(list(res.values()))


# ---------------------------------------------------------------------------- AC8: pressures
def _pressure_extremes(a: np.ndarray) -> tuple[float, ...]:
    """AC8's values: (min j1, min j2, max j1, max j2) [bar], each joint from its two columns."""
    j1, j2 = a[:, [COL["P1a"], COL["P1b"]]], a[:, [COL["P2a"], COL["P2b"]]]
    return (j1.min() / 1e5, j2.min() / 1e5, j1.max() / 1e5, j2.max() / 1e5)


@pytest.mark.slow
@pytest.mark.parametrize("column", ["P1a", "P1b", "P2a", "P2b"])
@pytest.mark.parametrize(
    ("value", "fails"),
    [
        (0.19e5, {"AC8"}),
        (4.01e5, {"AC8"}),
        (0.2e5, set()),  # the band is closed: exactly 0.2 bar passes
        (4.0e5, set()),  # and exactly 4.0 bar
    ],
)
def test_ac8_pressure_band(tables, column: str, value: float, fails: set[str]) -> None:
    a, b = tables
    base = _pressure_extremes(a)
    a[12_345, COL[column]] = value
    res = checks(a, b, n_nu_clamped=0, n_saturated=0)
    assert failing(res) == fails, format_results(list(res.values()))
    # values: (min j1, min j2, max j1, max j2) [bar]; the edited sample is the extreme of its joint
    joint = int(column[1])
    index = joint - 1 if value < 1e5 else joint + 1
    expected = list(base)
    expected[index] = value / 1e5  # the other three extremes are the run's own
    assert res["AC8"].values == tuple(expected), res["AC8"].values


@pytest.mark.slow
def test_ac8_without_counters_says_nothing_of_them(tables) -> None:
    res = checks(*tables)
    assert res["AC8"].passed and res["AC8"].detail == "range 0.340 .. 3.426 bar"


@pytest.mark.slow
@pytest.mark.parametrize("counter", ["n_nu_clamped", "n_saturated"])
def test_ac8_fails_on_a_clamp_or_clipping_count(tables, counter: str) -> None:
    a, b = tables
    counters = {"n_nu_clamped": 0, "n_saturated": 0} | {counter: 1}
    res = checks(a, b, **counters)
    assert failing(res) == {"AC8"}, format_results(list(res.values()))
    assert "1 clamped" in res["AC8"].detail if counter == "n_nu_clamped" else "1 clipped" in res["AC8"].detail


# ---------------------------------------------------------------------------- AC9: estimates
PI = true_pi_new()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("row", "j", "ratio", "fails"),
    [
        (20_000, 1, 0.79, {"AC9"}),  # any estimate, any time: below 0.8 of true
        (20_000, 6, 1.21, {"AC9"}),  # above 1.2
        (40_000, 4, 1.021, {"AC9"}),  # gravity term 4 at the end: beyond 2 %
        (40_000, 8, 0.979, {"AC9"}),  # gravity term 8 at the end
        (39_999, 4, 1.03, set()),  # only the end counts for the 2 %
        (20_000, 2, 0.801, set()),
    ],
)
def test_ac9_estimate_ranges(tables, row: int, j: int, ratio: float, fails: set[str]) -> None:
    a, b = tables
    a[row, COL[f"pihat{j}"]] = ratio * PI[j - 1]
    res = checks(a, b)
    assert failing(res) == fails, format_results(list(res.values()))


@pytest.mark.slow
def test_ac9_uses_the_given_true_parameters(tables) -> None:
    """Judged against true values 10 % higher, the estimates end 9 % low: AC9 fails on them."""
    a, b = tables
    res = {r.id: r for r in run_checks(a, b, CP, pi_true=tuple(1.1 * p for p in PI))}
    assert failing(res) == {"AC9"}, format_results(list(res.values()))
    assert res["AC9"].detail.endswith("end t = 40 s")
    assert res["AC9"].values == pytest.approx((0.9985 / 1.1, 1.0066 / 1.1), abs=6e-5)  # documented / 1.1


# ------------------------------------------------------------------------- AC10: joint range
@pytest.mark.slow
def test_ac10_uses_the_given_joint_ranges(tables) -> None:
    a, b = tables
    ranges = ((0.2, 1.7), (0.1, 1.875))
    res = checks(a, b) | {r.id: r for r in run_checks(a, b, CP, joint_ranges=ranges)}
    q = a[:, [COL["q1"], COL["q2"]]]
    expected = tuple(min(q[:, i].min() - lo, hi - q[:, i].max()) for i, (lo, hi) in enumerate(ranges))
    assert res["AC10"].values == pytest.approx(expected, abs=1e-15)  # the same subtractions


@pytest.mark.slow
@pytest.mark.parametrize(
    ("joint", "value", "fails"),
    [
        (1, 0.29, {"AC10"}),  # 0.29 rad above q_lo = 0
        (2, 1.875 - 0.29, {"AC10"}),  # 0.29 rad below q_hi = 1.875
        (1, 0.30, set()),  # exactly 0.30 rad of margin passes (q_lo = 0: the margin is exact)
    ],
)
def test_ac10_margin_to_the_joint_range(tables, joint: int, value: float, fails: set[str]) -> None:
    a, b = tables
    k = 25_000
    error = a[k, COL[f"q{joint}d"]] - a[k, COL[f"q{joint}"]]
    for table in (a, b):  # the same position in both runs: AC7 unaffected
        table[k, COL[f"q{joint}"]] = value
    set_tracking_error(a, k, joint, error)  # AC1-AC3 unaffected
    res = checks(a, b)
    assert failing(res) == fails, format_results(list(res.values()))
    if fails:
        assert min(res["AC10"].values) == pytest.approx(0.29, abs=1e-12)
