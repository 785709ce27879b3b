"""The paper's figures (Figs 4-7) and the decoupling figure, drawn from exchange-format columns (SPEC S10.2).

Every function takes a mapping ``column name -> 1-D array`` as read from ``exchange.csv`` and writes one
PNG. Pressures are plotted in bar (1 bar = 1e5 Pa), errors in mrad or µrad.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

Columns = Mapping[str, np.ndarray]
PA_PER_BAR = 1e5


#: margins around and between the axes [inch]: room for the tick labels and the axis label on the left
#: (tick labels of up to seven characters, e.g. "-0.0005"), the x label below, the title above
_MARGINS = {"left": 1.05, "right": 0.15, "bottom": 0.55, "top": 0.35, "between_x": 1.05, "between_y": 0.45}
#: PNG compression: zlib level 1 writes the same pixels as the default level 6 in a third of the time
_PNG = {"compress_level": 1}


def _figure(rows: int, cols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    # a bare Figure (no pyplot): no global figure registry, no display backend needed
    fig = Figure(figsize=size)
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=True, squeeze=False))
    # a fixed layout instead of tight_layout, which measures every text of the figure first (a third
    # of the time of drawing it): the margins above fit every label these figures have
    width, height = size
    m = _MARGINS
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


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110, pil_kwargs=_PNG)
    return path


def plot_positions(run: Columns, path: Path) -> Path:
    """Fig 4 (:func:`positions_figure`) written to ``path``."""
    return _save(positions_figure(run), path)


def positions_figure(run: Columns) -> Figure:
    """Fig 4: joint angles with their references, and the tracking errors [mrad]."""
    t = run["t"]
    fig, axes = _figure(2, 2, (11, 6))
    for i in (1, 2):
        q, qd = run[f"q{i}"], run[f"q{i}d"]
        axes[0, i - 1].plot(t, qd, "k--", lw=1.0, label=f"$q_{{d,{i}}}$")
        axes[0, i - 1].plot(t, q, lw=1.0, label=f"$q_{i}$")
        axes[0, i - 1].set_ylabel("angle [rad]")
        axes[0, i - 1].set_title(f"joint {i}: position")
        axes[0, i - 1].legend(loc="upper right")
        axes[1, i - 1].plot(t, 1e3 * (qd - q), lw=0.8)
        axes[1, i - 1].set_ylabel(r"$\tilde q$ [mrad]")
        axes[1, i - 1].set_xlabel("t [s]")
        axes[1, i - 1].set_title(f"joint {i}: tracking error")
        axes[1, i - 1].grid(alpha=0.3)
    return fig


def plot_stiffness(run: Columns, path: Path) -> Path:
    """Fig 5 (:func:`stiffness_figure`) written to ``path``."""
    return _save(stiffness_figure(run), path)


def stiffness_figure(run: Columns) -> Figure:
    """Fig 5: joint stiffness and its reference [N m/rad]."""
    t = run["t"]
    fig, grid = _figure(1, 2, (11, 3.6))
    axes = grid[0]
    for i in (1, 2):
        axes[i - 1].plot(t, run[f"Sd{i}"], "k--", lw=1.0, label=f"$S_{{d,{i}}}$")
        axes[i - 1].plot(t, run[f"S{i}"], lw=1.0, label=f"$S_{i}$")
        axes[i - 1].set_xlabel("t [s]")
        axes[i - 1].set_ylabel("stiffness [N m/rad]")
        axes[i - 1].set_title(f"joint {i}: stiffness")
        axes[i - 1].legend(loc="upper right")
        axes[i - 1].grid(alpha=0.3)
    return fig


def plot_pressures(run: Columns, path: Path) -> Path:
    """Fig 6 (:func:`pressures_figure`) written to ``path``."""
    return _save(pressures_figure(run), path)


def pressures_figure(run: Columns) -> Figure:
    """Fig 6: the four muscle pressures [bar]."""
    t = run["t"]
    fig, grid = _figure(1, 2, (11, 3.6))
    axes = grid[0]
    for i in (1, 2):
        for side in ("a", "b"):
            axes[i - 1].plot(t, run[f"P{i}{side}"] / PA_PER_BAR, lw=0.9, label=f"$P_{{{i}{side}}}$")
        axes[i - 1].set_xlabel("t [s]")
        axes[i - 1].set_ylabel("pressure [bar]")
        axes[i - 1].set_title(f"joint {i}: muscle pressures")
        axes[i - 1].legend(loc="upper right")
        axes[i - 1].grid(alpha=0.3)
    return fig


def plot_estimates(run: Columns, path: Path, pi_true: Sequence[float] | None = None) -> Path:
    """Fig 7 (:func:`estimates_figure`) written to ``path``."""
    return _save(estimates_figure(run, pi_true), path)


def estimates_figure(run: Columns, pi_true: Sequence[float] | None = None) -> Figure:
    """Fig 7: parameter estimates, relative to ``pi_true`` when given (else raw, S5.3 units)."""
    t = run["t"]
    fig, grid = _figure(1, 1, (11, 4))
    ax = grid[0, 0]
    for j in range(1, 9):
        values = run[f"pihat{j}"]
        ax.plot(
            t, values / pi_true[j - 1] if pi_true is not None else values, lw=0.9, label=rf"$\hat\Pi_{j}$"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$\hat\Pi_j / \Pi_j$" if pi_true is not None else r"$\hat\Pi_j$")
    ax.set_title("adaptive parameter estimates")
    ax.legend(ncol=4, loc="lower right")
    ax.grid(alpha=0.3)
    return fig


def plot_decoupling(
    run_a: Columns,
    run_b: Columns,
    path: Path,
    title: str = "decoupling: effect of the stiffness steps on position",
) -> Path:
    """The figure of :func:`decoupling_figure` written to ``path``."""
    return _save(decoupling_figure(run_a, run_b, title), path)


def decoupling_figure(
    run_a: Columns, run_b: Columns, title: str = "decoupling: effect of the stiffness steps on position"
) -> Figure:
    """Position difference between run A and run B [µrad] (default: stiffness steps vs constant S_d)."""
    n = min(len(run_a["t"]), len(run_b["t"]))
    t = run_a["t"][:n]
    fig, grid = _figure(1, 1, (11, 3.6))
    ax = grid[0, 0]
    for i in (1, 2):
        ax.plot(t, 1e6 * (run_a[f"q{i}"][:n] - run_b[f"q{i}"][:n]), lw=0.9, label=f"joint {i}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$q^A - q^B$ [µrad]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    return fig


def all_figures(
    run: Columns,
    *,
    pi_true: Sequence[float] | None = None,
    run_b: Columns | None = None,
    comparison: tuple[str, str] = (
        "fig_decoupling.png",
        "decoupling: effect of the stiffness steps on position",
    ),
) -> dict[str, Figure]:
    """Figs 4-7 of ``run`` (and ``q^A - q^B`` with ``run_b``) by the file name :func:`draw_all` gives them;
    nothing is written."""
    figures = {
        "fig4_positions.png": positions_figure(run),
        "fig5_stiffness.png": stiffness_figure(run),
        "fig6_pressures.png": pressures_figure(run),
        "fig7_estimates.png": estimates_figure(run, pi_true),
    }
    if run_b is not None:
        figures[comparison[0]] = decoupling_figure(run, run_b, comparison[1])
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
) -> list[Path]:
    """Draw Figs 4-7 of ``run`` into ``out_dir``; with ``run_b``, also ``q^A - q^B`` as ``comparison``
    (file name, title)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [
        plot_positions(run, out_dir / "fig4_positions.png"),
        plot_stiffness(run, out_dir / "fig5_stiffness.png"),
        plot_pressures(run, out_dir / "fig6_pressures.png"),
        plot_estimates(run, out_dir / "fig7_estimates.png", pi_true),
    ]
    if run_b is not None:
        paths.append(plot_decoupling(run, run_b, out_dir / comparison[0], comparison[1]))
    return paths
