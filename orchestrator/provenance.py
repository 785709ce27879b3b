"""Provenance of a run for its ``metadata.json``: scenario label, status, FMU identities, versions.

Generic: it reads the system description, the results and the FMUs' model descriptions, nothing a
particular study adds (a study's derived files are passed in by name, see :func:`run_metadata`).
"""

from __future__ import annotations

import hashlib
import platform
import sys
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from softarm.orchestrator.results import Results
from softarm.orchestrator.system import System, system_to_dict

__all__ = ["fmu_identity", "run_metadata", "unconnected_inputs", "versions"]


#: the keys of metadata.json that the engine writes (here, and the runner and the output folder): a
#: study's derived file may not be named like one of them (:class:`orchestrator.runner.RunProducts`)
RESERVED_KEYS = frozenset(
    {
        "scenario", "created", "command", "status", "error", "time_reached", "rows", "last_row_time",
        "messages", "conversions", "algorithm", "step", "start", "stop", "wall_time_s",
        "stepping_wall_time_s", "fmus", "unconnected_inputs", "system", "versions", "complete", "target",
        "study_error", "files", "not_written", "pid", "timings", "write_error", "written",
    }
)  # fmt: skip


def run_metadata(
    system: System, label: str, results: Results, wall: float, derived: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """Provenance of a run: scenario, FMU hashes and GUIDs, algorithm, step, timing, versions.

    ``derived`` maps each file a study derives from the results (its name without suffix) to what
    became of it (``"written"`` or ``"not written: <why>"``).
    """
    err = results.error
    return {
        "scenario": label,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": sys.argv,
        "status": results.status,
        "error": None
        if err is None
        else {
            "message": str(err),
            "instance": getattr(err, "instance", None),
            "call": getattr(err, "call", None),
            "time": getattr(err, "time", None),
            "log": [str(m) for m in getattr(err, "log", ())],
        },
        "time_reached": results.time_reached,
        "rows": len(results),
        "last_row_time": float(results.data[-1, 0]) if len(results) else None,
        "messages": list(results.messages),
        "conversions": list(results.conversions),
        "algorithm": system.experiment.algorithm,
        "step": system.experiment.step,
        "start": system.experiment.start,
        "stop": system.experiment.stop,
        "wall_time_s": wall,
        "stepping_wall_time_s": results.wall_time,
        "fmus": {c.name: fmu_identity(Path(c.fmu)) for c in system.components if c.fmu is not None},
        "unconnected_inputs": unconnected_inputs(system),
        "system": system_to_dict(system),
        **(derived or {}),
        "versions": versions(),
    }


def fmu_identity(path: Path) -> dict[str, Any]:
    """sha256, GUID and generator of an FMU file."""
    import fmpy

    md = fmpy.read_model_description(str(path), validate=False)
    return {
        "path": str(path),
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "guid": md.guid,
        "model_name": md.modelName,
        "generation_tool": md.generationTool,
        "fmi_version": md.fmiVersion,
    }


def unconnected_inputs(system: System) -> dict[str, dict[str, str | None]]:
    """The inputs no connection drives, per instance, with the start value they are held at.

    Legal in FMI, and often intended (a disturbance input left at 0, references the controller makes
    itself), but a forgotten measurement wire shows here.

    Returns
    -------
    dict
        ``{instance: {FMU variable name: start value as written in the model description}}``.
    """
    import fmpy

    driven = {(c.target, system.component(c.target).fmu_name(c.target_var)) for c in system.connections}
    held: dict[str, dict[str, str | None]] = {}
    for comp in system.components:
        if comp.fmu is None or not Path(comp.fmu).is_file():
            continue
        md = fmpy.read_model_description(str(comp.fmu), validate=False)
        inputs = {
            v.name: None if v.start is None else str(v.start)
            for v in md.modelVariables
            if v.causality == "input" and (comp.name, v.name) not in driven
        }
        if inputs:
            held[comp.name] = inputs
    return held


def versions() -> dict[str, str]:
    """Versions of Python, the platform and the packages a run depends on."""
    from importlib import metadata as importlib_metadata

    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for package in ("softarm", "numpy", "fmpy", "pythonfmu", "matplotlib"):
        try:
            out[package] = importlib_metadata.version(package)
        except importlib_metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out
