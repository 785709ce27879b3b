"""Figures of a sweep, drawn from its result table.

* ``fig_metrics_<parameter>.png``: each metric against that varied parameter (lines for a 1-D grid,
  scatter otherwise; one colour per value of a second grid axis, e.g. the stiffness source);
* ``fig_heatmap_<metric>.png``: the metric over a 2-D grid (grid-only sweeps, per main metric);
* ``fig_histograms.png``: histograms of the metrics (sweeps with random draws);
* ``fig_failures.png``: which samples failed and why (only when some did).

Every figure is titled with the study, its output folder's name as the user gave it and the date of the
sweep (never a path of the machine, nor the staging folder the sweep is written in). Metrics are shown
in the units the documentation uses (errors in mrad, relative errors in %, pressures in bar); every axis
and colour bar names its unit; a grid axis whose values are spaced geometrically is drawn on a log axis;
a metric that is the same in every sample is left out, and a note under the panels says so with its
value.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ...outdir import METADATA_NAME
from .description import SweepSpec

__all__ = ["draw_sweep_figures", "metric_unit", "parameter_units"]

_MAX_PANELS = 12  # metrics drawn per figure (the first ones of the kept list, verdicts last)
#: PNG compression: zlib level 1 writes the same pixels as the default level 6 in a fraction of the time
_PNG = {"compress_level": 1}
#: (pattern of the metric's name, factor from its SI value, unit shown)
_METRIC_UNITS: tuple[tuple[re.Pattern[str], float, str], ...] = (
    (re.compile(r"^q[12]_err_(max|rms)_"), 1e3, "mrad"),
    (re.compile(r"^S[12]_err_settled$"), 100.0, "%"),
    (re.compile(r"^pihat_err_final$"), 100.0, "%"),
    (re.compile(r"^P_(max|min)$"), 1e-5, "bar"),
    (re.compile(r"^n_(saturated|nu_clamped)$"), 1.0, "samples"),
    (re.compile(r"^saturated$"), 1.0, "1 = clipped"),
)
#: the relative spread of ratios below which a grid axis counts as geometrically spaced (a log axis)
_GEOMETRIC_TOLERANCE = 1e-6


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_")


def metric_unit(metric: str) -> tuple[float, str]:
    """Factor from the metric's value and the unit it is shown in (``(1.0, "1")`` when unknown)."""
    for pattern, factor, unit in _METRIC_UNITS:
        if pattern.match(metric):
            return factor, unit
    return 1.0, "1"


def parameter_units(system: Any, spec: SweepSpec) -> dict[str, str]:
    """The unit of every varied parameter, from the FMUs' model descriptions.

    A linked ``set`` axis has the unit of its parameters, a ``scale`` axis is relative to the nominal
    values ("x nominal"); ``experiment.*`` keys are in s; a parameter whose FMU cannot be read has none.
    """
    from ...interface import fmu_interface

    descriptions: dict[str, dict[str, str]] = {}

    def unit_of(name: str) -> str:
        instance, _, variable = name.partition(".")
        if instance == "experiment":
            return "s"
        try:
            component = system.component(instance)
        except (KeyError, ValueError, AttributeError):
            return ""
        if component.fmu is None:
            return ""
        key = str(component.fmu)
        if key not in descriptions:
            try:
                variables = fmu_interface(key).variables.values()
            except Exception:  # any unreadable FMU: its parameters are then drawn without a unit
                variables = None
            descriptions[key] = {} if variables is None else {v.name: v.unit or "" for v in variables}
        return descriptions[key].get(component.fmu_name(variable), "")

    units: dict[str, str] = {}
    for name in spec.parameters:
        mode, names = spec.links.get(name, ("", (name,)))
        units[name] = "x nominal" if mode == "scale" else unit_of(names[0])
    return units


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else f"{name} [1]"


def _geometric(values: Sequence[Any]) -> bool:
    """Three or more positive numbers with a constant ratio (e.g. 5, 10, 20, 40)."""
    try:
        x = np.sort(np.asarray(values, dtype=float))
    except (TypeError, ValueError):
        return False
    if x.size < 3 or not np.all(x > 0):
        return False
    ratios = x[1:] / x[:-1]
    return bool(np.all(ratios > 1.0) and np.ptp(ratios) <= _GEOMETRIC_TOLERANCE * ratios.mean())


