"""Qualify a component for a role: ``softarm qualify FMU --role plant|controller --report DIR``.

A battery in levels, each check with a verdict PASS, FAIL or N/A (a check that does not apply says why):

``contract``
    the file, a binary for this platform that loads and instantiates, fmpy's validation, the role's
    signals (what ``softarm check`` does);
``fmi``
    the FMU as a host sees it, each case in its own process (a crash is a FAIL naming the signal);
``reference``
    open loop beside our component of the same role under fixed stimuli, sample by sample;
``closed-loop``
    with our other component in the default study (AC1-AC10), the constant-stiffness run and the
    disturbance study, and the distance from our trajectories;
``robustness``
    the plant's step halved and doubled, the controller's sample period kept.

:func:`qualify` is the Python entry point; the report is ``report.html``, ``report.json``, ``junit.xml``
and PNG figures in the report folder, which is replaced whole when the qualification ends (:mod:`.report`).

The FMU is read once, within the archive limits (:func:`.levels.admit`): unpacked into one folder that
every level uses. A file that cannot be an FMU, or is one the levels do not run (an FMI version outside
:data:`FMI_VERSIONS`, no co-simulation, no binary for this platform), stops at the contract level (run
even when skipped); every other level is then N/A with the reason.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import tempfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .checks import (
    FMI_VERSIONS,
    LEVELS,
    TOLERANCES,
    Check,
    QualifyError,
    parse_levels,
    parse_tolerances,
)

if TYPE_CHECKING:
    from ...archive import ArchiveLimits
    from .levels import Admission, Candidate

__all__ = [
    "FMI_VERSIONS",
    "LEVELS",
    "TOLERANCES",
    "Check",
    "QualifyError",
    "QualifyReport",
    "qualify",
    "scenario_entry",
]


@dataclass(frozen=True)
class QualifyReport:
    """The outcome of :func:`qualify`.

    Attributes
    ----------
    checks
        Every check, in the order the levels ran.
    paths
        ``{"html", "json", "junit"}``: the report files.
    """

    checks: tuple[Check, ...]
    paths: Mapping[str, Path]

    @property
    def passed(self) -> bool:
        """No check failed (N/A checks do not count against the component)."""
        return not any(c.failed for c in self.checks)

    def check(self, check_id: str) -> Check:
        """The check called ``check_id``."""
        for c in self.checks:
            if c.id == check_id:
                return c
        raise KeyError(check_id)


def scenario_entry(
    scenario: str | Path, role: str, fmu_dir: Path | None = None
) -> tuple[Path | None, dict[str, str], dict[str, tuple[float, float]], dict[str, Any]]:
    """The component of ``role`` in a scenario file, as ``softarm run`` reads it.

    Returns
    -------
    tuple
        ``(fmu, rename, transforms, parameters)``: its FMU, its renames (contract name -> FMU name), the
        ``(factor, offset)`` of each of its connections by its contract name, and its parameters.

    Raises
    ------
    QualifyError
        The scenario has no component called ``role``.
    """
    from ..runs import default_fmu_dir, load_scenario

    system, _ = load_scenario(str(scenario), fmu_dir or default_fmu_dir())
    if role not in system.names:
        raise QualifyError(f"scenario {scenario}: no component '{role}' (it has {', '.join(system.names)})")
    comp = system.component(role)
    transforms = {}
    for c in system.connections:
        port = c.target_var if c.target == role else c.source_var if c.source == role else None
        if port is not None and c.transformed:
            transforms[port] = (c.factor, c.offset)
    return comp.fmu, dict(comp.rename), transforms, dict(comp.parameters)


def _cache_dir() -> Path:
    """Where the runs of our own loop are kept between qualifications (``SOFTARM_QUALIFY_CACHE``, else
    the user cache folder); keyed by the FMU files' contents, so a rebuilt FMU is run again."""
    import os

    given = os.environ.get("SOFTARM_QUALIFY_CACHE")
    if given:
        return Path(given)
    import platformdirs

    return Path(platformdirs.user_cache_dir("softarm")) / "qualify"


