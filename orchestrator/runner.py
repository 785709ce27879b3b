"""A study's runs in child processes, written into a staging folder and put in place as one.

``softarm run`` (the parent) checks everything, takes the output folder's lock and creates the staging
folder (:mod:`orchestrator.outdir`); then every run of the study (a main run and its companions) is one
child process, ``python -m softarm.orchestrator.run_process``, all at once where there are cores
(``--jobs``). The processes are started before the checks (:func:`start_processes`): they start Python
and import what a run needs while the parent checks, then wait for their job; one that gets none ends
quietly. A child loads its FMUs, steps, and writes its files in its staging sub-folder: ``results.npz``
+ ``units.json`` (and, on request, ``results.csv``), the table and figures its study derives from them
(:class:`RunProducts`, none by default), and ``metadata.json`` last (with the CPU and wall time of each
phase, ``timings``). The main run's process stays after its report, with what drawing needs imported,
and draws the study's comparison figure of the main run against a companion at the parent's request:
as soon as the companion has written its derived table (it says so on its report pipe), so that the
figure is drawn while the companion still draws its own. Once every child succeeded, the parent
commits the staging folder in place of the target.

The runner knows no study: a study names its :class:`RunProducts` by reference (``"module:attribute"``),
which the parent and each child import (:func:`load_products`).

Signals: the children run in their own sessions, so a terminal's Ctrl-C reaches only the parent, which
passes every SIGINT, SIGTERM and SIGHUP on to each child. In a child, a first one (all three alike) stops
the stepping at the next communication point (the master's deferred handler: never inside an FMU) or,
while the files are written, lets the file being written finish and skips the rest; a second one
interrupts at once. A child whose parent dies (SIGKILL) sees its stdin close and stops the same way.
Each child reports its outcome (status, rows, error with instance, call and time) as one JSON object
on a pipe of its own.
"""

from __future__ import annotations

import contextlib
import errno
import gc
import importlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .errors import (
    OrchestratorError,
    SimulationError,
    SimulationInterruptedError,
    json_record,
)
from .outdir import (
    ENDED_STATUSES,
    METADATA_NAME,
    OutputTransaction,
    check_folder,
    fsync_path,
    pause_point,
    run_folder,
    running_metadata,
    write_json_atomic,
)
from .results import (
    RECORDED_NAME,
    RESULTS_NAME,
    UNITS_NAME,
    Results,
    write_recorded,
)
from .stopping import STOP_SIGNALS, StopSignals, StopToken, stop_requests
from .system import System

__all__ = [
    "ProductError",
    "RunJob",
    "RunOutcome",
    "RunProcess",
    "RunProducts",
    "RunReport",
    "StudyOutcome",
    "StudyRun",
    "execute_run",
    "load_products",
    "run_study",
    "start_processes",
    "write_kept_rows",
]

_FIGURES_PHASE = "figures"


class ProductError(OrchestratorError):
    """The results do not hold what a study's derived table needs (the table is then not written)."""


@dataclass(frozen=True)
class RunProducts:
    """What a study derives from each of its runs, besides ``results.npz`` and ``units.json``.

    Attributes
    ----------
    table
        File name of the derived table; its phase (test hook) is ``write:<table>``, and metadata.json
        says under the name without suffix whether it was written.
    derive
        ``derive(results, system) -> table``; raises :class:`ProductError` when the run lacks what the
        table needs.
    write
        ``write(path, table, csv) -> paths``: the table's file and, with ``csv``, its CSV text too.
    applies
        ``applies(system) -> None``, or why the table does not apply to this system.
    figures
        ``figures(directory, table) -> paths``: the run's figures.
    compare
        ``compare(run_dir, companion_dir, path, title) -> path``: the main run against a companion.
    warm_run
        Import ahead what deriving and drawing a run's products (and the comparison, which the main
        run's process draws) need, or None. ``warm_run(job_arrived)`` runs in a thread of a run's
        process from its start, beside the wait for the job, and starts no further step once
        ``job_arrived()`` is true (it is joined before the run writes its files).
    held
        ``held(system) -> {instance: {input: why}}``: the inputs the study leaves unconnected on
        purpose, and why (metadata.json's ``held_inputs``,
        :func:`orchestrator.provenance.unconnected_inputs`); None: no reasons known.
    """

    table: str
    derive: Callable[[Results, System], np.ndarray]
    write: Callable[[Path, np.ndarray, bool], list[Path]]
    applies: Callable[[System], str | None]
    figures: Callable[[Path, np.ndarray], list[Path]]
    compare: Callable[[Path, Path, Path, str], Path]
    warm_run: Callable[[Callable[[], bool]], None] | None = None
    held: Callable[[System], Mapping[str, Mapping[str, str]]] | None = None

    def __post_init__(self) -> None:
        from .provenance import RESERVED_KEYS

        stem = Path(self.table).stem
        if not stem or stem in RESERVED_KEYS or Path(self.table).name != self.table:
            raise OrchestratorError(
                f"RunProducts.table = {self.table!r}: the derived table needs a plain file name whose stem "
                f"is not a key of metadata.json ({', '.join(sorted(RESERVED_KEYS))})"
            )


def load_products(ref: str | None) -> RunProducts | None:
    """The :class:`RunProducts` named by ``ref`` (``"module:attribute"``); None for None."""
    if ref is None:
        return None
    module, _, name = ref.partition(":")
    products = getattr(importlib.import_module(module), name, None)
    if not isinstance(products, RunProducts):
        raise OrchestratorError(f"{ref!r} does not name the RunProducts of a study")
    return products


@dataclass(frozen=True)
class StudyRun:
    """One run of a study: its system, its label, its folder relative to the output folder ("": the top);
    the times [s] it takes a snapshot at, and the snapshot file it goes on from (None: from the start;
    :mod:`orchestrator.snapshot`)."""

    system: System
    label: str
    rel: str
    snapshot_at: tuple[float, ...] = ()
    resume: str | None = None
    resume_inputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    initial_states: dict[str, str] = field(default_factory=dict)


class ReportError(OrchestratorError):
    """A run's job or report is not what a run process sends (a version mismatch, a cut pipe)."""