def _split_constant(frame: Any, metrics: Sequence[str]) -> tuple[list[str], list[str]]:
    """Metrics that vary over the ok samples, and notes for those that do not (name = value unit)."""
    varying, notes = [], []
    for metric in metrics:
        values = frame[metric].to_numpy(dtype=float)
        values = values[np.isfinite(values)]
        if values.size and np.ptp(values) == 0.0:
            factor, unit = metric_unit(metric)
            shown = "" if unit == "1" or "=" in unit else f" {unit}"  # a count or flag needs no unit here
            notes.append(f"{metric} = {factor * values[0]:.4g}{shown}")
        else:
            varying.append(metric)
    return varying, notes


def _plotted_metrics(spec: SweepSpec, frame: Any) -> list[str]:
    continuous = [m for m in spec.metrics if not m.startswith("AC")]
    return [m for m in continuous if np.isfinite(frame[m].to_numpy(dtype=float)).any()]


def _grid(n: int) -> tuple[int, int]:
    cols = min(n, 3)
    return math.ceil(n / cols), cols


def _caption(spec: SweepSpec, out_dir: Path) -> str:
    """Study, output folder and date of the sweep (from its metadata.json, else today).

    The folder is the one the user named (metadata.json's ``target`` while the sweep is written in its
    staging folder), never the staging folder's name with its partial tag.
    """
    from ...outdir import PARTIAL_TAG

    study = Path(spec.source).stem
    when = datetime.now(UTC)
    meta: dict[str, Any] = {}
    try:
        loaded = json.loads((out_dir / METADATA_NAME).read_text(encoding="utf-8"))
        meta = loaded if isinstance(loaded, dict) else {}
        when = datetime.fromisoformat(str(meta.get("created"))).astimezone(UTC)
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    folder = Path(str(meta.get("target") or Path(out_dir).resolve())).name.split(PARTIAL_TAG)[0]
    return f"sweep {study} · {folder} · {when:%Y-%m-%d}"


def _finish(fig: Any, title: str, notes: Sequence[str], path: Path, legend: tuple | None = None) -> Path:
    """Title, legend above the panels, notes below them, a layout that keeps every text on the canvas."""
    import matplotlib.pyplot as plt

    width, height = fig.get_size_inches()
    top = 1.0 - 0.45 / height  # room for the title [inch]
    if legend is not None:
        handles, labels = legend
        fig.legend(
            handles,
            labels,
            loc="upper center",
            bbox_to_anchor=(0.5, top),
            ncol=min(len(labels), 6),
            frameon=False,
            fontsize=8,
        )
        top -= 0.3 / height
    bottom = 0.0
    if notes:
        text = "constant in every sample, not drawn: " + "; ".join(notes)
        lines = _wrap(text, int(width * 14))
        fig.text(0.01, 0.01, "\n".join(lines), fontsize=7, va="bottom", ha="left")
        bottom = (0.15 + 0.14 * len(lines)) / height
    fig.suptitle(title, y=1.0 - 0.08 / height, va="top", fontsize=10)
    fig.tight_layout(rect=(0.0, bottom, 1.0, top))
    # laid out once: with the layout engine left set, savefig would draw the figure twice, the first
    # time only to lay it out again
    fig.set_layout_engine(None)
    fig.savefig(path, dpi=90, pil_kwargs=_PNG)
    plt.close(fig)
    return path


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width=max(width, 40))


def _axis_values(frame: Any, name: str, factor: float = 1.0) -> np.ndarray:
    return factor * frame[name].to_numpy(dtype=float)


