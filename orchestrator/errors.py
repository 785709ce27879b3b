"""Typed exceptions of the co-simulation master.

Every failure the master can diagnose has its own class, so that a caller (the CLI, a test) can react to
it without parsing messages. All derive from :class:`OrchestratorError`.
"""

from __future__ import annotations

import difflib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Literal, get_args

if TYPE_CHECKING:
    from .table import Results

__all__ = [
    "LOG_STATUSES",
    "FMULoadError",
    "LinearizationError",
    "LogMessage",
    "OrchestratorError",
    "SimulationError",
    "SimulationInterruptedError",
    "SlaveCallError",
    "SystemDescriptionError",
    "WiringError",
    "describe",
    "did_you_mean",
    "json_record",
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


#: the status of an FMU log message: the FMI 2.0 status names, and ``ILLEGAL`` for a code outside them
LogStatus = Literal["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING", "ILLEGAL"]
LOG_STATUSES: tuple[str, ...] = get_args(LogStatus)


@dataclass(frozen=True)
class LogMessage:
    """One message from a slave's logger callback.

    Attributes
    ----------
    instance
        The instance name the FMU passed.
    status
        One of :data:`LOG_STATUSES` (the FMI status of the message).
    category
        The FMU's log category (e.g. ``"logStatusError"``).
    message
        The text, trailing white space removed.
    """

    instance: str
    status: LogStatus
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{self.status}] {self.instance} ({self.category}): {self.message}"

    @classmethod
    def of_code(cls, instance: str, code: int, category: str, message: str) -> LogMessage:
        """The message of an FMI status code (0 OK ... 5 pending; another code: ``ILLEGAL``)."""
        status = LOG_STATUSES[code] if 0 <= code < len(LOG_STATUSES) - 1 else "ILLEGAL"
        return cls(instance, status, category, message)  # type: ignore[arg-type]  # one of LOG_STATUSES

    def to_json(self) -> str:
        """One line of JSON."""
        return json.dumps({f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def from_json(cls, text: str | bytes) -> LogMessage:
        """The message of :meth:`to_json`.

        Raises
        ------
        OrchestratorError
            Not such a message: a field is missing or not text, or the status is not one of
            :data:`LOG_STATUSES`.
        """
        data = json_record(json.loads(text), "an FMU log message", [f.name for f in fields(cls)])
        if any(not isinstance(data[f.name], str) for f in fields(cls)):
            raise OrchestratorError("an FMU log message has a field that is not text")
        if data["status"] not in LOG_STATUSES:
            raise OrchestratorError(
                f"an FMU log message has status {data['status']!r}, not one of {', '.join(LOG_STATUSES)}"
            )
        return cls(**{f.name: data[f.name] for f in fields(cls)})


def json_record(
    data: object, what: str, names: Sequence[str], error: type[OrchestratorError] = OrchestratorError
) -> dict[str, Any]:
    """``data`` (parsed JSON) as an object holding every key of ``names``, for a record's ``from_json``.

    Raises
    ------
    OrchestratorError
        (``error``) ``data`` is not an object, or lacks keys; the message names ``what`` and the keys.
    """
    if not isinstance(data, dict):
        raise error(f"{what} is not a JSON object")
    missing = sorted(set(names) - set(data))
    if missing:
        raise error(f"{what} lacks {', '.join(missing)}")
    return data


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


class LinearizationError(OrchestratorError, ValueError):
    """An FMU cannot be linearised as asked: it lacks Model Exchange or directional derivatives, the
    operating point names a variable the FMU does not have, has the wrong length or a value that is not
    finite, or the FMU refused a call or answered a value that is not finite (its log in the message)."""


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

    Every part of the message is a field, so that a caller builds what it shows from them
    (:meth:`one_line`, :attr:`status`) and never parses the text.

    Parameters
    ----------
    message
        What went wrong (:attr:`reason`).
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

    #: a stop request ended the run (:class:`SimulationInterruptedError`), not a failure
    interrupted: bool = False

    def __init__(
        self,
        message: str,
        *,
        instance: str | None = None,
        call: str | None = None,
        time: float | None = None,
        log: Sequence[LogMessage] = (),
        result: Results | None = None,
    ) -> None:
        self.instance = instance
        self.call = call
        self.time = time
        self.log: tuple[LogMessage, ...] = tuple(log)
        self.result = result
        self.reason = message
        text = self.headline
        if self.log:
            text += "\n  last FMU log messages:\n" + "\n".join(f"    {m}" for m in self.log)
        super().__init__(text)

    @property
    def status(self) -> Literal["error", "interrupted"]:
        """How the run ended: ``"interrupted"`` (a stop request) or ``"error"``."""
        return "interrupted" if self.interrupted else "error"

    @property
    def headline(self) -> str:
        """Where and what, without the log: ``instance 'x' in call at t = ... s: reason``."""
        where = []
        if self.instance is not None:
            where.append(f"instance '{self.instance}'")
        if self.call is not None:
            where.append(f"in {self.call}")
        if self.time is not None:
            where.append(f"at t = {self.time:.9g} s")
        return (" ".join(where) + ": " if where else "") + self.reason

    def one_line(self) -> str:
        """The error on one line, built from its fields: where and what, then the FMU's last log
        messages, each line stripped, joined by ``" | "`` (e.g. a sweep's ``error`` column)."""
        parts = (self.headline, *(str(m) for m in self.log))
        return " | ".join(line.strip() for part in parts for line in part.splitlines() if line.strip())


class SimulationInterruptedError(SimulationError):
    """The run was interrupted (Ctrl-C, a stop request); ``result`` holds the rows recorded so far."""

    interrupted = True


def describe(exc: BaseException) -> str:
    """The text of ``exc`` as a run's error shows it: one of ours (an :class:`OrchestratorError`, e.g. a
    slave's :class:`SlaveCallError`) as it is, any other prefixed with its type (``ValueError: ...``)."""
    return str(exc) if isinstance(exc, OrchestratorError) else f"{type(exc).__name__}: {exc}"
