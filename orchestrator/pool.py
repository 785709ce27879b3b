"""FMU instances kept between the runs of one process: instantiated once, reset between runs.

A run of the master unpacks each FMU, loads its binary, instantiates it and frees it all again at its
end; for runs of a few hundredths of a second (a sweep of native FMUs) that costs as much as the
stepping. Given a :class:`SlavePool`, :func:`orchestrator.master.simulate` takes each component's slave
from it and gives it back at the end of the run: a slave given back after a run that completed
(terminated without error) is kept, and the next run of the same component (same instance name, same
FMU file unchanged on disk, same interface) gets it after ``fmi2Reset``, which puts the instance back
in the state of a fresh one (FMI 2.0, section 2.1.6): the run then sets it up, sets its parameters and
initialises it as it would a new instance, so its numbers are those of a fresh instance.

Only FMI 2.0 co-simulation slaves (:class:`~orchestrator.slaves.FMUSlave`) are kept; any other slave
(model exchange, FMI 3.0) is made and freed per run as without a pool. A slave whose run failed, was
interrupted, or whose reset fails is freed.

A pool may be shared by threads (each slave serves one run at a time). :meth:`SlavePool.close` frees
what it keeps; a pool is also a context manager that closes it.
"""

from __future__ import annotations

import contextlib
import os
import threading
from types import TracebackType
from typing import Any

from .model_exchange import make_slave
from .slaves import FMUSlave, Slave
from .system import Component

__all__ = ["SlavePool"]


def _key(component: Component) -> tuple[Any, ...]:
    """What a kept slave must share with the component it serves: the instance name (the FMU was
    instantiated under it), the FMU file as it is on disk, how it runs."""
    path = os.fspath(component.fmu)  # type: ignore[arg-type]  # the caller checked it is set
    stat = os.stat(path)
    return (component.name, os.path.realpath(path), stat.st_size, stat.st_mtime_ns, component.interface)


def _reusable(slave: Slave) -> bool:
    """Only FMI 2.0 co-simulation slaves of exactly :class:`FMUSlave` know how to be reset."""
    return type(slave) is FMUSlave


class SlavePool:
    """Slaves kept for the next run of the same component (see the module docstring).

    Attributes
    ----------
    created
        Slaves made (each an FMU unpacked, loaded and instantiated at its first setup).
    reused
        Runs served by a kept slave, reset.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._idle: dict[tuple[Any, ...], list[FMUSlave]] = {}
        # id of a slave out on a run -> the slave (held: its id is not reused meanwhile) and its key
        self._lent: dict[int, tuple[Slave, tuple[Any, ...] | None]] = {}
        self._closed = False
        self.created = 0
        self.reused = 0

    def take(self, component: Component, *, validate: bool = True) -> Slave:
        """A slave for ``component`` (which has an FMU): a kept one, reset, else a new one
        (:func:`~orchestrator.model_exchange.make_slave`). Give it back with :meth:`give_back`."""
        key = _key(component)
        while True:
            with self._lock:
                idle = self._idle.get(key)
                slave = idle.pop() if idle else None
            if slave is None:
                break
            try:
                slave.reset()
            except Exception:  # e.g. fmi2Reset refused: a fresh instance instead
                with contextlib.suppress(Exception):
                    slave.free()
                continue
            with self._lock:
                self._lent[id(slave)] = (slave, key)
                self.reused += 1
            return slave
        made = make_slave(component, validate=validate)
        with self._lock:
            self.created += 1
            self._lent[id(made)] = (made, key if _reusable(made) else None)
        return made

    def give_back(self, slave: Slave, *, keep: bool) -> bool:
        """The end of ``slave``'s run: kept for the next run if ``keep`` (its run completed and it was
        terminated) and it can be reset, else freed. Whether it came from :meth:`take` (a slave that did
        not is left alone)."""
        with self._lock:
            if not self._holds(slave):
                return False
            _, key = self._lent.pop(id(slave))
            if keep and key is not None and not self._closed:
                self._idle.setdefault(key, []).append(slave)  # type: ignore[arg-type]  # see _reusable
                return True
        with contextlib.suppress(Exception):
            slave.free()
        return True

    def lent(self, slave: Slave) -> bool:
        """Whether ``slave`` came from :meth:`take` and has not been given back."""
        with self._lock:
            return self._holds(slave)

    def _holds(self, slave: Slave) -> bool:
        """:meth:`lent`, the lock held by the caller."""
        entry = self._lent.get(id(slave))
        return entry is not None and entry[0] is slave

    def close(self) -> None:
        """Free every slave kept; those out on a run are freed when given back, and the pool keeps
        nothing more."""
        with self._lock:
            self._closed = True
            kept = [s for slaves in self._idle.values() for s in slaves]
            self._idle.clear()
        for slave in kept:
            with contextlib.suppress(Exception):
                slave.free()

    def __enter__(self) -> SlavePool:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