def _identity(
    path: Path, given: Path, role: str, levels: tuple[str, ...], tol: Mapping[str, float], readable: bool
) -> dict[str, Any]:
    """The component's identity; its model description only when the guarded reading found it
    ``readable`` (a member beyond the limits is never read)."""
    found: dict[str, Any] = {"fmu": str(given), "role": role}
    try:
        with path.open("rb") as fh:
            digest = hashlib.file_digest(fh, "sha256")
        found |= {"size [bytes]": path.stat().st_size, "sha256": digest.hexdigest()}
        if readable:
            from ...interface import fmu_interface

            declared = fmu_interface(path)
            found |= {
                "modelName": declared.model_name,
                "guid": declared.guid,
                "fmiVersion": declared.fmi_version,
                "generationTool": declared.generation_tool or "",
            }
        else:
            found["unreadable"] = "not an FMU the contract level could read (contract.file says why)"
    except Exception as exc:  # an unreadable file is reported by the contract level; keep what we have
        found["unreadable"] = " ".join(str(exc).split())[:200]
    found |= {
        "levels": ", ".join(levels),
        "tolerances": ", ".join(f"{k}={v:g}" for k, v in tol.items()),
        "date (UTC)": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
    }
    return found


def qualify(
    fmu: str | Path | None,
    role: str,
    report: str | Path,
    *,
    scenario: str | Path | None = None,
    rename: Mapping[str, str] | None = None,
    only: Iterable[str] | None = None,
    skip: Iterable[str] | None = None,
    tolerance: Iterable[str] | Mapping[str, float] | None = None,
    fmu_dir: str | Path | None = None,
    progress: Callable[[Check], None] | None = None,
    limits: ArchiveLimits | None = None,
) -> QualifyReport:
    """Run the qualification battery on a component and write its report.

    Parameters
    ----------
    fmu
        The candidate ``.fmu``; None takes the FMU of ``role``'s entry in ``scenario``.
    role
        ``"plant"`` or ``"controller"``.
    report
        The report folder: absent, empty or an earlier report, replaced whole at the end (the files are
        written into ``REPORT.partial-<time>`` beside it first; a qualification stopped before its end,
        by Ctrl-C or an error, leaves the earlier report as it was and removes its own files).
    scenario
        A ``.toml`` scenario (or shipped name) whose ``role`` entry gives the renames, the connections'
        factors and offsets and the parameters, as ``softarm run`` reads them.
    rename
        Contract name -> FMU name, applied over the scenario's renames.
    only, skip
        Levels to run or leave out (names of :data:`LEVELS`, comma-separated items allowed).
    tolerance
        ``KEY=VALUE`` items or a mapping over :data:`TOLERANCES` (units there).
    fmu_dir
        Where our FMUs are (the other role and the reference); default: where ``softarm build`` puts them,
        built if missing.
    progress
        Called with each check as it is decided.
    limits
        What the FMU's archive must keep to be unpacked (:class:`orchestrator.archive.ArchiveLimits`:
        members, their sizes); default: the limits of ``softarm run``.

    Returns
    -------
    QualifyReport
        Every check; ``passed`` exactly when none failed.

    Raises
    ------
    QualifyError
        Unknown role, level or tolerance, a malformed rename, no FMU given; (``ReportFolderError``) a
        report folder that holds files no qualification wrote.
    OutputBusyError
        Another qualification, run or sweep is writing the report folder (or a folder holding it).
    """
    from ...outdir import OutputTransaction
    from ..runs import default_fmu_dir
    from . import levels as lv
    from .report import REPORT_FOLDER, write_report

    if role not in ("plant", "controller"):
        raise QualifyError(f"unknown role {role!r}; the roles are plant and controller")
    selected = parse_levels(only, skip)
    tol = parse_tolerances(tolerance)
    if Path(report).exists() and not Path(report).is_dir():  # said before anything is built or run
        raise QualifyError(f"report folder {report} is a file: give a folder (it is made if missing)")
    ours = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    needed = [ours / n for n in ("SoftArmPlant.fmu", "SoftArmController.fmu", "TorquePulse.fmu")]
    if not all(p.is_file() for p in needed):
        from ....fmus.build import build_all

        build_all(ours)
    entry_fmu, names, transforms, parameters = (None, {}, {}, {})
    if scenario is not None:
        entry_fmu, names, transforms, parameters = scenario_entry(scenario, role, ours)
    for key, value in (rename or {}).items():
        if not isinstance(value, str) or not value or not key:
            raise QualifyError(f"rename {key!r}={value!r}: both names must be non-empty")
        names[key] = value
    path = Path(fmu) if fmu is not None else entry_fmu
    if path is None:
        raise QualifyError("no FMU to qualify: give FMU or a scenario whose component has one")
    path = path.resolve()
    if not path.is_file():
        raise QualifyError(f"no FMU file {path}")
    cand = lv.Candidate(path, role, ours, names, transforms, parameters)
    # the path as given (no machine's folder in a report made from a relative path)
    given = Path(fmu) if fmu is not None else path
    output = OutputTransaction(Path(report), REPORT_FOLDER)
    with output, tempfile.TemporaryDirectory(prefix="softarm_qualify_fmu_") as scratch:
        staging = output.stage({"": {"qualify": str(given), "role": role}})
        try:
            admission = lv.admit(path, Path(scratch, "fmu"), limits)
            checks = _levels(cand, selected, tol, staging, admission, progress)
            identity = _identity(path, given, role, selected, tol, bool(admission.version))
            written = write_report(staging, checks, identity)
            _finished(staging, checks)
            output.commit()
        except BaseException:  # Ctrl-C, an error: the earlier report stays as it was, nothing of this one
            output.abandon()
            raise
    return QualifyReport(tuple(checks), {k: output.out / p.name for k, p in written.items()})


