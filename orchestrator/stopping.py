"""Stopping a co-simulation, one way: a :class:`StopToken` passed in and polled.

The master checks ``stop.requested`` before each communication point (its compiled loop every
:data:`~orchestrator.master.CHUNK` steps at most) and, once it is set, ends the run at that point (status
``"interrupted"``, the rows so far kept): never inside an FMU. A sweep checks it before each sample and,
on Dask, cancels the samples in flight once it is set. Whoever wants to stop a run sets the token: a
signal handler (:class:`StopSignals` turns SIGINT, SIGTERM and SIGHUP into requests on a token), a
notebook's interrupt, another thread, a test. The master installs a signal handler of its own only when
it is given no token.

What a stopped run gives back is one exception type, :class:`Interrupted`, with the partial result
attached; it is a ``KeyboardInterrupt``, so ``except KeyboardInterrupt`` keeps catching a Ctrl-C.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["STOP_SIGNALS", "Interrupted", "StopSignals", "StopToken", "deferred_interrupt", "stop_requests"]

#: the signals that ask a run to stop: Ctrl-C, a service manager, a closed terminal
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """A run or sweep was stopped (a stop token, Ctrl-C, SIGTERM, SIGHUP) before it finished.

    A ``KeyboardInterrupt``: code that catches Ctrl-C as ``KeyboardInterrupt`` catches this too.

    Attributes
    ----------
    result
        What was done before the stop: the API's partial ``StudyResult`` or ``SweepResult`` (None:
        nothing was recorded).
    """

    def __init__(self, message: str, result: Any = None) -> None:
        super().__init__(message)
        self.result = result

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "interrupted"


class StopToken:
    """Stop requests: counted, with the first one's cause; settable from any thread or signal handler.

    The state is guarded by a re-entrant lock: a signal handler runs in the main thread between two
    bytecodes, possibly while that thread is inside :meth:`request` already (a second Ctrl-C), and a
    plain lock would deadlock there.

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
        self._changed = threading.Condition(threading.RLock())
        self._listeners: list[Callable[[int | None], None]] = []

    @property
    def requested(self) -> bool:
        """A stop has been requested."""
        return self.count > 0

    def request(self, signum: int | None = None) -> None:
        """Ask the run to stop at the next communication point (``signum``: the signal that asked).

        Every listener (:meth:`listening`) is then called with ``signum``, in the caller's thread.
        """
        with self._changed:
            self.count += 1
            if self.first is None:
                self.first = signum
            listeners = tuple(self._listeners)
            self._changed.notify_all()
        for listener in listeners:
            listener(signum)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until a stop is requested, at most ``timeout`` [s]; whether one is."""
        with self._changed:
            return self._changed.wait_for(lambda: self.count > 0, timeout)

    @contextlib.contextmanager
    def listening(self, listener: Callable[[int | None], None]) -> Iterator[None]:
        """Call ``listener(signum)`` on each request made while inside (e.g. to pass it on to the
        processes that do the work)."""
        with self._changed:
            self._listeners.append(listener)
        try:
            yield
        finally:
            with self._changed:
                self._listeners.remove(listener)

    def describe(self) -> str:
        """The first request's signal name, e.g. ``"SIGTERM"`` (``"SIGINT"`` for one without a signal)."""
        return signal.Signals(self.first).name if self.first is not None else "SIGINT"


