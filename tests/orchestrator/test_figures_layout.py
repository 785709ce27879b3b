"""The figures' fixed layout (``orchestrator.study.figures._MARGINS``, no ``tight_layout``) keeps every label
visible: each axes with its labels lies inside the canvas, and no two axes' labels overlap.

Drawn from a run with wide tick labels on purpose (values such as -0.000625 and 1.5e5 on the y axes),
not only from the default study, so that the margins are checked against more than the usual case.
"""

from __future__ import annotations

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
