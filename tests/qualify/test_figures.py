"""The qualify report's figures: no text covers another, the title says what the stimulus is in seconds,
and a second line gives the state the runs start from, read from the run."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from softarm.orchestrator.study.qualify import figures
from softarm.orchestrator.study.qualify.sim import Outcome
from softarm.orchestrator.study.qualify.stimuli import PLANT_INPUTS, plant_stimuli

NAMES = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")
Q0, QDOT0 = (0.85, 1.339711431702997), (1.2566370614359172, 0.9896016858807851)


def _outcome(offset: float) -> Outcome:
    t = np.arange(2001) * 1e-3
    columns = {"time": t}
    for j, name in enumerate(NAMES):
        columns[name] = np.sin((j + 1) * t) + offset * t
    for i in (0, 1):  # the default study's start, as the reference level sets our plant up
        columns[f"q{i + 1}"] += Q0[i]
        columns[f"q{i + 1}dot"] += QDOT0[i]
    return Outcome(tuple(columns), np.column_stack(list(columns.values())))


def _kept(monkeypatch: pytest.MonkeyPatch) -> list:
    drawn = []
    finish = figures._finish

    def keep(fig, top, path):
        drawn.append(fig)
        FigureCanvasAgg(fig).draw()  # lay it out as savefig does, then keep it open for the checks
        return finish(fig, top, path)

    monkeypatch.setattr(figures, "_finish", keep)
    return drawn


def _lines(fig) -> list:
    """The figure's own texts besides its title (matplotlib keeps the title among them too)."""
    return [t for t in fig.texts if t is not fig._suptitle]


def _boxes_apart(fig) -> None:
    """The title, the start line, the legend and every axes with its labels: pairwise apart, on the canvas."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    texts = [*_lines(fig), fig._suptitle, *fig.legends]
    boxes = [("text", t.get_window_extent(renderer)) for t in texts]
    boxes += [(ax.get_ylabel() or "axes", ax.get_tightbbox(renderer)) for ax in fig.axes]
    canvas = fig.bbox
    for name, box in boxes:
        assert canvas.x0 - 1 <= box.x0 and box.x1 <= canvas.x1 + 1 and canvas.y0 - 1 <= box.y0, name
        assert box.y1 <= canvas.y1 + 1, name
    for i, (a_name, a) in enumerate(boxes):
        for b_name, b in boxes[i + 1 :]:
            assert not a.overlaps(b), f"{a_name} overlaps {b_name}: {a} / {b}"


def test_the_reference_figure_keeps_the_legend_off_the_title_and_says_where_the_runs_start(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn = _kept(monkeypatch)
    step = plant_stimuli()[0]
    path = figures.comparison_figure(
        tmp_path / "reference_step.png",
        _outcome(0.0),
        _outcome(1e-3),
        NAMES,
        f"plant reference: {step.description}",
    )
    assert path.stat().st_size > 10_000
    (fig,) = drawn
    _boxes_apart(fig)
    (start,) = [t.get_text() for t in _lines(fig)]
    assert start == "starts at q(0) = (0.850, 1.340) rad, q̇(0) = (1.257, 0.990) rad/s"
    assert [ax.get_title() for ax in fig.axes[:2]] == ["ours and the candidate", "candidate − ours"]


def test_the_closed_loop_figure_keeps_the_legend_off_the_title(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    drawn = _kept(monkeypatch)
    t = np.arange(4001) * 1e-2
    exchange = np.column_stack(
        [t, Q0[0] + 0.1 * np.sin(t), Q0[1] + 0.1 * np.sin(2 * t), *(np.sin(t) for _ in range(20))]
    )
    exchange[0, 3:5] = QDOT0
    ours, theirs = Outcome(exchange=exchange), Outcome(exchange=exchange + 1e-6)
    figures.closed_loop_figure(tmp_path / "closed_loop_default.png", theirs, ours, "closed loop, default")
    (fig,) = drawn
    _boxes_apart(fig)
    assert [t.get_text() for t in _lines(fig)] == [
        "starts at q(0) = (0.850, 1.340) rad, q̇(0) = (1.257, 0.990) rad/s"
    ]


def _first_time(t: np.ndarray, changed: np.ndarray) -> float:
    return float(t[np.flatnonzero(changed)[0]])


def test_the_stimuli_say_their_times_in_seconds_as_their_tables_have_them() -> None:
    # the descriptions head the figures: no "T" (the controller's sample period is T), no "from rest"
    # (both plants start on the reference trajectory), and each time equals the table's (exact: the
    # grid times are k * 1 ms, printed with %g)
    by_name = {s.name: s for s in plant_stimuli()}
    for stim in by_name.values():
        assert not re.search(r"\d T\b", stim.description) and "from rest" not in stim.description, (
            stim.description
        )
    col = {n: i for i, n in enumerate(PLANT_INPUTS)}
    t, table = by_name["step"].grid()
    assert (
        f"at t = {_first_time(t, table[:, col['P1a']] != table[0, col['P1a']]):g} s"
        in by_name["step"].description
    )
    t, table = by_name["ramp"].grid()
    ramp = table[:, col["P1b"]]
    begin = float(t[np.flatnonzero(ramp > ramp[0])[0] - 1])  # the last sample before it rises
    end = _first_time(t, ramp == ramp.max())
    assert f"from t = {begin:g} s to {end:g} s" in by_name["ramp"].description
    t, table = by_name["pulse"].grid()
    assert (
        f"from t = {_first_time(t, table[:, col['tau_ext1']] != 0):g} s for 50 ms"
        in by_name["pulse"].description
    )
