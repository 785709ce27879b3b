"""Acceptance checks AC1-AC10 (docs/model.md), computed from exchange-format arrays (docs/model.md: the
exchange format).

Windows are half-open ``[a, b)`` unless docs/model.md says otherwise (AC3 uses ``[30, 40]``). Sample times
are matched to window bounds with a half-sample tolerance, so a logged ``t`` with rounding noise falls in
the window its index belongs to.
"""

from __future__ import annotations

import csv
import functools
import io
import itertools
import math
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...controller.parameters import ControllerParameters, true_pi_new
from .direct import EXCHANGE_COLUMNS
from .errors import AcceptanceError

__all__ = [
    "AcceptanceError",
    "CheckResult",
    "CheckResults",
    "all_passed",
    "format_results",
    "load_exchange",
    "load_exchange_csv",
    "run_checks",
    "summary_line",
]

_BAR = 1e5  # Pa per bar
AC_SPAN = 40.0  # s: the windows of AC1-AC3 reach t0 + 40 s


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one acceptance check.

    Attributes
    ----------
    id : str
        ``'AC1'`` ... ``'AC10'``.
    description : str
        What is measured.
    values : tuple of float
        The measured value per joint (units as in ``unit``).
    threshold : str
        The pass condition, human readable.
    passed : bool or None
        One of three states: True (passed), False (failed), None (the check does not apply to this
        run, see ``not_applicable``; whatever was given).
    unit : str
        Unit of ``values``.
    detail : str
        Further numbers (window values, ranges).
    not_applicable : str
        Why the check cannot apply to this run ("" when it applies): a run too short for the windows
        of AC1-AC3, no stiffness step for AC5, no run B for AC7.
    """

    id: str
    description: str
    values: tuple[float, ...]
    threshold: str
    passed: bool | None
    unit: str = ""
    detail: str = ""
    not_applicable: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        object.__setattr__(self, "passed", None if self.not_applicable else bool(self.passed))

    @property
    def applicable(self) -> bool:
        """Whether the check applies to the run (see ``not_applicable``)."""
        return not self.not_applicable

    @property
    def failed(self) -> bool:
        """Whether the check applies and failed (``[c for c in checks if c.failed]``: the failures)."""
        return self.passed is False

    @property
    def verdict(self) -> str:
        """``"PASS"``, ``"FAIL"`` or ``"N/A"`` (the check cannot apply to this run)."""
        if self.passed is None:
            return "N/A"
        return "PASS" if self.passed else "FAIL"

    def __str__(self) -> str:
        return format_results([self])


class CheckResults(list):
    """The checks of a run (a list of :class:`CheckResult`) that prints as a table
    (:func:`format_results`) with the summary line under it."""

    def __str__(self) -> str:
        return f"{format_results(self)}\n{summary_line(self)}" if self else "no checks"

    __repr__ = __str__

    def _repr_html_(self) -> str:  # a notebook shows the same table
        from html import escape

        return f"<pre>{escape(str(self))}</pre>"


def load_exchange(path: str | Path) -> np.ndarray:
    """Read an exchange table, ``exchange.npz`` (binary, as ``softarm run`` writes it) or a CSV
    (:func:`load_exchange_csv`), into an array with columns in :data:`EXCHANGE_COLUMNS` order.

    An ``.npz`` in the format of earlier runs (the binary copy of the ``exchange.csv`` beside it) is read
    through that CSV.

    Raises
    ------
    AcceptanceError
        The file cannot be read, misses exchange columns, or holds non-finite entries or no rows.
    """
    from ..errors import OrchestratorError
    from ..results import BINARY_SUFFIX, read_columns

    path = Path(path)
    if path.suffix != BINARY_SUFFIX:
        return load_exchange_csv(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            earlier = "csv_sha256" in archive.files  # a binary copy of the CSV beside it
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise AcceptanceError(f"{path}: cannot be read ({exc})") from exc
    if earlier:
        return load_exchange_csv(path.with_suffix(".csv"))
    try:
        columns, data, _ = read_columns(path)
    except OrchestratorError as exc:
        raise AcceptanceError(str(exc)) from exc
    missing = [c for c in EXCHANGE_COLUMNS if c not in columns]
    if missing:
        raise AcceptanceError(f"{path}: missing exchange columns {missing}")
    if columns != EXCHANGE_COLUMNS:
        data = data[:, [columns.index(c) for c in EXCHANGE_COLUMNS]]
    return _checked(data, path)


def load_exchange_csv(path: str | Path) -> np.ndarray:
    """Read an exchange.csv (docs/model.md: the exchange format) into an array with columns in
    :data:`EXCHANGE_COLUMNS` order.

    Parameters
    ----------
    path : str or Path
        CSV file with a header row naming (at least) every exchange column, in any order.

    Returns
    -------
    numpy.ndarray, shape (rows, 23)

    Raises
    ------
    AcceptanceError
        Missing columns, non-numeric or non-finite entries, no rows.

    Notes
    -----
    A file softarm wrote is read from its binary copy (``exchange.npz``) while the CSV holds the bytes
    the copy was made from (:func:`orchestrator.results.read_binary_copy`); any other file is parsed.
    """
    from ..results import read_binary_copy

    copy = read_binary_copy(path)
    if copy is not None and copy.shape[1] == len(EXCHANGE_COLUMNS):
        return _checked(copy, path)
    with Path(path).open(newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise AcceptanceError(f"{path}: empty file, expected a header row") from None
        missing = [c for c in EXCHANGE_COLUMNS if c not in header]
        if missing:
            raise AcceptanceError(f"{path}: missing exchange columns {missing}")
        idx = [header.index(c) for c in EXCHANGE_COLUMNS]
        body = fh.read()
    rows = _parse_rows_fast(body, len(header), idx)
    if rows is None:  # not the plain layout softarm writes: parse row by row, naming a bad line
        rows = []
        for line_no, row in enumerate(csv.reader(io.StringIO(body, newline="")), start=2):
            if not row:
                continue
            try:
                rows.append([float(row[i]) for i in idx])
            except (ValueError, IndexError):
                raise AcceptanceError(f"{path}:{line_no}: non-numeric or short row") from None
    return _checked(np.array(rows, dtype=float).reshape(-1, len(EXCHANGE_COLUMNS)), path)


def _checked(data: np.ndarray, path: str | Path) -> np.ndarray:
    """``data`` if it has rows and every value is finite."""
    if len(data) == 0:
        raise AcceptanceError(f"{path}: no data rows")
    if not np.all(np.isfinite(data)):
        raise AcceptanceError(f"{path}: non-finite values")
    return data


def _parse_rows_fast(body: str, width: int, idx: list[int]) -> np.ndarray | None:
    """The rows of ``body`` (CSV text after the header) parsed by numpy's C reader, or None.

    Only for the plain layout: every non-empty line holds exactly ``width`` unquoted fields. Anything
    else (quotes, short or long rows, a field ``float`` accepts but numpy does not) makes numpy's
    reader fail and returns None; the caller's row-by-row parser then decides, so both give the same
    values and the same errors.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # numpy's "input contained no data"
        try:
            table = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=float, comments=None)
        except ValueError:
            return None
    if table.size == 0:
        return None
    if table.shape[1] != width:
        return None
    return table[:, idx]


