"""Typed exceptions of the co-simulation master.

Every failure the master can diagnose has its own class, so that a caller (the CLI, a test) can react to
it without parsing messages. All derive from :class:`OrchestratorError`.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from softarm.orchestrator.results import Results

__all__ = [
    "FMULoadError",
    "OrchestratorError",
    "SimulationError",
    "SimulationInterruptedError",
    "SlaveCallError",
    "SystemDescriptionError",
    "WiringError",
    "did_you_mean",
]


def did_you_mean(name: str, candidates: Iterable[str], listing: str | None = None, shown: int = 12) -> str:
    """A `` (did you mean 'x', 'y'?)`` suffix naming the closest candidates.

    Without a close candidate: an empty string, or with ``listing`` (e.g. ``"its inputs"``) a
    `` (its inputs: 'a', 'b', ...)`` suffix naming up to ``shown`` of them.
    """
    names = list(candidates)
    close = difflib.get_close_matches(name, names, n=3)
    if close:
        return f" (did you mean {', '.join(repr(c) for c in close)}?)"
    if listing is None or not names:
        return ""
    more = f", ... {len(names) - shown} more" if len(names) > shown else ""
    return f" ({listing}: {', '.join(repr(c) for c in sorted(names)[:shown])}{more})"


class OrchestratorError(Exception):
    """Base class of all errors raised by the orchestrator."""


class SystemDescriptionError(OrchestratorError, ValueError):
    """The system description (TOML, dict or override) is malformed; the message names the key.

    Parameters
    ----------
    message
        The message (for several problems: one line each).
    problems
        Every problem found, one sentence each; default ``(message,)``.
    """

    def __init__(self, message: str, problems: Sequence[str] | None = None) -> None:
        self.problems: tuple[str, ...] = tuple(problems) if problems else (message,)
        super().__init__(message)

    @classmethod
    def of(cls, problems: Sequence[str]) -> SystemDescriptionError:
        """One error listing ``problems`` (one line each)."""
        return cls("\n".join(problems), problems)


class FMULoadError(OrchestratorError):
    """An FMU cannot be used: missing file, wrong FMI version or kind, or an invalid model description."""


class WiringError(OrchestratorError):
    """The system does not fit the FMUs' interfaces.

    Parameters
    ----------
    problems
        Every problem found, one sentence each; the message lists them all.
    """

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems: tuple[str, ...] = tuple(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{len(self.problems)} wiring problem(s):\n{lines}")


class SlaveCallError(OrchestratorError):
    """A call into a slave returned a status worse than warning (raised by slave implementations).

    Parameters
    ----------
    call
        The FMI function, e.g. ``"fmi2DoStep"``.
    status
        The FMI status code (2 discard, 3 error, 4 fatal).
    """

    def __init__(self, call: str, status: int) -> None:
        self.call = call
        self.status = status
        label = {2: "discard", 3: "error", 4: "fatal"}.get(status, "illegal status")
        super().__init__(f"{call} returned status {status} ({label})")


class SimulationError(OrchestratorError):
    """The run stopped before the stop time.

    Parameters
    ----------
    message
        What went wrong.
    instance
        Instance name of the slave that failed, or None (e.g. an interruption).
    call
        The call that failed (``"doStep"``, ``"getReal"``, ``"setReal"``, ``"setup"`` ...), or None.
    time
        Communication point at which the failing call was made [s].
    log
        The slave's last log messages (its own explanation, e.g. a Python traceback).
    result
        The rows recorded up to the last completed communication point.
    """

    def __init__(
        self,
        message: str,
        *,
        instance: str | None = None,
        call: str | None = None,
        time: float | None = None,
        log: Sequence[str] = (),
        result: Results | None = None,
    ) -> None:
        self.instance = instance
        self.call = call
        self.time = time
        self.log: tuple[str, ...] = tuple(log)
        self.result = result
        self.reason = message
        where = []
        if instance is not None:
            where.append(f"instance '{instance}'")
        if call is not None:
            where.append(f"in {call}")
        if time is not None:
            where.append(f"at t = {time:.9g} s")
        text = (" ".join(where) + ": " if where else "") + message
        self.headline = text  # where and what, without the log
        if self.log:
            text += "\n  last FMU log messages:\n" + "\n".join(f"    {m}" for m in self.log)
        super().__init__(text)

    def one_line(self) -> str:
        """The error on one line, built from its fields: where and what, then the FMU's last log
        messages, each line stripped, joined by ``" | "`` (e.g. a sweep's ``error`` column)."""
        parts = (self.headline, *self.log)
        return " | ".join(line.strip() for part in parts for line in part.splitlines() if line.strip())


class SimulationInterruptedError(SimulationError):
    """The run was interrupted (Ctrl-C); ``result`` holds the rows recorded so far."""
