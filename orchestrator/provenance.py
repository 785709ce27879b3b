"""Provenance of a run for its ``metadata.json``: scenario label, status, FMU identities, versions.

Generic: it reads the system description, the results and the FMUs' model descriptions, nothing a
particular study adds (a study's derived files are passed in by name, see :func:`run_metadata`).
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .results import Results
from .system import System, system_to_dict

__all__ = [
    "NO_REASON",
    "RunWriting",
    "fmu_identity",
    "run_metadata",
    "softarm_version",
    "unconnected_inputs",
    "versions",
]


#: the keys of metadata.json that the engine writes (here, and the runner and the output folder): a
#: study's derived file may not be named like one of them (:class:`orchestrator.runner.RunProducts`)
RESERVED_KEYS = frozenset(
    {
        "scenario", "created", "command", "status", "error", "time_reached", "rows", "rows_from_snapshot",
        "last_row_time",
        "messages", "conversions", "algorithm", "step", "start", "stop", "wall_time_s",
        "stepping_wall_time_s", "fmus", "held_inputs", "system", "versions", "complete", "target",
        "study_error", "files", "not_written", "pid", "timings", "write_error", "written",
    }
)  # fmt: skip


@dataclass(frozen=True)
class RunWriting:
    """What became of a run's files: the entries of metadata.json after the provenance.

    Attributes
    ----------
    files
        Names of the files written, in order (metadata.json not among them).
    not_written
        The files a stop request or a failed write left out (or cut short).
    write_error
        Why a file could not be written (None: none failed).
    interrupted
        Why a stop request ended the writes early (the run's status is then ``interrupted``), or None.
    complete
        The run is complete once written (False inside a staging folder, until the study is committed).
    command
        The command line recorded (None: this process's).
    timings
        CPU and wall time of each phase (``{phase: {"cpu_s", "start", "end"}}``).
    """

    files: Sequence[str] = ()
    not_written: Sequence[str] = ()
    write_error: str | None = None
    interrupted: str | None = None
    complete: bool = True
    command: Sequence[str] | None = None
    timings: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


def run_metadata(
    system: System,
    label: str,
    results: Results,
    wall: float,
    derived: Mapping[str, str] | None = None,
    writing: RunWriting | None = None,
    held: Mapping[str, Mapping[str, str]] | None = None,
) -> dict[str, Any]:
    """A run's metadata.json: provenance (scenario, FMU hashes and GUIDs, algorithm, step, timing,
    versions, the inputs held at their start values), then what became of its files.

    ``derived`` maps each file a study derives from the results (its name without suffix) to what
    became of it (``"written"`` or ``"not written: <why>"``). ``writing``: the run's files
    (:class:`RunWriting`); None for a run kept in memory (``files`` is then empty). A stop request or
    a failed write during the writes sets the status and error. ``held``: why the study leaves inputs
    unconnected (:func:`unconnected_inputs`).
    """
    err = results.error
    meta: dict[str, Any] = {
        "scenario": label,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": sys.argv,
        "status": results.status,
        "error": None
        if err is None
        else {
            "message": str(err),
            "instance": err.instance,
            "call": err.call,
            "time": err.time,
            "log": [str(m) for m in err.log],
        },
        "time_reached": results.time_reached,
        "rows": len(results),
        # of them, taken from the snapshot a continued run went on from (not stepped by this run)
        "rows_from_snapshot": results.rows_copied,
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
        "held_inputs": unconnected_inputs(system, held),
        "system": system_to_dict(system),
        **(derived or {}),
        "versions": versions(),
    }
    if writing is None:
        meta["files"] = []
        return meta
    if writing.interrupted is not None:
        meta["status"], meta["error"] = "interrupted", {"message": writing.interrupted}
    elif writing.write_error is not None:
        meta["status"] = "error"
        meta["error"] = meta["error"] or {"message": writing.write_error}
    meta["write_error"] = writing.write_error
    meta["complete"] = writing.complete and meta["status"] == "ok"
    meta["files"] = list(writing.files)
    meta["not_written"] = list(writing.not_written)
    meta["pid"] = os.getpid()
    if writing.command is not None:
        meta["command"] = list(writing.command)
    meta["timings"] = dict(writing.timings)
    return meta


def fmu_identity(path: Path) -> dict[str, Any]:
    """sha256, GUID and generator of an FMU file."""
    from .interface import fmu_interface

    interface = fmu_interface(path)
    return {
        "path": str(path),
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "guid": interface.guid,
        "model_name": interface.model_name,
        "generation_tool": interface.generation_tool,
        "fmi_version": interface.fmi_version,
    }


#: why an unconnected input is held, when nobody said why (a forgotten wire looks like this)
NO_REASON = "not connected: held at its start value"


def unconnected_inputs(
    system: System, reasons: Mapping[str, Mapping[str, str]] | None = None
) -> dict[str, dict[str, dict[str, str | None]]]:
    """The inputs no connection drives, per instance: the start value each is held at, and why.

    Legal in FMI, and often intended (a disturbance input left at 0, references the controller makes
    itself, which an application says in ``reasons``), but a forgotten measurement wire shows here too:
    its reason is :data:`NO_REASON`.

    Parameters
    ----------
    system
        The system.
    reasons
        ``{instance: {FMU variable name: why it is left unconnected}}``, for the inputs an application
        leaves so on purpose.

    Returns
    -------
    dict
        ``{instance: {FMU variable name: {"start": start value as written in the model description,
        "why": the reason, or NO_REASON}}}``.
    """
    from .interface import fmu_interface

    reasons = reasons or {}
    driven = {(c.target, system.component(c.target).fmu_name(c.target_var)) for c in system.connections}
    held: dict[str, dict[str, dict[str, str | None]]] = {}
    for comp in system.components:
        if comp.fmu is None or not Path(comp.fmu).is_file():
            continue
        known = reasons.get(comp.name, {})
        inputs = {
            v.name: {"start": v.start, "why": known.get(v.name, NO_REASON)}
            for v in fmu_interface(comp.fmu).variables.values()
            if v.causality == "input" and (comp.name, v.name) not in driven
        }
        if inputs:
            held[comp.name] = inputs
    return held


def softarm_version() -> str:
    """The installed softarm's version; ``0+unknown`` in a source tree that was never installed."""
    from importlib import metadata as importlib_metadata

    try:
        return importlib_metadata.version("softarm")
    except importlib_metadata.PackageNotFoundError:
        return "0+unknown"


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