def _window(
    t: np.ndarray, a: float, b: float, T: float, closed: bool = False, ordered: bool = False
) -> np.ndarray | slice:
    """The rows of ``t`` in ``[a, b)`` (``closed``: ``[a, b]``) with half a sample of tolerance: a
    boolean mask, or, for ``ordered`` times (ascending, see :func:`_ordered`), the slice of the same
    rows (found by bisection instead of a pass over every row; indexing with either gives the same
    values in the same order)."""
    eps = 0.5 * T
    if ordered:
        lo = int(np.searchsorted(t, a - eps, "left"))
        hi = int(np.searchsorted(t, b + eps, "right") if closed else np.searchsorted(t, b - eps, "left"))
        return slice(lo, max(lo, hi))
    return (t >= a - eps) & ((t <= b + eps) if closed else (t < b - eps))


def _ordered(t: np.ndarray) -> bool:
    """Whether the times ascend (never decrease; no NaN), as those of a run do."""
    return bool(np.all(t[1:] >= t[:-1]))


def _rms(x: np.ndarray) -> float:
    """RMS of the 1-D ``x``; NaN when empty (the check then fails).

    The sum is taken row after row, as numpy's mean over axis 0 of a row-major ``(rows, 2)`` array
    adds (a running sum: ``np.add.accumulate``), not pairwise as numpy sums one column: the values of
    the checks as specified on those blocks, bit for bit, whatever the table's layout."""
    if not x.size:
        return math.nan
    return float(np.sqrt(np.add.accumulate(x * x)[-1] / x.size))


