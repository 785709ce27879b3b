"""The acceptance module's file reader, result type and report lines, exactly (short runs only)."""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.study.acceptance import (
    TABLE_WIDTH,
    AcceptanceError,
    CheckResult,
    CheckResults,
    all_passed,
    format_results,
    load_exchange_csv,
    run_checks,
    summary_line,
)
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, run_direct, write_exchange_csv


@pytest.fixture(scope="module")
def short() -> np.ndarray:
    """50 ms of the default loop: 51 rows."""
    return run_direct(t_end=0.05).exchange


def test_round_trip_is_exact_and_columns_may_come_in_any_order(short: np.ndarray, tmp_path: Path) -> None:
    path = write_exchange_csv(tmp_path / "x.csv", short)
    assert np.array_equal(load_exchange_csv(path), short)
    # another tool's file: columns reversed, one extra column, spaces after the commas
    order = [*reversed(EXCHANGE_COLUMNS), "extra"]
    lines = [", ".join(order)]
    for row in short:
        values = dict(zip(EXCHANGE_COLUMNS, row, strict=True)) | {"extra": 7.0}
        lines.append(",".join(repr(float(values[c])) for c in order))
    other = tmp_path / "other.csv"
    other.write_text("\n".join(lines) + "\n")
    assert np.array_equal(load_exchange_csv(other), short)