@dataclass(frozen=True)
class RunJob:
    """What the parent sends a run process: one JSON line on its stdin (:meth:`to_json`)."""

    system: dict[str, Any]
    label: str
    directory: str
    rel: str
    draw: bool
    progress: bool
    command: tuple[str, ...]
    validate: bool
    spawned: float | None
    report_fd: int
    csv: bool
    snapshot_at: tuple[float, ...] = ()
    resume: str | None = None
    resume_inputs: dict[str, dict[str, Any]] = field(default_factory=dict)
    initial_states: dict[str, str] = field(default_factory=dict)
    #: the study's comparison figure, drawn by this run's process when the parent asks for it after
    #: the report: this run's folder, the companion's, the figure's path and its title (None: none)
    compare: tuple[str, str, str, str] | None = None

    def to_json(self) -> str:
        """One line of JSON."""
        return json.dumps(
            {**self.__dict__, "command": list(self.command), "snapshot_at": list(self.snapshot_at)}
        )

    @classmethod
    def from_json(cls, text: str | bytes) -> RunJob:
        """The job of :meth:`to_json`.

        Raises
        ------
        ReportError
            A field is missing.
        """
        data = json_record(json.loads(text), "a run's job", [f.name for f in fields(cls)], ReportError)
        return cls(
            **{
                **{f.name: data[f.name] for f in fields(cls)},
                "command": tuple(data["command"]),
                "snapshot_at": tuple(data["snapshot_at"]),
                "compare": tuple(data["compare"]) if data["compare"] is not None else None,
            }
        )


