"""One sample: one full co-simulation through the FMUs, where it runs (a Dask worker, or in-process).

Everything a worker needs travels with the work (:func:`make_job`): the base system as a dict whose
FMU paths are ``{sha256}`` placeholders, and the FMU files' bytes. A worker writes each FMU once into
its temporary folder under its sha256 (:func:`unpack_fmus`), so workers need nothing but softarm
installed and no shared file system.

A worker keeps what serves every sample in a :class:`SampleCache`: the FMU files it wrote and the FMU
instances of the samples before (a :class:`~orchestrator.pool.SlavePool`: instantiated once, reset
between samples). Unless the results are kept, a sample records only the variables its metrics read
(:func:`metric_record`).

On Dask a task runs a batch of samples (:func:`run_samples`) and publishes each finished row as it
goes (:func:`rows_topic`).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import socket
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

from ...errors import OrchestratorError, SimulationError, describe
from ...pool import SlavePool
from ...stopping import StopToken
from ...system import System, Value, system_from_dict, system_to_dict

__all__ = [
    "CACHE_PLUGIN",
    "EVENT_TOPIC",
    "SAMPLE_STATUSES",
    "SampleCache",
    "SampleRow",
    "SampleRowError",
    "apply_values",
    "make_job",
    "metric_record",
    "rows_topic",
    "run_sample",
    "run_samples",
    "unpack_fmus",
]

#: Dask event topic on which each attempt of a sample announces itself (sample id, worker, pid)
EVENT_TOPIC = "softarm-sweep"
#: the name of the Dask worker plugin that holds a worker's :class:`SampleCache`
CACHE_PLUGIN = "softarm-sample-cache"
#: Dask event topic (followed by a sweep's digest, :func:`rows_topic`) on which a worker publishes each
#: finished sample's row as soon as it is done
ROWS_TOPIC = "softarm-sweep-rows"


#: how a sample ended: finished, failed, stopped by a stop request (not a result), or lost with its worker
SampleStatus = Literal["ok", "error", "interrupted", "lost"]
SAMPLE_STATUSES: tuple[str, ...] = get_args(SampleStatus)


class SampleRowError(OrchestratorError):
    """A sweep row (a journal line) is not what :meth:`SampleRow.to_json` writes."""


@dataclass(frozen=True)
class SampleRow:
    """One finished sample: what a worker returns and what the journal (``rows.jsonl``) holds.

    Attributes
    ----------
    sample
        The sample's id.
    status
        One of :data:`SAMPLE_STATUSES`.
    error
        Why it did not finish, on one line ("" when it did).
    worker
        ``host:pid`` of the process that ran it ("" when unknown).
    metrics
        Metric name -> value (NaN for a failed run).
    wall_time_s
        Wall-clock time of the sample [s] (NaN when unknown).
    attempts
        Times it was started (1 + the deaths of workers that were running it).
    worker_address
        The Dask worker's address (None: not on Dask); not written to the journal.
    results
        With ``keep_results``: ``columns``, ``data`` and ``exchange`` (written under ``runs/``, not to
        the journal).
    instantiated
        FMU instances the sample made (0 when its process had them from an earlier sample, reset); not
        written to the journal.
    """

    sample: int
    status: SampleStatus
    error: str = ""
    worker: str = ""
    metrics: Mapping[str, float] = field(default_factory=dict)
    wall_time_s: float = math.nan
    attempts: int = 1
    worker_address: str | None = None
    results: dict[str, Any] | None = field(default=None, repr=False, compare=False)
    instantiated: int = field(default=0, compare=False)

    def __post_init__(self) -> None:
        if self.status not in SAMPLE_STATUSES:
            raise SampleRowError(
                f"sample {self.sample}: status {self.status!r} is not one of {', '.join(SAMPLE_STATUSES)}"
            )

    def replace(self, **changes: Any) -> SampleRow:
        """This row with ``changes`` (e.g. ``attempts``, ``results=None``)."""
        return dataclasses.replace(self, **changes)

    def to_json(self) -> str:
        """The journal's line (without ``worker_address`` and ``results``); floats round-trip exactly."""
        data = {
            "sample": self.sample,
            "status": self.status,
            "error": self.error,
            "worker": self.worker,
            "metrics": dict(self.metrics),
            "wall_time_s": self.wall_time_s,
            "attempts": self.attempts,
        }
        return json.dumps(data, allow_nan=True)

    @classmethod
    def from_json(cls, text: str | bytes) -> SampleRow:
        """The row of a journal line (:meth:`to_json`).

        Raises
        ------
        SampleRowError
            Not a row: no ``sample`` or ``status``, a status outside :data:`SAMPLE_STATUSES`, or a
            field of the wrong type.
        ValueError
            Not JSON.
        """
        data = json.loads(text)
        if not isinstance(data, dict) or "sample" not in data or "status" not in data:
            raise SampleRowError("a sweep row lacks its sample or status")
        try:
            return cls(
                sample=int(data["sample"]),
                status=data["status"],
                error=str(data.get("error", "")),
                worker=str(data.get("worker", "")),
                metrics={str(k): float(v) for k, v in dict(data.get("metrics", {})).items()},
                wall_time_s=float(data.get("wall_time_s", math.nan)),
                attempts=int(data.get("attempts", 1)),
            )
        except (TypeError, ValueError) as exc:
            sid = data["sample"]
            raise SampleRowError(f"sample {sid!r}: a field of its row is malformed ({exc})") from exc

    @classmethod
    def of_error(cls, sample: int, error: SimulationError, **where: Any) -> SampleRow:
        """The row of a sample whose co-simulation stopped early: its status and message from the
        error's fields (``interrupted:`` before an interruption's message)."""
        text = error.one_line()  # where and what, then the FMU's last log lines
        message = f"{error.status}: {text}" if error.interrupted else text
        return cls(sample, error.status, message, **where)