def _colmax(x: np.ndarray) -> float:
    """Maximum of the 1-D ``x`` (NaN if it holds one); NaN when empty (the check then fails)."""
    return float(np.max(x)) if x.size else math.nan


def _switches(sd: np.ndarray) -> list[int]:
    return [int(i) + 1 for i in np.flatnonzero(sd[1:] != sd[:-1])]


def _steps_of(target: np.ndarray, switches: list[int] | None = None) -> tuple[int, tuple[int, ...], bytes]:
    """The float64 ``target`` as its stretches: its length, the rows where it changes
    (:func:`_switches`; given: those of a longer array it begins, whose switches past its end are
    dropped) and its value (float64 bytes) at the start of each stretch, all that
    :func:`_first_order` reads of it. Small, and a key for :func:`_ideal_response`."""
    edges = tuple(i for i in (_switches(target) if switches is None else switches) if i < target.size)
    return target.size, edges, np.ascontiguousarray(target[[0, *edges]], dtype=np.float64).tobytes()


@functools.lru_cache(maxsize=8)
def _ideal_response(gain: float, start: float, steps: tuple[int, tuple[int, ...], bytes]) -> np.ndarray:
    """:func:`_first_order` of the target given by its stretches (:func:`_steps_of`), remembered: the
    runs of a sweep share their stiffness references, and so their ideal response (read-only: it is
    shared)."""
    out = _stepwise(gain, start, steps)
    out.flags.writeable = False
    return out


def _first_order(gain: float, start: float, target: np.ndarray) -> np.ndarray:
    """``S_f[k+1] = S_f[k] - gain (S_f[k] - target[k])`` from ``S_f[0] = start``: ``len(target) + 1``
    values.

    Each value is computed on Python floats with the same operations in the same order as on the rows
    of arrays (the same bits), without numpy's cost per row. Where the target holds still, the value
    reaches a fixed point once ``gain (S_f - target)`` no longer changes it in floating point: a step
    that returns its own input returns it at every later step of the same target, so the rest of that
    stretch is filled with it (the same bits as stepping on, in a fraction of the time).
    """
    return _stepwise(gain, start, _steps_of(np.asarray(target, dtype=np.float64)))


def _stepwise(gain: float, start: float, steps: tuple[int, tuple[int, ...], bytes]) -> np.ndarray:
    """:func:`_first_order` of the target given by its stretches (:func:`_steps_of`)."""
    size, inner, values = steps
    out = np.empty(size + 1)
    out[0] = value = start
    edges = [0, *inner, size]
    for (a, b), sd in zip(itertools.pairwise(edges), np.frombuffer(values).tolist(), strict=True):
        column = []
        for _ in range(b - a):
            new = value - gain * (value - sd)
            if new == value and math.copysign(1.0, new) == math.copysign(1.0, value):  # bit for bit
                break
            value = new
            column.append(value)
        out[a + 1 : a + 1 + len(column)] = column
        out[a + 1 + len(column) : b + 1] = value
    return out


