"""Which samples of a line a figure needs: per pixel column the first, the last, the lowest and the
highest (min/max decimation).

A line drawn through these samples covers, in every pixel column, the same vertical span as the line
through all samples (the lowest and the highest sample of the column are kept, so no peak is lost), and
it enters and leaves each column at the same points (the first and the last sample are kept): at the
figure's resolution the two look the same. A 40 s run at 1 ms has 40001 samples; a figure axis is about
500 to 1100 pixels wide, so at most four samples per pixel column are drawn.
"""

from __future__ import annotations

import numpy as np

__all__ = ["column_extremes"]


def column_extremes(columns: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the samples to draw: in each run of equal ``columns`` its first and last sample and
    the first of its lowest and of its highest ``y``, in ascending order.

    Parameters
    ----------
    columns : numpy.ndarray of int, shape (n,)
        The pixel column each sample falls in (non-decreasing where the samples' x is, as a time axis).
    y : numpy.ndarray, shape (n,)
        The values.

    Returns
    -------
    numpy.ndarray of int
        Sorted indices into ``y``; all of them (``arange(n)``) when ``y`` holds a NaN, whose gap in the
        line a decimation could move.
    """
    y = np.asarray(y)
    n = len(y)
    if n < 5 or np.isnan(y).any():
        return np.arange(n)
    columns = np.asarray(columns)
    starts = np.flatnonzero(np.concatenate(([True], columns[1:] != columns[:-1])))
    ends = np.concatenate((starts[1:], [n])) - 1
    segment = np.repeat(np.arange(len(starts)), np.diff(np.concatenate((starts, [n]))))
    keep = [starts, ends]
    for extreme in (np.minimum, np.maximum):
        value = extreme.reduceat(y, starts)
        where = np.flatnonzero(y == value[segment])  # each segment holds its extreme at least once
        first = np.concatenate(([True], segment[where][1:] != segment[where][:-1]))
        keep.append(where[first])
    return np.unique(np.concatenate(keep))