def apply_values(system: System, values: Mapping[str, Value]) -> System:
    """``system`` with ``instance.parameter`` and ``experiment.KEY`` values set (already type-checked)."""
    if not values:
        return system
    data = system_to_dict(system)
    for name, value in values.items():
        inst, _, var = name.partition(".")
        if inst == "experiment":
            data["experiment"][var] = value
        else:
            data["components"][inst]["parameters"][var] = value
    return system_from_dict(data)


#: the controller's variables the exchange table reads (:func:`..runs.exchange_from_results`), and its
#: counters at the end (optional)
_EXCHANGE_INPUTS = ("q1", "q2", "q1dot", "q2dot")
_EXCHANGE_OUTPUTS = (
    "q1d",
    "q2d",
    "Sd1",
    "Sd2",
    "P1a",
    "P1b",
    "P2a",
    "P2b",
    *(f"pihat{j}" for j in range(1, 9)),
)
_COUNTERS = ("n_nu_clamped", "n_saturated")


def metric_record(system: System) -> tuple[str, ...] | None:
    """The recorded variables a sample's metrics read: the exchange table's sources and the
    controller's counters, where its FMU has them. None (record what the system says) when a component
    has no FMU file, or the controller's FMU lacks an output the exchange table needs (the metrics then
    say what is missing)."""
    from ...interface import fmu_interface
    from ..runs import CONTROLLER, PLANT

    names = {c.name: c for c in system.components}
    if CONTROLLER not in names or PLANT not in names or any(c.fmu is None for c in names.values()):
        return None

    def has(role: str, name: str, causalities: tuple[str, ...]) -> bool:
        comp = names[role]
        var = fmu_interface(Path(comp.fmu)).variables.get(comp.fmu_name(name))  # type: ignore[arg-type]
        return var is not None and var.causality in causalities

    record = [
        f"{CONTROLLER}.{n}" if has(CONTROLLER, n, ("input",)) else f"{PLANT}.{n}" for n in _EXCHANGE_INPUTS
    ]
    if not all(has(CONTROLLER, n, ("output",)) for n in _EXCHANGE_OUTPUTS):
        return None
    record += [f"{CONTROLLER}.{n}" for n in _EXCHANGE_OUTPUTS]
    record += [f"{CONTROLLER}.{n}" for n in _COUNTERS if has(CONTROLLER, n, ("output",))]
    return tuple(record)


