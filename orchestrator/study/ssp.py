"""SSP export of the study's systems: the engine's :func:`orchestrator.ssp.export_ssp` set up for the
Jacobi hosts the study is run in (libcosim, Ecos).

Such a host delivers the controller's pressures to the plant one sample late (docs/model.md: the delay
compensation); the
controller compensates it with its parameter ``delay_compensation`` (``"model"``), which the export
writes by default on every component that has it (``softarm export-ssp``).
"""

from __future__ import annotations

from pathlib import Path

from ..system import System

__all__ = ["export_ssp"]


def export_ssp(
    system: System,
    out_path: str | Path,
    *,
    delay_compensation: str | None = "model",
    name: str = "softarm",
    transformed: list[str] | None = None,
) -> Path:
    """Write ``system`` as an SSP 1.0 archive (:func:`orchestrator.ssp.export_ssp`).

    Parameters
    ----------
    system, out_path, name, transformed
        As for :func:`orchestrator.ssp.export_ssp`.
    delay_compensation
        ``"model"`` (default: the archive is meant for Jacobi hosts such as libcosim and Ecos, which
        add one sample of loop delay: docs/model.md), another value of the controller's parameter, or None to
        keep the system's values.

    Returns
    -------
    Path
        ``out_path``.
    """
    from .. import ssp

    jacobi = None if delay_compensation is None else {"delay_compensation": delay_compensation}
    return ssp.export_ssp(system, out_path, jacobi_parameters=jacobi, name=name, transformed=transformed)
