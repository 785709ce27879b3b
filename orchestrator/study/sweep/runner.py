"""Running a sweep: serially in this process, or on Dask (a local cluster, or one at ``tcp://HOST:PORT``).

Survival rules (README "Sweeps"):

* a sample whose co-simulation fails is a row with ``status = error`` and its message;
* a worker process that dies (kill -9, segfault) has its batch of samples rescheduled by Dask on
  another worker (its finished samples are kept: each is published as it finishes). After
  ``distributed.scheduler.allowed-failures`` + 1 deaths with that batch (softarm's local cluster:
  :data:`RETRIES` = 3, so 4 attempts; an external scheduler: its own setting, default 3) the sample
  that was running is recorded with ``status = lost`` and those never started run again in another
  batch. The ``attempts`` column is the number of times the sample was started (1 + the worker deaths
  during it), counted from the Dask event every attempt logs (topic ``softarm-sweep``: sample, worker,
  pid);
* a stop request (Ctrl-C, SIGTERM, SIGHUP: :class:`~orchestrator.stopping.StopSignals`; or a stop
  token given by the caller) stops scheduling, cancels the samples in flight, keeps every finished row
  and reports how many were not run; ``--resume`` runs only the samples not in the journal (and the
  lost ones);
* every worker process is restarted after ``recycle_after`` samples that instantiated FMUs, which
  bounds its memory (pythonfmu keeps ~50 kB per FMU instantiation). A worker keeps its FMU instances
  between samples (:class:`~.task.SampleCache`, reset between them), so normally only its first sample
  instantiates them and it is never restarted.

A Dask task runs a batch of samples (:func:`.task.run_samples`): one sample until their time is
known, then about :data:`_BATCH_S` of them, fewer towards the end (a share of what is left per worker
thread), so that Dask's cost per task is shared. Each finished sample's row is published at once as a
Dask event (:func:`.task.rows_topic`) and recorded when it arrives: the progress and the journal follow
every sample, not every batch. While the samples are short (a median below :data:`_PIPELINE_BELOW_S`)
a worker thread has the next batch waiting beside the one it runs, so that it never waits for the
round trip to the sweep's process between two; a sample is never queued behind a long one. The sweep's
process waits for finished samples without polling (a published row or a finished batch wakes it).
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import itertools
import json
import logging
import os
import shutil
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from ...errors import OrchestratorError
from ...outdir import (
    PARTIAL_TAG,
    WRITTEN_KEY,
    FolderKind,
    OutputTransaction,
    check_written,
    exchange_path,
    fsync_path,
    is_softarm_journal,
    is_softarm_sweep,
    write_json_atomic,
    written_files,
)
from ...stopping import StopSignals, StopToken, stop_requests
from ...system import System
from .description import SweepSpec
from .sampling import Sample, make_samples
from .table import (
    CSV_NAME,
    JOURNAL_NAME,
    METADATA_NAME,
    PARQUET_NAME,
    Journal,
    SweepTableError,
    read_journal,
    rows_to_frame,
    write_table,
)
from .task import SampleCache, SampleRow, SampleRowError, make_job, prepare_fmus, run_sample

__all__ = [
    "CONNECT_TIMEOUT_S",
    "RETRIES",
    "SchedulerError",
    "SweepNotStartedError",
    "SweepOutcome",
    "check_scheduler_address",
    "probe_scheduler",
    "run_sweep",
    "sweep_digest",
]

#: allowed-failures of softarm's local cluster: a sample may see this many worker deaths and still run
RETRIES = 3
#: softarm's local cluster: RETRIES, its worker processes without Dask's MALLOC_TRIM_THRESHOLD_ (set,
#: it also fixes glibc's threshold for mmap: every array above 128 kB is mapped afresh and page-faulted
#: at each sample, which made a sample of native FMUs half as slow again), forked by their nannies;
#: Dask's one thread per numerical library stays
_LOCAL_CLUSTER_CONFIG = {
    "distributed.scheduler.allowed-failures": RETRIES,
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # each nanny forks its worker from what it preloaded (cluster.py); fork is Linux's, elsewhere spawn
    "distributed.worker.multiprocessing-method": "fork" if sys.platform.startswith("linux") else "spawn",
}
RUNS_DIR = "runs"
#: s: how long a scheduler at ``--scheduler`` has to accept the connection and answer as Dask does
CONNECT_TIMEOUT_S = 30.0
_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


class SchedulerError(OrchestratorError):
    """``--scheduler`` is malformed, unreachable, or does not answer as a Dask scheduler."""


class SweepNotStartedError(OrchestratorError):
    """The sweep was stopped (Ctrl-C, SIGTERM, SIGHUP) before its first sample: nothing was changed."""


#: a sweep's folder: its table, metadata and figures, its kept results; its journal says it is softarm's
SWEEP_FOLDER = FolderKind(
    "sweep",
    JOURNAL_NAME,
    is_softarm_journal,
    (JOURNAL_NAME, CSV_NAME, PARQUET_NAME, METADATA_NAME, "fig_*.png"),
    folders=(RUNS_DIR,),
    example="sweep",
    error=SweepTableError,
)


@dataclass(frozen=True)
class SweepOutcome:
    """How a sweep ended.

    Attributes
    ----------
    out_dir
        The result folder.
    frame
        The result table (pandas DataFrame), every finished sample.
    total, ok, failed, lost, not_run
        Sample counts.
    interrupted
        A stop request (Ctrl-C, SIGTERM, SIGHUP, a stop token) stopped the sweep.
    files
        Files written.
    """

    out_dir: Path
    frame: Any
    total: int
    ok: int
    failed: int
    lost: int
    not_run: int
    interrupted: bool
    files: tuple[Path, ...]

    @property
    def status(self) -> str:
        """``"interrupted"`` (stopped), ``"failed"`` (a sample failed or was lost) or ``"ok"``."""
        if self.interrupted:
            return "interrupted"
        return "failed" if self.failed + self.lost else "ok"


# ----------------------------------------------------------------------------------- progress
class Progress:
    """Done/failed counts and the time left on stderr: a bar on a terminal, else a line per 10 %."""

    def __init__(self, total: int, already: int, stream: TextIO | None = None, width: int = 30) -> None:
        self.total, self.done, self.failed = total, already, 0
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.started = time.perf_counter()
        self.session = 0
        self.tty = self.stream.isatty()
        self.tenth = 10 * already // max(total, 1)

    def update(self, row: SampleRow) -> None:
        """Count one finished row and redraw."""
        self.done += 1
        self.session += 1
        self.failed += row.status != "ok"
        elapsed = time.perf_counter() - self.started
        left = (self.total - self.done) * elapsed / self.session
        fraction = self.done / max(self.total, 1)
        text = (
            f"{self.done}/{self.total} done, {self.failed} failed, "
            f"{_duration(left)} left ({_duration(elapsed)} so far)"
        )
        if self.tty:
            bar = "#" * int(self.width * fraction)
            end = "\n" if self.done >= self.total else ""
            print(f"\r  [{bar:.<{self.width}}] {text}   ", end=end, file=self.stream, flush=True)
        elif int(10 * fraction) > self.tenth or self.done >= self.total:
            self.tenth = int(10 * fraction)
            print(f"  {text}", file=self.stream, flush=True)

    def close(self) -> None:
        """End the bar's line."""
        if self.tty and self.done < self.total:
            print(file=self.stream, flush=True)