def make_job(
    system: System,
    label: str,
    metrics: Sequence[str],
    windows: Sequence[tuple[float, float]],
    keep: bool,
    snapshot: Path | None = None,
    held: Mapping[str, Value] | None = None,
) -> dict[str, Any]:
    """What every sample task carries: the system with FMUs by sha256, the FMU bytes, what to compute;
    ``record``: what a sample records (None: what the system says; see :func:`metric_record`);
    ``snapshot``: the bytes of the snapshot file each sample goes on from, and ``held``: the held
    inputs of the sweep's ``set`` (set once it is restored)."""
    record = None if keep else metric_record(system)
    data = system_to_dict(system)
    fmus: dict[str, bytes] = {}
    for entry in data["components"].values():
        if "fmu" in entry:
            blob = Path(entry["fmu"]).read_bytes()
            sha = hashlib.sha256(blob).hexdigest()
            fmus[sha] = blob
            entry["fmu"] = sha
    return {
        "system": data,
        "fmus": fmus,
        "label": label,
        "metrics": list(metrics),
        "windows": [list(w) for w in windows],
        "keep_results": keep,
        "record": None if record is None else list(record),
        "snapshot": snapshot.read_bytes() if snapshot is not None else None,
        "held": dict(held or {}),
    }


@dataclass
class SampleCache:
    """What one process keeps for the samples it runs: the FMU files it wrote (sha256 -> path) and
    the FMU instances of its earlier samples (reset for the next one). Close it to free them."""

    pool: SlavePool = field(default_factory=SlavePool)
    paths: dict[str, Path] = field(default_factory=dict)
    #: the job last run and its base system (:func:`base_system`): the same job object serves every
    #: sample of a sweep on a worker (Dask keeps one copy per worker)
    base: tuple[Mapping[str, Any], System] | None = None
    #: the job last run and the snapshot its samples go on from (read and checked once per job)
    resume: tuple[Mapping[str, Any], Any] | None = None

    def base_system(self, job: Mapping[str, Any]) -> System:
        """:func:`base_system` of ``job`` with the FMUs unpacked here, made once per job."""
        paths = self.unpack(job["fmus"])
        if self.base is None or self.base[0] is not job:
            self.base = (job, base_system(job, paths))
        return self.base[1]

    def snapshot(self, job: Mapping[str, Any]) -> Any:
        """The :class:`~orchestrator.snapshot.Snapshot` of ``job["snapshot"]``, read once per job (its
        rows before the snapshot's time can be large: reading them for every sample would cost what
        the snapshot saves)."""
        from ...snapshot import read_snapshot

        if self.resume is None or self.resume[0] is not job:
            self.resume = (job, read_snapshot(job["snapshot"], "the sweep's snapshot"))
        return self.resume[1]

    def unpack(self, fmus: Mapping[str, bytes]) -> dict[str, Path]:
        """:func:`unpack_fmus`, once per FMU and cache (while the files stay in place)."""
        if any(sha not in self.paths or not self.paths[sha].is_file() for sha in fmus):
            self.paths.update(unpack_fmus(fmus))
        return {sha: self.paths[sha] for sha in fmus}

    def close(self) -> None:
        """Free the FMU instances kept."""
        self.pool.close()


def worker_cache() -> SampleCache | None:
    """The :class:`SampleCache` of the Dask worker this runs on (its plugin :data:`CACHE_PLUGIN`);
    None elsewhere, or when the worker has none."""
    if "distributed" not in sys.modules:
        return None  # not on a Dask worker (a serial run): importing Dask would take a second
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None
    return getattr(worker.plugins.get(CACHE_PLUGIN), "cache", None)


def unpack_fmus(fmus: Mapping[str, bytes]) -> dict[str, Path]:
    """Write each FMU into this machine's sweep folder (:func:`~.launch.sweep_fmu_folder`) as
    ``<sha256>.fmu`` (once); return the paths."""
    from .launch import sweep_fmu_folder

    folder = sweep_fmu_folder()
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for sha, blob in fmus.items():
        path = folder / f"{sha}.fmu"
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != sha:
            tmp = folder / f".{sha}.{os.getpid()}.tmp"
            tmp.write_bytes(blob)
            os.replace(tmp, path)  # atomic: two workers on one machine never see half a file
        paths[sha] = path
    return paths


def base_system(job: Mapping[str, Any], paths: Mapping[str, Path]) -> System:
    """The job's system with each FMU at ``paths[sha256]`` and the job's recording, before a
    sample's values."""
    data = copy.deepcopy(job["system"])
    for entry in data["components"].values():
        if "fmu" in entry:
            entry["fmu"] = str(paths[entry["fmu"]])
    if job.get("record") is not None:
        data["record"] = {"variables": list(job["record"])}
    return system_from_dict(data)


