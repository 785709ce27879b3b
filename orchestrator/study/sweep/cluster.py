"""The local Dask cluster of ``softarm sweep``: a scheduler in this process, each worker a fresh interpreter.

Dask's ``LocalCluster`` starts its worker processes with :mod:`multiprocessing`, whose ``spawn`` start
method runs the caller's ``__main__`` module again in every worker. A plain script that calls
:func:`softarm.sweep` at its top level (no ``if __name__ == "__main__":`` guard) would then call it
again in each worker, which refuses to start processes while it is being bootstrapped ("Nanny failed to
start"). Here every worker is instead a Dask nanny started as ``python -m distributed.cli.dask_spec``: a
new interpreter that never sees the caller's script. Its own worker process is started from that
interpreter, whose main module is Dask's command line (guarded), so nothing of the caller runs twice.

On Linux the nanny forks its worker process (``distributed.worker.multiprocessing-method = fork``)
instead of spawning a second interpreter: the nanny imports what a sample runs with (its ``preload``,
:func:`.worker_setup.dask_setup`) before it forks, so a worker starts, and restarts after a death or a
recycling, with numpy, fmpy and softarm's master already loaded, and each worker costs one
interpreter's start instead of two. The nanny gets the environment Dask gives a spawned worker
(``distributed.nanny.pre-spawn-environ``: one thread per numerical library, a fixed hash seed), which
the forked worker inherits.

Each worker runs in a session of its own: Ctrl-C in a terminal reaches ``softarm sweep`` only, which
stops scheduling and closes the workers itself. Its log goes to a temporary file, read only when the
worker does not start (its last line then says why).
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import dask.config
from distributed.deploy.spec import ProcessInterface, SpecCluster

__all__ = ["START_TIMEOUT_S", "WorkerStartError", "local_cluster"]

#: s: the longest the cluster waits for its workers to connect (imports on a busy machine are slow)
START_TIMEOUT_S = 180.0
#: the cluster listens on this machine only, as Dask's LocalCluster does
_HOST = "127.0.0.1"
#: s: a worker whose scheduler is gone (this process killed) closes itself after this long
_DEATH_TIMEOUT_S = 60.0
#: Python's hash seed in the workers, the one Dask gives the workers it spawns
_HASH_SEED = "6640"


class WorkerStartError(RuntimeError):
    """A worker process of the local cluster exited before it connected; the message says why."""


class _WorkerProcess(ProcessInterface):
    """One Dask nanny (and its worker) in a new interpreter (``python -m distributed.cli.dask_spec``)."""

    def __init__(self, scheduler: str, name: Any = None, options: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.scheduler = scheduler
        self.name = name
        self.options = {**(options or {}), "name": name}
        self.process: asyncio.subprocess.Process | None = None
        fd, log = tempfile.mkstemp(prefix="softarm_worker_", suffix=".log")
        os.close(fd)
        self.log = Path(log)

    async def start(self) -> None:
        spec = json.dumps({"cls": "distributed.Nanny", "opts": self.options})
        env = {
            **os.environ,
            **_spawn_environment(),  # what Dask sets for a spawned worker, for the nanny that forks it
            "DASK_LOGGING__DISTRIBUTED": "error",  # start-up chatter: not the user's
            # the caller's Dask configuration (dask.config.set), as a LocalCluster's workers inherit it
            "DASK_INTERNAL_INHERIT_CONFIG": dask.config.serialize(dask.config.global_config),
        }
        with self.log.open("wb") as log:
            self.process = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "distributed.cli.dask_spec", self.scheduler, "--spec", spec,
                stdin=asyncio.subprocess.DEVNULL, stdout=log, stderr=log, env=env,
                start_new_session=True,  # a terminal's Ctrl-C is for softarm sweep, not its workers
            )  # fmt: skip
        await super().start()

    def exited(self) -> str | None:
        """Why the process has exited (its exit status and the last line of its log), None if it runs."""
        if self.process is None or self.process.returncode is None:
            return None
        try:
            lines = [ln for ln in self.log.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            lines = []
        said = f": {lines[-1].strip()}" if lines else ""
        return f"worker {self.name} exited with status {self.process.returncode}{said}"

    async def close(self) -> None:
        if self.process is not None and self.process.returncode is None:
            import psutil  # a dependency of distributed

            try:
                family = psutil.Process(self.process.pid).children(recursive=True)
            except psutil.Error:
                family = []
            for child in family:  # the nanny's worker process, then the nanny
                try:
                    child.kill()
                except psutil.Error:
                    pass
            self.process.kill()
            await self.process.wait()
        self.log.unlink(missing_ok=True)
        await super().close()


def _spawn_environment() -> dict[str, str]:
    """The variables Dask sets before it spawns a worker process (``pre-spawn-environ``, those not
    unset by None, and Python's hash seed as Dask fixes it), as strings."""
    env = {k: str(v) for k, v in (dask.config.get("distributed.nanny.pre-spawn-environ") or {}).items()}
    env = {k: v for k, v in env.items() if v != "None"}
    if env.get("PYTHONHASHSEED") in (None, "0"):
        env["PYTHONHASHSEED"] = _HASH_SEED
    return env


def local_cluster(workers: int, preload: tuple[str, ...] = ()) -> tuple[SpecCluster, Any]:
    """A local cluster of ``workers`` worker processes of one thread each, and a client of it, ready.

    Parameters
    ----------
    workers
        Worker processes.
    preload
        Modules each worker and its nanny import at start (Dask's ``preload`` and ``preload_nanny``).

    Raises
    ------
    WorkerStartError
        A worker exited before it connected, or they did not all connect within
        :data:`START_TIMEOUT_S`.
    """
    from distributed import Client, Scheduler
    from distributed.worker_memory import parse_memory_limit

    options = {
        "host": _HOST,
        "nthreads": 1,
        # the memory of the machine shared by the workers, as LocalCluster shares it
        "memory_limit": parse_memory_limit("auto", 1, workers, logger=logging.getLogger(__name__)),
        "preload": list(preload),
        "preload_nanny": list(preload),  # imported before the nanny forks its worker
        "death_timeout": _DEATH_TIMEOUT_S,
    }
    scheduler = {"host": _HOST, "dashboard": True, "dashboard_address": ":0"}
    cluster = SpecCluster(
        scheduler={"cls": Scheduler, "options": scheduler},
        workers={i: {"cls": _WorkerProcess, "options": {"options": options}} for i in range(workers)},
        silence_logs=logging.CRITICAL,  # shutdown chatter; failures are in the rows
    )
    client = None
    try:
        client = Client(cluster)
        _wait_for_workers(cluster, client, workers)
    except BaseException:
        if client is not None:
            client.close()
        cluster.close()
        raise
    return cluster, client


def _wait_for_workers(cluster: SpecCluster, client: Any, workers: int) -> None:
    """Return when ``workers`` workers have connected; raise :class:`WorkerStartError` as soon as one
    process has exited, or after :data:`START_TIMEOUT_S`."""
    import time

    deadline = time.monotonic() + START_TIMEOUT_S
    while len(client.nthreads()) < workers:
        for process in cluster.workers.values():
            why = process.exited() if isinstance(process, _WorkerProcess) else None
            if why is not None:
                raise WorkerStartError(f"the local Dask cluster did not start: {why}")
        if time.monotonic() > deadline:
            raise WorkerStartError(
                f"the local Dask cluster did not start: {workers} worker(s) did not connect within "
                f"{START_TIMEOUT_S:g} s"
            )
        time.sleep(0.05)
