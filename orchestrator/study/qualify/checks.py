"""What a qualification check reports, the levels, and the tolerances ``--tolerance`` changes."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from ...errors import OrchestratorError

__all__ = [
    "FMI_VERSIONS",
    "LEVELS",
    "TOLERANCES",
    "VERDICTS",
    "Check",
    "QualifyError",
    "parse_levels",
    "parse_tolerances",
]

#: the levels in the order they run
LEVELS = ("contract", "fmi", "reference", "closed-loop", "robustness")
#: the FMI versions (``fmiVersion`` of modelDescription.xml) whose co-simulation FMUs the levels after
#: ``contract`` run: the one place that says it. An FMU of another version is an FMU all the same; the
#: contract level reports its version and the other levels are N/A, saying why.
FMI_VERSIONS = ("2.0", "3.0")
VERDICTS = ("PASS", "FAIL", "N/A")

#: default tolerances: name -> (value, unit, meaning)
TOLERANCES: Mapping[str, tuple[float, str, str]] = MappingProxyType(
    {
        "q_abs": (1e-6, "rad", "reference: largest |q - q_ours| of a plant, joint angle"),
        "qdot_abs": (1e-5, "rad/s", "reference: largest |qdot - qdot_ours| of a plant"),
        "S_rel": (1e-6, "1", "reference: largest |S - S_ours| / max|S_ours| of a plant's stiffness"),
        "tau_abs": (1e-6, "N.m", "reference: largest |tau - tau_ours| of a plant's joint torque"),
        "P_rel": (1e-6, "1", "reference: largest |P - P_ours| / P_max of a controller's pressures"),
        "ref_abs": (1e-9, "rad or N.m/rad", "reference: largest difference of a controller's references"),
        "closed_q_abs": (1e-4, "rad", "closed-loop: largest |q - q_ours| over the run"),
        "robust_q_abs": (5e-3, "rad", "robustness: largest |q - q_nominal| with another step"),
        "fmi_timeout": (120.0, "s", "fmi: time a case may take before it counts as hung"),
        "run_timeout": (900.0, "s", "reference, closed-loop, robustness: time one simulation may take"),
    }
)


class QualifyError(OrchestratorError, ValueError):
    """A qualification request that cannot run: bad role, level, tolerance or rename."""


@dataclass(frozen=True)
class Check:
    """One check's outcome, a row of the report.

    Attributes
    ----------
    id
        Stable identifier, ``level.name`` (``reference.step.q2``, ``closed-loop.default.AC9``).
    level
        One of :data:`LEVELS`.
    verdict
        ``"PASS"``, ``"FAIL"`` or ``"N/A"``.
    value, threshold
        The measured value and the pass condition, as text with units.
    why
        One line: what was found (for N/A: why the check does not apply).
    figures
        File names (in the report folder) of the figures that show it.
    log
        The FMU's last log messages or a child process's output, if any.
    """

    id: str
    level: str
    verdict: str
    value: str = ""
    threshold: str = ""
    why: str = ""
    figures: tuple[str, ...] = ()
    log: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise QualifyError(f"check {self.id}: verdict {self.verdict!r} is not one of {VERDICTS}")
        if self.level not in LEVELS:
            raise QualifyError(f"check {self.id}: level {self.level!r} is not one of {LEVELS}")

    @property
    def failed(self) -> bool:
        """Whether the check counts against the component."""
        return self.verdict == "FAIL"

    def to_data(self) -> dict[str, object]:
        """The check as JSON-ready data."""
        return {
            "id": self.id,
            "level": self.level,
            "verdict": self.verdict,
            "value": self.value,
            "threshold": self.threshold,
            "why": self.why,
            "figures": list(self.figures),
            "log": list(self.log),
        }


def parse_levels(only: Iterable[str] | None, skip: Iterable[str] | None) -> tuple[str, ...]:
    """The selected levels, in :data:`LEVELS` order.

    Parameters
    ----------
    only, skip
        Level names (each item may hold several, comma separated); None or empty: no restriction.

    Raises
    ------
    QualifyError
        Naming an unknown level and the allowed ones.
    """

    def names(items: Iterable[str] | None) -> set[str]:
        found = {n.strip() for item in (items or ()) for n in str(item).split(",") if n.strip()}
        bad = sorted(found - set(LEVELS))
        if bad:
            raise QualifyError(f"unknown level(s) {', '.join(bad)}; the levels are {', '.join(LEVELS)}")
        return found

    chosen, dropped = names(only), names(skip)
    selected = tuple(lv for lv in LEVELS if (not chosen or lv in chosen) and lv not in dropped)
    if not selected:
        raise QualifyError("--only and --skip leave no level to run")
    return selected


def parse_tolerances(items: Iterable[str] | Mapping[str, float] | None) -> dict[str, float]:
    """The tolerances: :data:`TOLERANCES` with the given ``KEY=VALUE`` items (or mapping) applied.

    Raises
    ------
    QualifyError
        An unknown key (naming the known ones), a malformed item, or a value that is not a positive
        finite number.
    """
    values = {k: v[0] for k, v in TOLERANCES.items()}
    pairs: list[tuple[str, object]] = []
    if isinstance(items, Mapping):
        pairs = list(items.items())
    else:
        for item in items or ():
            key, sep, text = str(item).partition("=")
            if not sep:
                raise QualifyError(f"--tolerance {item!r} must look like KEY=VALUE, e.g. q_abs=1e-5")
            pairs.append((key.strip(), text.strip()))
    for key, raw in pairs:
        if key not in TOLERANCES:
            raise QualifyError(f"unknown tolerance {key!r}; the tolerances are {', '.join(TOLERANCES)}")
        try:
            value = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise QualifyError(f"tolerance {key}: {raw!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise QualifyError(f"tolerance {key}: {raw!r} must be a positive finite number")
        values[key] = value
    return values
