"""The paper's figures (Figs 4-7) and the decoupling figure, drawn from the columns of ``exchange.csv``.

Every function takes a mapping ``column name -> 1-D array`` as read from ``exchange.csv`` and writes one
PNG. Pressures are plotted in bar (1 bar = 1e5 Pa), errors in mrad or µrad. A ``caption`` (scenario, run
and date of the run, :func:`orchestrator.study.runs.figure_caption`) heads each figure; legends sit above
the axes, off the data.

Each line is drawn from the samples the figure can show (:func:`orchestrator.study.decimate.column_extremes`:
per pixel column the first, last, lowest and highest sample), not from all of them: the same picture
from at most four samples per pixel column instead of the 40001 of a 40 s run. For that the x limits
of each axes are set before its lines are added, to what matplotlib's autoscaling gives (the data's
span and a margin of 5 % of it on each side), and each figure is made at the resolution it is saved at.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .decimate import column_extremes

Columns = Mapping[str, np.ndarray]
PA_PER_BAR = 1e5


#: margins around and between the axes [inch]: room for the tick labels and the axis label on the left
#: (tick labels of up to seven characters, e.g. "-0.0005"), the x label below, the caption, the axes
#: title and the legend above (one row, beside the title)
_MARGINS = {"left": 1.05, "right": 0.15, "bottom": 0.55, "top": 0.75, "between_x": 1.05, "between_y": 0.5}
#: the caption's place from the top edge [inch]
_CAPTION_FROM_TOP = 0.12
#: PNG compression: zlib level 1 writes the same pixels as the default level 6 in a third of the time
_PNG = {"compress_level": 1}
#: the resolution the figures are made and saved at [pixels per inch]
_DPI = 110
#: the margin matplotlib's autoscaling leaves on each side of the data (``axes.xmargin``), as a share of
#: the data's span
_X_MARGIN = 0.05


def _figure(
    rows: int,
    cols: int,
    size: tuple[float, float],
    caption: str | None = None,
    *,
    sharex: bool = True,
    between_y: float | None = None,
) -> tuple[Figure, np.ndarray]:
    # a bare Figure (no pyplot): no global figure registry, no display backend needed
    fig = Figure(figsize=size, dpi=_DPI)  # the pixel columns of the lines are those of the saved PNG
    if caption:
        fig.suptitle(caption, y=1.0 - _CAPTION_FROM_TOP / size[1], va="top", fontsize=10)
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=sharex, squeeze=False))
    # a fixed layout instead of tight_layout, which measures every text of the figure first (a third
    # of the time of drawing it): the margins above fit every label these figures have
    width, height = size
    m = dict(_MARGINS)
    if between_y is not None:  # room for an x axis label between two rows
        m["between_y"] = between_y
    axes_w = (width - m["left"] - m["right"] - (cols - 1) * m["between_x"]) / cols
    axes_h = (height - m["bottom"] - m["top"] - (rows - 1) * m["between_y"]) / rows
    fig.subplots_adjust(
        left=m["left"] / width,
        right=1.0 - m["right"] / width,
        bottom=m["bottom"] / height,
        top=1.0 - m["top"] / height,
        wspace=m["between_x"] / axes_w,
        hspace=m["between_y"] / axes_h,
    )
    return fig, axes


def _xlim(ax, x: np.ndarray) -> None:
    """The x limits autoscaling would give ``x`` (its span and :data:`_X_MARGIN` of it on each side),
    set before any line is drawn (:func:`_line` needs them)."""
    x0, x1 = float(x[0]), float(x[-1])
    margin = _X_MARGIN * (x1 - x0)
    ax.set_xlim(x0 - margin, x1 + margin)


def pixel_columns(ax, x: np.ndarray) -> np.ndarray:
    """The pixel column of the saved figure each ``x`` falls in (the axes' x limits set)."""
    points = np.column_stack((x, np.zeros_like(x)))
    return np.floor(ax.transData.transform(points)[:, 0]).astype(np.int64)


def _line(ax, x: np.ndarray, y: np.ndarray, *args, **kwargs) -> None:
    """``ax.plot(x, y, ...)`` through the samples its pixel columns can show (:func:`column_extremes`)."""
    keep = column_extremes(pixel_columns(ax, x), y)
    ax.plot(x[keep], y[keep], *args, **kwargs)


def _title(ax, text: str) -> None:
    # left-aligned, so that the legend fits beside it above the axes; at y = 1 (above the axes, by the
    # title's pad) as matplotlib's automatic place is for axes without tick labels on top, which it
    # would find by measuring the axes' every tick label (about a sixth of the time of a figure)
    ax.set_title(text, loc="left", fontsize=10, y=1.0)


def _legend(ax, ncol: int) -> None:
    """The legend above the axes, right-aligned, in one row: never on the data."""
    ax.legend(
        loc="lower right",
        bbox_to_anchor=(1.0, 1.0),
        ncol=ncol,
        frameon=False,
        fontsize=8,
        borderaxespad=0.1,
        handlelength=1.6,
        columnspacing=1.0,
    )


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, pil_kwargs=_PNG)
    return path


