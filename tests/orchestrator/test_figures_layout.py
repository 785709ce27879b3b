"""The figures' fixed layout (``orchestrator.study.figures._MARGINS``, no ``tight_layout``) keeps every label
visible: each axes with its labels lies inside the canvas, and no two axes' labels overlap.

Drawn from a run with wide tick labels on purpose (values such as -0.000625 and 1.5e5 on the y axes),
not only from the default study, so that the margins are checked against more than the usual case.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from softarm.controller.parameters import true_pi_new
from softarm.orchestrator.study import figures
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS


def _run(scale: float) -> dict[str, np.ndarray]:
    t = np.arange(4001) * 1e-2
    run = {name: scale * np.sin(0.3 * (j + 1) * t) for j, name in enumerate(EXCHANGE_COLUMNS)}
    run["t"] = t
    return run


def _texts_inside_and_apart(fig: Figure) -> None:
    """Each axes with everything drawn around it (tick labels, axis labels, title, legend: its tight
    bounding box) inside the canvas, and no two of them overlapping."""
    renderer = FigureCanvasAgg(fig).get_renderer()  # the canvas savefig draws on
    canvas = fig.bbox
    tolerance = 1.0  # px: an antialiased glyph edge may touch the border
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]
    for box in boxes:
        assert box.x0 >= canvas.x0 - tolerance and box.x1 <= canvas.x1 + tolerance, box
        assert box.y0 >= canvas.y0 - tolerance and box.y1 <= canvas.y1 + tolerance, box
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a, b)


@pytest.mark.parametrize("scale", [1.0, -6.25e-4, 1.5e5])
def test_every_label_of_every_figure_is_on_the_canvas(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, scale: float
) -> None:
    drawn: list[Figure] = []
    save = figures._save

    def keep(fig: Figure, path: Path) -> Path:
        drawn.append(fig)
        return save(fig, path)

    monkeypatch.setattr(figures, "_save", keep)
    run = _run(scale)
    paths = figures.draw_all(run, tmp_path, pi_true=true_pi_new(), run_b=_run(0.5 * scale))
    assert len(drawn) == len(paths) == 5 and all(p.stat().st_size > 0 for p in paths)
    for fig in drawn:
        _texts_inside_and_apart(fig)


# ------------------------------------------------------------------ titles, units, texts on the canvas
def _visible_texts(fig: Figure) -> list:
    """Every text drawn, except tick labels: matplotlib keeps labels for ticks beyond the view limits
    that it never draws; the drawn ones are inside each axes' tight box (:func:`_texts_inside_and_apart`)."""
    from matplotlib.text import Text

    tick_labels = {
        id(label)
        for ax in fig.axes
        for axis in (ax.xaxis, ax.yaxis)
        for tick in (*axis.get_major_ticks(), *axis.get_minor_ticks())
        for label in (tick.label1, tick.label2)
    }
    texts = []
    for text in fig.findobj(Text):
        axes = text.axes
        drawn = text.get_visible() and text.get_text().strip() and (axes is None or axes.get_visible())
        if drawn and id(text) not in tick_labels:
            texts.append(text)
    return texts


def _every_text_on_the_canvas(fig: Figure) -> None:
    canvas_agg = FigureCanvasAgg(fig)
    canvas_agg.draw()  # lay the figure out at its own dpi first: text positions are those of the last draw
    renderer = canvas_agg.get_renderer()
    canvas = fig.bbox
    tolerance = 1.0  # px: an antialiased glyph edge may touch the border
    for text in _visible_texts(fig):
        box = text.get_window_extent(renderer)
        inside = (
            box.x0 >= canvas.x0 - tolerance
            and box.x1 <= canvas.x1 + tolerance
            and box.y0 >= canvas.y0 - tolerance
            and box.y1 <= canvas.y1 + tolerance
        )
        assert inside, (text.get_text(), box)


def _unit(label: str) -> bool:
    """An axis label names its unit in brackets: "t [s]", "angle [rad]", "[mrad]"."""
    return bool(re.search(r"\[[^\]]+\]", label))


def test_run_figures_have_titles_units_and_every_text_on_the_canvas(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn: list[Figure] = []
    save = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path: (drawn.append(fig), save(fig, path))[1])
    caption = "scenario default · run results · 2026-12-18"
    figures.draw_all(_run(1.0), tmp_path, pi_true=true_pi_new(), run_b=_run(0.5), caption=caption)
    assert len(drawn) == 5
    for fig in drawn:
        assert fig._suptitle is not None and fig._suptitle.get_text() == caption
        for ax in fig.axes:
            assert ax.get_title(loc="left"), "every panel has a title"
            assert _unit(ax.get_ylabel()), ax.get_ylabel()
            if ax.get_xlabel() or not ax.get_shared_x_axes().get_siblings(ax)[1:]:
                assert _unit(ax.get_xlabel()), ax.get_xlabel()
        _every_text_on_the_canvas(fig)