def test_blank_lines_are_skipped_not_the_end(short: np.ndarray, tmp_path: Path) -> None:
    path = write_exchange_csv(tmp_path / "x.csv", short)
    lines = path.read_text().splitlines()
    path.write_text("\n".join([*lines[:10], "", *lines[10:]]) + "\n")
    assert np.array_equal(load_exchange_csv(path), short)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("", "{path}: empty file, expected a header row"),
        ("t,q1\n0,1\n", "{path}: missing exchange columns ['q2', 'q1dot'"),
        ("HEADER\n", "{path}: no data rows"),
        ("HEADER\nROW\nx" + ",0" * 22 + "\n", "{path}:3: non-numeric or short row"),
        ("HEADER\nROW\n0,1\n", "{path}:3: non-numeric or short row"),
        ("HEADER\nROW\n" + "inf" + ",0" * 22 + "\n", "{path}: non-finite values"),
    ],
)
def test_malformed_files_name_the_file_and_line(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    row = ",".join("0.5" for _ in EXCHANGE_COLUMNS)
    path.write_text(content.replace("HEADER", ",".join(EXCHANGE_COLUMNS)).replace("ROW", row))
    with pytest.raises(AcceptanceError) as info:
        load_exchange_csv(path)
    assert str(info.value).startswith(message.format(path=path)), str(info.value)


def test_check_result_holds_plain_floats_and_a_bool() -> None:
    r = CheckResult("AC1", "d", (np.float64(0.5), 1), "<= 1", np.bool_(True))
    assert r.values == (0.5, 1.0) and all(type(v) is float for v in r.values)
    assert r.passed is True
    assert CheckResult("AC2", "d", [], "t", 0).passed is False


def test_report_lines_are_exact() -> None:
    results = [
        CheckResult("AC1", "ratio", (0.1, 0.25), "<= 0.40", True, "-"),
        CheckResult("AC10", "margin", (0.29,), ">= 0.30 rad", False, "rad", "j1 low"),
    ]
    assert format_results(results) == (
        "CHECK VERDICT  VALUES       THRESHOLD\n"
        "AC1   PASS     0.1, 0.25 -  <= 0.40\n"
        "      ratio\n"
        "AC10  FAIL     0.29 rad     >= 0.30 rad\n"
        "      margin; j1 low"
    )


def test_checks_print_as_a_table_of_short_lines_with_their_summary() -> None:
    """``print(study.verify())``: a table with the summary under it, no line longer than the table's
    width (a long reason is wrapped under its check), in a notebook too."""
    long = "the run ends at t = 0.1 s after its start; the windows reach 40 s " * 3
    results = CheckResults(
        [
            CheckResult("AC1", "ratio", (math.nan,), "<= 0.40", False, not_applicable=long),
            CheckResult("AC10", "margin", (0.29, 0.5), ">= 0.30 rad", False, "rad"),
        ]
    )
    text = str(results)
    assert text == repr(results) and f"<pre>{html.escape(text)}</pre>" == results._repr_html_()
    lines = text.splitlines()
    assert lines[0].split() == ["CHECK", "VERDICT", "VALUES", "THRESHOLD"]
    assert (
        lines[1].split()[:2] == ["AC1", "N/A"]
        and lines[-1] == "0 passed, 1 failed, 1 N/A of 2: a check fails"
    )
    assert max(len(line) for line in lines) <= TABLE_WIDTH, text
    assert " ".join(" ".join(lines).split()).count("the windows reach 40 s") == 3  # wrapped, not cut
    assert "CheckResult(" not in text
    assert [c.id for c in results if c.failed] == ["AC10"]  # N/A is not a failure


def test_run_checks_refuses_malformed_arrays(short: np.ndarray) -> None:
    with pytest.raises(AcceptanceError, match=r"run A has shape \(1, 23\), expected \(rows >= 2, 23\)"):
        run_checks(short[:1])
    with pytest.raises(AcceptanceError, match=r"run A has shape \(23,\)"):
        run_checks(short[0])
    run_checks(short[:2])  # two rows are enough to evaluate (and fail) every check


def test_ac9_on_a_short_run_is_n_a_unless_an_estimate_leaves_its_range(short: np.ndarray) -> None:
    """AC9's end ratios are specified at t = 40 s: on a shorter run (the estimates still near their
    start, 0.85 of true) the check is N/A with the reason; its range [0.8, 1.2] holds at every t, so a
    short run whose estimate leaves it fails."""
    res = {r.id: r for r in run_checks(short)}
    ac9 = res["AC9"]
    assert ac9.verdict == "N/A" and not ac9.passed, ac9
    assert "end ratios are specified at t = 40 s" in ac9.not_applicable and "ends at t = 0.05 s" in (
        ac9.not_applicable
    ), ac9.not_applicable
    # the end ratios are still reported, and are far from 1 after 50 ms (they start at 0.85): judged as
    # at 40 s, the check would fail (a margin of 0.02 beyond its own 2 % band: no rounding question)
    assert all(abs(v - 1.0) > 0.04 for v in ac9.values), ac9.values
    low = short.copy()
    low[-1, EXCHANGE_COLUMNS.index("pihat1")] *= 0.79 / 0.85  # pihat1 below 0.8 of true at the end
    bad = {r.id: r for r in run_checks(low)}["AC9"]
    assert bad.verdict == "FAIL" and bad.applicable, bad


def test_run_b_must_be_on_run_as_time_grid(short: np.ndarray) -> None:
    b = short.copy()
    b[:, 0] += 0.4e-3  # within half a sample: the same grid
    res = {r.id: r for r in run_checks(short, b)}
    assert res["AC7"].values == (0.0, 0.0) and res["AC7"].detail == ""
    b[:, 0] += 0.2e-3  # 0.6 sample off
    with pytest.raises(AcceptanceError, match="not on run A's time grid"):
        run_checks(short, b)


def test_a_short_run_says_n_a_for_the_checks_that_cannot_apply(short: np.ndarray) -> None:
    """50 ms: the [10, 40) windows are empty, so AC1-AC3 do not apply (NaN values, never passed); AC5
    has no step of S_d; AC7 applies only with run B."""
    res = {r.id: r for r in run_checks(short, short)}
    for ac in ("AC1", "AC2", "AC3"):
        assert not res[ac].passed and all(math.isnan(v) for v in res[ac].values), res[ac]
        assert res[ac].verdict == "N/A" and "the windows reach 40 s" in res[ac].not_applicable, res[ac]
    # AC4 skips 2 s after t = 0: no sample of a 50 ms run is judged (NaN values, as the sweep metric)
    assert not res["AC4"].passed and all(math.isnan(v) for v in res["AC4"].values)
    assert res["AC4"].verdict == "N/A" and "within 2 s of t = 0" in res["AC4"].not_applicable, res["AC4"]
    assert not res["AC5"].passed and all(math.isnan(v) for v in res["AC5"].values)
    assert res["AC5"].verdict == "N/A" and res["AC5"].not_applicable == "S_d has no step in this run"
    assert res["AC7"].passed and res["AC8"].passed and res["AC10"].passed
    without_b = {r.id: r for r in run_checks(short)}
    assert without_b["AC7"].verdict == "N/A" and "no run B" in without_b["AC7"].not_applicable
    # the other checks do not depend on run B (repr: NaN values compare unequal)
    assert all(repr(without_b[k]) == repr(res[k]) for k in res if k != "AC7")


def test_all_passed_counts_n_a_only_when_not_strict() -> None:
    ok = CheckResult("AC1", "d", (0.1,), "t", True)
    na = CheckResult("AC7", "d", (math.nan,), "t", True, not_applicable="no run B")
    bad = CheckResult("AC8", "d", (9.0,), "t", False)
    assert na.passed is None and na.verdict == "N/A"  # the third state, whatever the flag said
    assert not na.failed and bad.failed and not ok.failed
    assert all_passed([ok, na]) and not all_passed([ok, na], strict=True)
    assert not all_passed([ok, na, bad]) and all_passed([ok]) and all_passed([ok], strict=True)
    assert summary_line([ok, na, bad]) == "1 passed, 1 failed, 1 N/A of 3: a check fails"
    strict = summary_line([ok, na], strict=True)
    assert strict.startswith("1 passed, 0 failed, 1 N/A of 2: the full set does not pass"), strict
    assert format_results([na]).splitlines()[1:] == [
        "AC7   N/A      -       t",
        "      d",
        "      not applicable: no run B",
    ]


#: what `softarm verify` prints for each check besides the numbers: description, threshold, unit
#: (docs/model.md: the acceptance checks)
TEXTS = {
    "AC1": ("RMS(q~) on [30,40) / RMS(q~) on [0,10)", "<= 0.40", "-"),
    "AC2": (
        "RMS(q~) over [0,10),[10,20),[20,30),[30,40) strictly decreasing",
        "strictly decreasing",
        "mrad (last window)",
    ),
    "AC3": ("max|q~| on [30,40]", "<= 2.5 mrad", "mrad"),
    "AC4": ("max|S - S_d|/S_d outside [t_s, t_s + 2 s) of every switch and of t = 0", "<= 1 %", "%"),
    "AC5": (
        "time from each S_d step to entering the 5 % band of the step",
        "in [0.50, 0.70] s",
        "s (slowest)",
    ),
    "AC6": ("max|S - S_f| (ideal first-order response from S_init)", "<= 0.05 N m/rad", "N m/rad"),
    "AC7": ("max|q^A - q^B| (run B: constant S_d)", "<= 1e-4 rad", "rad"),
    "AC8": (
        "0.2 bar <= P <= 4.0 bar at all samples (no nu-clamp, no clipping)",
        "[0.2, 4.0] bar",
        "bar (min j1, j2; max j1, j2)",
    ),
    "AC9": (
        "all pihat_j/Pi_j in [0.8, 1.2]; pihat_4/Pi_4, pihat_8/Pi_8 within 2 % at the end",
        "[0.8, 1.2]; end 1 +- 0.02",
        "- (end ratios 4, 8)",
    ),
    "AC10": ("distance of q to the ends of [q_lo, q_hi]", ">= 0.30 rad", "rad"),
}


@pytest.mark.parametrize("run_b", [True, False])
def test_each_check_says_what_it_measures_and_its_threshold(short: np.ndarray, run_b: bool) -> None:
    results = run_checks(short, short if run_b else None)
    assert [r.id for r in results] == list(TEXTS)
    assert {r.id: (r.description, r.threshold, r.unit) for r in results} == TEXTS