def draw_sweep_figures(
    frame: Any, spec: SweepSpec, out_dir: Path, units: Mapping[str, str] | None = None
) -> list[Path]:
    """Draw every figure of a sweep into ``out_dir``; return the paths.

    Parameters
    ----------
    frame : pandas.DataFrame
        The sweep's table (one row per sample).
    spec : SweepSpec
        The checked description.
    out_dir : Path
        Where the figures go.
    units : Mapping[str, str], optional
        Unit of each varied parameter (:func:`parameter_units`); without it parameter axes say "[1]".
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = dict(units or {})
    caption = _caption(spec, out_dir)
    written: list[Path] = []
    ok = frame[frame["status"] == "ok"]
    metrics, notes = _split_constant(ok, _plotted_metrics(spec, ok if len(ok) else frame))
    metrics = metrics[:_MAX_PANELS]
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
        log_x = param in spec.grid and _geometric(spec.grid[param])
        rows, cols = _grid(len(metrics))
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows + 0.6), squeeze=False)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            factor, unit = metric_unit(metric)
            sets = [(None, ok)] if group is None else [(v, ok[ok[group] == v]) for v in spec.grid[group]]
            for value, sub in sets:
                x, y = _axis_values(sub, param), _axis_values(sub, metric, factor)
                label = None if group is None else f"{group.split('.')[-1]} = {value}"
                if lines and len(others) <= 1:
                    order = np.argsort(x, kind="stable")
                    ax.plot(x[order], y[order], "o-", ms=3, label=label)
                else:
                    ax.scatter(x, y, s=8, alpha=0.7, label=label)
            if log_x:  # the grid values as plain tick labels (no 6x10^0 minor labels crowding them)
                from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

                ax.set_xscale("log")
                ax.xaxis.set_major_locator(FixedLocator([float(v) for v in spec.grid[param]]))
                ax.set_xticklabels([f"{float(v):g}" for v in spec.grid[param]])
                ax.xaxis.set_minor_locator(NullLocator())
                ax.xaxis.set_minor_formatter(NullFormatter())
            else:
                ax.ticklabel_format(axis="x", useOffset=False)
            ax.ticklabel_format(axis="y", useOffset=False)
            ax.set_xlabel(_label(param, units.get(param, "")) + (", log scale" if log_x else ""), fontsize=8)
            ax.set_ylabel(f"[{unit}]", fontsize=8)
            ax.set_title(metric, fontsize=9)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        legend = axes.flat[0].get_legend_handles_labels() if group is not None else None
        title = f"{caption}: metrics against {param} ({len(ok)} ok of {len(frame)} samples)"
        written.append(_finish(fig, title, notes, out_dir / f"fig_metrics_{_safe(param)}.png", legend))

    grid_numeric = [p for p in spec.grid if p in numeric_params]
    if len(spec.grid) == 2 and len(grid_numeric) == 2 and not spec.draws:
        px, py = grid_numeric
        xs, ys = list(spec.grid[px]), list(spec.grid[py])
        for metric in metrics[:6]:
            factor, unit = metric_unit(metric)
            z = np.full((len(ys), len(xs)), np.nan)
            for _, r in frame.iterrows():
                z[ys.index(r[py]), xs.index(r[px])] = factor * r[metric] if r["status"] == "ok" else np.nan
            fig, ax = plt.subplots(figsize=(6.0, 4.8))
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
            spacing = {p: ", log-spaced" if _geometric(spec.grid[p]) else "" for p in (px, py)}
            ax.set_xlabel(_label(px, units.get(px, "")) + spacing[px])
            ax.set_ylabel(_label(py, units.get(py, "")) + spacing[py])
            ax.set_title(f"{metric} [{unit}]", fontsize=9)
            bar = fig.colorbar(im, ax=ax)
            bar.set_label(f"{metric} [{unit}]")
            bar.formatter.set_useOffset(False)
            written.append(_finish(fig, caption, notes, out_dir / f"fig_heatmap_{_safe(metric)}.png"))

    if spec.draws and metrics:
        rows, cols = _grid(len(metrics))
        fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows + 0.6), squeeze=False)
        group = next(iter(categorical), None)
        for ax, metric in zip(axes.flat, metrics, strict=False):
            factor, unit = metric_unit(metric)
            sets = [(None, ok)] if group is None else [(v, ok[ok[group] == v]) for v in spec.grid[group]]
            for value, sub in sets:
                y = _axis_values(sub, metric, factor)
                y = y[np.isfinite(y)]
                if y.size:
                    ax.hist(y, bins=20, alpha=0.5, label=None if group is None else str(value))
            ax.ticklabel_format(axis="x", useOffset=False)
            ax.set_xlabel(f"{metric} [{unit}]", fontsize=8)
            ax.set_ylabel("count [samples]", fontsize=8)
            ax.set_title(metric, fontsize=9)
        for ax in list(axes.flat)[len(metrics) :]:
            ax.set_visible(False)
        legend = axes.flat[0].get_legend_handles_labels() if group is not None else None
        title = f"{caption}: distribution of the metrics over {len(ok)} ok samples"
        written.append(_finish(fig, title, notes, out_dir / "fig_histograms.png", legend))

    failed = frame[frame["status"] != "ok"]
    if len(failed):
        fig, ax = plt.subplots(figsize=(8, max(2.5, 0.3 * min(len(failed), 40) + 1.5)))
        reasons = [str(e).split(" (")[0][:70] for e in failed["error"]]
        kinds = sorted(set(reasons))
        ax.scatter(failed["sample"], [kinds.index(r) for r in reasons], c="tab:red", s=14)
        ax.set_yticks(range(len(kinds)), kinds, fontsize=7)
        ax.set_xlim(-0.5, spec.size - 0.5)
        ax.set_xlabel("sample [id]")
        ax.set_ylabel("cause [error message]")
        title = f"{caption}: failed or lost samples ({len(failed)} of {len(frame)})"
        written.append(_finish(fig, title, (), out_dir / "fig_failures.png"))
    return written
