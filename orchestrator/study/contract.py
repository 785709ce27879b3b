"""The FMU interface contract (docs/guide/connections.md) as data, and :func:`check_fmu` (behind ``softarm
check``).

A *required* signal is one the default wiring needs to close the loop (plant ``q1, q2, q1dot, q2dot`` to the
controller, controller ``P1a ... P2b`` to the plant); its absence is an error. An *optional* signal may be
absent (a warning says what is lost), but if present it must match like a required one: causality, type
Real, a non-constant variability and the unit (compared by BaseUnit exponents when the FMU defines them).

FMI 2.0 and FMI 3.0 FMUs are checked alike: FMI 3.0's ``Float64`` is the contract's Real. An FMI 3.0
FMU's clocks are checked too: each must be one the master activates (an input clock of constant
interval, with Event Mode), and a note gives its interval and the signals it clocks.

Units: a unit with the contract's base units but another factor or offset (``bar``, ``deg``, ``N.m/deg``)
is a note, because ``softarm run`` converts it on the connection; other base units are an error; a
signal without a unit is a warning (its values pass unchanged). The contract cannot see a sign
convention (a joint counted clockwise): give such a connection ``factor = -1`` in the scenario.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from ..errors import OrchestratorError, did_you_mean
from ..interface import BaseUnit, FMUInterface, fmu_interface
from ..problems import Problem, ProblemKind, ProblemLevel
from ..units import Transform, UnitConversionError

__all__ = ["CONTRACTS", "ROLES", "CheckReport", "ContractError", "Signal", "check_fmu"]

ROLES = ("plant", "controller")
_SI = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")  # order of the exponent tuples below
_BASE_UNITS: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {
        "Pa": (1, -1, -2, 0, 0, 0, 0, 0),
        "N": (1, 1, -2, 0, 0, 0, 0, 0),
        "N.m": (1, 2, -2, 0, 0, 0, 0, 0),
        "N.m/rad": (1, 2, -2, 0, 0, 0, 0, -1),
        "kg.m": (1, 1, 0, 0, 0, 0, 0, 0),
        "rad": (0, 0, 0, 0, 0, 0, 0, 1),
        "rad/s": (0, 0, -1, 0, 0, 0, 0, 1),
    }
)


class ContractError(OrchestratorError, ValueError):
    """``check_fmu`` was called with an unknown role or a malformed rename mapping."""


@dataclass(frozen=True)
class Signal:
    """One variable of the S12 contract.

    Attributes
    ----------
    name, causality, unit
        Contract name, ``"input"`` or ``"output"``, and the unit string of S12.
    required
        Needed to close the loop with the default wiring: absent is an error, not a warning.
    wired
        Connected by the default wiring (direct-feedthrough and unit-spelling checks matter).
    absent
        What is lost when an optional signal is absent (the warning's explanation).
    """

    name: str
    causality: str
    unit: str
    required: bool = True
    wired: bool = True
    absent: str = ""


def _signals(
    names: tuple[str, ...], causality: str, unit: str, absent: str = "", *, wired: bool | None = None
) -> tuple[Signal, ...]:
    """Required signals when ``absent`` is empty, else optional; wired (by default) when required."""
    wired = not absent if wired is None else wired
    return tuple(Signal(n, causality, unit, not absent, wired, absent) for n in names)


_PRESSURES = ("P1a", "P1b", "P2a", "P2b")
_MEASURED = (
    "the controller's stiffness_source=measured and measured_corrected read the measured stiffness; "
    "pair this plant with a controller set to stiffness_source=estimate"
)
_REFS = "the acceptance checks and figures of `softarm run` read the references in use"
_DIAG = "diagnostic output only"
_PIHAT = "diagnostic: the acceptance check and figure of the estimates read it"
CONTRACTS: Mapping[str, tuple[Signal, ...]] = MappingProxyType(
    {
        "plant": (
            *_signals(_PRESSURES, "input", "Pa"),
            *_signals(
                ("tau_ext1", "tau_ext2"), "input", "N.m", "the external torques stay at 0 (their default)"
            ),
            *_signals(("q1", "q2"), "output", "rad"),
            *_signals(("q1dot", "q2dot"), "output", "rad/s"),
            *_signals(("S1", "S2"), "output", "N.m/rad", _MEASURED, wired=True),
            *_signals(("tau1", "tau2"), "output", "N.m", _DIAG),
        ),
        "controller": (
            *_signals(("q1", "q2"), "input", "rad"),
            *_signals(("q1dot", "q2dot"), "input", "rad/s"),
            *_signals(("S1", "S2"), "input", "N.m/rad", "fine if it uses no measured stiffness", wired=True),
            *_signals(_PRESSURES, "output", "Pa"),
            *_signals(("q1d", "q2d"), "output", "rad", _REFS),
            *_signals(("Sd1", "Sd2"), "output", "N.m/rad", _REFS),
            *_signals(tuple(f"pihat{j}" for j in (1, 2, 3, 6, 7)), "output", "kg.m", _PIHAT),
            *_signals(("pihat4", "pihat5", "pihat8"), "output", "N", _PIHAT),
            *_signals(("nu1", "nu2"), "output", "Pa", _DIAG),
            *_signals(("S1hat", "S2hat"), "output", "N.m/rad", _DIAG),
        ),
    }
)


@dataclass(frozen=True)
class CheckReport:
    """Everything :func:`check_fmu` found; ``ok`` when there is no error.

    Attributes
    ----------
    path, role
        The FMU checked and the role it was checked against.
    errors, warnings, notes
        One sentence each, prefixed by the contract name concerned (``"q1: ..."``) where there is one.
    problems
        The same findings as :class:`~orchestrator.problems.Problem` records (their ``level`` says which
        of the three lists holds each), to be filtered by kind.
    """

    path: Path
    role: str
    errors: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    problems: tuple[Problem, ...] = ()

    def of_level(self, level: ProblemLevel, *, besides: tuple[ProblemKind, ...] = ()) -> list[Problem]:
        """The findings of ``level``, without those of the kinds ``besides``."""
        return [p for p in self.problems if p.level == level and p.kind not in besides]

    @property
    def ok(self) -> bool:
        """No errors (warnings and notes are tolerated)."""
        return not self.errors

    def adding(self, found: Sequence[Problem]) -> CheckReport:
        """This report with the findings ``found`` after its own (e.g. why the FMU cannot run here)."""
        return _report(self.path, self.role, [*self.problems, *found])

    def format(self) -> str:
        """One line per finding, then a summary line."""
        lines = [
            f"{level}: {text}"
            for level, items in (("error", self.errors), ("warning", self.warnings), ("note", self.notes))
            for text in items
        ]
        verdict = "passes" if self.ok else "FAILS"
        lines.append(
            f"{self.path.name} {verdict} the {self.role} contract: {len(self.errors)} error(s), "
            f"{len(self.warnings)} warning(s), {len(self.notes)} note(s)"
        )
        return "\n".join(lines)


def _unit_finding(sig: Signal, declared: str | None, definitions: Mapping[str, BaseUnit]) -> tuple[str, str]:
    """``(level, message)`` about ``declared`` against the contract unit, level "" when it matches
    (``definitions``: the FMU's units that declare a BaseUnit)."""
    if not declared:
        return "warning", (
            f"declares no unit, expected '{sig.unit}': `softarm run` passes its values unchanged (with a "
            f"warning), so they must be in '{sig.unit}'"
        )
    base = definitions.get(declared)
    if base is None:
        if declared == sig.unit:
            return "", ""
        return "error", (
            f"unit '{declared}', expected '{sig.unit}' (and the FMU's UnitDefinitions give no "
            f"BaseUnit of '{declared}' that would show them equivalent or convertible)"
        )
    got, want = tuple(getattr(base, k) for k in _SI), _BASE_UNITS[sig.unit]
    if got != want:

        def show(exps: tuple[int, ...]) -> str:
            return ".".join(f"{k}{e}" for k, e in zip(_SI, exps, strict=True) if e) or "1"

        return "error", (
            f"unit '{declared}' has base units {show(got)}, expected '{sig.unit}' ({show(want)}): "
            "different base units cannot be converted"
        )
    if base.factor != 1.0 or base.offset != 0.0:
        offset = f" + {base.offset:g}" if base.offset else ""
        # the contract's units are SI (factor 1, offset 0): the master converts on the connection
        try:
            to_si = Transform(float(base.factor), float(base.offset))
        except UnitConversionError as exc:
            return "error", f"unit '{declared}': unusable BaseUnit ({exc})"
        if sig.causality == "input":
            direction = f"'{sig.unit}' -> '{declared}': {to_si.inverse()}"
        else:
            direction = f"'{declared}' -> '{sig.unit}': {to_si}"
        return "note", (
            f"unit '{declared}' is {base.factor:g} x {sig.unit}{offset} (BaseUnit factor/offset): "
            f"`softarm run` converts it on the connection ({direction})"
        )
    if declared != sig.unit:
        return ("warning" if sig.wired else "note"), (
            f"unit '{declared}' is '{sig.unit}' spelled differently (same base units); `softarm run` "
            "accepts it where both FMUs define their units (UnitDefinitions)"
        )
    return "", ""


def _check_clocks(interface: FMUInterface, add: Callable[..., None]) -> None:
    """The FMI 3.0 clocks: each one the master can activate (error otherwise), and a note on each."""
    if not interface.clocks:
        return
    cs = interface.co_simulation
    if cs is not None and not cs.has_event_mode:
        add("capability", "", 'declares clocks but hasEventMode="false": FMI 3.0 needs Event Mode for clocks')
    clocked: dict[int, list[str]] = {}
    for v in interface.variables.values():
        for reference in v.clocks:
            if v.causality in ("input", "output"):
                clocked.setdefault(reference, []).append(v.name)
    for clock in interface.clocks.values():
        signals = clocked.get(clock.value_reference, [])
        what = f"clocks {', '.join(signals)}" if signals else "clocks no input or output"
        if clock.causality != "input" or clock.interval_variability != "constant":
            add(
                "clock",
                clock.name,
                f"{clock.causality} clock of intervalVariability={clock.interval_variability!r} ({what}): "
                'the master activates input clocks of intervalVariability="constant" only',
            )
            continue
        interval = (
            "its interval asked of the FMU" if clock.interval is None else f"every {clock.interval:g} s"
        )
        shift = f" from {clock.shift:g} s after the start" if clock.shift else ""
        add(
            "clock",
            clock.name,
            f"periodic input clock, {interval}{shift} ({what}): the master activates it in Event Mode",
            "note",
        )


def _report(path: Path, role: str, found: Sequence[Problem]) -> CheckReport:
    def lines(level: str) -> tuple[str, ...]:
        return tuple(str(p) for p in found if p.level == level)

    return CheckReport(path, role, lines("error"), lines("warning"), lines("note"), tuple(found))


def check_fmu(
    path: str | Path,
    role: str,
    rename: Mapping[str, str] | None = None,
    *,
    validation: Sequence[str] | None = None,
) -> CheckReport:
    """Check an FMU against the S12 contract of ``role``, listing every mismatch at once.

    Parameters
    ----------
    path
        The ``.fmu`` file.
    role
        ``"plant"`` or ``"controller"``.
    rename
        Contract name -> the FMU's variable name (as ``[components.X.rename]`` of a scenario).
    validation
        The problems ``fmpy.validation.validate_fmu`` already reported for this file (it is not run
        again); None runs it.

    Returns
    -------
    CheckReport
        Errors (FMI version or kind, fmpy validation, missing required signals, causality, type,
        variability, unit, plant direct feedthrough), warnings and notes.

    Raises
    ------
    ContractError
        Unknown role, or a rename value that is not a string.
    FMULoadError
        The file is missing or is not a zip with a modelDescription.xml.
    """
    from fmpy.validation import validate_fmu

    if role not in CONTRACTS:
        raise ContractError(f"unknown role {role!r}{did_you_mean(role, ROLES)}; expected one of {ROLES}")
    rename = dict(rename or {})
    if bad := [k for k, v in rename.items() if not isinstance(v, str) or not v]:
        raise ContractError(f"rename values must be non-empty variable names; bad entries: {bad}")
    path, contract = Path(path), CONTRACTS[role]
    found: list[Problem] = []

    def add(kind: ProblemKind, where: str, message: str, level: ProblemLevel = "error") -> None:
        found.append(Problem(kind, where, message, level))

    interface = fmu_interface(path)
    version, kinds = interface.fmi_version, interface.kinds
    if version not in ("2.0", "3.0"):
        add("version", "", f"is an FMI {version} FMU; the contract is for FMI 2.0 and FMI 3.0")
    if "co-simulation" not in kinds and "model exchange" not in kinds:
        add("version", "", f"has neither a co-simulation nor a model-exchange interface ({kinds or 'none'})")
    elif "co-simulation" not in kinds:
        add(
            "capability",
            "",
            "model exchange only: the master integrates it (the component's [components.NAME.solver])",
            "note",
        )
    try:
        problems = validate_fmu(str(path)) if validation is None else validation
    except Exception as exc:  # fmpy raises plain Exception on unreadable descriptions
        add("file", "", f"cannot read modelDescription.xml: {exc}")
        return _report(path, role, found)
    for p in problems:
        add("validation", "fmpy validation", str(p))
    names = {s.name for s in contract}
    for key in rename:
        if key not in names:
            add("rename", "", f"rename key '{key}' is not a {role} contract name{did_you_mean(key, names)}")
    if len(set(rename.values())) < len(rename):
        add("rename", "", f"rename maps several contract names to one FMU variable: {rename}")
    cs = interface.co_simulation
    if cs is not None:
        if cs.needs_execution_tool:
            add("capability", "", "needsExecutionTool=true: the FMU needs its authoring tool to run", "note")
        if not cs.can_handle_variable_communication_step_size:
            add(
                "capability",
                "",
                "canHandleVariableCommunicationStepSize=false: fine, the master uses a fixed step",
                "note",
            )
    _check_clocks(interface, add)
    variables = interface.variables
    deps = {u.name: u.dependencies for u in interface.outputs}
    real = "Float64" if interface.fmi3 else "Real"
    signals = {n for n, v in variables.items() if v.causality in ("input", "output")}
    taken = {rename.get(s.name, s.name) for s in contract}  # not suggested for another signal
    for sig in contract:
        fname = rename.get(sig.name, sig.name)
        label = sig.name if fname == sig.name else f"{sig.name} (FMU '{fname}')"
        what = f"{role} {sig.causality} {label} [{sig.unit}]"
        v = variables.get(fname)
        if v is None:
            hint = did_you_mean(fname, signals - taken)
            if sig.required:
                add("missing", "", f"{what} is missing{hint}; map another name to it with rename")
            else:
                add("missing", "", f"optional {what} is absent{hint}: {sig.absent}", "warning")
            continue
        if v.type != "Real":
            add("type", label, f"type {v.fmi_type or v.type}, expected {real}")
        if v.causality != sig.causality:
            add("causality", label, f"causality '{v.causality}', expected '{sig.causality}'")
        elif v.variability in ("constant", "fixed", "tunable"):
            add(
                "variability",
                label,
                f"variability '{v.variability}', but it is exchanged every step "
                "(expected continuous or discrete)",
            )
        if v.type == "Real":
            level, text = _unit_finding(sig, v.unit, interface.base_units)
            if level:
                add("unit", label, text, level)  # type: ignore[arg-type]  # "error", "warning" or "note"
        if role != "plant" or sig.causality != "output" or v.causality != "output":
            continue
        if deps.get(fname, ()) is None:
            add(
                "dependency",
                label,
                f"declares no dependencies, which FMI {version} reads as depending directly on every "
                'input; the master then sees a plant-controller cycle; declare dependencies=""',
                "warning" if sig.wired else "note",
            )
        direct = [  # a clock is no signal: depending on one is no feedthrough
            d
            for d in deps.get(fname) or ()
            if d in variables and variables[d].causality == "input" and d not in interface.clocks
        ]
        if direct:
            add(
                "dependency",
                label,
                f"declares a direct dependency on input(s) {', '.join(direct)}: a plant's outputs "
                "at t_k must be its state at t_k; with direct feedthrough from the pressures the "
                "plant-controller loop is algebraic, and the default Gauss-Seidel order (controller first, "
                "reading the plant's outputs before P_k is set) gives it values that change once P_k is set",
                "error" if sig.wired else "warning",
            )
    return _report(path, role, found)