def _duration(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


# --------------------------------------------------------------------------------------- folder
def sweep_partials(out_dir: Path) -> list[Path]:
    """The partial folders of sweeps into ``out_dir`` (``OUT.partial-<time>`` holding a sweep journal),
    oldest first."""
    return sorted(
        p
        for p in out_dir.parent.glob(f"{glob.escape(out_dir.name)}{PARTIAL_TAG}*")
        if p.is_dir() and not p.is_symlink() and is_softarm_sweep(p, JOURNAL_NAME)
    )


def _journal_less_partials(out_dir: Path) -> list[Path]:
    """Partial folders of sweeps into ``out_dir`` whose journal is gone: their ``metadata.json`` is a
    sweep's (it names the description's sha256), but no ``rows.jsonl`` is beside it."""
    from ...outdir import read_json

    found = []
    for folder in sorted(out_dir.parent.glob(f"{glob.escape(out_dir.name)}{PARTIAL_TAG}*")):
        if not folder.is_dir() or folder.is_symlink() or (folder / JOURNAL_NAME).exists():
            continue
        meta = read_json(folder / "metadata.json")
        if isinstance(meta, dict) and "sweep" in meta and "sha256" in meta:
            found.append(folder)
    return found


def resumed_rows(out_dir: Path, digest: str, resume: bool) -> tuple[Path | None, dict[int, SampleRow]]:
    """Where ``--resume`` takes its rows from, and them (nothing is changed).

    ``--resume`` takes the rows of this sweep (same description) from the folder among ``out_dir`` and
    its partial folders (:func:`sweep_partials`, left by interrupted sweeps) that holds the most
    finished samples (``out_dir`` on a tie, then the newest partial).

    Returns
    -------
    (Path or None, dict)
        The folder the rows come from (None: a fresh sweep) and the rows by sample id.

    Raises
    ------
    SweepTableError
        ``--resume`` finds no journal of this sweep.
    """
    if not resume:
        return None, {}
    candidates = [p for p in (out_dir, *reversed(sweep_partials(out_dir))) if (p / JOURNAL_NAME).is_file()]
    orphans = _journal_less_partials(out_dir)
    if not candidates and orphans:  # an earlier run left folders, but their journals are gone
        names = ", ".join(p.name for p in orphans)
        raise SweepTableError(
            f"--resume: the partial sweep folder(s) {names} beside {out_dir} hold no {JOURNAL_NAME} (the "
            "journal of finished samples was removed): there is nothing to resume from; run the sweep "
            "without --resume (`softarm clean` lists and removes the partial folders)"
        )
    if not candidates:
        raise SweepTableError(f"--resume: {out_dir} holds no {JOURNAL_NAME} (no earlier run of this sweep)")
    found: list[tuple[int, int, Path, dict[int, SampleRow]]] = []
    refused: SweepTableError | None = None
    for order, folder in enumerate(candidates):
        try:
            rows = read_journal(folder / JOURNAL_NAME, digest)
        except SweepTableError as exc:  # another description's sweep: not this one's rows
            refused = refused or exc
            continue
        finished = sum(row.status in ("ok", "error") for row in rows.values())
        found.append((-finished, order, folder, rows))
    if not found:  # every candidate belongs to another description
        raise refused or SweepTableError(f"--resume: {out_dir} holds no journal of this sweep")
    _, _, source, rows = min(found, key=lambda f: (f[0], f[1]))
    check_written(source)  # the rows as the earlier sweep left them (a sweep killed lists none)
    return source, rows


def _copy_rows(source: Path, staging: Path) -> None:
    """The journal and kept results of ``source`` (an earlier run of the sweep) into ``staging``."""
    shutil.copy2(source / JOURNAL_NAME, staging / JOURNAL_NAME)
    if (source / RUNS_DIR).is_dir():
        shutil.copytree(source / RUNS_DIR, staging / RUNS_DIR, symlinks=True)


# ------------------------------------------------------------------------------------- scheduler
def check_scheduler_address(address: str) -> tuple[str, str, int]:
    """Split ``SCHEME://HOST:PORT``; the scheme, host and port.

    Raises
    ------
    SchedulerError
        The address lacks a scheme among tcp, tls, ws, wss, ucx, a host, or a port in 1 ... 65535.
    """
    from urllib.parse import urlsplit

    form = "give it as tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)"
    try:
        parts = urlsplit(address)
        port = parts.port
    except ValueError as exc:  # e.g. a port that is not a number or out of range
        raise SchedulerError(f"--scheduler {address!r} is not an address ({exc}); {form}") from None
    if parts.scheme not in _SCHEMES or not parts.hostname or port is None or not 0 < port < 65536:
        raise SchedulerError(f"--scheduler {address!r} is not a Dask scheduler address; {form}")
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise SchedulerError(f"--scheduler {address!r} has more than SCHEME://HOST:PORT; {form}")
    return parts.scheme, parts.hostname, port


def probe_scheduler(address: str, timeout: float | None = None) -> None:
    """Connect to ``address`` and ask for its identity as a Dask client does, within ``timeout`` [s]
    (default :data:`CONNECT_TIMEOUT_S`).

    Ctrl-C while waiting raises ``KeyboardInterrupt`` at once (the wait runs in this thread's event loop).

    Raises
    ------
    SchedulerError
        Nothing accepts the connection, or what does is not a Dask scheduler, within ``timeout``.
    """
    import asyncio

    from distributed.comm import connect

    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout

    async def identity() -> Any:
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            await comm.close()

    try:
        answer = asyncio.run(asyncio.wait_for(identity(), timeout))
    except TimeoutError:
        raise SchedulerError(
            f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s (nothing listens there, "
            "or what listens is not Dask)"
        ) from None
    except OSError as exc:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({exc})") from None
    except Exception as exc:  # whatever a non-Dask peer makes Dask's protocol raise
        raise SchedulerError(
            f"--scheduler {address}: what answers there is not a Dask scheduler ({type(exc).__name__})"
        ) from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise SchedulerError(f"--scheduler {address}: what answers there is not a Dask scheduler")


# ------------------------------------------------------------------------------------------ run
def run_sweep(
    spec: SweepSpec,
    system: System,
    out_dir: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    serial: bool = False,
    resume: bool = False,
    draw: bool = True,
    log: Callable[[str], None] | None = None,
    stream: TextIO | None = None,
    stop: StopToken | None = None,
) -> SweepOutcome:
    """Run every sample of ``spec`` not yet done and write the table, metadata and figures.

    Parameters
    ----------
    spec, system
        The checked description and its base system (:func:`.description.load_sweep`).
    out_dir
        Result folder.
    scheduler
        ``tcp://HOST:PORT`` of a running Dask scheduler; None starts a local cluster.
    workers
        Worker processes of the local cluster (default: one per core).
    serial
        Run the samples one after the other in this process (no Dask).
    resume
        Keep the rows in ``out_dir``'s journal and run only the missing (and lost) samples.
    draw
        Draw the figures.
    log
        Where status lines go (default: stderr).
    stream
        Where the progress bar goes (default: stderr).
    stop
        Stop requests from elsewhere (e.g. another thread, through the Python API): polled between
        samples and by the master (serial), or while the samples run on Dask, whose samples in flight
        are then cancelled. SIGINT, SIGTERM and SIGHUP set this sweep's own token (in the main thread;
        a second one raises ``KeyboardInterrupt``). Either way the finished rows are kept and the table
        written.
    """
    say = log or (lambda text: print(text, file=sys.stderr, flush=True))
    held = {name: value for name, value in spec.fixed.items() if name in spec.held}
    job = make_job(system, spec.base, spec.metrics, spec.windows, spec.keep_results, spec.snapshot, held)
    digest = sweep_digest(spec, job)
    samples = make_samples(spec)
    output = OutputTransaction(out_dir, SWEEP_FOLDER, say)
    out_dir = output.out
    if scheduler is not None:
        check_scheduler_address(scheduler)
    # one sweep or run per folder tree (lock, repair, check); SIGINT, SIGTERM, SIGHUP and `stop` set `token`
    closing: list[threading.Thread] = []  # the local cluster's close, while the table is written
    with output, stop_requests(stop, raise_on_second=True) as token, _joined(closing):
        source, done = resumed_rows(out_dir, digest, resume)  # nothing changed yet
        done = {sid: row for sid, row in done.items() if row.status in ("ok", "error") and sid < len(samples)}
        todo = [s for s in samples if s.id not in done]
        if resume:
            say(f"resuming from {source}: {len(done)} of {len(samples)} samples are done, {len(todo)} to run")
        first = {"sweep": spec.source, "journal_sha256": digest}
        progress = Progress(len(samples), len(done), stream)
        recorder = _Recorder(output, digest, source, first, dict(done), progress)
        info: dict[str, Any] = {"mode": "serial" if serial else "dask", "journal_sha256": digest}
        # what the table is written with, imported while the samples run (a Dask sweep's process waits);
        # on Dask once the workers have a batch of samples each: before, the import would hold the GIL
        # while this process starts the workers, imports Dask and schedules the first samples
        warming = _Warming(_TABLE_MODULES)
        if serial or not todo:
            warming.start()
        started = time.perf_counter()
        interrupted = False
        try:
            try:
                if not todo:
                    recorder.start()
                elif serial:
                    interrupted = _run_serial(todo, job, digest, recorder, spec.expand, token)
                else:
                    if scheduler is None:  # the local cluster's workers share this machine's FMU folder
                        checking = threading.Thread(
                            target=prepare_fmus, args=(job["fmus"],), name="softarm-sweep-fmus", daemon=True
                        )
                        checking.start()  # while the cluster starts
                        closing.append(checking)
                    interrupted = _run_dask(
                        todo,
                        job,
                        digest,
                        scheduler,
                        workers,
                        spec.recycle_after,
                        recorder,
                        say,
                        info,
                        spec.expand,
                        token,
                        closing,
                        warming.start,
                    )
            finally:
                recorder.close()
                warming.join()
            if not recorder.started:  # stopped while connecting: the previous sweep is as it was
                raise SweepNotStartedError(f"interrupted before the sweep started; {out_dir} is untouched")
            staging = recorder.staging
            rows = recorder.rows
            wall = time.perf_counter() - started
            values = {s.id: s.values for s in samples}
            frame = rows_to_frame(rows.values(), spec.parameters, spec.metrics, values)
            counts = Counter(row.status for row in rows.values())
            not_run = len(samples) - len(rows)
            meta = _metadata(spec, system, samples, counts, not_run, interrupted, wall, info)
            meta.update(
                status="interrupted" if interrupted else "ok",
                complete=False,
                pid=os.getpid(),
                target=str(out_dir),
            )
            if interrupted:
                meta["study_error"] = f"interrupted: {not_run} sample(s) not run"
            files = write_table(frame, staging, meta)
            if draw and len(frame):
                from .figures import draw_sweep_figures, parameter_units

                files += draw_sweep_figures(frame, spec, staging, parameter_units(system, spec))
            # every file of the sweep with its size and sha256, for --resume and readers to check
            listed = {**json.loads(json.dumps(meta, default=str)), WRITTEN_KEY: written_files(staging)}
            write_json_atomic(staging / METADATA_NAME, listed)
        except SweepNotStartedError:
            raise
        except BaseException as exc:
            if recorder.staging is not None:
                if isinstance(exc, KeyboardInterrupt):
                    cause = "interrupted again while the table was being written"
                else:
                    cause = f"{type(exc).__name__}: {exc}".rstrip(": ")
                recorder.fail(cause)
                kept = f"the sweep's rows so far are in {recorder.staging} (not a complete sweep)"
                say(f"  {kept}; {_untouched(out_dir)}")
            raise
        if interrupted:
            fsync_path(staging)
            folder = staging
            say(f"  the partial sweep is in {staging} (`--resume` continues it); {_untouched(out_dir)}")
        else:
            try:
                output.commit()  # the whole folder in place of the previous sweep, in one exchange
            except BaseException:
                if exchange_path(out_dir).exists():  # cut short inside the exchange of entries
                    said = f"the sweep was being put in place of {out_dir}"
                    say(f"  {said}: the next run, sweep, verify or clean of it completes that")
                elif staging.exists():  # not in place: the complete sweep is where it was written
                    say(f"  the sweep is in {staging}, not put in place of {out_dir}; {_untouched(out_dir)}")
                raise
            folder = out_dir
            files = [out_dir / Path(f).relative_to(staging) for f in files]
        if source is not None and source != out_dir and source != staging:
            shutil.rmtree(source, ignore_errors=True)  # its rows are all in the new folder
    return SweepOutcome(
        folder,
        frame,
        len(samples),
        counts.get("ok", 0),
        counts.get("error", 0),
        counts.get("lost", 0),
        not_run,
        interrupted,
        tuple(files),
    )


#: the modules the table is written with (not needed before the samples are done)
_TABLE_MODULES = ("pandas", "pyarrow.parquet")


def _import(modules: Sequence[str]) -> None:
    """Import ``modules`` (those that fail are left for their users to report)."""
    import importlib

    for name in modules:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


class _Warming:
    """:func:`_import` of ``modules`` in a thread of its own, started once (:meth:`start`, again: a
    no-op) and joined if it was (:meth:`join`)."""

    def __init__(self, modules: Sequence[str]) -> None:
        self.thread = threading.Thread(target=_import, args=(modules,), name="softarm-sweep-imports")

    def start(self) -> None:
        if self.thread.ident is None:
            self.thread.start()

    def join(self) -> None:
        if self.thread.ident is not None:
            self.thread.join()


@contextlib.contextmanager
def _joined(threads: list[threading.Thread]) -> Iterator[None]:
    """On the way out, wait for each thread of ``threads`` (as it is then) to end."""
    try:
        yield
    finally:
        for thread in threads:
            thread.join()


def _untouched(out_dir: Path) -> str:
    if out_dir.exists():
        return f"the previous sweep in {out_dir} is untouched"
    return f"{out_dir} was not created"


class _Recorder:
    """The sweep's writes: into its staging folder ``OUT.partial-<time>``, created (with the rows of the
    run resumed) only once the samples are about to run, then one :meth:`finish` per finished
    sample. Nothing of ``OUT`` is touched here."""

    def __init__(
        self,
        output: OutputTransaction,
        digest: str,
        source: Path | None,
        first: Mapping[str, Any],
        rows: dict[int, SampleRow],
        progress: Progress,
    ) -> None:
        self.output, self.digest, self.source, self.first = output, digest, source, dict(first)
        self.rows = rows
        self.progress = progress
        self.journal: Journal | None = None
        self.staging: Path | None = None

    @property
    def started(self) -> bool:
        """The staging folder has been created and the journal opened."""
        return self.journal is not None

    def start(self) -> None:
        """Create the staging folder, with the rows resumed, and open the journal (idempotent)."""
        if self.journal is not None:
            return
        self.staging = staging = self.output.stage({"": self.first})  # its "running" metadata.json
        if self.source is not None:
            _copy_rows(self.source, staging)
        self.journal = Journal(staging / JOURNAL_NAME, self.digest, fresh=self.source is None)

    def finish(self, row: SampleRow) -> None:
        """Record one finished sample: its kept results, its journal line, its row, the progress."""
        self.start()
        if row.results is not None:
            _write_run(self.staging, row.sample, row.results)  # type: ignore[arg-type]  # started above
            row = row.replace(results=None)
        self.journal.add(row)  # type: ignore[union-attr]  # started just above
        self.rows[row.sample] = row
        self.progress.update(row)

    def fail(self, cause: str) -> None:
        """Leave the staging folder as a recognisable partial sweep: status error, the cause, its files."""
        if self.staging is not None:
            self.output.partial("error", cause)

    def close(self) -> None:
        """Close the journal and the progress line."""
        if self.journal is not None:
            self.journal.close()
        self.progress.close()


def sweep_digest(spec: SweepSpec, job: Mapping[str, Any]) -> str:
    """sha256 of the description and of the base system with its FMUs' sha256: what a journal belongs to.

    A changed description, base scenario or FMU makes ``--resume`` refuse the old journal.
    """
    identity = {"sweep": spec.digest(), "system": job["system"]}
    if job.get("snapshot") is not None:  # the journal belongs to this snapshot's bytes too
        identity["snapshot"] = hashlib.sha256(job["snapshot"]).hexdigest()
    text = json.dumps(identity, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _write_run(out_dir: Path, sample_id: int, results: Mapping[str, Any]) -> None:
    import pandas as pd

    folder = out_dir / RUNS_DIR
    folder.mkdir(exist_ok=True)
    pd.DataFrame(results["data"], columns=results["columns"]).to_parquet(
        folder / f"sample-{sample_id:05d}.parquet", index=False
    )
    if "exchange" in results:
        from ..direct import EXCHANGE_COLUMNS

        pd.DataFrame(results["exchange"], columns=list(EXCHANGE_COLUMNS)).to_parquet(
            folder / f"sample-{sample_id:05d}-exchange.parquet", index=False
        )


def _run_serial(
    todo: Sequence[Sample],
    job: Mapping[str, Any],
    digest: str,
    recorder: _Recorder,
    expand: Callable,
    stop: StopToken | None = None,
) -> bool:
    """One sample after the other in this process, the FMUs instantiated once (reset between
    samples); True if a stop request (or Ctrl-C) stopped it."""
    recorder.start()
    cache = SampleCache()
    try:
        for sample in todo:
            if stop is not None and stop.requested:
                return True
            row = run_sample(job, digest, sample.id, expand(sample.values), stop, cache)
            if row.status == "interrupted":
                return True  # stopped inside the co-simulation: that sample is not a result
            recorder.finish(row)
    except KeyboardInterrupt:
        return True
    finally:
        cache.close()
    return False


def _run_dask(
    todo: Sequence[Sample],
    job: Mapping[str, Any],
    digest: str,
    scheduler: str | None,
    workers: int | None,
    recycle_after: int,
    recorder: _Recorder,
    say: Callable[[str], None],
    info: dict[str, Any],
    expand: Callable,
    stop: StopSignals,
    closing: list[threading.Thread],
    ready: Callable[[], None] = lambda: None,
) -> bool:
    """Run the samples on Dask; True if a stop request stopped it (the batches in flight are then
    cancelled). Fills ``info`` for metadata.json; appends to ``closing`` the thread that closes the
    client and the local cluster (join it before the sweep returns); calls ``ready()`` (again and
    again) once the batches sized by the first samples' time are submitted.

    ``stop`` is polled while the samples run. While the cluster starts or is connected to (calls that
    poll nothing), a stop signal raises ``KeyboardInterrupt`` at once (:meth:`StopSignals.raising`).
    """
    import dask.config  # not distributed: the local cluster's workers are started before it is imported

    from .task import EVENT_TOPIC, rows_topic, run_samples

    begun = time.perf_counter()
    timeline: dict[str, float] = {}  # s since the Dask part began: where a sweep's fixed time goes
    info["timeline_s"] = timeline
    cluster = None
    client = None
    dashboard: threading.Timer | None = None
    attempts: Counter[int] = Counter()
    futures: dict[Any, list[Sample]] = {}
    try:
        with stop.raising():  # connecting: nothing of ours runs, and the calls poll no token
            if scheduler is None:
                from .launch import launch_workers

                n = workers or os.cpu_count() or 1
                preload = ("softarm.orchestrator.study.sweep.worker_setup",)
                with dask.config.set(_LOCAL_CLUSTER_CONFIG):  # the configuration the workers inherit
                    # they start while distributed is imported here and the scheduler starts
                    launched = launch_workers(n, preload)
                try:
                    # imported outside the block above: leaving it puts back the configuration as it
                    # was, which would drop the defaults distributed adds when imported
                    from .cluster import local_cluster
                except BaseException:
                    launched.kill()
                    raise
                with dask.config.set(_LOCAL_CLUSTER_CONFIG):
                    # workers that never run the caller's script (a plain script needs no __main__ guard)
                    cluster, client = local_cluster(n, preload, launched)
                say(f"local Dask cluster: {n} worker process(es) at {cluster.scheduler_address}")
            else:
                from distributed import Client

                probe_scheduler(scheduler)  # reachable and speaking Dask, or a clear error in time
                client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s")
                say(f"Dask scheduler {scheduler}")
                client.wait_for_workers(1, timeout=120)
        timeline["workers_ready"] = time.perf_counter() - begun
        if stop.requested:  # set from another thread while connecting
            return True
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        link = client.dashboard_link if _has_dashboard() else None
        if link and cluster is not None:  # the local cluster draws its dashboard once the sweep lasts
            from .cluster import start_dashboard

            dashboard = threading.Timer(_DASHBOARD_AFTER_S, start_dashboard, args=(cluster,))
            dashboard.name, dashboard.daemon = "softarm-sweep-dashboard", True
            dashboard.start()  # cancelled when the samples are done
            say(f"dashboard: {link} (from {_DASHBOARD_AFTER_S:g} s into the sweep)")
        else:
            say(f"dashboard: {link}" if link else "dashboard: not available (pip install 'bokeh>=3.1')")
        info["scheduler"] = client.scheduler.address
        info["allowed_failures"] = client.run_on_scheduler(_allowed_failures)
        info["workers"] = {addr: n for addr, n in client.nthreads().items()}
        slots = max(1, sum(client.nthreads().values()))
        from .worker_setup import SampleCachePlugin

        # each worker keeps its FMU files and instances for all its samples (also after a restart)
        client.register_plugin(SampleCachePlugin(), name=SampleCachePlugin.name)
        recorder.start()  # the sweep is known to start: only now is the older sweep replaced

        queue = as_completed()
        woken = getattr(queue, "thread_condition", None) or threading.Condition()
        streamed: list[SampleRow] = []  # rows published by the workers, not yet recorded
        started: Counter[int] = Counter()  # attempts started per sample (the workers' announcements)
        lock = threading.Lock()

        def on_start(event: tuple[float, Any]) -> None:  # in the client's event loop
            msg = event[1]
            if isinstance(msg, dict) and msg.get("sweep") == digest:
                with lock:
                    started[int(msg["sample"])] += 1

        def on_row(event: tuple[float, Any]) -> None:  # in the client's event loop
            row = _streamed_row(event[1])
            if row is not None:
                with lock:
                    streamed.append(row)
                with woken:
                    woken.notify_all()

        # subscribed before the first batch is submitted (the same stream to the scheduler, in order)
        client.subscribe_topic(EVENT_TOPIC, on_start)
        client.subscribe_topic(rows_topic(digest), on_row)

        job_future = client.submit(_job_value, job, key=f"softarm-job-{digest[:16]}", pure=False)
        session = f"{digest[:16]}-{os.getpid()}-{time.monotonic_ns()}"  # keys of no earlier sweep
        pending = list(reversed(todo))
        waiting = {s.id for s in todo}  # not recorded yet
        per_worker: Counter[str] = Counter()  # samples that instantiated FMUs, per worker process
        placed: Counter[str] = Counter()  # batches in flight placed on each worker
        unrecorded: Counter[str] = Counter()  # their samples not recorded yet, per worker
        where: dict[Any, str] = {}  # batch -> the worker it was placed on
        batch_of: dict[int, Any] = {}  # sample in flight -> its batch
        resubmitted: Counter[int] = Counter()  # samples put back after their batch's worker died
        submitted = itertools.count()  # the batches' numbers, in their keys
        recycled = 0
        # the workers' threads, asked again after a restart, for a worker not known yet, and every
        # _THREADS_S (workers that joined or left): not once per batch, a round trip to the scheduler
        threads = {"by_worker": dict(client.nthreads()), "asked": time.monotonic()}

        def nthreads(again: bool = False) -> dict[str, int]:
            if again or time.monotonic() - threads["asked"] > _THREADS_S:
                threads.update(by_worker=dict(client.nthreads()), asked=time.monotonic())
            return threads["by_worker"]  # type: ignore[return-value]

        durations: list[float] = []  # the wall times of the finished samples on their workers [s]

        def median() -> float | None:
            recent = sorted(durations[-_PIPELINE_OVER:])
            return recent[len(recent) // 2] if recent else None

        def depth() -> int:
            """Batches placed per worker thread: a second one waits on the worker while the samples
            are short (the worker then never waits for the round trip to this process between two),
            never behind a long one."""
            m = median()
            return 2 if m is not None and m < _PIPELINE_BELOW_S else 1

        def batch_size() -> int:
            """Samples per batch: one until a sample's time is known, then about :data:`_BATCH_S`
            of them; towards the end a share of what is left per worker thread, so that none waits
            long for another's last batch."""
            m = median()
            if m is None or job["keep_results"]:  # kept results travel with the batch's result
                return 1
            share = -(-len(pending) // (2 * slots))
            return max(1, min(int(_BATCH_S / max(m, 1e-3)), share, _BATCH_MAX))

        def free_worker() -> tuple[str | None, int]:
            """A worker with a free place (:func:`depth`) and how many samples it may take: as many
            as its samples in flight leave before it is due for a restart (each may instantiate
            FMUs)."""
            places = depth()
            for addr, count in sorted(nthreads().items()):
                room = recycle_after - per_worker[addr] - unrecorded[addr]
                if placed[addr] < count * places and room > 0:
                    return addr, room
            return None, 1

        def submit(addr: str | None, room: int) -> None:
            size = min(batch_size(), room, len(pending))
            batch = [pending.pop() for _ in range(size)]
            fut = client.submit(
                run_samples,
                job_future,
                digest,
                [(s.id, expand(s.values)) for s in batch],
                key=f"softarm-samples-{session}-{next(submitted)}",
                pure=False,
                # a preference, not a rule: if that worker dies, Dask runs the batch elsewhere
                workers=None if addr is None else [addr],
                allow_other_workers=True,
            )
            futures[fut] = batch
            batch_of.update((s.id, fut) for s in batch)
            if addr is not None:
                placed[addr] += 1
                unrecorded[addr] += size
                where[fut] = addr
            queue.add(fut)

        def release(sample: int) -> None:
            """``sample`` is no longer in flight in its batch."""
            placed_on = where.get(batch_of.pop(sample, None))
            if placed_on is not None:
                unrecorded[placed_on] -= 1

        def record(row: SampleRow) -> None:
            """Record a finished sample once (a batch retried after a worker's death runs it again);
            its attempts: the times it was started."""
            if row.sample not in waiting:
                return
            waiting.discard(row.sample)
            release(row.sample)
            with lock:
                row = row.replace(attempts=max(1, started[row.sample]))
            attempts[row.sample] = row.attempts
            if row.status == "ok":
                durations.append(row.wall_time_s)
            addr = row.worker_address
            recorder.finish(row)
            timeline.setdefault("first_sample", time.perf_counter() - begun)
            timeline["last_sample"] = time.perf_counter() - begun
            if addr:
                if addr not in nthreads():
                    nthreads(again=True)
                per_worker[addr] += 1 if row.instantiated else 0

        def take_streamed() -> None:
            with lock:
                rows = streamed[:]
                streamed.clear()
            for row in rows:
                record(row)

        def arrived() -> bool:
            with lock:
                return bool(streamed)

        def killed(samples: list[Sample], exc: BaseException) -> list[SampleRow]:
            """The rows of a batch whose workers died more often than allowed: its samples started and
            not finished are lost; those never started go back to be run (a few times at most)."""
            rows = []
            for sample in samples:
                if sample.id not in waiting:
                    continue
                with lock:
                    ran = started[sample.id]
                if ran or resubmitted[sample.id] >= RETRIES:
                    message = f"the worker running it died {info['allowed_failures'] + 1} times ({exc})"
                    rows.append(_lost_row(sample, message))
                else:
                    resubmitted[sample.id] += 1
                    release(sample.id)
                    pending.append(sample)
            return rows

        def top_up() -> None:
            while pending and not stop.requested:
                target, room = free_worker()
                if target is None and futures:
                    break
                submit(target, room)

        for _ in range(min(slots, len(pending))):
            submit(*free_worker())
        for batch in _completed(queue, stop, arrived):
            take_streamed()  # the samples finished so far, batch or not
            for fut in batch:
                samples = futures.pop(fut)
                try:
                    rows = fut.result()
                except KilledWorker as exc:
                    rows = killed(samples, exc)
                except Exception as exc:  # the task itself could not run (e.g. softarm missing on a worker)
                    error = f"{type(exc).__name__}: {exc}"
                    rows = [_lost_row(s, error).replace(status="error") for s in samples]
                fut.release()
                for row in rows:  # those not published (kept results), or whose event is still on its way
                    record(row)
                addr = where.pop(fut, None)
                if addr is not None:
                    placed[addr] -= 1
                for worker in sorted({r.worker_address for r in rows if r.worker_address}):
                    if per_worker[worker] >= recycle_after and placed[worker] == 0:
                        # bounded memory: a fresh process, restarted idle by its nanny (the address changes)
                        del per_worker[worker]
                        client.restart_workers([worker], raise_for_error=False)
                        nthreads(again=True)
                        recycled += 1
            top_up()
            if durations:  # the batches by the samples' time are on their way: the workers are busy
                ready()
        take_streamed()  # finished before the stop: results
        info["recycled_workers"] = recycled
        info["batches"] = next(submitted)  # Dask tasks, each a batch of samples
        if not stop.requested:
            return False
        client.cancel(list(futures))  # the batches in flight: their samples not finished are not results
        return True
    except KeyboardInterrupt:  # a second stop signal, or one while connecting
        if client is not None and futures:
            client.cancel(list(futures))
        return True
    finally:
        if dashboard is not None:
            dashboard.cancel()
        if client is not None:
            info.setdefault("attempts_total", sum(attempts.values()))
        # the local cluster's processes take a while to end: they do while the table is written
        closing.append(threading.Thread(target=_close, args=(client, cluster), name="softarm-sweep-close"))
        closing[-1].start()


def _close(client: Any, cluster: Any) -> None:
    """Close the client, then the local cluster (None: not there), without their shutdown chatter.

    One quiet span for both: the local scheduler runs on in this process until the cluster is closed,
    and it logs a client's closed connection at CRITICAL with a traceback."""
    with _quiet():
        if client is not None:
            with _quiet():  # a failed close of the client still closes the cluster
                client.close()
        if cluster is not None:
            with _quiet():
                cluster.close()


#: s: the longest a Dask sweep waits for a finished sample before it looks again (a finished sample and
#: a stop request each wake it at once)
_POLL_S = 0.05
#: s: how long a sweep on softarm's local cluster runs before its scheduler draws the dashboard (Bokeh's
#: applications cost about a quarter of a second of CPU: not worth it for a sweep over before)
_DASHBOARD_AFTER_S = 20.0
#: s: how often a Dask sweep asks the scheduler again which workers there are
_THREADS_S = 1.0
#: a second batch waits on each worker thread while the median of the last _PIPELINE_OVER samples'
#: wall times is below _PIPELINE_BELOW_S [s]
_PIPELINE_OVER = 20
_PIPELINE_BELOW_S = 0.5
#: s: the time a batch of samples (one Dask task) aims at, at most _BATCH_MAX samples: long enough that
#: Dask's cost per task (a few milliseconds in the scheduler's process and in the worker) is small beside
#: it. A stop or a worker's death costs no finished sample of a batch (each is published as it finishes),
#: but a batch retried after its worker died runs its finished samples again, and a batch cancelled on
#: an external cluster runs to its end there
_BATCH_S = 1.0
_BATCH_MAX = 64


def _completed(queue: Any, stop: StopToken, arrived: Callable[[], bool]) -> Iterator[list[Any]]:
    """The futures of ``queue`` (``distributed.as_completed``) in batches as they finish, until it is
    empty or a stop is requested; an empty batch when only ``arrived()`` (rows published by the
    workers). A finished future, a published row, or a stop request ends the wait at once: the queue
    notifies its ``thread_condition`` after each future it takes in (as its own blocking iteration
    waits), and a published row and a stop request notify it too."""
    ready = getattr(queue, "thread_condition", None) or threading.Condition()

    def wake(_signum: int | None) -> None:
        with ready:  # a re-entrant lock: also from a signal handler in the waiting thread
            ready.notify_all()

    with stop.listening(wake):
        while not queue.is_empty() and not stop.requested:
            batch = queue.next_batch(block=False)
            if batch or arrived():
                yield batch  # finished samples are results, stop or not
                continue
            with ready:
                ready.wait_for(lambda: queue.has_ready() or arrived() or stop.requested, _POLL_S)


class _quiet:  # noqa: N801 - a context manager used like a function
    """Suppress the shutdown chatter (and errors) of closing a client or cluster."""

    def __enter__(self) -> None:
        self.level = logging.getLogger("distributed").level
        # above CRITICAL: the scheduler's "Closed comm ... while trying to write" is a CRITICAL record
        logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)

    def __exit__(self, *exc: object) -> bool:
        logging.getLogger("distributed").setLevel(self.level)
        return exc[0] is not None and not issubclass(exc[0], KeyboardInterrupt)  # type: ignore[arg-type]


def _has_dashboard() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def _job_value(job: Mapping[str, Any]) -> Mapping[str, Any]:
    """The job as a Dask task result: uploaded once, fetched by each worker once, recomputable."""
    return job


def _streamed_row(msg: Any) -> SampleRow | None:
    """The row a worker published (:func:`.task.run_samples`); None for anything else."""
    if not isinstance(msg, dict) or not isinstance(msg.get("row"), str):
        return None
    try:
        row = SampleRow.from_json(msg["row"])
    except (ValueError, SampleRowError):
        return None
    return row.replace(worker_address=msg.get("address"), instantiated=int(msg.get("instantiated", 0)))


def _allowed_failures(dask_scheduler: Any) -> int:
    return int(dask_scheduler.allowed_failures)


def _lost_row(sample: Sample, message: str) -> SampleRow:
    return SampleRow(sample.id, "lost", message)


def _metadata(
    spec: SweepSpec,
    system: System,
    samples: Sequence[Sample],
    counts: Counter[str],
    not_run: int,
    interrupted: bool,
    wall: float,
    info: Mapping[str, Any],
) -> dict[str, Any]:
    from importlib import metadata as importlib_metadata

    from ...provenance import fmu_identity, versions

    vers = versions()
    for package in ("dask", "distributed", "pandas", "pyarrow"):
        try:
            vers[package] = importlib_metadata.version(package)
        except importlib_metadata.PackageNotFoundError:
            vers[package] = "not installed"
    return {
        "sweep": spec.source,
        "sha256": spec.digest(),
        "journal_sha256": info.get("journal_sha256"),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": sys.argv,
        "description": spec.raw,
        "base": spec.base,
        "seed": spec.seed,
        "latin_hypercube": spec.latin_hypercube,
        "parameters": list(spec.parameters),
        "nominal": spec.nominal,
        "distributions": {k: [d.kind, d.a, d.b] for k, d in spec.draws.items()},
        "grid": {k: list(v) for k, v in spec.grid.items()},
        "metrics": list(spec.metrics),
        "windows": [list(w) for w in spec.windows],
        "counts": {
            "samples": len(samples),
            "ok": counts.get("ok", 0),
            "failed": counts.get("error", 0),
            "lost": counts.get("lost", 0),
            "not_run": not_run,
        },
        "interrupted": interrupted,
        "wall_time_s": wall,
        "execution": dict(info),
        "fmus": {c.name: fmu_identity(Path(c.fmu)) for c in system.components if c.fmu is not None},
        "versions": vers,
    }
