"""What the study derives from each of its runs (the engine's :class:`~orchestrator.runner.RunProducts`).

``exchange.npz`` (the loop's signals, one row per sample; ``exchange.csv`` too on request) from the
results of a run of the arm loop, Figs 4-7 from it, and the figure of run A against its companion
(q^A - q^B). ``softarm run`` hands :data:`REF` to the engine's runner, which imports it in each child process.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..outdir import METADATA_NAME
from ..results import Results
from ..runner import ProductError, RunProducts
from ..system import System
from .runs import CONTROLLER, EXCHANGE_NAME, PLANT, StudyError, read_metadata


def _derive(results: Results, system: System) -> np.ndarray:
    from .runs import exchange_from_results

    try:
        return exchange_from_results(results, system)
    except StudyError as exc:  # e.g. a swapped-in controller without the diagnostics
        raise ProductError(str(exc)) from exc


def _write(path: Path, exchange: np.ndarray, csv: bool) -> list[Path]:
    from .direct import write_exchange

    return write_exchange(path, exchange, csv)


def _applies(system: System) -> str | None:
    return None if {PLANT, CONTROLLER} <= set(system.names) else "the system has no plant and controller"


def _draw_run_figures(directory: Path, exchange: np.ndarray) -> list[Path]:
    from ...controller.parameters import true_pi_new
    from .direct import EXCHANGE_COLUMNS
    from .figures import draw_all
    from .runs import figure_caption

    run = {name: exchange[:, j] for j, name in enumerate(EXCHANGE_COLUMNS)}
    return draw_all(run, directory, pi_true=true_pi_new(), caption=figure_caption(directory))


def _compare(run_dir: Path, companion_dir: Path, path: Path, title: str) -> Path:
    from .figures import plot_decoupling
    from .runs import figure_caption, read_exchange

    return plot_decoupling(
        read_exchange(run_dir), read_exchange(companion_dir), path, title, figure_caption(run_dir)
    )


#: what a run's process prepares while it waits for its job, in this order: the modules (matplotlib's
#: import is about 0.3 s of CPU), then a first small figure (fonts, mathtext)
_WARM_MODULES = (
    ".direct",
    "matplotlib",
    "matplotlib.axes",
    "matplotlib.figure",
    "matplotlib.backends.backend_agg",
    ".figures",
)


def _warm_run(job_arrived: Callable[[], bool]) -> None:
    """What deriving the exchange table and drawing the figures need, step by step while the run's
    process waits for its job (beside the parent's checks); once the job has arrived no further step
    starts, so that the stepping shares the interpreter with one step at most (the rest is imported
    where it is used)."""
    import importlib

    for name in _WARM_MODULES:
        if job_arrived():
            return
        importlib.import_module(name, __package__)  # ".x": a module of this package
    if not job_arrived():
        from .figures import warm

        warm()


def _held(system: System) -> dict[str, dict[str, str]]:
    from .held import held_reasons

    return held_reasons(system)


RUN_PRODUCTS = RunProducts(
    EXCHANGE_NAME,
    _derive,
    _write,
    _applies,
    _draw_run_figures,
    _compare,
    warm_run=_warm_run,
    held=_held,
)
#: the reference the engine's runner resolves (:func:`orchestrator.runner.load_products`)
REF = f"{__name__}:RUN_PRODUCTS"


def export_kept_rows(directory: Path, draw: bool = True, csv: bool = False) -> list[Path]:
    """Write the result files, exchange table and figures of the interrupted runs in ``directory``
    (``csv``: their CSV text too).

    An interrupted run keeps its rows in ``rows.npz`` and writes nothing else from them (so that a stop
    is quick); this writes what it left out, for the run in ``directory`` and each companion run in its
    sub-folders that kept rows.

    Raises
    ------
    StudyError
        No run there kept rows, or one's metadata.json has no system to derive its table from.
    """
    from ..outdir import require_folder
    from ..results import RECORDED_NAME
    from ..runner import write_kept_rows
    from ..system import system_from_dict

    directory = Path(directory)
    require_folder(directory)
    if not directory.is_dir():
        raise StudyError(f"{directory}: no such folder")
    folders = [
        f
        for f in (directory, *sorted(p for p in directory.iterdir() if p.is_dir()))
        if (f / RECORDED_NAME).is_file()
    ]
    if not folders:
        raise StudyError(f"{directory} holds no {RECORDED_NAME}: no interrupted run kept its rows there")
    written: list[Path] = []
    for folder in folders:
        meta = read_metadata(folder) or {}
        if not isinstance(meta.get("system"), dict):
            raise StudyError(f"{folder / METADATA_NAME} holds no system: its table cannot be derived")
        written += write_kept_rows(folder, RUN_PRODUCTS, system_from_dict(meta["system"]), draw, csv)
    return written
