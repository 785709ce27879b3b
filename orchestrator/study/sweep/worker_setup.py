"""Dask preload of softarm's local-cluster workers: Ctrl-C belongs to ``softarm sweep``, not to them.

A terminal sends SIGINT to the whole process group, worker processes included. In a worker it would
raise ``KeyboardInterrupt`` wherever the worker is, mostly inside an FMU's Python code, where an exception
reaching pythonfmu's C++ layer corrupts the heap (README "Known limitations"), and the worker would die
noisily. The workers therefore ignore SIGINT; ``softarm sweep`` stops scheduling and closes them.
"""

from __future__ import annotations

import signal
import threading
from typing import Any


def dask_setup(worker: Any) -> None:
    """Called by Dask in each worker process at start (also after a restart by its nanny)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