def prepare_fmus(fmus: Mapping[str, bytes]) -> None:
    """Unpack ``fmus`` into this machine's folder and validate each once (:func:`passed_validation`),
    as a worker here does at its first sample: done by the sweep while its local cluster starts, the
    workers find them ready. Never raises (a worker then does it and reports what fails)."""
    try:
        for path in unpack_fmus(fmus).values():
            passed_validation(path)
    except Exception:  # e.g. a full disk: each worker tries again and says why
        return


def passed_validation(path: Path) -> bool:
    """Whether the FMU ``path`` (unpacked by :func:`unpack_fmus`, named by its sha256) passes fmpy's
    validation: checked the first time, then remembered by a marker file beside it (the verdict depends
    only on the bytes and fmpy's version), so that each sample does not validate the FMUs again. An FMU
    that fails is validated by the master again, which reports the problems."""
    import fmpy
    from fmpy.validation import validate_fmu

    marker = path.with_name(f"{path.stem}.fmpy-{fmpy.__version__}.valid")
    if marker.is_file():
        return True
    try:
        if validate_fmu(str(path)):
            return False
    except Exception:  # e.g. not a zip file: the master loads it again and says what is wrong
        return False
    tmp = marker.with_name(f".{marker.name}.{os.getpid()}.tmp")
    tmp.write_bytes(b"")
    os.replace(tmp, marker)
    return True


def _announce(sample_id: int, sweep: str) -> str | None:
    """Log a Dask event for this attempt (a retry shows as a second event); the worker's address."""
    if "distributed" not in sys.modules:
        return None  # not on a Dask worker (a serial run): importing Dask would take a second
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None  # not on a Dask worker (serial run)
    worker.log_event(
        EVENT_TOPIC, {"sweep": sweep, "sample": sample_id, "pid": os.getpid(), "worker": worker.address}
    )
    return worker.address


def run_sample(
    job: Mapping[str, Any],
    sweep: str,
    sample_id: int,
    values: Mapping[str, Value],
    stop: StopToken | None = None,
    cache: SampleCache | None = None,
) -> SampleRow:
    """Run one sample; never raises for a failing run (the row carries the error).

    ``stop`` is polled by the master (a serial sweep's stop requests); a sample it stopped has status
    ``interrupted`` and is not a result. ``cache``: what this process keeps between samples (default:
    the Dask worker's, :func:`worker_cache`; none: the FMUs are instantiated for this sample alone).

    Returns
    -------
    SampleRow
        Status ``ok``, ``error`` or ``interrupted``; ``metrics`` NaN for a failed run; with
        ``keep_results``, ``results`` (``columns``, ``data``, ``exchange``).
    """
    started = time.perf_counter()
    address = _announce(sample_id, sweep)
    where = {"worker": f"{socket.gethostname()}:{os.getpid()}", "worker_address": address}
    metrics = {name: math.nan for name in job["metrics"]}
    cache = cache or worker_cache()
    made = cache.pool.created if cache is not None else 0
    try:
        evaluated, kept = _simulate(job, values, stop, cache)
        metrics.update({k: v for k, v in evaluated.items() if k in metrics})
        row = SampleRow(int(sample_id), "ok", results=kept, **where)
    except _SampleFailedError as exc:
        row = SampleRow.of_error(int(sample_id), exc.error, results=exc.kept, **where)
    except Exception as exc:  # any other problem of this sample is its row, not the end of the sweep
        row = SampleRow(int(sample_id), "error", describe(exc), **where)
    made = cache.pool.created - made if cache is not None else len(job.get("fmus", ()))
    return row.replace(metrics=metrics, wall_time_s=time.perf_counter() - started, instantiated=made)


def rows_topic(sweep: str) -> str:
    """The Dask event topic of sweep ``sweep``'s finished rows (:func:`run_samples`)."""
    return f"{ROWS_TOPIC}-{sweep[:16]}"


