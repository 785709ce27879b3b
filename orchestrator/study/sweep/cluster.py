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

The nannies are started before Dask is imported in this process (:func:`.launch.launch_workers`), so
that they start while this process imports Dask and starts the scheduler.

The scheduler listens for its dashboard from the start, but draws it (Bokeh's applications, about a
quarter of a second of this process's CPU) only when :func:`start_dashboard` is called: a short sweep is
over before anyone would open it.
"""

from __future__ import annotations

import logging
from typing import Any

from distributed.deploy.spec import ProcessInterface, SpecCluster

from .launch import HOST, Launched, WorkerLaunch, launch_workers, nanny_options

__all__ = ["START_TIMEOUT_S", "WorkerStartError", "launch_workers", "local_cluster", "start_dashboard"]

#: s: the longest the cluster waits for its workers to connect (imports on a busy machine are slow)
START_TIMEOUT_S = 180.0
#: s: how often it looks whether they have; the samples start on average half of it after the last
#: one connected
_WAIT_POLL_S = 0.01


class WorkerStartError(RuntimeError):
    """A worker process of the local cluster exited before it connected; the message says why."""


class _WorkerProcess(ProcessInterface):
    """One Dask nanny (and its worker) in a new interpreter (``python -m distributed.cli.dask_spec``):
    the one ``launched`` started already, else one started now."""

    def __init__(
        self,
        scheduler: str,
        name: Any = None,
        options: dict[str, Any] | None = None,
        launched: WorkerLaunch | None = None,
    ) -> None:
        super().__init__()
        self.scheduler = scheduler
        self.name = name
        self.options = dict(options or {})
        self.launched = launched

    async def start(self) -> None:
        if self.launched is None:
            self.launched = WorkerLaunch(self.scheduler, self.name, self.options)
        await super().start()

    def exited(self) -> str | None:
        """Why the process has exited (its exit status and the last line of its log), None if it runs."""
        return None if self.launched is None else self.launched.exited()

    async def close(self) -> None:
        if self.launched is not None:
            self.launched.kill()
        await super().close()


def local_cluster(
    workers: int, preload: tuple[str, ...] = (), launched: Launched | None = None
) -> tuple[SpecCluster, Any]:
    """A local cluster of ``workers`` worker processes of one thread each, and a client of it, ready.

    Parameters
    ----------
    workers
        Worker processes.
    preload
        Modules each worker and its nanny import at start (Dask's ``preload`` and ``preload_nanny``).
    launched
        The nannies already started for it (:func:`.launch.launch_workers`, ``workers`` of them with
        ``preload``); their scheduler listens at the port they were given. Were that port taken
        meanwhile, they are killed and the cluster starts without them.

    Raises
    ------
    WorkerStartError
        A worker exited before it connected, or they did not all connect within
        :data:`START_TIMEOUT_S`.
    """
    if launched is not None:
        try:
            return _start(workers, preload, launched)
        except Exception as exc:
            if not _port_taken(exc):
                raise
    return _start(workers, preload, None)


def _port_taken(exc: BaseException | None) -> bool:
    """Whether ``exc`` says the scheduler could not listen at its port: an ``OSError``, which
    ``SpecCluster`` and the scheduler wrap in ``RuntimeError``s."""
    while exc is not None:
        if isinstance(exc, OSError):
            return True
        exc = exc.__cause__
    return False


def _start(workers: int, preload: tuple[str, ...], launched: Launched | None) -> tuple[SpecCluster, Any]:
    from distributed import Client, Scheduler

    options = nanny_options(workers, preload)
    scheduler = {"host": HOST, "port": 0 if launched is None else launched.port}
    # the dashboard's port and address now, its pages from start_dashboard
    scheduler |= {"dashboard": False, "dashboard_address": ":0"}
    specs = {
        i: {
            "cls": _WorkerProcess,
            "options": {"options": options, "launched": None if launched is None else launched.workers[i]},
        }
        for i in range(workers)
    }
    cluster = None
    client = None
    try:
        cluster = SpecCluster(
            scheduler={"cls": Scheduler, "options": scheduler},
            workers=specs,
            silence_logs=logging.CRITICAL,  # shutdown chatter; failures are in the rows
        )
        client = Client(cluster)
        _wait_for_workers(cluster, workers)
    except BaseException:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if launched is not None:
            launched.kill()  # those the cluster did not take over
        raise
    return cluster, client


def start_dashboard(cluster: SpecCluster) -> bool:
    """Add Dask's dashboard (Bokeh's applications) to the running scheduler of ``cluster``, at the
    address it listens at since its start (``client.dashboard_link``). Whether it is being added
    (False: Bokeh is not installed)."""
    try:
        import distributed.dashboard.scheduler as dashboard
    except ImportError:
        return False
    scheduler = cluster.scheduler

    def connect() -> None:  # on the scheduler's event loop, as the scheduler connects it itself
        try:
            dashboard.connect(scheduler.http_application, scheduler.http_server, scheduler, prefix="/")
        except Exception:  # a dashboard that fails is not the sweep's failure
            logging.getLogger(__name__).debug("the dashboard did not start", exc_info=True)

    try:
        cluster.loop.add_callback(connect)
    except RuntimeError:  # the cluster closed meanwhile
        return False
    return True


def _wait_for_workers(cluster: SpecCluster, workers: int) -> None:
    """Return when ``workers`` workers have connected; raise :class:`WorkerStartError` as soon as one
    process has exited, or after :data:`START_TIMEOUT_S`."""
    import time

    deadline = time.monotonic() + START_TIMEOUT_S
    # the scheduler runs in this process: its table of workers, read without a round trip to it
    while len(cluster.scheduler.workers) < workers:
        for process in cluster.workers.values():
            why = process.exited() if isinstance(process, _WorkerProcess) else None
            if why is not None:
                raise WorkerStartError(f"the local Dask cluster did not start: {why}")
        if time.monotonic() > deadline:
            raise WorkerStartError(
                f"the local Dask cluster did not start: {workers} worker(s) did not connect within "
                f"{START_TIMEOUT_S:g} s"
            )
        time.sleep(_WAIT_POLL_S)