def run_checks(
    run_a: np.ndarray,
    run_b: np.ndarray | None = None,
    params: ControllerParameters | None = None,
    pi_true: tuple[float, ...] | None = None,
    joint_ranges: tuple[tuple[float, float], tuple[float, float]] | None = None,
    n_nu_clamped: int | None = None,
    n_saturated: int | None = None,
) -> list[CheckResult]:
    """Compute AC1-AC10 (docs/model.md).

    Parameters
    ----------
    run_a : numpy.ndarray, shape (rows, 23)
        Exchange data of run A (default scenario).
    run_b : numpy.ndarray, optional
        Exchange data of run B (constant ``S_d``) for AC7; without it AC7 is not applicable.
    params : ControllerParameters, optional
        Source of ``T``, ``K_s``, ``S_init`` and (default) the joint ranges; default: the values of
        docs/model.md.
    pi_true : tuple of 8 float, optional
        True ``Pi_new`` for AC9; default: the plant's defaults (docs/model.md).
    joint_ranges : ((q_lo, q_hi), (q_lo, q_hi)), optional
        Admissible ranges [rad] for AC10; default from the geometry in ``params``.
    n_nu_clamped, n_saturated : int, optional
        Controller counters for AC8, if known (the pressure band already excludes clamp and clipping).

    Returns
    -------
    list of CheckResult
        AC1 ... AC10 in order. A check that cannot apply says why in ``not_applicable``: AC1-AC3 on a
        run that ends before ``t0 + 40 s``, AC4 on a run with no sample outside its 2 s settling
        windows, AC9 on such a run unless an estimate leaves [0.8, 1.2] (its
        end ratios are specified at 40 s), AC5 on a run without a step of ``S_d``, AC7 without run B.

    Raises
    ------
    AcceptanceError
        Malformed arrays, or run B not on the same time grid as run A.
    """
    cp = ControllerParameters() if params is None else params
    pt = np.asarray(true_pi_new() if pi_true is None else pi_true, dtype=float)
    ranges = joint_ranges or ((cp.joint1.q_lo, cp.joint1.q_hi), (cp.joint2.q_lo, cp.joint2.q_hi))
    a = np.asarray(run_a, dtype=float)
    if a.ndim != 2 or a.shape[1] != len(EXCHANGE_COLUMNS) or a.shape[0] < 2:
        raise AcceptanceError(f"run A has shape {a.shape}, expected (rows >= 2, {len(EXCHANGE_COLUMNS)})")
    T = cp.T
    t = a[:, 0]
    t0, t1 = float(t[0]), float(t[-1])
    # per column (views of ``a``: contiguous in a column-major table, as a sweep's is), with the
    # operations numpy applies to each column of the row-major (rows, 2) blocks these checks are
    # specified on (:func:`_rms`): the values do not depend on the table's memory layout
    col = {name: a[:, j] for j, name in enumerate(EXCHANGE_COLUMNS)}
    q = (col["q1"], col["q2"])
    qt = (col["q1d"] - q[0], col["q2d"] - q[1])
    S = (col["S1"], col["S2"])
    Sd = (col["Sd1"], col["Sd2"])
    P = tuple(col[name] for name in ("P1a", "P1b", "P2a", "P2b"))
    ratio = [col[f"pihat{j + 1}"] / pt[j] for j in range(len(pt))]
    results: list[CheckResult] = []
    # half a sample of tolerance: a run to t0 + 40 s whose last logged time has rounding noise is long enough
    short = (
        f"the run ends at t = {t1 - t0:g} s after its start; the windows reach {AC_SPAN:g} s"
        if t1 < t0 + AC_SPAN - 0.5 * T
        else ""
    )

    # AC1 / AC2: windowed RMS of the tracking error.
    edges = [t0 + 10.0 * i for i in range(5)]
    ordered = _ordered(t)
    windows = [_window(t, edges[i], edges[i + 1], T, ordered=ordered) for i in range(4)]
    rms = np.array([[_rms(x[w]) for x in qt] for w in windows])
    r1 = rms[3] / rms[0]
    results.append(
        CheckResult(
            "AC1",
            "RMS(q~) on [30,40) / RMS(q~) on [0,10)",
            tuple(r1),
            "<= 0.40",
            bool(np.all(r1 <= 0.40)),
            "-",
            not_applicable=short,
        )
    )
    dec = [bool(np.all(np.diff(rms[:, i]) < 0.0)) for i in range(2)]
    results.append(
        CheckResult(
            "AC2",
            "RMS(q~) over [0,10),[10,20),[20,30),[30,40) strictly decreasing",
            tuple(float(v) for v in rms[3] * 1e3),
            "strictly decreasing",
            all(dec),
            "mrad (last window)",
            "; ".join(
                f"j{i + 1}: " + ", ".join(f"{v * 1e3:.3g}" for v in rms[:, i]) + " mrad" for i in range(2)
            ),
            not_applicable=short,
        )
    )

    # AC3: max tracking error on [30, 40].
    w3 = _window(t, t0 + 30.0, t0 + 40.0, T, closed=True, ordered=ordered)
    m3 = np.array([_colmax(np.abs(x[w3])) for x in qt])
    results.append(
        CheckResult(
            "AC3",
            "max|q~| on [30,40]",
            tuple(m3 * 1e3),
            "<= 2.5 mrad",
            bool(np.all(m3 <= 2.5e-3)),
            "mrad",
            not_applicable=short,
        )
    )

    # AC4: relative stiffness error outside [t_s, t_s + 2 s) of every switch and of t = 0.
    switches = [_switches(sd) for sd in Sd]
    sw_idx = sorted({0, *switches[0], *switches[1]})
    keep = np.ones(len(t), dtype=bool)
    for i in sw_idx:
        keep[_window(t, float(t[i]), float(t[i]) + 2.0, T, ordered=ordered)] = False
    # elementwise over every row, then the rows kept: the same values as on the rows kept alone
    e4 = np.array([_colmax((np.abs(s - sd) / sd)[keep]) for s, sd in zip(S, Sd, strict=True)])
    results.append(
        CheckResult(
            "AC4",
            "max|S - S_d|/S_d outside [t_s, t_s + 2 s) of every switch and of t = 0",
            tuple(e4 * 100.0),
            "<= 1 %",
            bool(np.all(e4 <= 0.01)),
            "%",
            f"switch times {[round(float(t[i]), 9) for i in sw_idx[1:]]} s",
            not_applicable=""
            if keep.any()
            else "every sample lies within 2 s of t = 0 or of a switch of S_d (the settling AC4 skips)",
        )
    )

    # AC5: time from each S_d step to entering the 5 % band of the step.
    times: list[list[float]] = [[], []]
    for j in range(2):
        idx = switches[j]
        for n_sw, i in enumerate(idx):
            stop = idx[n_sw + 1] if n_sw + 1 < len(idx) else len(t)
            new, old = Sd[j][i], Sd[j][i - 1]
            inside = np.flatnonzero(np.abs(S[j][i:stop] - new) <= 0.05 * abs(new - old))
            times[j].append(float(t[i + inside[0]] - t[i]) if inside.size else math.inf)
    flat5 = times[0] + times[1]
    results.append(
        CheckResult(
            "AC5",
            "time from each S_d step to entering the 5 % band of the step",
            tuple(max(v) if v else math.nan for v in times),
            "in [0.50, 0.70] s",
            bool(flat5) and all(0.50 <= v <= 0.70 for v in flat5),
            "s (slowest)",
            "; ".join(f"j{j + 1}: " + ", ".join(f"{v:.4f}" for v in times[j]) for j in range(2)),
            not_applicable="" if flat5 else "S_d has no step in this run",
        )
    )

    # AC6: distance to the ideal discrete first-order response.
    ks = np.asarray(cp.K_s)
    start = np.empty(2)
    start[:] = cp.S_init
    e6 = np.empty(2)
    for j in range(2):
        target = Sd[j][:-1]
        ideal = _ideal_response(float(T * ks[j]), float(start[j]), _steps_of(target, switches[j]))
        e6[j] = np.max(np.abs(S[j] - ideal))
    results.append(
        CheckResult(
            "AC6",
            "max|S - S_f| (ideal first-order response from S_init)",
            tuple(e6),
            "<= 0.05 N m/rad",
            bool(np.all(e6 <= 0.05)),
            "N m/rad",
        )
    )

    # AC7: stiffness steps do not move the joints (run A vs run B).
    if run_b is None:
        results.append(
            CheckResult(
                "AC7",
                "max|q^A - q^B| (run B: constant S_d)",
                (math.nan, math.nan),
                "<= 1e-4 rad",
                False,
                "rad",
                not_applicable="no run B (the constant-stiffness run) beside this run",
            )
        )
    else:
        b = np.asarray(run_b, dtype=float)
        if b.shape != a.shape or np.max(np.abs(b[:, 0] - t)) > 0.5 * T:
            raise AcceptanceError(f"run B (shape {b.shape}) is not on run A's time grid (shape {a.shape})")
        qb = (b[:, EXCHANGE_COLUMNS.index("q1")], b[:, EXCHANGE_COLUMNS.index("q2")])
        e7 = np.array([np.max(np.abs(qa - qo)) for qa, qo in zip(q, qb, strict=True)])
        results.append(
            CheckResult(
                "AC7",
                "max|q^A - q^B| (run B: constant S_d)",
                tuple(e7),
                "<= 1e-4 rad",
                bool(np.all(e7 <= 1e-4)),
                "rad",
            )
        )

    # AC8: physical pressures.
    pj = [P[0:2], P[2:4]]
    pmin = tuple(float(np.minimum(*(p.min() for p in pair))) / _BAR for pair in pj)
    pmax = tuple(float(np.maximum(*(p.max() for p in pair))) / _BAR for pair in pj)
    ok8 = min(pmin) >= 0.2 and max(pmax) <= 4.0 and not n_nu_clamped and not n_saturated
    counters = "" if n_nu_clamped is None else f"; {n_nu_clamped} clamped, {n_saturated} clipped"
    results.append(
        CheckResult(
            "AC8",
            "0.2 bar <= P <= 4.0 bar at all samples (no nu-clamp, no clipping)",
            pmin + pmax,
            "[0.2, 4.0] bar",
            ok8,
            "bar (min j1, j2; max j1, j2)",
            f"range {min(pmin):.3f} .. {max(pmax):.3f} bar{counters}",
        )
    )

    # AC9: parameter estimates.
    lo, hi = float(np.min([r.min() for r in ratio])), float(np.max([r.max() for r in ratio]))
    g4, g8 = float(ratio[3][-1]), float(ratio[7][-1])
    in_range = lo >= 0.8 and hi <= 1.2
    ok9 = in_range and abs(g4 - 1.0) <= 0.02 and abs(g8 - 1.0) <= 0.02
    # the end ratios are specified at t0 + 40 s (the estimates start at 0.85 and converge over the run):
    # on a shorter run only the range applies, so a range violation still fails and the rest is N/A
    end_na = (
        f"the end ratios are specified at t = {AC_SPAN:g} s after the start; the run ends at t = "
        f"{t1 - t0:g} s (the range [0.8, 1.2] holds on it)"
        if short and in_range
        else ""
    )
    results.append(
        CheckResult(
            "AC9",
            "all pihat_j/Pi_j in [0.8, 1.2]; pihat_4/Pi_4, pihat_8/Pi_8 within 2 % at the end",
            (g4, g8),
            "[0.8, 1.2]; end 1 +- 0.02",
            ok9,
            "- (end ratios 4, 8)",
            f"range [{lo:.4f}, {hi:.4f}] at all t; end t = {t1:g} s",
            not_applicable=end_na,
        )
    )

    # AC10: model validity (margin to the joint range).
    marg = tuple(float(min(np.min(q[i] - ranges[i][0]), np.min(ranges[i][1] - q[i]))) for i in range(2))
    results.append(
        CheckResult(
            "AC10", "distance of q to the ends of [q_lo, q_hi]", marg, ">= 0.30 rad", min(marg) >= 0.30, "rad"
        )
    )
    return CheckResults(results)