def _finished(staging: Path, checks: list[Check]) -> None:
    """The staging folder's metadata.json (its "running" record) says the qualification ended; the
    commit then adds ``complete`` and the list of the files written, with their sha256."""
    from ...outdir import METADATA_NAME, read_json, write_json_atomic

    meta = read_json(staging / METADATA_NAME) or {}
    meta.pop("note", None)
    write_json_atomic(
        staging / METADATA_NAME, {**meta, "status": "ok", "passed": not any(c.failed for c in checks)}
    )


def _levels(
    cand: Candidate,
    selected: tuple[str, ...],
    tol: Mapping[str, float],
    folder: Path,
    admission: Admission,
    progress: Callable[[Check], None] | None,
) -> list[Check]:
    """The checks of the ``selected`` levels on the admitted candidate, figures written into ``folder``;
    every child process started is killed at once when this is interrupted (:class:`.children.Children`)."""
    from . import levels as lv
    from .children import Children

    checks: list[Check] = []

    def add(found: list[Check]) -> None:
        for c in found:
            checks.append(c)
            if progress is not None:
                progress(c)

    children = Children()
    unpacked = {cand.fmu: admission.unpacked} if admission.unpacked is not None else {}
    runner = lv.Runner(tol["run_timeout"], children, _cache_dir(), unpacked)
    if admission.refusal and "contract" not in selected:  # what stops every level is said
        selected = ("contract", *selected)
    runnable = True
    for level in selected:
        if level != "contract" and admission.refusal:
            add([Check(f"{level}.run", level, "N/A", why=admission.refusal)])
            continue
        if level != "contract" and level != "fmi" and not runnable:
            add([Check(f"{level}.run", level, "N/A", why="the contract level found the FMU unable to run")])
            continue
        if level == "contract":
            add(lv.contract_level(cand, tol, admission, children))
            runnable = not any(c.failed for c in checks if c.id in ("contract.runs", "contract.signals"))
        elif level == "fmi":
            add(lv.fmi_level(cand, tol, admission, children))
        elif level == "reference":
            add(lv.reference_level(cand, tol, folder, runner))
        elif level == "closed-loop":
            add(lv.closed_loop_level(cand, tol, folder, runner))
        else:
            add(lv.robustness_level(cand, tol, folder, runner))
    return checks