class StopSignals(StopToken):
    """SIGINT, SIGTERM and SIGHUP as stop requests: a :class:`StopToken` set by signal handlers.

    Installed as the handler of each of the three that is not ignored (a signal ignored when the process
    started, e.g. SIGINT of a background job or SIGHUP under ``nohup``, stays ignored, as Python itself
    does for SIGINT), and only in the main thread (the only one where Python lets a handler be set;
    elsewhere the token is set by other means only). Each signal only requests a stop (and is
    forwarded): the master, given this token (``simulate(..., stop=...)``), stops at the next
    communication point, never inside an FMU.

    Parameters
    ----------
    forward
        Called with the signal number for each signal (e.g. to pass it to child processes).
    raise_on_second
        Raise ``KeyboardInterrupt`` on the second signal (a run writing a file, or an FMU that never
        returns, stops at once).
    signals
        The signals handled (default :data:`STOP_SIGNALS`).
    over_default_only
        Take a signal over only from Python's own default handler (``signal.default_int_handler`` for
        SIGINT, ``SIG_DFL`` for the others): a host application with a handler of its own keeps it (the
        master's handling of Ctrl-C for a run given no token, and the API's).
    """

    def __init__(
        self,
        forward: Callable[[int], None] | None = None,
        *,
        raise_on_second: bool = False,
        signals: tuple[int, ...] = STOP_SIGNALS,
        over_default_only: bool = False,
    ) -> None:
        super().__init__()
        self._forward = forward
        self._raise = raise_on_second
        self._signals = tuple(signals)
        self._over_default_only = over_default_only
        self._raise_now = False
        #: the signals received (requests made by code, e.g. a token given from elsewhere, not counted)
        self.signalled = 0
        self._previous: dict[int, Any] = {}

    def disarm(self) -> None:
        """From now on only count: no ``KeyboardInterrupt`` (the run is writing its last words)."""
        self._raise = False

    def note(self, signum: int = signal.SIGINT) -> None:
        """Count a stop request that arrived another way (e.g. the run ended interrupted)."""
        if not self.requested:
            self.request(signum)

    @contextlib.contextmanager
    def raising(self) -> Iterator[None]:
        """While inside, a signal also raises ``KeyboardInterrupt`` at once: for code that runs no FMU
        and waits in a call that polls nothing (connecting to a Dask cluster)."""
        before, self._raise_now = self._raise_now, True
        try:
            if self.requested:
                raise KeyboardInterrupt
            yield
        finally:
            self._raise_now = before

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self._signals:
                current = signal.getsignal(sig)
                if current == signal.SIG_IGN:  # ignored at start (nohup, a background job): stays ignored
                    continue
                default = signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL
                if self._over_default_only and current != default:
                    continue
                self._previous[sig] = signal.signal(sig, self)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def __call__(self, signum: int, frame: object) -> None:
        self.signalled += 1
        self.request(signum)
        if self._forward is not None:
            self._forward(signum)
        # the second signal and every one after it: someone insists (a request made by code does not count)
        if self._raise_now or (self._raise and self.signalled >= 2):
            raise KeyboardInterrupt


@contextlib.contextmanager
def stop_requests(stop: StopToken | None, **options: Any) -> Iterator[StopSignals]:
    """:class:`StopSignals` (``options`` as it takes them) that ``stop``, a token given from elsewhere
    (another thread, the Python API), sets too: one request on it, made before or while inside, is one
    request here. Whoever does the work polls (and passes on) this one token."""
    with StopSignals(**options) as signals:
        if stop is None:
            yield signals
            return
        with stop.listening(signals.request):
            if stop.requested:  # set before the work began
                signals.request(stop.first)
            yield signals


def deferred_interrupt(stop: StopToken | None) -> contextlib.AbstractContextManager[StopSignals]:
    """The token a co-simulation in this process polls: set by ``stop`` (if given) and by Ctrl-C.

    Python raises ``KeyboardInterrupt`` wherever the main thread happens to be, and during a
    co-simulation that is mostly inside an FMU's own Python code (pythonfmu, in this process). An
    exception there reaches pythonfmu's C++ layer, which corrupts the heap: the process then segfaults.
    So while a run steps, SIGINT only requests a stop; the loop stops at the next communication point.
    A second Ctrl-C raises ``KeyboardInterrupt`` at once, wherever that lands (an FMU that never returns
    can still be stopped). The handler is taken over only from Python's own default one, in the main
    thread: a process that ignores SIGINT (``nohup``), a host application with its own handler, or a
    run whose caller already turns signals into its token (:class:`StopSignals`) keeps its behaviour.
    """
    return stop_requests(stop, signals=(signal.SIGINT,), raise_on_second=True, over_default_only=True)