def plot_positions(run: Columns, path: Path, caption: str | None = None) -> Path:
    """Fig 4 (:func:`positions_figure`) written to ``path``."""
    return _save(positions_figure(run, caption), path)


#: the zoom of Fig 4: at most this many seconds on each side of the largest tracking error, and
#: narrowed until the reference moves by at most this many times that error in it (so that the error
#: is a visible share of the zoom's height)
_ZOOM_HALF_WIDTH = 0.5
_ZOOM_ERRORS = 4.0


def _zoom_window(t: np.ndarray, q: np.ndarray, qd: np.ndarray) -> tuple[int, int, int]:
    """``(k, lo, hi)``: the sample of the largest ``|q_d - q|`` and a window ``[lo, hi)`` around it in
    which ``q_d`` spans at most :data:`_ZOOM_ERRORS` times that error (at least 5 samples a side)."""
    error = np.abs(qd - q)
    k = int(np.argmax(error))
    step = float(t[1] - t[0]) if len(t) > 1 else 1.0
    half = max(5, round(_ZOOM_HALF_WIDTH / step))
    while True:
        lo, hi = max(0, k - half), min(len(t), k + half + 1)
        window = qd[lo:hi]
        if half <= 5 or float(window.max() - window.min()) <= _ZOOM_ERRORS * float(error[k]):
            return k, lo, hi
        half = max(5, half * 2 // 3)


def positions_figure(run: Columns, caption: str | None = None) -> Figure:
    """Fig 4: joint angles with their references, the tracking errors [mrad], and a zoom on the angle
    and its reference around the largest tracking error (over the whole run the two lines coincide:
    the errors are milliradians on a swing of tenths of a radian)."""
    t = run["t"]
    fig, axes = _figure(3, 2, (11, 9.4), caption, sharex=False, between_y=0.95)
    for i in (1, 2):
        whole, error, zoom = axes[0, i - 1], axes[1, i - 1], axes[2, i - 1]
        error.sharex(whole)
        q, qd = run[f"q{i}"], run[f"q{i}d"]
        k, lo, hi = _zoom_window(t, q, qd)
        _xlim(whole, t)  # and so of `error`, which shares it
        _line(whole, t, qd, "k--", lw=1.0, label=f"$q_{{d,{i}}}$")
        _line(whole, t, q, lw=1.0, label=f"$q_{i}$")
        whole.axvline(float(t[k]), color="tab:orange", lw=1.0, label="zoom (below)")
        whole.set_ylabel("angle [rad]")
        _title(whole, f"joint {i}: position")
        _legend(whole, 3)
        _line(error, t, 1e3 * (qd - q), lw=0.8)
        error.set_ylabel(r"$\tilde q$ [mrad]")
        error.set_xlabel("t [s]")
        _title(error, f"joint {i}: tracking error")
        error.grid(alpha=0.3)
        zoom.set_xlim(float(t[lo]), float(t[hi - 1]))
        _line(zoom, t[lo:hi], qd[lo:hi], "k--", lw=1.2, label=f"$q_{{d,{i}}}$")
        _line(zoom, t[lo:hi], q[lo:hi], lw=1.2, label=f"$q_{i}$")
        _legend(zoom, 2)
        zoom.set_ylabel("angle [rad]")
        zoom.set_xlabel(f"t [s]; the largest error, {1e3 * abs(qd[k] - q[k]):.3g} mrad, at t = {t[k]:.3g} s")
        _title(zoom, f"joint {i}: zoom on the largest error")
        zoom.grid(alpha=0.3)
    return fig


def plot_stiffness(run: Columns, path: Path, caption: str | None = None) -> Path:
    """Fig 5 (:func:`stiffness_figure`) written to ``path``."""
    return _save(stiffness_figure(run, caption), path)


def stiffness_figure(run: Columns, caption: str | None = None) -> Figure:
    """Fig 5: joint stiffness and its reference [N m/rad]."""
    t = run["t"]
    fig, grid = _figure(1, 2, (11, 4.0), caption)
    axes = grid[0]
    for i in (1, 2):
        _xlim(axes[i - 1], t)
        _line(axes[i - 1], t, run[f"Sd{i}"], "k--", lw=1.0, label=f"$S_{{d,{i}}}$")
        _line(axes[i - 1], t, run[f"S{i}"], lw=1.0, label=f"$S_{i}$")
        axes[i - 1].set_xlabel("t [s]")
        axes[i - 1].set_ylabel("stiffness [N m/rad]")
        _title(axes[i - 1], f"joint {i}: stiffness")
        _legend(axes[i - 1], 2)
        axes[i - 1].grid(alpha=0.3)
    return fig


def plot_pressures(run: Columns, path: Path, caption: str | None = None) -> Path:
    """Fig 6 (:func:`pressures_figure`) written to ``path``."""
    return _save(pressures_figure(run, caption), path)


def pressures_figure(run: Columns, caption: str | None = None) -> Figure:
    """Fig 6: the four muscle pressures [bar]."""
    t = run["t"]
    fig, grid = _figure(1, 2, (11, 4.0), caption)
    axes = grid[0]
    for i in (1, 2):
        _xlim(axes[i - 1], t)
        for side in ("a", "b"):
            _line(axes[i - 1], t, run[f"P{i}{side}"] / PA_PER_BAR, lw=0.9, label=f"$P_{{{i}{side}}}$")
        axes[i - 1].set_xlabel("t [s]")
        axes[i - 1].set_ylabel("pressure [bar]")
        _title(axes[i - 1], f"joint {i}: muscle pressures")
        _legend(axes[i - 1], 2)
        axes[i - 1].grid(alpha=0.3)
    return fig


def plot_estimates(
    run: Columns, path: Path, pi_true: Sequence[float] | None = None, caption: str | None = None
) -> Path:
    """Fig 7 (:func:`estimates_figure`) written to ``path``."""
    return _save(estimates_figure(run, pi_true, caption), path)


def estimates_figure(
    run: Columns, pi_true: Sequence[float] | None = None, caption: str | None = None
) -> Figure:
    """Fig 7: parameter estimates, relative to ``pi_true`` when given (else raw: kg m or N)."""
    t = run["t"]
    fig, grid = _figure(1, 1, (11, 4.4), caption)
    ax = grid[0, 0]
    _xlim(ax, t)
    for j in range(1, 9):
        values = run[f"pihat{j}"]
        _line(
            ax, t, values / pi_true[j - 1] if pi_true is not None else values, lw=0.9, label=rf"$\hat\Pi_{j}$"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\hat\Pi_j / \Pi_j$ [1]" if pi_true is not None else r"$\hat\Pi_j$ [kg m or N]")
    _title(
        ax, "adaptive parameter estimates" + (" relative to their true values" if pi_true is not None else "")
    )
    _legend(ax, 8)
    ax.grid(alpha=0.3)
    return fig


#: below this largest difference [rad] the comparison is drawn in µrad, else in mrad
_MICRO_BELOW = 1e-3
#: a difference smaller than this share of its largest value counts as none, for the time axis
_VISIBLE_SHARE = 0.01


def _difference_unit(largest: float) -> tuple[float, str]:
    """Scale and unit that give readable numbers for a largest difference of ``largest`` rad."""
    return (1e6, "µrad") if largest < _MICRO_BELOW else (1e3, "mrad")


def _visible_span(t: np.ndarray, differences: Sequence[np.ndarray]) -> tuple[float, float]:
    """The time span in which any difference is visible (above 1 % of the largest), with a margin of
    5 % of the run on each side, inside the run; the whole run when nothing differs."""
    size = np.max(np.abs(np.vstack(differences)), axis=0)
    largest = float(size.max(initial=0.0))
    t0, t1 = float(t[0]), float(t[-1])
    if not largest > 0.0:
        return t0, t1
    visible = np.flatnonzero(size > _VISIBLE_SHARE * largest)
    margin = 0.05 * (t1 - t0)
    return max(t0, float(t[visible[0]]) - margin), min(t1, float(t[visible[-1]]) + margin)


def _hidden_note(t: np.ndarray, differences: Sequence[np.ndarray], lo: float, hi: float) -> str:
    """Why the time axis leaves out the start or the end of the run: ``""`` if it shows all of it."""
    size = np.max(np.abs(np.vstack(differences)), axis=0)
    nonzero = np.flatnonzero(size)
    parts = []
    for sign, hidden, edge in (("<", t < lo, lo), (">", t > hi, hi)):
        if not hidden.any():
            continue
        if size[hidden].any():
            why = "the difference stays below 1 % of its largest value there"
        elif sign == "<":  # the last sample at which the runs are still equal
            why = f"runs A and B are equal up to t = {float(t[nonzero[0] - 1]):.4g} s"
        else:
            why = f"runs A and B are equal again from t = {float(t[nonzero[-1] + 1]):.4g} s"
        parts.append(f"t {sign} {edge:.3g} s not shown: {why}")
    return "".join(f"; {p}" for p in parts)


def plot_decoupling(
    run_a: Columns,
    run_b: Columns,
    path: Path,
    title: str = "decoupling: effect of the stiffness steps on position",
    caption: str | None = None,
) -> Path:
    """The figure of :func:`decoupling_figure` written to ``path``."""
    return _save(decoupling_figure(run_a, run_b, title, caption), path)


def decoupling_figure(
    run_a: Columns,
    run_b: Columns,
    title: str = "decoupling: effect of the stiffness steps on position",
    caption: str | None = None,
) -> Figure:
    """Position difference between run A and run B (default: stiffness steps vs constant S_d), in µrad
    or mrad, whichever gives readable numbers, over the time span where the runs differ."""
    n = min(len(run_a["t"]), len(run_b["t"]))
    t = run_a["t"][:n]
    differences = [run_a[f"q{i}"][:n] - run_b[f"q{i}"][:n] for i in (1, 2)]
    largest = max(float(np.max(np.abs(d), initial=0.0)) for d in differences)
    scale, unit = _difference_unit(largest)
    fig, grid = _figure(1, 1, (11, 4.0), caption)
    ax = grid[0, 0]
    lo, hi = _visible_span(t, differences)
    ax.set_xlim(lo, hi)
    for i, difference in zip((1, 2), differences, strict=True):
        _line(ax, t, scale * difference, lw=0.9, label=f"joint {i}")
    ax.set_xlabel("t [s]" + _hidden_note(t, differences, lo, hi))
    ax.set_ylabel(f"$q^A - q^B$ [{unit}]")
    _title(ax, title)
    _legend(ax, 2)
    ax.grid(alpha=0.3)
    return fig


def warm() -> None:
    """Draw a small figure with the fonts, mathtext and legend the figures use, nothing saved: a
    process's first figure loads and parses them (about 0.04 s), so a process that waits for its data
    (a run's process before its job, the parent while the runs step) does it ahead."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig, grid = _figure(1, 1, (2.0, 2.0), "caption")
    ax = grid[0, 0]
    _title(ax, r"$\hat\Pi_1$ $q_{d,1}$ [mrad]")
    ax.plot([0.0, 1.0], [0.0, 1.0], "k--", lw=1.0, label="$S_1$")
    _legend(ax, 1)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    FigureCanvasAgg(fig).draw()


def all_figures(
    run: Columns,
    *,
    pi_true: Sequence[float] | None = None,
    run_b: Columns | None = None,
    comparison: tuple[str, str] = (
        "fig_decoupling.png",
        "decoupling: effect of the stiffness steps on position",
    ),
    caption: str | None = None,
) -> dict[str, Figure]:
    """Figs 4-7 of ``run`` (and ``q^A - q^B`` with ``run_b``) by the file name :func:`draw_all` gives them;
    nothing is written.

    The figures are made at 110 dpi, and their lines hold the samples the pixel columns at that
    resolution can show (:func:`_line`): saved at a higher resolution they keep every extreme, but a
    line's course inside a 110-dpi column is drawn straight."""
    figures = {
        "fig4_positions.png": positions_figure(run, caption),
        "fig5_stiffness.png": stiffness_figure(run, caption),
        "fig6_pressures.png": pressures_figure(run, caption),
        "fig7_estimates.png": estimates_figure(run, pi_true, caption),
    }
    if run_b is not None:
        figures[comparison[0]] = decoupling_figure(run, run_b, comparison[1], caption)
    return figures


def draw_all(
    run: Columns,
    out_dir: Path,
    *,
    pi_true: Sequence[float] | None = None,
    run_b: Columns | None = None,
    comparison: tuple[str, str] = (
        "fig_decoupling.png",
        "decoupling: effect of the stiffness steps on position",
    ),
    caption: str | None = None,
) -> list[Path]:
    """Draw Figs 4-7 of ``run`` into ``out_dir``; with ``run_b``, also ``q^A - q^B`` as ``comparison``
    (file name, title). ``caption`` heads every figure (scenario, run, date)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [
        plot_positions(run, out_dir / "fig4_positions.png", caption),
        plot_stiffness(run, out_dir / "fig5_stiffness.png", caption),
        plot_pressures(run, out_dir / "fig6_pressures.png", caption),
        plot_estimates(run, out_dir / "fig7_estimates.png", pi_true, caption),
    ]
    if run_b is not None:
        paths.append(plot_decoupling(run, run_b, out_dir / comparison[0], comparison[1], caption))
    return paths
