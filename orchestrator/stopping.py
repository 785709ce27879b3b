"""A request to stop a co-simulation, passed in and polled: :class:`StopToken`.

The master checks ``stop.requested`` before each communication point (its compiled loop every
:data:`~orchestrator.master.CHUNK` steps at most) and, once it is set, ends the run at that point (status
``"interrupted"``, the rows so far kept): never inside an FMU. Whoever wants to stop a run sets the
token: a signal handler (:class:`orchestrator.outdir.StopSignals` is one), a notebook's interrupt,
another thread, a test. The master installs a signal handler of its own only when it is given no token.
"""

from __future__ import annotations

import signal

__all__ = ["StopToken"]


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