@pytest.mark.parametrize(("largest", "unit"), [(1.5e-5, "µrad"), (1.08e-2, "mrad")])
def test_the_comparison_is_in_a_readable_unit_over_the_span_where_the_runs_differ(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, largest: float, unit: str
) -> None:
    drawn: list[Figure] = []
    save = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path: (drawn.append(fig), save(fig, path))[1])
    t = np.arange(40001) * 1e-3
    run_a = {"t": t, "q1": np.zeros_like(t), "q2": np.zeros_like(t)}
    run_b = dict(run_a)
    pulse = np.where((t >= 30.0) & (t < 31.0), largest * np.sin(np.pi * (t - 30.0)), 0.0)
    run_b = {"t": t, "q1": -pulse, "q2": 0.5 * pulse}
    figures.plot_decoupling(run_a, run_b, tmp_path / "cmp.png", "deflection", caption="x")
    ax = drawn[0].axes[0]
    assert ax.get_ylabel().endswith(f"[{unit}]")
    lo, hi = ax.get_xlim()
    # the pulse spans [30, 31) s; the margin is 5 % of the 40 s run on each side (2 s), so the axis shows
    # [28, 33] s instead of [0, 40] s; 5 ms of tolerance: the sine is below 1 % of its peak (the visibility
    # threshold) for its first and last 3.2 ms
    assert lo == pytest.approx(28.0, abs=5e-3) and hi == pytest.approx(33.0, abs=5e-3)
    ymax = max(abs(v) for v in ax.get_ylim())
    assert 1.0 < ymax < 100.0  # readable numbers: the largest difference is 10.8 or 15 in its unit
    # the axis says why it leaves the start and the end out: the runs are equal there
    assert ax.get_xlabel() == (
        "t [s]; t < 28 s not shown: runs A and B are equal up to t = 30 s"
        "; t > 33 s not shown: runs A and B are equal again from t = 31 s"
    )


def test_the_comparison_over_the_whole_run_has_no_note(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn: list[Figure] = []
    save = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path: (drawn.append(fig), save(fig, path))[1])
    t = np.arange(4001) * 1e-2
    run_a = {"t": t, "q1": 1e-5 * np.sin(t), "q2": np.zeros_like(t)}
    run_b = {"t": t, "q1": np.zeros_like(t), "q2": np.zeros_like(t)}
    figures.plot_decoupling(run_a, run_b, tmp_path / "cmp.png", "deflection", caption="x")
    assert drawn[0].axes[0].get_xlabel() == "t [s]"


def test_fig4_zooms_in_where_the_tracking_error_is_largest_so_that_q_and_q_d_part(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # over 40 s a swing of 0.4 rad hides an error of milliradians: the zoom's window is chosen so that the
    # error is a visible share of its height (at least a fifth: the window spans at most 4 errors of q_d)
    drawn: list[Figure] = []
    save = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path: (drawn.append(fig), save(fig, path))[1])
    t = np.arange(40001) * 1e-3
    run = {"t": t}
    for i, (a, f, e) in enumerate(((0.4, 0.5, 9e-3), (0.45, 0.7, 8e-3)), start=1):
        run[f"q{i}d"] = 0.9 + a * np.sin(2 * np.pi * f * t)
        run[f"q{i}"] = run[f"q{i}d"] - e * np.exp(-t / 5.0) * np.sin(3.0 * t)
    figures.plot_positions(run, tmp_path / "fig4.png", caption="x")
    (fig,) = drawn
    zooms = [
        ax
        for ax in fig.axes
        if ax.get_title(loc="left").startswith("joint") and "zoom" in ax.get_title(loc="left")
    ]
    assert len(zooms) == 2
    for i, ax in enumerate(zooms, start=1):
        error = np.abs(run[f"q{i}d"] - run[f"q{i}"])
        k = int(np.argmax(error))
        lo, hi = ax.get_xlim()
        assert lo <= t[k] <= hi and hi - lo < 1.0
        window = (t >= lo) & (t <= hi)
        y0, y1 = ax.get_ylim()
        assert error[window].max() >= 0.2 * (y1 - y0) / 1.1  # matplotlib pads the y range by 5 % a side
        assert f"{1e3 * error[k]:.3g} mrad, at t = {t[k]:.3g} s" in ax.get_xlabel()
    _texts_inside_and_apart(fig)
    renderer = FigureCanvasAgg(fig).get_renderer()
    for ax in fig.axes:  # each panel's title beside its legend, not under it
        legend = ax.get_legend()
        if legend is not None:
            title = ax.title if ax.get_title() else ax._left_title
            assert not title.get_window_extent(renderer).overlaps(legend.get_window_extent(renderer)), title


