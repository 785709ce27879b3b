"""What softarm sets up in a sweep's Dask workers.

:func:`dask_setup` is the Dask preload of softarm's local-cluster workers: Ctrl-C belongs to
``softarm sweep``, not to them. A terminal sends SIGINT to the whole process group, worker processes
included. In a worker it would raise ``KeyboardInterrupt`` wherever the worker is, mostly inside an FMU's
Python code, where an exception reaching pythonfmu's C++ layer corrupts the heap (README "Known
limitations"), and the worker would die noisily. The workers therefore ignore SIGINT; ``softarm sweep``
stops scheduling and closes them. It also imports what a sample runs with
(:func:`~.task.load_sample_code`); in a nanny, before it forks its worker (:mod:`.cluster`), and freezes
it out of the garbage collector's walks (:func:`gc.freeze`).

:class:`SampleCachePlugin` is the worker plugin every sweep registers (on a local cluster or at
``--scheduler``): each worker process keeps one :class:`~.task.SampleCache` (the FMU files it wrote, the
FMU instances of its samples, reset between them) for all the samples it runs, and frees it when it
closes.
"""

from __future__ import annotations

import gc
import signal
import threading
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from .task import CACHE_PLUGIN, SampleCache, load_sample_code

__all__ = ["SampleCachePlugin", "dask_setup"]


def dask_setup(server: Any) -> None:
    """Called by Dask in each worker process and in its nanny at start (a worker also after a restart
    by its nanny)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    load_sample_code()
    # what is imported now (Dask, numpy, fmpy, softarm: most of the process's objects) lives as long as
    # the process: frozen out of the cyclic collector's walks, which each sample's garbage would
    # otherwise make through all of it (about 4 % of a sweep's time); in a nanny, before it forks its
    # worker, which then shares those pages instead of copying them on the collector's writes
    gc.freeze()


class SampleCachePlugin(WorkerPlugin):
    """The Dask worker plugin holding the worker's :class:`~.task.SampleCache` as ``cache``, found by
    :func:`~.task.worker_cache`."""

    name = CACHE_PLUGIN

    def __init__(self) -> None:
        self.cache: SampleCache | None = None

    def setup(self, worker: Any) -> None:
        """Called by Dask once per worker process (a restarted one gets a new plugin)."""
        self.cache = SampleCache()

    def teardown(self, worker: Any) -> None:
        """Called by Dask when the worker closes: free the FMU instances kept."""
        if self.cache is not None:
            self.cache.close()
            self.cache = None

    def __getstate__(self) -> dict[str, Any]:
        return {"cache": None}  # travels to the workers empty: each makes its own
