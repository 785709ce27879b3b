"""The worker processes of softarm's local Dask cluster, started before Dask is imported here.

Each worker is a Dask nanny in a new interpreter, ``python -m distributed.cli.dask_spec ADDRESS``
(:mod:`.cluster` says why). Such an interpreter takes about a second to import Dask and what a sample
runs with; the sweep's own process takes about as long to import Dask and start the scheduler (and its
dashboard). :func:`launch_workers` therefore picks the scheduler's port first and starts the nannies at
once, without importing Dask (only ``dask.config``): both starts then overlap, and the nannies connect
as soon as the scheduler listens (a Dask worker retries its connection until then).

Each nanny runs in a session of its own: Ctrl-C in a terminal reaches ``softarm sweep`` only, which
stops scheduling and closes the workers itself. Its log goes to a temporary file, read only when the
worker does not start (its last line then says why).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "FMU_FOLDER_ENV",
    "HOST",
    "Launched",
    "WorkerLaunch",
    "launch_workers",
    "nanny_environment",
    "nanny_options",
    "sweep_fmu_folder",
]

#: the cluster listens on this machine only, as Dask's LocalCluster does
HOST = "127.0.0.1"
#: s: a worker whose scheduler is gone (this process killed) closes itself after this long
_DEATH_TIMEOUT_S = 60.0
#: Python's hash seed in the workers, the one Dask gives the workers it spawns
_HASH_SEED = "6640"


#: the environment variable naming the folder where a machine's sweep processes keep the FMU files of
#: their samples (:func:`sweep_fmu_folder`)
FMU_FOLDER_ENV = "SOFTARM_SWEEP_FMUS"


def sweep_fmu_folder() -> Path:
    """The folder of this machine where sweeps keep their FMU files, shared by the sweep's own process
    and its local workers (whose temporary folders are their own): ``$SOFTARM_SWEEP_FMUS``, or
    ``softarm-sweep-fmus-<uid>`` in the temporary folder."""
    given = os.environ.get(FMU_FOLDER_ENV)
    return Path(given) if given else Path(tempfile.gettempdir()) / f"softarm-sweep-fmus-{os.getuid()}"


class WorkerLaunch:
    """One nanny process (and, once it runs, its worker), started at once.

    Parameters
    ----------
    scheduler
        The scheduler's address, ``tcp://HOST:PORT`` (it need not listen yet).
    name
        The worker's name.
    options
        The nanny's options (:func:`nanny_options`).
    env
        Its environment (default: :func:`nanny_environment`, as the Dask configuration is now).
    """

    def __init__(
        self, scheduler: str, name: Any, options: dict[str, Any], env: dict[str, str] | None = None
    ) -> None:
        self.name = name
        spec = json.dumps({"cls": "distributed.Nanny", "opts": {**options, "name": name}})
        fd, log = tempfile.mkstemp(prefix="softarm_worker_", suffix=".log")
        self.log = Path(log)
        # the worker's temporary files (the FMUs it unpacks and keeps between samples, Dask's scratch
        # space) go into a folder of its own, removed with the worker: a worker is killed when the
        # sweep ends, so its own clean-up never runs
        self.temp = Path(tempfile.mkdtemp(prefix="softarm_worker_"))
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_spec", scheduler, "--spec", spec],
                stdin=subprocess.DEVNULL, stdout=fd, stderr=fd,
                env={
                    **(env or nanny_environment()),
                    "TMPDIR": str(self.temp),
                    FMU_FOLDER_ENV: str(sweep_fmu_folder()),  # the FMUs the sweep prepared for it
                },
                start_new_session=True,  # a terminal's Ctrl-C is for softarm sweep, not its workers
            )  # fmt: skip
        except BaseException:
            self.log.unlink(missing_ok=True)
            shutil.rmtree(self.temp, ignore_errors=True)
            raise
        finally:
            os.close(fd)

    def exited(self) -> str | None:
        """Why the process has exited (its exit status and the last line of its log), None if it runs."""
        if self.process.poll() is None:
            return None
        try:
            lines = [ln for ln in self.log.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            lines = []
        said = f": {lines[-1].strip()}" if lines else ""
        return f"worker {self.name} exited with status {self.process.returncode}{said}"

    def kill(self) -> None:
        """Kill the nanny's worker process, then the nanny; remove the log and the temporary folder."""
        if self.process.poll() is None:
            import psutil  # a dependency of distributed

            try:
                family = psutil.Process(self.process.pid).children(recursive=True)
            except psutil.Error:
                family = []
            for child in family:  # the nanny's worker process, then the nanny
                with contextlib.suppress(psutil.Error):
                    child.kill()
            with contextlib.suppress(OSError):
                self.process.kill()
            self.process.wait()
        self.log.unlink(missing_ok=True)
        shutil.rmtree(self.temp, ignore_errors=True)


