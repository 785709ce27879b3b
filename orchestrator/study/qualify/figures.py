"""The report's figures: candidate beside ours, and their difference (PNG, matplotlib's Agg backend).

Each figure has its title on top, a second line with the state the runs start from (read from our run:
the reference level starts our plant as the default study does, not at rest), the legend in a band of
its own below them, and a heading over each column; the panels are laid out under that band, so no text
covers another.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .sim import Outcome

__all__ = ["closed_loop_figure", "comparison_figure", "start_line"]

_UNITS = {"q": "rad", "S": "N.m/rad", "P": "Pa", "t": "N.m"}
_TITLE_IN = 0.32  # inch: the title line
_START_IN = 0.24  # inch: the line of the initial state
_LEGEND_IN = 0.3  # inch: the legend's band


def _unit(name: str) -> str:
    if name.endswith("dot"):
        return "rad/s"
    if name.startswith("Sd") or name.startswith("S"):
        return "N.m/rad"
    return _UNITS.get(name[0], "")


def start_line(values: dict[str, float]) -> str:
    """``"starts at q(0) = (0.850, 1.340) rad, q̇(0) = (1.257, 0.990) rad/s"`` from the values present
    (``q1``, ``q2``, ``q1dot``, ``q2dot`` at the first sample); "" if none is."""
    parts = []
    for symbol, names, unit in (("q", ("q1", "q2"), "rad"), ("q̇", ("q1dot", "q2dot"), "rad/s")):
        if all(n in values for n in names):
            parts.append(f"{symbol}(0) = ({values[names[0]]:.3f}, {values[names[1]]:.3f}) {unit}")
    return "starts at " + ", ".join(parts) if parts else ""


def _head(fig: Any, title: str, start: str, legend: tuple[list, list]) -> float:
    """Title, start line and legend on top of ``fig``; return the top of the panels (figure fraction)."""
    height = fig.get_size_inches()[1]
    fig.suptitle(title, y=1.0 - 0.06 / height, va="top", fontsize=10)
    top = 1.0 - _TITLE_IN / height
    if start:
        fig.text(0.5, top, start, ha="center", va="top", fontsize=8.5)
        top -= _START_IN / height
    handles, labels = legend
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, top), ncol=len(labels),
               frameon=False, fontsize=8)  # fmt: skip
    return top - _LEGEND_IN / height


def _finish(fig: Any, top: float, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout(rect=(0.0, 0.0, 1.0, top))
    # laid out once: with the layout engine left set, savefig would draw the figure twice, the first
    # time only to lay it out again; zlib level 1 writes the same pixels faster than the default 6
    fig.set_layout_engine(None)
    fig.savefig(path, dpi=80, pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path


def comparison_figure(path: Path, ours: Outcome, theirs: Outcome, names: Sequence[str], title: str) -> Path:
    """One row per output: both signals (left) and candidate minus ours (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(ours.data), len(theirs.data))
    t = ours.column("time")[:n]
    height = 1.7 * len(names) + 0.4 + _TITLE_IN + _START_IN + _LEGEND_IN
    fig, axes = plt.subplots(len(names), 2, figsize=(10, height), squeeze=False, sharex=True)
    for row, name in zip(axes, names, strict=True):
        a, b = theirs.column(name)[:n], ours.column(name)[:n]
        row[0].plot(t, b, label="ours", lw=1.6)
        row[0].plot(t, a, "--", label="candidate", lw=1.0)
        row[0].set_ylabel(f"{name} [{_unit(name)}]")
        row[1].plot(t, a - b, color="tab:red", lw=1.0, label="candidate − ours")
        row[1].set_ylabel(f"diff [{_unit(name)}]")
    axes[0][0].set_title("ours and the candidate", fontsize=9)
    axes[0][1].set_title("candidate − ours", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    first = {c: float(ours.data[0, i]) for i, c in enumerate(ours.columns)} if n else {}
    top = _head(fig, title, start_line(first), axes[0][0].get_legend_handles_labels())
    return _finish(fig, top, path)


def closed_loop_figure(path: Path, theirs: Outcome, ours: Outcome, title: str) -> Path:
    """Joint angles of both runs and their difference (exchange tables)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(theirs.exchange), len(ours.exchange))
    a, b = np.asarray(theirs.exchange)[:n], np.asarray(ours.exchange)[:n]
    fig, axes = plt.subplots(2, 2, figsize=(10, 4.2 + _TITLE_IN + _START_IN + _LEGEND_IN), sharex=True)
    for j in (0, 1):
        axes[j][0].plot(b[:, 0], b[:, 1 + j], label="ours", lw=1.6)
        axes[j][0].plot(a[:, 0], a[:, 1 + j], "--", label="candidate", lw=1.0)
        axes[j][0].set_ylabel(f"q{j + 1} [rad]")
        axes[j][1].plot(a[:, 0], a[:, 1 + j] - b[:, 1 + j], color="tab:red", lw=1.0)
        axes[j][1].set_ylabel(f"q{j + 1} diff [rad]")
    axes[0][0].set_title("ours and the candidate", fontsize=9)
    axes[0][1].set_title("candidate − ours", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    # exchange columns t, q1, q2, q1dot, q2dot: our run's first row is the state both start from
    first = dict(zip(("q1", "q2", "q1dot", "q2dot"), b[0, 1:5], strict=True)) if n else {}
    top = _head(fig, title, start_line(first), axes[0][0].get_legend_handles_labels())
    return _finish(fig, top, path)
