"""The report's figures: candidate beside ours, and their difference (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .sim import Outcome

__all__ = ["closed_loop_figure", "comparison_figure"]

_UNITS = {"q": "rad", "S": "N.m/rad", "P": "Pa", "t": "N.m"}


def _unit(name: str) -> str:
    if name.endswith("dot"):
        return "rad/s"
    if name.startswith("Sd") or name.startswith("S"):
        return "N.m/rad"
    return _UNITS.get(name[0], "")


def comparison_figure(path: Path, ours: Outcome, theirs: Outcome, names: Sequence[str], title: str) -> Path:
    """One row per output: both signals (left) and candidate minus ours (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(ours.data), len(theirs.data))
    t = ours.column("time")[:n]
    fig, axes = plt.subplots(len(names), 2, figsize=(10, 1.7 * len(names) + 0.8), squeeze=False, sharex=True)
    for row, name in zip(axes, names, strict=True):
        a, b = theirs.column(name)[:n], ours.column(name)[:n]
        row[0].plot(t, b, label="ours", lw=1.6)
        row[0].plot(t, a, "--", label="candidate", lw=1.0)
        row[0].set_ylabel(f"{name} [{_unit(name)}]")
        row[1].plot(t, a - b, color="tab:red", lw=1.0)
        row[1].set_ylabel(f"diff [{_unit(name)}]")
    axes[0][0].legend(loc="upper left", bbox_to_anchor=(0.0, 1.45), ncol=2, fontsize=8, frameon=False)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def closed_loop_figure(path: Path, theirs: Outcome, ours: Outcome, title: str) -> Path:
    """Joint angles of both runs and their difference (exchange tables)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(len(theirs.exchange), len(ours.exchange))
    a, b = np.asarray(theirs.exchange)[:n], np.asarray(ours.exchange)[:n]
    fig, axes = plt.subplots(2, 2, figsize=(10, 4.6), sharex=True)
    for j in (0, 1):
        axes[j][0].plot(b[:, 0], b[:, 1 + j], label="ours", lw=1.6)
        axes[j][0].plot(a[:, 0], a[:, 1 + j], "--", label="candidate", lw=1.0)
        axes[j][0].set_ylabel(f"q{j + 1} [rad]")
        axes[j][1].plot(a[:, 0], a[:, 1 + j] - b[:, 1 + j], color="tab:red", lw=1.0)
        axes[j][1].set_ylabel(f"q{j + 1} diff [rad]")
    axes[0][0].legend(loc="upper left", bbox_to_anchor=(0.0, 1.3), ncol=2, fontsize=8, frameon=False)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