@dataclass(frozen=True)
class Launched:
    """The nannies :func:`launch_workers` started, and the address their scheduler is to listen at."""

    port: int
    workers: tuple[WorkerLaunch, ...]

    @property
    def address(self) -> str:
        """``tcp://HOST:PORT``."""
        return f"tcp://{HOST}:{self.port}"

    def kill(self) -> None:
        """Kill every process started."""
        for worker in self.workers:
            worker.kill()


def nanny_options(workers: int, preload: tuple[str, ...]) -> dict[str, Any]:
    """The options of each nanny of a local cluster of ``workers``: one thread, an equal share of the
    machine's memory (as LocalCluster shares it), ``preload`` imported by the nanny and its worker."""
    return {
        "host": HOST,
        "nthreads": 1,
        "memory_limit": 1.0 / workers,  # a fraction of the machine's memory, as Dask reads a float <= 1
        "preload": list(preload),
        "preload_nanny": list(preload),  # imported before the nanny forks its worker
        "death_timeout": _DEATH_TIMEOUT_S,
    }


def launch_workers(workers: int, preload: tuple[str, ...]) -> Launched:
    """Start ``workers`` nannies for a scheduler yet to listen at a free port of this machine.

    The port is free when it is picked; the scheduler binds it a moment later (were it taken meanwhile,
    the scheduler fails to start and :mod:`.cluster` starts again without launching first).
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((HOST, 0))
        port = int(probe.getsockname()[1])
    options = nanny_options(workers, preload)
    env = nanny_environment()
    started: list[WorkerLaunch] = []
    try:
        for i in range(workers):
            started.append(WorkerLaunch(f"tcp://{HOST}:{port}", i, options, env))
    except BaseException:
        Launched(port, tuple(started)).kill()
        raise
    return Launched(port, tuple(started))


def nanny_environment() -> dict[str, str]:
    """A nanny's environment: this one, what Dask sets for a worker it spawns (the nanny forks its
    worker, which inherits it), Dask's start-up chatter off, and the caller's Dask configuration
    (``dask.config.set``), as a LocalCluster's workers inherit it."""
    import dask.config

    return {
        **os.environ,
        **_spawn_environment(),
        "DASK_LOGGING__DISTRIBUTED": "error",  # start-up chatter: not the user's
        "DASK_INTERNAL_INHERIT_CONFIG": dask.config.serialize(dask.config.global_config),
    }


def _spawn_environment() -> dict[str, str]:
    """The variables Dask sets before it spawns a worker process (``distributed.nanny.pre-spawn-environ``
    as configured, over distributed's own defaults, read from its ``distributed.yaml`` without importing
    it; those set to None left out), and Python's hash seed as Dask fixes it."""
    import dask.config
    import yaml

    key = "distributed.nanny.pre-spawn-environ"
    defaults: dict[str, Any] = {}
    spec = importlib.util.find_spec("distributed")
    if spec is not None and spec.origin is not None:
        with contextlib.suppress(OSError, yaml.YAMLError):
            defaults = yaml.safe_load(Path(spec.origin).with_name("distributed.yaml").read_text()) or {}
    merged = dask.config.merge(defaults, dask.config.config)
    env = {k: str(v) for k, v in (dask.config.get(key, {}, config=merged) or {}).items() if v is not None}
    if env.get("PYTHONHASHSEED") in (None, "0"):
        env["PYTHONHASHSEED"] = _HASH_SEED
    return env
