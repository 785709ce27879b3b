"""A request to stop a co-simulation, passed in and polled: :class:`StopToken`.

The master checks ``stop.requested`` before each communication point (its compiled loop every
:data:`~orchestrator.master.CHUNK` steps at most) and, once it is set, ends the run at that point (status
``"interrupted"``, the rows so far kept): never inside an FMU. Whoever wants to stop a run sets the
token: a signal handler (:class:`orchestrator.outdir.StopSignals` is one), a notebook's interrupt,
another thread, a test. The master installs a signal handler of its own only when it is given no token.
"""

from __future__ import annotations

import signal
import threading

__all__ = ["DeferredInterrupt", "StopToken"]


class StopToken:
    """Stop requests: counted, with the first one's cause.

    Attributes
    ----------
    count
        Requests so far.
    first
        The signal number of the first request (None: not a signal, or none yet).
    """

    def __init__(self) -> None:
        self.count = 0
        self.first: int | None = None

    @property
    def requested(self) -> bool:
        """A stop has been requested."""
        return self.count > 0

    def request(self, signum: int | None = None) -> None:
        """Ask the run to stop at the next communication point (``signum``: the signal that asked)."""
        self.count += 1
        if self.first is None:
            self.first = signum

    def describe(self) -> str:
        """The first request's signal name, e.g. ``"SIGTERM"`` (``"SIGINT"`` for one without a signal)."""
        return signal.Signals(self.first).name if self.first is not None else "SIGINT"


class DeferredInterrupt:
    """The master's own stop handling, for a run given no :class:`StopToken`: Ctrl-C acted on between
    two steps.

    Python raises ``KeyboardInterrupt`` wherever the main thread happens to be, and during a
    co-simulation that is mostly inside an FMU's own Python code (pythonfmu, in this process). An
    exception there reaches pythonfmu's C++ layer, which corrupts the heap: the process then segfaults.
    So while the master runs, SIGINT only requests a stop on :attr:`token`; the loop stops at the next
    communication point. A second Ctrl-C raises ``KeyboardInterrupt`` at once, wherever that lands (an
    FMU that never returns can still be stopped; a step it interrupts is reported as interrupted).

    The handler is installed only over Python's own default one, in the main thread: a process that
    ignores SIGINT (``nohup``) or a host application with its own handler keeps its behaviour. Given a
    token, the master installs nothing and only polls it.
    """

    def __init__(self, token: StopToken | None = None) -> None:
        self.token = token if token is not None else StopToken()
        self._own = token is None
        self._installed = False
        self._previous: object = signal.default_int_handler

    def __enter__(self) -> StopToken:
        current = signal.getsignal(signal.SIGINT)
        if (
            self._own
            and threading.current_thread() is threading.main_thread()
            and current is signal.default_int_handler
        ):
            self._previous = current
            signal.signal(signal.SIGINT, self._note)
            self._installed = True
        return self.token

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def _note(self, signum: int, frame: object) -> None:
        if self.token.requested:
            signal.default_int_handler(signum, frame)  # second Ctrl-C: raises KeyboardInterrupt
        self.token.request(signum)
