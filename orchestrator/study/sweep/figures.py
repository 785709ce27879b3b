"""Figures of a sweep, drawn from its result table.

* ``fig_metrics_<parameter>.png``: each metric against that varied parameter (lines for a 1-D grid,
  scatter otherwise; one colour per value of a second grid axis, e.g. the stiffness source);
* ``fig_heatmap_<metric>.png``: the metric over a 2-D grid (grid-only sweeps, per main metric);
* ``fig_histograms.png``: histograms of the metrics (sweeps with random draws);
* ``fig_failures.png``: which samples failed and why (sample id against the error, or "no failure").
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
from softarm.orchestrator.study.sweep.description import SweepSpec

__all__ = ["draw_sweep_figures"]

_MAX_PANELS = 12  # metrics drawn per figure (the first ones of the kept list, verdicts last)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_")


def _plotted_metrics(spec: SweepSpec, frame: Any) -> list[str]:
    continuous = [m for m in spec.metrics if not m.startswith("AC")]
    numeric = [m for m in continuous if np.isfinite(frame[m].to_numpy(dtype=float)).any()]
    return numeric[:_MAX_PANELS]


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 3)
    return math.ceil(n / cols), cols


def draw_sweep_figures(frame: Any, spec: SweepSpec, out_dir: Path) -> list[Path]:
    """Draw every figure of a sweep into ``out_dir``; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    ok = frame[frame["status"] == "ok"]
    metrics = _plotted_metrics(spec, frame)
    numeric_params = [p for p in spec.parameters if frame[p].map(lambda v: isinstance(v, int | float)).all()]
    categorical = [p for p in spec.grid if p not in numeric_params or len(spec.grid[p]) <= 4]
    for param in spec.parameters:
        if not metrics or param not in numeric_params:
            continue
        others = [a for a in spec.grid if a != param]
        if len(others) == 1 and len(spec.grid[others[0]]) <= 8:
            group = others[0]  # one line (or colour) per value of the other axis
        else:
            group = next((c for c in categorical if c != param), None)
        lines = param in spec.grid and not spec.draws and (not others or group == others[0])
        rows, cols = _grid(len(metrics))
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            sets = [(None, ok)] if group is None else [(v, ok[ok[group] == v]) for v in spec.grid[group]]
            for value, sub in sets:
                x, y = sub[param].to_numpy(dtype=float), sub[metric].to_numpy(dtype=float)
                label = None if group is None else f"{group.split('.')[-1]} = {value}"
                if lines and len(others) <= 1:
                    order = np.argsort(x, kind="stable")
                    ax.plot(x[order], y[order], "o-", ms=3, label=label)
                else:
                    ax.scatter(x, y, s=8, alpha=0.7, label=label)
            ax.set_xlabel(param)
            ax.set_title(metric, fontsize=9)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        if group is not None:
            axes.flat[0].legend(fontsize=7)
        fig.suptitle(f"{spec.source}: metrics against {param} ({len(ok)} ok of {len(frame)} samples)")
        fig.tight_layout()
        path = out_dir / f"fig_metrics_{_safe(param)}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)

    grid_numeric = [p for p in spec.grid if p in numeric_params]
    if len(spec.grid) == 2 and len(grid_numeric) == 2 and not spec.draws:
        px, py = grid_numeric
        xs, ys = list(spec.grid[px]), list(spec.grid[py])
        for metric in metrics[:6]:
            z = np.full((len(ys), len(xs)), np.nan)
            for _, r in frame.iterrows():
                z[ys.index(r[py]), xs.index(r[px])] = r[metric] if r["status"] == "ok" else np.nan
            fig, ax = plt.subplots(figsize=(5.5, 4.2))
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
            for (i, j), v in np.ndenumerate(z):
                ax.text(
                    j,
                    i,
                    "failed" if np.isnan(v) else f"{v:.3g}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="w",
                )
            ax.set_xlabel(px)
            ax.set_ylabel(py)
            ax.set_title(metric)
            fig.colorbar(im, ax=ax)
            fig.tight_layout()
            path = out_dir / f"fig_heatmap_{_safe(metric)}.png"
            fig.savefig(path, dpi=90)
            plt.close(fig)
            written.append(path)

    if spec.draws and metrics:
        rows, cols = _grid(len(metrics))
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
        group = next(iter(categorical), None)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            sets = [(None, ok)] if group is None else [(v, ok[ok[group] == v]) for v in spec.grid[group]]
            for value, sub in sets:
                y = sub[metric].to_numpy(dtype=float)
                y = y[np.isfinite(y)]
                if y.size:
                    ax.hist(y, bins=20, alpha=0.5, label=None if group is None else str(value))
            ax.set_title(metric, fontsize=9)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        if group is not None:
            axes.flat[0].legend(fontsize=7)
        fig.suptitle(f"{spec.source}: distribution of the metrics over {len(ok)} ok samples")
        fig.tight_layout()
        path = out_dir / "fig_histograms.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)

    failed = frame[frame["status"] != "ok"]
    fig, ax = plt.subplots(figsize=(8, max(2.5, 0.3 * min(len(failed), 40) + 1.5)))
    if len(failed):
        reasons = [str(e).split(" (")[0][:70] for e in failed["error"]]
        kinds = sorted(set(reasons))
        ax.scatter(failed["sample"], [kinds.index(r) for r in reasons], c="tab:red", s=14)
        ax.set_yticks(range(len(kinds)), kinds, fontsize=7)
        ax.set_xlim(-0.5, spec.size - 0.5)
    else:
        ax.text(
            0.5, 0.5, f"no failure in {len(frame)} samples", ha="center", va="center", transform=ax.transAxes
        )
        ax.set_yticks([])
    ax.set_xlabel("sample")
    ax.set_title(f"{spec.source}: failed or lost samples ({len(failed)} of {len(frame)})")
    fig.tight_layout()
    path = out_dir / "fig_failures.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    written.append(path)
    return written