# ------------------------------------------------------------------ sweep figures
def _sweep_spec(tmp_path: Path, *, grid: dict, draws: dict, links: dict, samples: int = 1):
    from softarm.orchestrator.study.sweep.description import SweepSpec

    return SweepSpec(
        source=str(tmp_path / "deep" / "folder" / "my_study.toml"),  # a machine path: never in a figure
        raw={},
        base="default",
        fixed={},
        grid=grid,
        links=links,
        draws=draws,
        seed=1 if draws else None,
        samples=samples,
        latin_hypercube=False,
        metrics=("q1_err_max_30_40", "S2_err_settled", "P_max", "n_nu_clamped", "AC_all"),
        windows=((30.0, 40.0),),
        keep_results=False,
        recycle_after=250,
    )


def _sweep_frame(spec, rows: list[dict], failed: set[int]):
    import pandas as pd

    records = []
    for sid, values in enumerate(rows):
        ok = sid not in failed
        rec = {"sample": sid, **values, "status": "ok" if ok else "error"}
        rec["error"] = "" if ok else "plant.doStep failed: joint 2 angle left its admissible range (t = 3 s)"
        rec.update(
            {
                "q1_err_max_30_40": 1e-3 * (1 + sid) if ok else np.nan,
                # tiny relative values around 4e-4: a matplotlib offset label unless shown in %
                "S2_err_settled": 4.1e-4 + 1e-7 * sid if ok else np.nan,
                "P_max": 3.43e5 if ok else np.nan,  # the same in every sample: left out with a note
                "n_nu_clamped": float(sid % 2) if ok else np.nan,
                "AC_all": 1.0 if ok else np.nan,
            }
        )
        records.append(rec)
    return pd.DataFrame.from_records(records)


def _draw_sweep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, spec, frame, units):
    from softarm.orchestrator.study.sweep import figures as sweep_figures

    drawn: dict[str, Figure] = {}
    finish = sweep_figures._finish

    def keep(fig, title, notes, path, legend=None):
        drawn[path.name] = fig
        return finish(fig, title, notes, path, legend)

    monkeypatch.setattr(sweep_figures, "_finish", keep)
    out = tmp_path / "sweep-out"
    out.mkdir()
    paths = sweep_figures.draw_sweep_figures(frame, spec, out, units)
    assert sorted(p.name for p in paths) == sorted(drawn)
    return drawn


def _check_sweep_figure(fig: Figure, tmp_path: Path) -> None:
    texts = [t.get_text() for t in _visible_texts(fig)]
    assert fig._suptitle is not None and "my_study" in fig._suptitle.get_text()
    assert "sweep-out" in fig._suptitle.get_text() and str(tmp_path) not in "\n".join(texts)
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        assert _unit(ax.get_xlabel()) or (not ax.get_xlabel() and ax.get_label() == "<colorbar>"), (
            ax.get_xlabel()
        )
        assert _unit(ax.get_ylabel()), ax.get_ylabel()
        assert not ax.yaxis.get_offset_text().get_text(), "no offset tick label"
    _every_text_on_the_canvas(fig)
    _texts_inside_and_apart(fig)