@dataclass(frozen=True)
class RunReport:
    """What a run process reports to the parent when it ends: one JSON object on its pipe.

    Attributes
    ----------
    status
        One of :data:`orchestrator.outdir.ENDED_STATUSES`.
    rows
        Rows recorded (None: the process ended without reporting).
    rows_from_snapshot
        Of them, the first rows a run continued from a snapshot took from it (not stepped).
    stepping_wall_time_s
        Wall-clock time of the stepping [s].
    files
        Names of the files written, in order.
    messages, error_log
        The FMUs' warnings and errors; the error's last log lines (shown once).
    conversions
        The unit conversions on connections.
    error_text
        Why the run did not finish (None: it did).
    first_time, last_time
        Time of the first and last row [s] (None: no row).
    """

    status: str
    rows: int | None = None
    rows_from_snapshot: int = 0
    stepping_wall_time_s: float = 0.0
    files: tuple[str, ...] = ()
    messages: tuple[str, ...] = ()
    conversions: tuple[dict[str, Any], ...] = ()
    error_text: str | None = None
    error_log: tuple[str, ...] = ()
    first_time: float | None = None
    last_time: float | None = None

    def __post_init__(self) -> None:
        if self.status not in ENDED_STATUSES:
            raise ReportError(
                f"a run's report has status {self.status!r}, not one of {', '.join(ENDED_STATUSES)}"
            )

    @property
    def ok(self) -> bool:
        """The run finished."""
        return self.status == "ok"

    def to_json(self) -> str:
        """One line of JSON."""
        return json.dumps({f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def from_json(cls, text: str | bytes) -> RunReport:
        """The report of :meth:`to_json`.

        Raises
        ------
        ReportError
            Not a report (a field missing, an unknown status).
        ValueError
            Not JSON.
        """
        data = json_record(json.loads(text), "a run's report", [f.name for f in fields(cls)], ReportError)
        sequences = {"files", "messages", "conversions", "error_log"}
        return cls(
            **{f.name: tuple(data[f.name]) if f.name in sequences else data[f.name] for f in fields(cls)}
        )


#: how a study ended: every run finished and was put in place, a run failed, or it was stopped
STUDY_STATUSES = ("ok", "failed", "interrupted")


@dataclass(frozen=True)
class RunOutcome:
    """One run of a study as it ended (:class:`StudyOutcome`).

    Attributes
    ----------
    label, rel
        The run's label and sub-folder (as in its :class:`StudyRun`).
    report
        What its process reported (None: the run was not started).
    files
        The files of its folder: those the run wrote, then (main run) the study's comparison figure.
    """

    label: str
    rel: str
    report: RunReport | None
    files: tuple[str, ...] = ()


@dataclass(frozen=True)
class StudyOutcome:
    """How :func:`run_study` ended: a record for its caller, which alone turns it into text.

    Attributes
    ----------
    status
        One of :data:`STUDY_STATUSES`.
    target
        The output folder.
    folder
        Where the runs' files are: ``target`` (committed), the staging folder ``target.partial-<time>``
        (a study that did not finish), or None (stopped before any run started: nothing written).
    runs
        Every run, in the order they were started (the companions first, the main run last).
    stopped_by
        The signal name of the first stop request (``"SIGINT"`` for a token set without one); None:
        no stop was requested.
    previous
        What became of an earlier run in ``target`` when this one did not finish: ``"untouched"``,
        ``"removed"`` (``discard_previous``), or None (there was none, or the study finished).
    error
        Why the study failed when every run finished (its comparison figure could not be drawn); None
        otherwise (a failed run says why in its report).
    """

    status: str
    target: Path
    folder: Path | None
    runs: tuple[RunOutcome, ...] = ()
    stopped_by: str | None = None
    previous: str | None = None
    error: str | None = None

    def __post_init__(self) -> None:
        if self.status not in STUDY_STATUSES:
            raise OrchestratorError(
                f"a study's status is one of {', '.join(STUDY_STATUSES)}, not {self.status!r}"
            )

    @property
    def ok(self) -> bool:
        """Every run finished and the study is in place."""
        return self.status == "ok"


# --------------------------------------------------------------------------------- one run
class _PhaseClock:
    """CPU and wall time of a run's phases, for metadata.json's ``timings`` (the benchmark's breakdown).

    ``phases[name] = {"cpu_s", "start", "end"}``: CPU seconds of this process in the phase, and its
    wall-clock start and end (Unix time [s]). ``"start"`` is the process's own start (interpreter,
    imports, reading the job; from ``spawned``, when the parent started it): its CPU is everything
    before the clock was made.
    """

    def __init__(self, spawned: float | None = None) -> None:
        self.phases: dict[str, dict[str, float]] = {}
        self._cpu, self._wall = time.process_time(), time.time()
        began = self._wall if spawned is None else spawned
        self.phases["start"] = {"cpu_s": self._cpu, "start": began, "end": self._wall}

    def mark(self, name: str) -> None:
        cpu, wall = time.process_time(), time.time()
        self.phases[name] = {"cpu_s": cpu - self._cpu, "start": self._wall, "end": wall}
        self._cpu, self._wall = cpu, wall


def _empty_results(system: System, error: SimulationError) -> Results:
    result = Results(("time",), ("s",), np.empty((0, 1)), error.status, error, system.experiment.start)
    error.result = result
    return result


def _simulate(
    system: System,
    progress: Callable[[int, int, float], None] | None,
    validate: bool,
    stop: StopSignals,
    snapshot_at: Sequence[float] = (),
    resume: str | None = None,
    resume_inputs: Mapping[str, Mapping[str, Any]] | None = None,
    initial_states: Mapping[str, str] | None = None,
) -> Results:
    """The master's run; a load failure or an interruption while loading becomes a result without rows.

    The master polls ``stop`` (a stop at the next communication point, never inside an FMU).
    ``snapshot_at``, ``resume``: the times to take snapshots at, the snapshot file to go on from.
    """
    from .master import simulate
    from .snapshot import read_snapshot

    try:
        return simulate(
            system,
            progress=progress,
            progress_every=200,
            raise_on_error=False,
            validate=validate,
            stop=stop,
            snapshot_at=snapshot_at,
            resume=read_snapshot(resume) if resume is not None else None,
            resume_inputs=resume_inputs,
            initial_states={k: Path(v).read_bytes() for k, v in (initial_states or {}).items()},
        )
    except KeyboardInterrupt:  # a second stop request while the FMUs were loaded
        return _empty_results(system, SimulationInterruptedError("interrupted while loading the FMUs"))
    except OrchestratorError as exc:  # an FMU that cannot be loaded, a wiring problem
        return _empty_results(system, SimulationError(str(exc), call="load"))


def execute_run(
    system: System,
    directory: Path,
    label: str,
    *,
    draw: bool = True,
    stop: StopSignals | None = None,
    rel: str = "",
    progress: Callable[[int, int, float], None] | None = None,
    complete: bool = True,
    command: Sequence[str] | None = None,
    validate: bool = True,
    products: RunProducts | None = None,
    spawned: float | None = None,
    snapshot_at: Sequence[float] = (),
    resume: str | None = None,
    resume_inputs: Mapping[str, Mapping[str, Any]] | None = None,
    initial_states: Mapping[str, str] | None = None,
    csv: bool = False,
    warmed: Callable[[], None] | None = None,
    table_written: Callable[[], None] | None = None,
) -> tuple[Results, list[Path], dict[str, Any]]:
    """Run ``system`` and write its files into ``directory``, ``metadata.json`` first and last.

    Parameters
    ----------
    system, directory, label
        What to run, where to write, the scenario's label in metadata.json.
    draw
        Draw the figures.
    stop
        Stop requests (SIGINT, SIGTERM, SIGHUP) noted outside the stepping: the file being written is
        finished, the others are skipped; the second request interrupts at once.
    rel
        The run's sub-folder in the study ("" for the main run), for the test hook's phase names.
    progress
        ``progress(k, n, t_k)`` during the stepping.
    complete
        The value of ``"complete"`` in metadata.json for a run that finished (False inside a staging
        folder, until the study is committed).
    command
        The command line recorded in metadata.json (default: this process's).
    validate
        Validate the FMUs with fmpy while loading them (False: the caller has).
    products
        The study's derived table and figures (default: none).
    spawned
        When this run's process was started (Unix time [s]), for metadata.json's ``timings``.
    snapshot_at
        Times [s] to take a snapshot at, each written as ``snapshot-t<time>.snapshot`` into
        ``directory`` (:mod:`orchestrator.snapshot`), those taken before a failure included.
    resume
        The snapshot file the run goes on from (None: from the start).
    resume_inputs
        Held inputs set once that snapshot's state is restored (:func:`orchestrator.master.simulate`).
    initial_states
        ``{instance: FMU state file}``: instances put in these states after initialisation (a state
        file of fmusim's ``--final-fmu-state-file``, or a snapshot's ``.fmustate``).
    csv
        Also write the tables as CSV text (``results.csv``, the study's table's CSV); the binary files
        are written either way.
    warmed
        Called after the stepping, before the files of rows that were not kept are written: waits for
        what a thread of this process imports and prepares ahead (:attr:`RunProducts.warm_run`).
    table_written
        Called once the study's derived table is written and durable, before the figures (a run's
        process tells its parent, which may then have the study's comparison figure drawn).

    Returns
    -------
    tuple
        The results, the files written, and the final metadata.
    """
    from .provenance import RunWriting, run_metadata

    stop = stop if stop is not None else StopSignals()
    phase = (lambda name: name) if not rel else (lambda name: f"{name}@{rel}")
    meta_path = directory / METADATA_NAME
    if not meta_path.is_file():  # outside a staging folder: say "running" before anything else
        write_json_atomic(meta_path, running_metadata({"scenario": label}))

    def stepping_progress(k: int, n: int, t: float) -> None:
        if k == 0 and "load" not in clock.phases:  # after the FMUs were loaded and the first step
            clock.mark("load")
        if progress is not None:
            progress(k, n, t)
        if 0 < k < n:
            pause_point(phase("step"))

    clock = _PhaseClock(spawned)
    started = time.perf_counter()
    results: Results | None = None
    try:
        pause_point(phase("load"))
        if not stop.requested:
            results = _simulate(
                system,
                stepping_progress,
                validate,
                stop,
                snapshot_at,
                resume,
                resume_inputs,
                initial_states,
            )
    except KeyboardInterrupt:  # a second stop request before the master took SIGINT over
        pass
    if results is None:
        results = _empty_results(
            system, SimulationInterruptedError(f"stopped by {stop.describe()} before loading")
        )
    if results.status == "interrupted":
        stop.note()
    wall = time.perf_counter() - started
    clock.mark("step" if "load" in clock.phases else "load")
    # the first stop request never costs a file: one that ended the stepping leaves its rows to write, and
    # one that came after it finds a run that is over, whose files are written whole (a stranded run
    # helps nobody); only a second one cuts the writing short
    noted = max(stop.count, 1)
    # an interrupted run keeps its rows as recorded (fast, exact) instead of its CSVs, table and figures,
    # which `softarm export-rows` writes on request (:func:`write_kept_rows`)
    keeps_rows = results.status == "interrupted" and len(results) > 0

    writes = _Writes(directory, stop, noted, clock, phase)
    phases: list[_WritePhase] = []
    if results.snapshots:  # first: a run that failed after a snapshot keeps it
        phases.append(_WritePhase("snapshots", lambda: _write_snapshots(results, directory)))
    if keeps_rows:
        phases.append(_WritePhase(RECORDED_NAME, lambda: [write_recorded(results, directory)]))
    elif len(results):
        if warmed is not None:  # not for kept rows, which need nothing of it: a stop stays quick
            try:
                warmed()
            except KeyboardInterrupt:  # a second stop request while waiting: the writes see it
                pass
        phases.append(_WritePhase(RESULTS_NAME, lambda: _write_results(results, directory, csv)))
        if products is not None and products.applies(system) is None:
            phases.append(
                _WritePhase(
                    products.table,
                    lambda: writes.table_files(products, results, system, csv),
                    done=table_written,
                )
            )
            if draw:
                draw_run = products.figures
                phases.append(
                    _WritePhase(
                        _FIGURES_PHASE,
                        lambda: draw_run(directory, writes.table),
                        ready=lambda: writes.table is not None,
                        error_path=directory,
                    )
                )
    writes.run(phases)
    files, skipped, cut = writes.files, writes.skipped, writes.cut
    table_error, write_error = writes.table_error, writes.write_error
    derived: dict[str, str] = {}
    if products is not None:
        if table_error is None and directory / products.table not in files:
            table_error = (
                "no row was recorded"
                if not len(results)
                else products.applies(system)
                or (
                    f"the run was interrupted: its rows are kept in {RECORDED_NAME}"
                    if keeps_rows and directory / RECORDED_NAME in files
                    else "the run stopped or failed before it was written"
                )
            )
        written = "written" if table_error is None else f"not written: {table_error}"
        derived[Path(products.table).stem] = written
    interrupted = None
    if cut is not None or (stop.count > noted and skipped):
        where = f"{cut} is incomplete" if cut is not None else f"not written: {', '.join(skipped)}"
        interrupted = f"interrupted by {stop.describe()} while writing the files ({where})"
    writing = RunWriting(
        files=[p.name for p in files],
        not_written=skipped + ([cut] if cut else []),
        write_error=write_error,
        interrupted=interrupted,
        complete=complete,
        command=command,
        timings=clock.phases,
    )
    held = products.held(system) if products is not None and products.held is not None else None
    meta = run_metadata(system, label, results, wall, derived, writing, held)
    try:
        write_json_atomic(meta_path, meta)
        files.append(meta_path)
    except OSError as exc:  # e.g. the disk is full: the "running" metadata stays, which is recognisable
        write_error = write_error or _write_failure(exc, meta_path)
        meta["status"], meta["error"] = "error", {"message": write_error}
    return results, files, meta


@dataclass(frozen=True)
class _WritePhase:
    """One file (or the figures) a run writes after stepping: its name (the test hook's ``write:<name>``),
    the writer returning the paths written, when it applies, and the path an OSError names by default."""

    name: str
    write: Callable[[], list[Path]]
    ready: Callable[[], bool] = lambda: True
    error_path: Path | None = None
    #: called once its files are written and durable
    done: Callable[[], None] | None = None


class _Writes:
    """Runs a run's write phases in one loop, which owns the pause (test hook), the skip after a later
    stop request or a failed write, the fsync of every file written and the mapping of errors."""

    def __init__(
        self, directory: Path, stop: StopSignals, noted: int, clock: _PhaseClock, phase: Callable[[str], str]
    ) -> None:
        self.directory, self.stop, self.noted, self.clock, self.phase = directory, stop, noted, clock, phase
        self.files: list[Path] = []
        self.skipped: list[str] = []
        self.cut: str | None = None  # the file a second stop request cut short
        self.table: np.ndarray | None = None
        self.table_error: str | None = None
        self.write_error: str | None = None

    def table_files(self, products: RunProducts, results: Results, system: System, csv: bool) -> list[Path]:
        """Derive and write the study's table (kept for the figures); the files written."""
        self.table = products.derive(results, system)
        return _write_table(products, self.directory, self.table, csv)

    def run(self, phases: Sequence[_WritePhase]) -> None:
        """Every phase in turn, then the pause before metadata.json; a second stop request cuts the
        current one short (``KeyboardInterrupt`` is caught here)."""
        current = ""
        try:
            for item in phases:
                if not item.ready():
                    continue
                if current:
                    self.clock.mark(current)
                current = item.name
                if self.stop.count > self.noted or self.write_error is not None:
                    self.skipped.append(item.name)
                    continue
                pause_point(
                    self.phase(f"write:{item.name}")
                )  # a signal here: this one finishes, not the next
                try:
                    written = item.write()
                    for path in written:
                        fsync_path(path)
                    self.files.extend(written)
                    if item.done is not None and written:
                        item.done()
                except ProductError as exc:  # e.g. a swapped-in controller without the diagnostics
                    self.table_error, self.table = str(exc), None
                except OSError as exc:
                    self.write_error = _write_failure(exc, item.error_path or self.directory / item.name)
                    self.table = None if item.name != _FIGURES_PHASE else self.table
            if current:
                self.clock.mark(current)
            current = METADATA_NAME
            pause_point(self.phase(f"write:{METADATA_NAME}"))
            self.stop.disarm()  # metadata.json and the report are written whatever comes now
        except KeyboardInterrupt:  # the second stop request: the file being written is cut short
            self.stop.disarm()
            self.cut = current


def _write_snapshots(results: Results, directory: Path) -> list[Path]:
    """Write the snapshots the run took into ``directory``; their paths."""
    from .snapshot import snapshot_name

    return [s.write(directory / snapshot_name(s.time)) for s in results.snapshots]


def _write_results(results: Results, directory: Path, csv: bool = False) -> list[Path]:
    from .results import CSV_NAME, write_results

    write_results(results, directory, csv=csv)
    return [directory / RESULTS_NAME, *([directory / CSV_NAME] if csv else []), directory / UNITS_NAME]


def _write_table(products: RunProducts, directory: Path, table: np.ndarray, csv: bool = False) -> list[Path]:
    """Write a study's derived table (with ``csv``, its CSV text too); the paths written."""
    return products.write(directory / products.table, table, csv)


def _write_failure(exc: OSError, path: Path) -> str:
    path = Path(exc.filename) if getattr(exc, "filename", None) else path
    full = (errno.EFBIG, errno.ENOSPC, errno.EDQUOT)
    hint = " (the disk is full or a file size limit is set)" if exc.errno in full else ""
    return f"cannot write {path}: {exc.strerror or exc}{hint}"


# --------------------------------------------------------------------------------- the child
#: what the parent sends the main run's process after its report when the study's comparison figure
#: is to be drawn there (one line on its stdin)
_COMPARE_REQUEST = b"compare\n"
#: what a run's process sends its parent on the report pipe once the study's derived table is written
#: (one line before the report): the comparison figure, which reads it, may be drawn from then on
_TABLE_WRITTEN = "table written"


class _ParentLine:
    """The parent's end of stdin after the job, read by a thread: a request to draw the comparison
    figure, or its close. While the run is going, the close means the parent died: the run stops as on
    one SIGINT; after the report it means no comparison is wanted."""

    def __init__(self) -> None:
        self.reported = threading.Event()  # set by the main thread once the report is written
        self.woken = threading.Event()  # a request came, or stdin closed
        self.compare = False
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        received = b""
        # the raw fd: a buffered reader's lock would block the interpreter's exit
        while chunk := os.read(0, 4096):
            received += chunk
            if _COMPARE_REQUEST in received:
                self.compare = True
                self.woken.set()
        self.woken.set()
        if not self.reported.is_set():
            os.kill(os.getpid(), signal.SIGINT)

    def wants_comparison(self) -> bool:
        """After the report: wait for the parent's request (True) or its close of stdin (False)."""
        self.woken.wait()
        return self.compare


def _collect_from_now() -> None:
    """The cyclic garbage collector on, if the process's program turned it off for the imports
    (:mod:`orchestrator.run_process`), with every object made so far frozen out of its walks."""
    if not gc.isenabled():
        gc.freeze()
        gc.enable()


def _products_argument(argv: Sequence[str]) -> str | None:
    """The ``--products REF`` of a run process's command line (see :class:`RunProcess`), or None."""
    return argv[argv.index("--products") + 1] if "--products" in argv[:-1] else None


def _read_job() -> RunJob | None:
    """The job (one JSON line on stdin); None when stdin closes before any byte of it."""
    line = b""
    while not line.endswith(b"\n"):
        chunk = os.read(0, 1)
        if not chunk:
            if not line:
                return None
            raise OrchestratorError("the run's job did not arrive complete on stdin")
        line += chunk
    return RunJob.from_json(line)


def child_main() -> int:
    """The run of a run's process (:mod:`orchestrator.run_process`): its job on stdin, its report on
    ``report_fd``; the exit status."""
    # what every run needs, imported while the parent still checks the scenario (started ahead); the
    # package versions its metadata.json records are read through importlib.metadata
    from importlib import metadata  # noqa: F401

    from . import master  # noqa: F401
    from .console import progress_bar

    products = load_products(_products_argument(sys.argv[1:]))
    warming: threading.Thread | None = None
    arrived = threading.Event()
    if products is not None and products.warm_run is not None:
        # in a thread beside the wait for the job, so that a job that comes first is not kept waiting
        # (matplotlib's import alone may take longer than the parent's checks); it stops preparing when
        # the job arrives, and is joined before the run writes its files
        prepare = products.warm_run
        warming = threading.Thread(target=_warm, args=(lambda: prepare(arrived.is_set),), daemon=True)
        warming.start()
    from .system import system_from_dict

    job = _read_job()
    arrived.set()
    _collect_from_now()
    if job is None:  # started ahead, then not needed (a failed check, a stop before the run)
        return 0
    report_fd = job.report_fd
    with StopSignals(raise_on_second=True) as stop:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # blocked by the parent until now
        parent = _ParentLine()
        system = system_from_dict(job.system)
        results, files, meta = execute_run(
            system,
            Path(job.directory),
            job.label,
            draw=job.draw,
            stop=stop,
            rel=job.rel,
            progress=progress_bar() if job.progress else None,
            complete=False,
            command=job.command,
            validate=job.validate,
            products=products,
            spawned=job.spawned,
            snapshot_at=job.snapshot_at,
            resume=job.resume,
            resume_inputs=job.resume_inputs,
            initial_states=job.initial_states,
            csv=job.csv,
            warmed=warming.join if warming is not None else None,
            table_written=lambda: _tell_parent(report_fd, _TABLE_WRITTEN),
        )
        error = results.error
        report = RunReport(
            status=meta["status"],
            rows=len(results),
            rows_from_snapshot=results.rows_copied,
            stepping_wall_time_s=results.wall_time,
            files=tuple(p.name for p in files),
            messages=tuple(results.messages),
            conversions=tuple(dict(c) for c in results.conversions),
            error_text="; then ".join(str(e) for e in (error, meta.get("write_error")) if e is not None)
            or (meta.get("error") or {}).get("message"),
            error_log=tuple(str(m) for m in error.log) if error is not None else (),
            first_time=float(results.data[0, 0]) if len(results) else None,
            last_time=float(results.data[-1, 0]) if len(results) else None,
        )
        try:
            parent.reported.set()  # from now on the close of stdin is no stop request
            _send_line(report_fd, report.to_json())
            if job.compare is not None and report.ok and parent.wants_comparison():
                _send_line(report_fd, json.dumps(_draw_compare(products, job.compare)))
        except BrokenPipeError:  # the parent is gone (SIGKILL): the files are in place, nobody to tell
            return 1
        finally:
            os.close(report_fd)
    return 0


def _send_line(fd: int, text: str) -> None:
    """``text`` and a newline, written whole to ``fd``."""
    data = (text + "\n").encode("utf-8")
    while data:
        data = data[os.write(fd, data) :]


def _tell_parent(fd: int, text: str) -> None:
    """A note to the parent before the report: lost if the parent is gone, which the report's own
    send finds out (and a parent that died stops the run through stdin's close)."""
    with contextlib.suppress(OSError):
        _send_line(fd, text)


def _draw_compare(products: RunProducts | None, compare: Sequence[str]) -> dict[str, str]:
    """Draw the study's comparison figure (``compare``: this run's folder, the companion's, the figure's
    path and title) and make it durable; ``{"file": name}``, or ``{"error": why}``."""
    run_dir, companion_dir, path, title = compare
    try:
        if products is None:
            raise OrchestratorError("the study has no products to draw its comparison figure with")
        drawn = products.compare(Path(run_dir), Path(companion_dir), Path(path), title)
        fsync_path(drawn)
    except Exception as exc:  # reported to the parent, which says why the study has no comparison
        return {"error": f"{type(exc).__name__}: {exc}"}
    return {"file": drawn.name}


# --------------------------------------------------------------------------------- the parent
def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class RunProcess:
    """A started ``python -m softarm.orchestrator.run_process`` that waits for its run's job on stdin.

    Started before its run is known (``softarm run`` starts them before its checks, which then overlap
    the children's interpreter start and imports), or when its run starts. It starts with the stop
    signals blocked (the mask survives exec) and keeps them blocked until its job arrives: one that
    arrives meanwhile waits until the child's handlers are in place. A process never given a job ends
    quietly when its stdin closes (:meth:`close`, or the parent's end).
    """

    def __init__(self, products: str | None = None) -> None:
        read_fd, write_fd = os.pipe()
        self.spawned = time.time()
        self.products = products  # the study's products, imported by the process before its job arrives
        argv = [sys.executable, "-m", "softarm.orchestrator.run_process"]
        if products is not None:
            argv += ["--products", products]
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            self.proc = subprocess.Popen(
                argv,
                stdin=subprocess.PIPE,
                pass_fds=(write_fd,),
                start_new_session=True,  # a terminal's Ctrl-C reaches the parent only, which passes it on
            )
        except BaseException:
            os.close(read_fd)
            raise
        finally:
            os.close(write_fd)
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        self.read_fd, self.report_fd = read_fd, write_fd

    def close(self) -> None:
        """End a process that was given no job (idempotent)."""
        if self.read_fd < 0:
            return
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        os.close(self.read_fd)
        self.read_fd = -1
        self.proc.wait()


def start_processes(count: int, products: str | None = None) -> list[RunProcess]:
    """``count`` run processes started ahead of their runs for a study with ``products`` (see
    :class:`RunProcess`)."""
    started: list[RunProcess] = []
    try:
        for _ in range(count):
            started.append(RunProcess(products))
    except BaseException:
        for process in started:
            process.close()
        raise
    return started


class _Child:
    """A started child run: its process and the read end of its report pipe."""

    def __init__(
        self,
        run: StudyRun,
        staging: Path,
        draw: bool,
        progress: bool,
        validate: bool = True,
        process: RunProcess | None = None,
        products: str | None = None,
        csv: bool = False,
        compare: tuple[str, str, str, str] | None = None,
    ) -> None:
        from .system import system_to_dict

        self.run = run
        self.stopped = 0  # stop signals passed on to the process
        self.compares = compare is not None  # the process stays after its report, to draw the figure
        self.received = b""  # what came on the report pipe and is not read yet
        self.table_written = False  # the process said its run's derived table is written
        self.report: RunReport | None = None  # its report, once it came (:meth:`feed`)
        self.asked = False  # the comparison figure was requested (:meth:`ask`)
        if process is not None and process.products != products:  # started for another study
            process.close()
            process = None
        process = process if process is not None else RunProcess(products)
        self.proc, self.read_fd = process.proc, process.read_fd
        process.read_fd = -1  # the process is this run's now
        job = RunJob(
            system=system_to_dict(run.system),
            label=run.label,
            directory=str(staging / run.rel),
            rel=run.rel,
            draw=draw,
            progress=progress,
            command=tuple(sys.argv),
            validate=validate,
            spawned=process.spawned,
            report_fd=process.report_fd,
            snapshot_at=run.snapshot_at,
            resume=run.resume,
            resume_inputs=run.resume_inputs,
            initial_states=run.initial_states,
            csv=csv,
            compare=compare,
        )
        if self.proc.stdin is None:  # Popen(stdin=PIPE) always sets it
            raise OrchestratorError("the run's process has no stdin")
        try:
            self.proc.stdin.write((job.to_json() + "\n").encode("utf-8"))
            self.proc.stdin.flush()  # stdin stays open: its end tells the child that the parent died
        except OSError:  # the process has died (e.g. one started ahead that failed at import): feed()
            # then reads no report and says how it ended, as for any run's process that died
            with contextlib.suppress(OSError):
                self.proc.stdin.close()  # the job's unsent bytes are dropped with it
            self.proc.stdin = None

    def stop(self, signum: int) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signum)

    def _line(self) -> bytes | None:
        """The next line on the report pipe (without its newline); None: the pipe closed first."""
        while b"\n" not in self.received:
            chunk = os.read(self.read_fd, 1 << 16)
            if not chunk:
                return None
            self.received += chunk
        line, _, self.received = self.received.partition(b"\n")
        return line

    def feed(self) -> bool:
        """Read what the report pipe has (one read: call it when the pipe is readable, or to block
        until it is) and take its lines: the note that the derived table is written, then the report.
        Whether the report is in (:attr:`report`). A process that is to draw the comparison figure
        (``compare``) and reported that its run finished then stays, waiting for :meth:`compare` or
        :meth:`finish`; any other has ended."""
        if self.report is not None:
            return True
        chunk = os.read(self.read_fd, 1 << 16)
        self.received += chunk
        while self.report is None and b"\n" in self.received:
            line, _, self.received = self.received.partition(b"\n")
            if line == _TABLE_WRITTEN.encode("utf-8"):
                self.table_written = True
            else:
                self.report = self._report(line)
        if self.report is None and not chunk:  # the pipe closed first (a cut report included)
            self.report = self._report(self.received)
        return self.report is not None

    def _report(self, line: bytes) -> RunReport:
        """The report in ``line``; the process is finished unless it is to stay for the comparison."""
        try:
            report = RunReport.from_json(line.decode("utf-8"))
        except (ValueError, ReportError):  # no report, or a cut one
            code = self.finish()
            how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"
            return RunReport("error", error_text=f"the run's process ended by {how} without reporting")
        if not (self.compares and report.ok):
            self.finish()
        return report

    def ask(self) -> None:
        """Ask the process to draw the comparison figure (its job's ``compare``); :meth:`compare` reads
        the answer. A process that is gone answers nothing, which :meth:`compare` reports."""
        if self.asked:
            return
        self.asked = True
        try:
            if self.proc.stdin is None:
                raise BrokenPipeError
            self.proc.stdin.write(_COMPARE_REQUEST)
            self.proc.stdin.flush()
        except OSError:  # gone: compare() finds no answer
            pass

    def compare(self) -> str:
        """Have the process draw the comparison figure (asked now unless :meth:`ask` did): the file's
        name.

        Raises
        ------
        OrchestratorError
            It could not be drawn, or the process ended without answering.
        """
        self.ask()
        try:
            line = self._line() if self.read_fd >= 0 else None
        except OSError:
            line = None
        if line is None:
            code = self.finish()
            raise OrchestratorError(
                f"the main run's process ended (status {code}) before it drew the comparison"
            )
        self.finish()
        try:
            answer = json.loads(line)
            if "error" in answer:
                raise OrchestratorError(f"the comparison figure was not drawn: {answer['error']}")
            return str(answer["file"])
        except (ValueError, TypeError, KeyError) as exc:  # not the answer the process gives
            raise OrchestratorError(
                f"the main run's process answered {line[:200]!r} about the comparison"
            ) from exc

    def finish(self) -> int:
        """Close the pipes (a process waiting to draw the comparison then ends) and wait for the
        process; its exit status (idempotent)."""
        if self.read_fd >= 0:
            os.close(self.read_fd)
            self.read_fd = -1
        if not self.compares:  # as before there was a comparison: the process ends, then stdin closes
            self.proc.wait()
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
            self.proc.stdin = None
        return self.proc.wait()


def study_output(
    out: Path,
    jobs: int | None,
    run_files: tuple[str, ...],
    run_dirs: tuple[str, ...],
    say: Callable[[str], None] | None = None,
) -> OutputTransaction:
    """The checks of ``--out`` and ``--jobs`` that need no lock; the output transaction of ``out``, not
    yet open (:func:`run_study` opens it: the lock, a repair, the check of the folder under the lock).

    The CLI calls it before anything else is touched (no build, no FMU loaded): a folder that cannot be
    ours is refused here at once, from a look without the lock (nothing is created for a command that
    then fails its checks), and once more, for certain, under the lock when the runs begin.

    Raises
    ------
    OrchestratorError
        ``jobs`` < 1, or ``out`` holds the current folder (:class:`orchestrator.outdir.OutputTransaction`).
    """
    if jobs is not None and jobs < 1:
        raise OrchestratorError(f"--jobs {jobs}: give 1 or more runs at the same time")
    output = OutputTransaction(out, run_folder(run_files, run_dirs), say)
    check_folder(output.out, output.kind)
    return output


def run_study(
    runs: Sequence[StudyRun],
    out: Path,
    *,
    jobs: int | None = None,
    draw: bool = True,
    discard_previous: bool = False,
    comparison: tuple[str, str, str] | None = None,
    run_files: tuple[str, ...] = (),
    run_dirs: tuple[str, ...] = (),
    echo: Callable[[str], None] | None = None,
    validate: bool = True,
    products: str | None = None,
    processes: list[RunProcess] | None = None,
    output: OutputTransaction | None = None,
    stop: StopToken | None = None,
    csv: bool = False,
) -> StudyOutcome:
    """Run a study's runs in child processes into a staging folder; commit it in place of ``out``.

    Parameters
    ----------
    runs
        The runs; the first is the main run (``rel == ""``). They are started last first (companions first).
    out
        The output folder.
    jobs
        Runs at the same time (default: as many as there are usable cores, at most the number of runs).
    draw
        Draw figures.
    discard_previous
        If the study does not finish, remove the previous run in ``out`` too.
    comparison
        ``(companion sub-folder, figure file, title)`` of the figure of the main run against that
        companion (``products.compare``), drawn by the main run's process once its run has finished and
        the companion's derived table is written (the companion may still be drawing its figures); it
        is part of the study when every run finishes.
    run_files, run_dirs
        The file names and sub-folders a softarm run writes (what may be replaced in ``out``).
    echo
        Where progress lines go (default: stderr): the runs started, an interrupted commit completed.
    validate
        Validate the FMUs with fmpy in the runs (False: the caller has).
    products
        ``"module:attribute"`` of the study's :class:`RunProducts` (default: none).
    processes
        Run processes started ahead (:func:`start_processes` with the same ``products``), used first;
        the runs take them from the list, and the ones left are ended when the study ends.
    output
        The transaction of ``out`` (:func:`study_output`; default: made here), opened here and closed
        when the study ends.
    stop
        Stop requests from elsewhere (another thread, the Python API), passed on to the runs as SIGINT
        is; SIGINT, SIGTERM and SIGHUP are handled either way (in the main thread).
    csv
        The runs also write their tables as CSV text (:func:`execute_run`).

    Returns
    -------
    StudyOutcome
        How it ended (``"ok"``, ``"failed"``, ``"interrupted"``), where the files are, every run's report.
    """
    # the comparison figure is drawn by the main run's process, which has what drawing needs imported
    # and warm, as soon as its run has finished and the companion's table is written (:meth:`_Child.ask`)
    drawer: _Child | None = None
    try:
        say = echo or (lambda line: print(line, file=sys.stderr, flush=True))
        derives = load_products(products)  # a wrong reference fails here, before anything is touched
        if output is None:
            output = study_output(out, jobs, run_files, run_dirs, say)
        out = output.out
        jobs = min(len(runs), jobs or usable_cores())
        with output:  # the lock, a repair, the check: once
            live: list[_Child] = []
            passing = threading.RLock()  # re-entrant: a signal may land while the main thread passes one on

            def pass_on(signum: int | None = None) -> None:
                """Every live child gets as many stop signals as were requested (at most two: the second
                interrupts at once), each one once: from a signal handler, another thread, or a child
                just started."""
                with passing:
                    for child in list(live):
                        while child.stopped < min(signals.count, 2):
                            child.stopped += 1
                            child.stop(signals.first or signal.SIGINT)

            with stop_requests(stop) as signals, signals.listening(pass_on):
                staging = output.stage({r.rel: {"scenario": r.label} for r in runs})
                reports: dict[str, RunReport] = {}
                wanted = draw and comparison is not None and derives is not None
                pending = list(reversed(runs))  # the reference run first, as before
                while pending and not signals.requested:
                    batch, pending = pending[:jobs], pending[jobs:]
                    for run in batch:
                        exp = run.system.experiment
                        span = exp.stop - exp.start
                        say(f"running {run.label} ({span:g} s, {exp.algorithm}) into {out / run.rel}")
                        shown = (
                            len(batch) == 1 or run.rel == ""
                        )  # parallel: one progress line, the main run's
                        # signals blocked from the start of the child until it is in `live`: none is lost
                        # between the two, and those that came before are passed on now
                        mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
                        try:
                            ahead = processes.pop(0) if processes else None
                            compare = None
                            if wanted and run.rel == "":
                                rel, name, title = comparison  # type: ignore[misc]  # wanted: given
                                compare = (str(staging), str(staging / rel), str(staging / name), title)
                            child = _Child(run, staging, draw, shown, validate, ahead, products, csv, compare)
                            if compare is not None:
                                drawer = child
                            with passing:
                                live.append(child)
                            pass_on()
                        finally:
                            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
                    # poll, not select: a report pipe may have a descriptor above select's 1024 (an
                    # API caller with many files open)
                    waiting = {child.read_fd: child for child in live}
                    pipes = select.poll()
                    for fd in waiting:
                        pipes.register(fd, select.POLLIN)
                    while waiting:
                        for fd, _ in pipes.poll():
                            child = waiting[fd]
                            if child.feed():  # the report is in (the pipe may be closed now)
                                pipes.unregister(fd)
                                del waiting[fd]
                                reports[child.run.rel] = child.report  # type: ignore[assignment]
                                with passing:
                                    live.remove(child)
                        if drawer is not None and _comparison_ready(drawer, comparison, live, reports):
                            drawer.ask()  # drawn while the companion still draws its own figures
                    if jobs == 1 and not all(r.ok for r in reports.values()):
                        break  # one after the other: a failed run ends the study
                if not reports:  # stopped before any run started: nothing to keep
                    output.abandon()
                    return StudyOutcome("interrupted", out, None, stopped_by=signals.describe())
                extra: list[str] = []
                all_ok = len(reports) == len(runs) and all(r.ok for r in reports.values())
                # every run stepped to its end and wrote its files: a stop request that came after that
                # (while they wrote, or now) stops nothing any more; the study is completed and committed
                failure: str | None = None  # why the study failed although every run finished
                if drawer is not None and (all_ok or drawer.asked):
                    # asked while a run was still writing, it is answered whatever became of that run:
                    # the figure, drawn from two written tables, is listed with the files kept
                    try:
                        extra = _draw_comparison(staging, comparison[1], drawer)  # type: ignore[index]
                    except OrchestratorError as exc:
                        if all_ok:
                            failure = str(exc)
                commits = all_ok and failure is None
                outcomes = tuple(_run_outcome(run, reports.get(run.rel), extra) for run in reversed(runs))
                stopped_by = signals.describe() if signals.requested else None
                if commits:
                    output.commit()
                    if stopped_by is not None:
                        late = f"{stopped_by} came after every run had finished"
                        say(f"{late}: the results are complete in {out}")
                    return StudyOutcome("ok", out, out, outcomes, stopped_by)
                interrupted = failure is None and (
                    signals.requested or any(r.status == "interrupted" for r in reports.values())
                )
                status = "interrupted" if interrupted else "failed"
                cause = failure or _study_cause(runs, reports, signals)
                output.partial("interrupted" if interrupted else "error", cause)
                previous = None
                if discard_previous:
                    output.discard_previous()
                    previous = "removed"
                elif out.exists():
                    previous = "untouched"
                return StudyOutcome(status, out, staging, outcomes, stopped_by, previous, failure)
    finally:
        for process in processes or ():
            process.close()
        if drawer is not None:  # not asked to draw (a run failed, an error here): it ends now
            drawer.finish()


def _run_outcome(run: StudyRun, report: RunReport | None, extra: Sequence[str]) -> RunOutcome:
    """The record of one run; the main run's files include the study's comparison figure (``extra``)."""
    if report is None:
        return RunOutcome(run.label, run.rel, None)
    return RunOutcome(run.label, run.rel, report, (*report.files, *(extra if run.rel == "" else ())))


def _study_cause(runs: Sequence[StudyRun], reports: dict[str, RunReport], stop: StopSignals) -> str:
    for run in reversed(runs):
        report = reports.get(run.rel)
        if report is not None and not report.ok:
            return f"{run.label}: {report.error_text or report.status}".splitlines()[0]
    if stop.requested:
        return f"stopped by {stop.describe()}"
    missing = [r.label for r in runs if r.rel not in reports]
    return f"not run: {', '.join(missing)}"


def _warm(prepare: Callable[[], None]) -> None:
    """``prepare()`` in a run's warm-up thread; an error is left to the phase that needs the module,
    which imports it again and reports it there."""
    try:
        prepare()
    except Exception:
        pass


def _comparison_ready(
    drawer: _Child,
    comparison: tuple[str, str, str] | None,
    live: Sequence[_Child],
    reports: Mapping[str, RunReport],
) -> bool:
    """Whether the comparison figure can be drawn now: the main run (``drawer``) finished, and the
    companion (``comparison[0]``) wrote its derived table or finished too."""
    if comparison is None or drawer.report is None or not drawer.report.ok:
        return False
    companion = reports.get(comparison[0])
    if companion is not None:
        return companion.ok
    return any(c.run.rel == comparison[0] and c.table_written for c in live)


def _draw_comparison(staging: Path, name: str, drawer: _Child) -> list[str]:
    """The comparison figure ``name``, drawn by the main run's process ``drawer`` into ``staging``, added
    to the main run's metadata.json; its name."""
    pause_point(f"write:{name}")
    path = staging / drawer.compare()
    # the main run's record lists it with the files the run wrote before (commit adds its checksum)
    from .outdir import read_json

    meta = read_json(staging / METADATA_NAME)
    if meta is not None:
        meta["files"] = [*(f for f in meta.get("files", ()) if f != path.name), path.name]
        write_json_atomic(staging / METADATA_NAME, meta)
    return [path.name]


def write_kept_rows(
    directory: Path, products: RunProducts | None, system: System, draw: bool = True, csv: bool = False
) -> list[Path]:
    """Write the files an interrupted run left out, from the rows it kept (``rows.npz``).

    ``results.npz`` (with ``csv``, ``results.csv`` too) and ``units.json``, the study's table and
    (``draw``) its figures, exactly as the run would have written them from the same rows; metadata.json
    then lists them. The folder stays what it
    was (a partial run stays partial).

    Raises
    ------
    OrchestratorError
        ``directory`` holds no kept rows, or they cannot be read.
    """
    from .outdir import read_json, record_written
    from .results import read_recorded

    results = read_recorded(directory)
    written = _write_results(results, directory, csv)
    if products is not None and products.applies(system) is None:
        table = products.derive(results, system)
        written += _write_table(products, directory, table, csv)
        if draw:
            written += products.figures(directory, table)
    meta = read_json(directory / METADATA_NAME) or {}
    meta["files"] = sorted({*meta.get("files", ()), *(p.name for p in written)})
    if products is not None and directory / products.table in written:
        meta[Path(products.table).stem] = "written"
    write_json_atomic(directory / METADATA_NAME, meta)
    record_written(directory, written)
    return written