def run_samples(
    job: Mapping[str, Any], sweep: str, samples: Sequence[tuple[int, Mapping[str, Value]]]
) -> list[SampleRow]:
    """Run a batch of samples (``(id, values)``) one after the other with :func:`run_sample`: one Dask
    task for several samples, whose cost per task is then shared.

    On a Dask worker each finished row is published at once as an event on :func:`rows_topic`
    (without kept results, which travel in the returned rows only): the sweep records every sample as
    it finishes, not only when its batch does, and keeps those finished when the batch's worker dies
    or the sweep is stopped.
    """
    worker = _worker()
    rows = []
    for sample_id, values in samples:
        row = run_sample(job, sweep, sample_id, values)
        if worker is not None and row.results is None:
            message = {"row": row.to_json(), "address": row.worker_address, "instantiated": row.instantiated}
            worker.log_event(rows_topic(sweep), message)
        rows.append(row)
    return rows


def _worker() -> Any:
    """The Dask worker this runs on; None elsewhere."""
    if "distributed" not in sys.modules:
        return None  # not on a Dask worker (a serial run): importing Dask would take a second
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


class _SampleFailedError(Exception):
    """The co-simulation of a sample stopped early: its error, and its results when they are kept."""

    def __init__(self, error: SimulationError, kept: dict | None) -> None:
        super().__init__(str(error))
        self.error = error
        self.kept = kept


def _simulate(
    job: Mapping[str, Any],
    values: Mapping[str, Value],
    stop: StopToken | None = None,
    cache: SampleCache | None = None,
) -> tuple[dict[str, float], dict | None]:
    from ...master import simulate
    from ..metrics import evaluate
    from ..runs import exchange_from_results

    paths = cache.unpack(job["fmus"]) if cache is not None else unpack_fmus(job["fmus"])
    base = cache.base_system(job) if cache is not None else base_system(job, paths)
    resume, inputs = None, None
    if job.get("snapshot") is not None:  # a sweep from a snapshot: held inputs are set once restored
        from ...snapshot import held_inputs, read_snapshot

        resume = (
            cache.snapshot(job)
            if cache is not None
            else read_snapshot(job["snapshot"], "the sweep's snapshot")
        )
        values, inputs = held_inputs(base, {**job.get("held", {}), **values})
    system = apply_values(base, values)
    validate = not all(passed_validation(path) for path in paths.values())  # once per machine and FMU
    pool = cache.pool if cache is not None else None
    results = simulate(
        system,
        raise_on_error=False,
        stop=stop,
        validate=validate,
        pool=pool,
        resume=resume,
        resume_inputs=inputs,
    )
    kept = None
    if job["keep_results"]:
        kept = {"columns": list(results.columns), "data": results.data}
    if results.error is not None:
        raise _SampleFailedError(results.error, kept)
    exchange = exchange_from_results(results, system, column_major=True)
    if kept is not None:
        kept["exchange"] = exchange
    counters = None
    if {"controller.n_nu_clamped", "controller.n_saturated"} <= set(results.columns):
        counters = (
            float(results["controller.n_nu_clamped"][-1]),
            float(results["controller.n_saturated"][-1]),
        )
    from ..runs import controller_parameters

    evaluation = evaluate(
        exchange,
        params=controller_parameters(system),
        pi_true=true_pi(system),
        counters=counters,
        windows=[tuple(w) for w in job["windows"]],
    )
    return evaluation.metrics, kept


def load_sample_code() -> None:
    """Import what a sample runs with (:func:`_simulate`'s imports, fmpy and its validation) and load
    the master's compiled loop: a worker that does so at its start (its nanny, which forks it, on
    softarm's local cluster) does not at its first sample."""
    import fmpy.validation  # noqa: F401 - for passed_validation
    import numpy.ctypeslib  # noqa: F401 - the compiled loop's views of the FMU binaries' arrays

    from ....fmus import controller_fmu, plant_fmu  # noqa: F401 - the parameters' tables (runs.py)
    from ...master import simulate  # noqa: F401
    from ...stepping import load_kernel
    from ..metrics import evaluate  # noqa: F401
    from ..runs import controller_parameters, exchange_from_results  # noqa: F401

    load_kernel()


def true_pi(system: System) -> tuple[float, ...]:
    """``Pi_new`` of the plant that runs (its masses, inertias, K and R), for AC9 under mismatch."""
    from ....controller.regressor import base_parameters, pi_new
    from ..runs import plant_parameters

    arm = plant_parameters(system)
    a = base_parameters(arm.m1, arm.m2, arm.l1, arm.l2, arm.I1, arm.I2, arm.g)
    return pi_new(a, arm.joint1.K * arm.joint1.R, arm.joint2.K * arm.joint2.R)