def test_grid_sweep_figures_have_units_log_axes_and_leave_constant_metrics_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    lambdas, scales = (5.0, 10.0, 20.0, 40.0), (0.25, 0.5, 1.0, 2.0, 4.0)
    spec = _sweep_spec(
        tmp_path,
        grid={"Lambda": lambdas, "Gamma_scale": scales},
        draws={},
        links={
            "Lambda": ("set", ("controller.Lambda1", "controller.Lambda2")),
            "Gamma_scale": ("scale", ("controller.Gamma1",)),
        },
    )
    rows = [{"Lambda": a, "Gamma_scale": b} for a in lambdas for b in scales]
    frame = _sweep_frame(spec, rows, failed=set())
    drawn = _draw_sweep(tmp_path, monkeypatch, spec, frame, {"Lambda": "1/s", "Gamma_scale": "x nominal"})
    assert "fig_failures.png" not in drawn  # nothing failed
    assert "fig_heatmap_P_max.png" not in drawn  # constant
    assert {"fig_metrics_Lambda.png", "fig_heatmap_q1_err_max_30_40.png"} <= set(drawn)
    metrics_fig = drawn["fig_metrics_Lambda.png"]
    panels = [ax for ax in metrics_fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["q1_err_max_30_40", "S2_err_settled", "n_nu_clamped"]
    assert all(ax.get_xscale() == "log" for ax in panels)  # 5, 10, 20, 40: log-spaced
    assert [ax.get_ylabel() for ax in panels] == ["[mrad]", "[%]", "[samples]"]
    assert panels[0].get_xlabel().startswith("Lambda [1/s]")
    notes = " ".join(t.get_text() for t in metrics_fig.texts)
    assert "P_max = 3.43 bar" in notes
    heat = drawn["fig_heatmap_q1_err_max_30_40.png"]
    assert heat.axes[1].get_ylabel() == "q1_err_max_30_40 [mrad]"  # the colour bar
    for fig in drawn.values():
        _check_sweep_figure(fig, tmp_path)


def test_random_sweep_figures_and_the_failures_figure_only_when_something_failed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sources = ("estimate", "measured")
    spec = _sweep_spec(
        tmp_path,
        grid={"controller.stiffness_source": sources},
        draws={"plant.R1": object()},
        links={},
        samples=6,
    )
    rng = np.random.default_rng(3)
    rows = [
        {"controller.stiffness_source": s, "plant.R1": float(0.04 * (1 + 0.1 * rng.uniform(-1, 1)))}
        for s in sources
        for _ in range(6)
    ]
    frame = _sweep_frame(spec, rows, failed={4})
    drawn = _draw_sweep(
        tmp_path, monkeypatch, spec, frame, {"controller.stiffness_source": "", "plant.R1": "m"}
    )
    assert {"fig_histograms.png", "fig_metrics_plant_R1.png", "fig_failures.png"} == set(drawn)
    hist = [ax for ax in drawn["fig_histograms.png"].axes if ax.get_visible()]
    assert [ax.get_xlabel() for ax in hist] == [
        "q1_err_max_30_40 [mrad]",
        "S2_err_settled [%]",
        "n_nu_clamped [samples]",
    ]
    assert drawn["fig_metrics_plant_R1.png"].axes[0].get_xlabel() == "plant.R1 [m]"
    assert drawn["fig_metrics_plant_R1.png"].legends, "the legend is the figure's, above the panels"
    for fig in drawn.values():
        _check_sweep_figure(fig, tmp_path)


def test_the_caption_names_scenario_run_and_day_never_a_machine_path(tmp_path: Path) -> None:
    import json

    from softarm.orchestrator.study.runs import figure_caption

    staging = tmp_path / "results.partial-20261218T145508.003733Z"
    companion = staging / "constant-stiffness"
    companion.mkdir(parents=True)
    target = tmp_path / "deep" / "results"
    for folder, scenario, where in ((staging, "default", target), (companion, "constant-stiffness", None)):
        meta = {"scenario": scenario, "created": "2026-12-18T23:59:59+00:00", "status": "running"}
        if where is not None:
            meta["target"] = str(where)
        else:
            meta["target"] = str(target / "constant-stiffness")
        (folder / "metadata.json").write_text(json.dumps(meta), encoding="utf-8")
    assert figure_caption(staging) == "scenario default · run results · 2026-12-18"
    assert (
        figure_caption(companion)
        == "scenario constant-stiffness · run results/constant-stiffness · 2026-12-18"
    )
    # a finished run's metadata.json has no target: the folder's own name, the partial tag dropped
    final = tmp_path / "mine"
    final.mkdir()
    (final / "metadata.json").write_text(
        json.dumps({"scenario": "default", "created": "bad"}), encoding="utf-8"
    )
    assert figure_caption(final) == "scenario default · run mine · date unknown"
    assert figure_caption(tmp_path / "nothing-here") is None


def test_sweep_figure_titles_name_the_folder_the_user_gave_never_the_staging_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from softarm.orchestrator.study.sweep import figures as sweep_figures

    titles: list[str] = []
    finish = sweep_figures._finish

    def keep(fig, title, notes, path, legend=None):
        titles.append(title)
        return finish(fig, title, notes, path, legend)

    monkeypatch.setattr(sweep_figures, "_finish", keep)
    spec = _sweep_spec(
        tmp_path, grid={"Lambda": (5.0, 10.0)}, draws={}, links={"Lambda": ("set", ("controller.Lambda1",))}
    )
    frame = _sweep_frame(spec, [{"Lambda": 5.0}, {"Lambda": 10.0}], failed=set())
    # as the runner draws them: in the staging folder, whose metadata.json names the target
    staging = tmp_path / "gains.partial-20261223T185108.885582Z"
    staging.mkdir()
    meta = {"created": "2026-12-23T18:51:08+00:00", "target": str(tmp_path / "deep" / "gains")}
    (staging / "metadata.json").write_text(json.dumps(meta), encoding="utf-8")
    sweep_figures.draw_sweep_figures(frame, spec, staging, {"Lambda": "1/s"})
    assert titles and all(t.startswith("sweep my_study · gains · 2026-12-23") for t in titles), titles
    # without a target (a finished sweep's folder, or no metadata): the folder's name, its partial tag dropped
    titles.clear()
    (staging / "metadata.json").unlink()
    sweep_figures.draw_sweep_figures(frame, spec, staging, {"Lambda": "1/s"})
    assert titles and all(" · gains · " in t and "partial" not in t for t in titles), titles