def all_passed(results: list[CheckResult], strict: bool = False) -> bool:
    """Whether every applicable check passed (``strict``: every check applied and passed).

    Parameters
    ----------
    results : list of CheckResult
        The checks, e.g. from :func:`run_checks`.
    strict : bool
        Demand the full set: a check that does not apply counts as failed.
    """
    return all(r.passed is True or (not strict and r.passed is None) for r in results)


#: the width of the table :func:`format_results` prints, and of its values column [characters]
TABLE_WIDTH = 100
_VALUES_WIDTH = 32


def format_results(results: list[CheckResult], width: int = TABLE_WIDTH) -> str:
    """The checks as a table of lines at most ``width`` characters long: a header, then per check a line
    with its id, verdict (PASS, FAIL, N/A), per-joint values and threshold, and under it what it
    measures and its details, wrapped. A check that does not apply says why instead of its values.
    """
    import textwrap

    values = {id(r): f"{', '.join(f'{v:.4g}' for v in r.values)} {r.unit}".strip() for r in results}
    measured = [values[id(r)] for r in results if r.applicable]
    left = max([len("VALUES"), *(len(v) for v in measured)]) if measured else len("VALUES")
    left = min(left, _VALUES_WIDTH)  # a longer one pushes its threshold to the right
    indent = " " * 6  # what a check measures, and why it does not apply: under its verdict
    lines = [f"{'CHECK':<6}{'VERDICT':<9}{'VALUES':<{left}}  THRESHOLD"]
    for r in results:
        if r.applicable:
            shown, texts = values[id(r)], [f"{r.description}; {r.detail}" if r.detail else r.description]
        else:
            shown, texts = "-", [r.description, f"not applicable: {r.not_applicable}"]
        lines.append(f"{r.id:<6}{r.verdict:<9}{shown:<{left}}  {r.threshold}".rstrip())
        for text in texts:
            lines += textwrap.wrap(text, width, initial_indent=indent, subsequent_indent=indent + "  ")
    return "\n".join(lines)


def summary_line(results: list[CheckResult], strict: bool = False) -> str:
    """How many checks passed, failed and did not apply, and the verdict (``strict``: N/A fails).

    Parameters
    ----------
    results : list of CheckResult
        The checks.
    strict : bool
        As for :func:`all_passed`.
    """
    passed = sum(r.passed is True for r in results)
    na = sum(r.passed is None for r in results)
    failed = sum(r.passed is False for r in results)
    verdict = "all applicable checks pass" if all_passed(results) else "a check fails"
    if strict:
        verdict = "the full set passes" if all_passed(results, strict=True) else "the full set does not pass"
        verdict += " (--strict: N/A counts as a failure)"
    return f"{passed} passed, {failed} failed, {na} N/A of {len(results)}: {verdict}"
