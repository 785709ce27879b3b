"""The figures' min/max decimation (``orchestrator.study.decimate``) keeps every extreme: in each pixel
column of the saved figure, the lowest and the highest value of the line drawn equal those of all the
samples, and so do the first and the last (an identity, compared exactly).

Checked on the pure function and on the lines of every figure as drawn (``figures.all_figures``), with
data that has single-sample peaks in both directions (a decimation that thins by a fixed stride would
lose them).
"""

from __future__ import annotations

import numpy as np
import pytest
from softarm.controller.parameters import true_pi_new
from softarm.orchestrator.study import figures
from softarm.orchestrator.study.decimate import column_extremes
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS


def _per_column(columns: np.ndarray, y: np.ndarray) -> dict[int, tuple[float, float, float, float]]:
    """Per pixel column: min, max, first and last value (a plain loop, independent of the decimation)."""
    out: dict[int, list[float]] = {}
    for c, v in zip(columns.tolist(), y.tolist(), strict=True):
        if c not in out:
            out[c] = [v, v, v, v]
        else:
            entry = out[c]
            entry[0], entry[1], entry[3] = min(entry[0], v), max(entry[1], v), v
    return {c: tuple(v) for c, v in out.items()}


def _spiky(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y = np.cumsum(rng.standard_normal(n)) * 1e-3
    spikes = rng.choice(n, size=40, replace=False)
    y[spikes] += rng.choice([-1.0, 1.0], size=40) * rng.uniform(0.5, 5.0, size=40)  # one sample each
    return y


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("width", [37, 481, 1078])
def test_every_extreme_of_each_column_is_kept(seed: int, width: int) -> None:
    n = 40001
    t = np.arange(n) * 1e-3
    columns = np.floor(t / t[-1] * (width - 1e-9)).astype(np.int64)
    y = _spiky(n, seed)
    keep = column_extremes(columns, y)
    assert np.all(np.diff(keep) > 0)  # in time order, none twice
    assert len(keep) <= 4 * width
    # identity: the same floats, not approximately
    assert _per_column(columns[keep], y[keep]) == _per_column(columns, y)


def test_a_line_with_nan_is_drawn_whole() -> None:
    y = _spiky(1000, 3)
    y[500] = np.nan  # a gap in the line: decimating could move it
    assert np.array_equal(column_extremes(np.arange(1000) // 10, y), np.arange(1000))


def _run(n: int = 40001) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    run = {name: _spiky(n, j) for j, name in enumerate(EXCHANGE_COLUMNS)}
    run["t"] = t
    run["P1a"] = 3e5 + 1e5 * run["P1a"]
    return run


def test_every_figure_line_keeps_the_extremes_of_its_pixel_columns() -> None:
    """Each line of each figure against the full data it was drawn from (the line's own x values
    locate those samples in the run): per pixel column of the saved figure, the same min, max, first
    and last value."""
    run, run_b = _run(), _run()
    run_b["q1"] = run["q1"] + 1e-4 * np.sin(run["t"])  # a visible difference for the comparison figure
    drawn = figures.all_figures(run, pi_true=true_pi_new(), run_b=run_b, caption="test")
    t = run["t"]
    checked = 0
    for fig in drawn.values():
        for ax in fig.axes:
            for line in ax.lines:
                x, y = (np.asarray(v, dtype=float) for v in line.get_data())
                if len(x) <= 2:  # axvline: a marker, not data
                    continue
                lo, hi = np.searchsorted(t, x[0]), np.searchsorted(t, x[-1]) + 1
                full_t = t[lo:hi]
                index = np.searchsorted(full_t, x)
                assert np.array_equal(full_t[index], x)  # the line's samples are samples of the run
                full_y = _full_values(run, run_b, y, index, lo, hi)
                assert full_y is not None, (ax.get_title(), line.get_label())
                columns = figures.pixel_columns(ax, full_t)
                assert len(x) < len(full_t) or len(full_t) < 4 * len(set(columns.tolist()))
                assert _per_column(columns[index], y) == _per_column(columns, full_y)
                checked += 1
    assert checked >= 20  # Figs 4-7 and the comparison: every data line was found and compared


def _full_values(run, run_b, y, index, lo, hi) -> np.ndarray | None:
    """The full series the drawn ``y`` was taken from, as the figure scaled it (None: not found)."""
    candidates = []
    for name in EXCHANGE_COLUMNS:
        v = run[name][lo:hi]
        candidates += [v, v / figures.PA_PER_BAR]
    for i in (1, 2):
        q, qd = run[f"q{i}"][lo:hi], run[f"q{i}d"][lo:hi]
        candidates += [1e3 * (qd - q)]
        d = run[f"q{i}"][lo:hi] - run_b[f"q{i}"][lo:hi]
        candidates += [1e3 * d, 1e6 * d]
    pi = true_pi_new()
    candidates += [run[f"pihat{j}"][lo:hi] / pi[j - 1] for j in range(1, 9)]
    for full in candidates:
        if np.array_equal(full[index], y):
            return full
    return None
