"""A problem found before a run (preflight, the contract check, qualification) as a record.

Callers filter problems by :attr:`Problem.kind` and :attr:`Problem.level`, never by their wording;
``str(problem)`` is the line the user reads (``"<where>: <message>"``, or the message alone).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, get_args

__all__ = ["PROBLEM_KINDS", "PROBLEM_LEVELS", "Problem", "ProblemKind", "ProblemLevel", "problems_of"]

#: what a problem is about
ProblemKind = Literal[
    "scenario",  # the scenario file or the form of its data (sections, keys, values, overrides)
    "experiment",  # the experiment's times and steps, against each other or an FMU's own
    "parameter",  # a parameter value
    "file",  # an FMU file: missing, not a regular file, not a zip, too large, unreadable description
    "version",  # not FMI 2.0 or 3.0, or no interface this master runs
    "validation",  # what fmpy's validation reports
    "binary",  # no binary for this platform, or it does not load
    "build",  # the shipped FMUs could not be built
    "role",  # an FMU of the other role (it meets the other contract)
    "missing",  # a contract signal the FMU does not have
    "rename",  # a rename mapping that does not fit the contract
    "type",  # a variable of another type than expected
    "causality",  # a variable of another causality than expected
    "variability",  # a variable of another variability than expected
    "unit",  # a unit that differs, is missing or cannot be converted
    "dependency",  # declared (or undeclared) direct dependencies of an output
    "capability",  # a capability flag worth knowing (needsExecutionTool ...)
    "clock",  # an FMI 3.0 clock: one the master activates (a note), or one it cannot
    "wiring",  # connections and parameters against the FMUs' variables
    "size",  # a run too large for the limits
]
PROBLEM_KINDS: tuple[str, ...] = get_args(ProblemKind)
#: how bad it is: an error stops the run (or fails the check), a warning or a note does not
ProblemLevel = Literal["error", "warning", "note"]
PROBLEM_LEVELS: tuple[str, ...] = get_args(ProblemLevel)


@dataclass(frozen=True)
class Problem:
    """One problem.

    Attributes
    ----------
    kind
        What it is about (:data:`ProblemKind`).
    where
        The file, value or variable concerned, as the user's line names it ("" when the message names
        it itself).
    message
        The sentence after ``where``.
    level
        ``"error"``, ``"warning"`` or ``"note"``.
    """

    kind: ProblemKind
    where: str
    message: str
    level: ProblemLevel = "error"

    def __post_init__(self) -> None:
        # a kind or level outside the lists would slip past every filter by kind, silently
        if self.kind not in PROBLEM_KINDS:
            raise ValueError(f"problem kind {self.kind!r}: not one of {', '.join(PROBLEM_KINDS)}")
        if self.level not in PROBLEM_LEVELS:
            raise ValueError(f"problem level {self.level!r}: not one of {', '.join(PROBLEM_LEVELS)}")

    def __str__(self) -> str:
        return f"{self.where}: {self.message}" if self.where else self.message

    def within(self, where: str) -> Problem:
        """The same problem named from further out: ``where`` before its whole line."""
        return Problem(self.kind, where, str(self), self.level)


def problems_of(
    kind: ProblemKind, lines: Iterable[str | Problem], level: ProblemLevel = "error"
) -> list[Problem]:
    """Lines of another module's report (a plain sentence each) as problems of ``kind``; problems stay."""
    return [line if isinstance(line, Problem) else Problem(kind, "", line, level) for line in lines]
