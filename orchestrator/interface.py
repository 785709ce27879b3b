"""The one reader of an FMU's ``modelDescription.xml``: what the FMU declares, as frozen records.

Everything in the package that needs a declared fact of an FMU (its variables, their types, units,
ranges and dependencies, its capability flags, GUID and model identifiers) reads it through
:func:`fmu_interface`, which parses the file once per file version without loading anything. fmpy's own
reading is used only where fmpy itself needs it, to validate: :func:`fmpy_description` is the one place
that calls ``fmpy.read_model_description`` (a test keeps it so). Loading an FMU with fmpy
(``FMU2Slave``) takes the GUID and the model identifier from these records.

The records keep the attribute text as declared (``start``, ``min``, ``max``, ``nominal``); the
defaults FMI 2.0 gives a missing attribute are filled in where a reader would otherwise have to know
them (``causality`` "local", ``variability`` "continuous", a BaseUnit's exponents 0, factor 1, offset 0).

FMI 3.0 descriptions are read into the same records. A variable's :attr:`FMUVariable.type` is the
master's name of its type where the master exchanges it as FMI 2.0 does: ``Float64`` is ``"Real"``,
``Int32`` ``"Integer"``, ``Boolean``, ``String`` and ``Enumeration`` (an Int64 in FMI 3.0) keep their
names; any other FMI 3.0 type (``Float32``, ``Int8`` ... ``UInt64``, ``Binary``, ``Clock``) keeps its
FMI 3.0 name, and an array variable is ``"<type> array"``, which the master refuses by that name. The
element as declared is :attr:`FMUVariable.fmi_type`. FMI 3.0's defaults are filled in likewise
(``variability`` "continuous" for Float32/Float64, else "discrete"); the ModelStructure (which names
variables by value reference in FMI 3.0) is read into the same :class:`Unknown` records by name, and
the clocks into :class:`ClockDeclaration` records.
"""

from __future__ import annotations

import functools
import sys
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .errors import FMULoadError
from .system import Value

__all__ = [
    "BASE_UNIT_FIELDS",
    "FMI3_TYPES",
    "POSITIVE_MIN",
    "BaseUnit",
    "Capabilities",
    "ClockDeclaration",
    "DeclaredType",
    "DefaultExperiment",
    "FMUInterface",
    "FMUVariable",
    "Unknown",
    "fmpy_description",
    "fmu_interface",
    "inspect_fmu",
    "number_text",
    "range_text",
    "typed_start",
]

#: the type elements of a ScalarVariable (FMI 1.0 and 2.0)
VARIABLE_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
#: the variable elements of FMI 3.0's ModelVariables
FMI3_TYPES = (
    "Float32",
    "Float64",
    "Int8",
    "UInt8",
    "Int16",
    "UInt16",
    "Int32",
    "UInt32",
    "Int64",
    "UInt64",
    "Boolean",
    "String",
    "Binary",
    "Enumeration",
    "Clock",
)
#: FMI 3.0 type -> the master's type, for the types it exchanges as FMI 2.0's (the others keep their name)
_FMI3_AS_MASTER = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}
_FMI3_AS_MASTER["Enumeration"] = "Enumeration"  # an Int64 in FMI 3.0, an Integer in the master
#: FMI 3.0 types whose default variability is "continuous" (the others: "discrete")
_FMI3_FLOATS = ("Float32", "Float64")
#: the attributes of a BaseUnit, in the order of :meth:`BaseUnit.as_tuple`
BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


@dataclass(frozen=True)
class BaseUnit:
    """A unit's SI base-unit exponents and its scaling (value in SI = factor * value + offset)."""

    kg: int = 0
    m: int = 0
    s: int = 0
    A: int = 0
    K: int = 0
    mol: int = 0
    cd: int = 0
    rad: int = 0
    factor: float = 1.0
    offset: float = 0.0

    def as_tuple(self) -> tuple[float, ...]:
        """``(kg, m, s, A, K, mol, cd, rad, factor, offset)`` as floats."""
        return tuple(float(getattr(self, f)) for f in BASE_UNIT_FIELDS)


@dataclass(frozen=True)
class DeclaredType:
    """One ``SimpleType`` of the TypeDefinitions (attribute text as declared, None when absent)."""

    name: str
    type: str
    quantity: str | None = None
    unit: str | None = None
    display_unit: str | None = None
    min: str | None = None
    max: str | None = None
    nominal: str | None = None
    description: str = ""


@dataclass(frozen=True)
class FMUVariable:
    """One ScalarVariable of an FMU's modelDescription.xml, as declared (attribute values as the text given).

    Attributes
    ----------
    name, value_reference
        As declared (None for a missing or non-numeric valueReference).
    causality, variability
        FMI strings; FMI 2.0's defaults (``"local"``, ``"continuous"``) when not declared.
    type
        The master's type: ``"Real"``, ``"Integer"``, ``"Boolean"``, ``"String"`` or ``"Enumeration"``
        (FMI 3.0: Float64, Int32, Boolean, String, Enumeration); another FMI 3.0 type keeps its name
        (``"Float32"``, ``"UInt8"``, ``"Clock"`` ...), an FMI 3.0 array is ``"<type> array"``.
    unit
        The variable's own ``unit`` (Real only, as FMI 2.0 has it; FMI 3.0: Float32 and Float64), or
        None; a unit of its declared type is in :attr:`FMUInterface.types`.
    start, min, max, nominal
        The attribute text, or None (``min``/``max`` of Real, Integer and Enumeration; ``nominal`` of Real).
    description, initial, declared_type, quantity, display_unit
        As declared ("" or None when absent); ``declared_type`` names a :class:`DeclaredType`.
    index
        Its 1-based position among the ScalarVariables (what ModelStructure's indices refer to; FMI 3.0:
        among the ModelVariables).
    fmi_type
        The type element as declared (``"Real"`` ... in FMI 2.0, ``"Float64"`` ... in FMI 3.0).
    clocks
        FMI 3.0: the value references of the clocks the variable belongs to (``clocks``), () for none.
    derivative
        Real only: the name of the variable this one is the time derivative of (the ``derivative``
        attribute, a 1-based index, resolved), or None: not a derivative, or an index that names no
        variable (validation reports it).
    """

    name: str
    value_reference: int | None
    causality: str
    variability: str
    type: str
    unit: str | None
    start: str | None
    description: str = ""
    initial: str | None = None
    declared_type: str | None = None
    quantity: str | None = None
    display_unit: str | None = None
    min: str | None = None
    max: str | None = None
    nominal: str | None = None
    index: int = 0
    derivative: str | None = None
    fmi_type: str = ""
    clocks: tuple[int, ...] = ()


@dataclass(frozen=True)
class ClockDeclaration:
    """One FMI 3.0 ``Clock`` variable, its timing as declared.

    Attributes
    ----------
    name, value_reference, causality
        As declared.
    interval_variability
        ``intervalVariability``: ``"constant"``, ``"fixed"``, ``"tunable"``, ``"changing"``,
        ``"countdown"`` or ``"triggered"``.
    interval
        The interval [s] (``intervalDecimal``, else ``intervalCounter / resolution``); None when not
        declared.
    shift
        The delay of the first activation after the start time [s] (``shiftDecimal``, else
        ``shiftCounter / resolution``; 0 when not declared).
    """

    name: str
    value_reference: int
    causality: str
    interval_variability: str
    interval: float | None = None
    shift: float = 0.0

    @property
    def periodic(self) -> bool:
        """A time-based clock whose activations the importer knows from the description alone
        (``constant`` with its interval declared)."""
        return self.interval_variability == "constant" and self.interval is not None


@dataclass(frozen=True)
class Unknown:
    """One ``Unknown`` of the ModelStructure (Outputs, Derivatives or InitialUnknowns).

    Attributes
    ----------
    name
        The variable it is about.
    dependencies
        Names of the variables it depends on directly; None when not declared (or not resolvable),
        which FMI 2.0 reads as "depends on all"; ``()`` for ``dependencies=""``.
    dependencies_kind
        ``dependenciesKind`` as declared, or None.
    """

    name: str
    dependencies: tuple[str, ...] | None = None
    dependencies_kind: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Capabilities:
    """The ``CoSimulation`` or ``ModelExchange`` element: its model identifier and capability flags."""

    model_identifier: str
    needs_execution_tool: bool = False
    can_handle_variable_communication_step_size: bool = False
    can_interpolate_inputs: bool = False
    max_output_derivative_order: int = 0
    can_run_asynchronuously: bool = False
    can_be_instantiated_only_once_per_process: bool = False
    can_not_use_memory_management_functions: bool = False
    can_get_and_set_fmu_state: bool = False
    can_serialize_fmu_state: bool = False
    provides_directional_derivative: bool = False
    has_event_mode: bool = False
    might_return_early_from_do_step: bool = False


#: attribute of the FMI 2.0 element -> field of :class:`Capabilities` (flags; the order integer apart)
_CAPABILITY_FLAGS = (
    ("needsExecutionTool", "needs_execution_tool"),
    ("canHandleVariableCommunicationStepSize", "can_handle_variable_communication_step_size"),
    ("canInterpolateInputs", "can_interpolate_inputs"),
    ("canRunAsynchronuously", "can_run_asynchronuously"),
    ("canBeInstantiatedOnlyOncePerProcess", "can_be_instantiated_only_once_per_process"),
    ("canNotUseMemoryManagementFunctions", "can_not_use_memory_management_functions"),
    ("canGetAndSetFMUstate", "can_get_and_set_fmu_state"),
    ("canSerializeFMUstate", "can_serialize_fmu_state"),
    ("providesDirectionalDerivative", "provides_directional_derivative"),
)
#: the same for FMI 3.0 (its spellings; canInterpolateInputs and canRunAsynchronuously are gone)
_CAPABILITY_FLAGS_3 = (
    ("needsExecutionTool", "needs_execution_tool"),
    ("canHandleVariableCommunicationStepSize", "can_handle_variable_communication_step_size"),
    ("canBeInstantiatedOnlyOncePerProcess", "can_be_instantiated_only_once_per_process"),
    ("canGetAndSetFMUState", "can_get_and_set_fmu_state"),
    ("canSerializeFMUState", "can_serialize_fmu_state"),
    ("providesDirectionalDerivatives", "provides_directional_derivative"),
    ("hasEventMode", "has_event_mode"),
    ("mightReturnEarlyFromDoStep", "might_return_early_from_do_step"),
)


@dataclass(frozen=True)
class DefaultExperiment:
    """The ``DefaultExperiment`` element's attribute text (None when absent), times in s."""

    start_time: str | None = None
    stop_time: str | None = None
    tolerance: str | None = None
    step_size: str | None = None


@dataclass(frozen=True)
class FMUInterface:
    """What an FMU's modelDescription.xml declares, read once per file version (:func:`fmu_interface`).

    Attributes
    ----------
    fmi_version
        ``fmiVersion`` (e.g. ``"2.0"``; ``"?"`` when missing).
    kinds
        A subset of {``"co-simulation"``, ``"model exchange"``}.
    model_name, guid
        As declared ("" when missing); ``guid`` is FMI 3.0's ``instantiationToken``.
    variables
        By name, in the order of the file.
    units
        Unit name -> its BaseUnit's attributes, as the text given ({} for a unit without BaseUnit).
    generation_tool
        ``generationTool`` (None when missing).
    description
        The model's ``description`` ("" when missing).
    co_simulation, model_exchange
        The interfaces' model identifiers and capability flags (None when the FMU lacks that interface).
    base_units
        Unit name -> its :class:`BaseUnit`, for the units that declare a readable one.
    types
        The TypeDefinitions by name.
    outputs, derivatives, initial_unknowns
        The ModelStructure, in the order of the file.
    default_experiment
        None when not declared.
    event_indicators
        ``numberOfEventIndicators`` (Model Exchange; 0 when not declared or not a number).
    clocks
        FMI 3.0: the Clock variables by name ({} for an FMU without clocks, and for FMI 2.0).
    """

    fmi_version: str
    kinds: tuple[str, ...]
    model_name: str
    guid: str
    variables: Mapping[str, FMUVariable]
    units: Mapping[str, Mapping[str, str]]
    generation_tool: str | None = None
    description: str = ""
    co_simulation: Capabilities | None = None
    model_exchange: Capabilities | None = None
    base_units: Mapping[str, BaseUnit] = field(default_factory=dict)
    types: Mapping[str, DeclaredType] = field(default_factory=dict)
    outputs: tuple[Unknown, ...] = ()
    derivatives: tuple[Unknown, ...] = ()
    initial_unknowns: tuple[Unknown, ...] = ()
    default_experiment: DefaultExperiment | None = None
    event_indicators: int = 0
    clocks: Mapping[str, ClockDeclaration] = field(default_factory=dict)

    @property
    def fmi3(self) -> bool:
        """An FMI 3.0 description (``fmiVersion`` 3.x)."""
        return self.fmi_version.startswith("3.")

    @property
    def model_identifiers(self) -> tuple[str, ...]:
        """The model identifiers of the co-simulation and model-exchange interfaces, distinct, in order."""
        found = [c.model_identifier for c in (self.co_simulation, self.model_exchange) if c is not None]
        return tuple(dict.fromkeys(found))

    def declared(self, variable: FMUVariable, attribute: str) -> str | None:
        """``attribute`` (``"unit"``, ``"min"``, ``"max"``, ``"nominal"``, ``"quantity"``,
        ``"display_unit"``) of ``variable``: its own, else that of its declared type, else None."""
        own = getattr(variable, attribute)
        if own is not None or variable.declared_type is None:
            return own
        declared = self.types.get(variable.declared_type)
        return None if declared is None else getattr(declared, attribute)

    def declared_range(self, variable: FMUVariable) -> tuple[float | None, float | None]:
        """``(min, max)`` of a Real, Integer or Enumeration ``variable`` as numbers (its own, else its
        declared type's); None where none is declared, or one cannot be read as a number."""

        def number(text: str | None) -> float | None:
            try:
                return None if text is None else float(text)
            except ValueError:
                return None

        if variable.type not in ("Real", "Integer", "Enumeration"):
            return None, None
        return number(self.declared(variable, "min")), number(self.declared(variable, "max"))


def fmu_interface(path: str | Path) -> FMUInterface:
    """The declared interface of the FMU at ``path``, without loading it; cached per file version
    (path, size, modification time): a rebuilt FMU is read again.

    Raises
    ------
    FMULoadError
        The file is missing or not an FMU.
    """
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError as exc:
        raise FMULoadError(f"{path}: no such file") from exc
    except OSError as exc:
        raise FMULoadError(f"{path}: not a readable FMU (zip with modelDescription.xml): {exc}") from exc
    return _read_interface(str(path.resolve()), info.st_size, info.st_mtime_ns)


def inspect_fmu(path: str | Path) -> tuple[str, tuple[str, ...]]:
    """Return ``(fmi_version, kinds)`` of an FMU without loading it, kinds ⊆ {co-simulation, model exchange}.

    Raises
    ------
    FMULoadError
        The file is missing or not an FMU.
    """
    interface = fmu_interface(path)
    return interface.fmi_version, interface.kinds


def fmpy_description(path: str | Path, **options: bool) -> Any:
    """fmpy's reading of the FMU's model description (``fmpy.read_model_description``), for fmpy's
    validation only: the package's one call of it. ``options`` are fmpy's (``validate`` defaults to
    False here). Raises whatever fmpy raises for a description it cannot read."""
    from fmpy import read_model_description

    return read_model_description(str(path), **{"validate": False, **options})


#: the ``min`` that says "> 0": the smallest positive normal double, the closest to 0 that an inclusive
#: FMI min can come and every XML reader still reads (a subnormal bound is a range error to C's strtod)
POSITIVE_MIN = sys.float_info.min


def range_text(low: float | None, high: float | None, unit: str | None = None) -> str:
    """A declared range as a user reads it: ``"> 0"`` (a min of :data:`POSITIVE_MIN`), ``">= 0"``,
    ``"<= 1"``, ``"in [1e-07, 1] s"``, ``"in (0, 1e+06]"``; "" when neither bound is declared."""
    shown = f" {unit}" if unit and unit != "1" else ""
    if low is not None and high is not None:
        opening = "(0" if low == POSITIVE_MIN else f"[{number_text(low)}"
        return f"in {opening}, {number_text(high)}]{shown}"
    if low is not None:
        return f"> 0{shown}" if low == POSITIVE_MIN else f">= {number_text(low)}{shown}"
    if high is not None:
        return f"<= {number_text(high)}{shown}"
    return ""


def number_text(x: float) -> str:
    """``x`` in its shortest form that reads back as ``x`` (``1e-07``, ``4``, ``0.1``)."""
    short = f"{x:g}"
    return short if float(short) == x else repr(float(x))


def typed_start(text: str | None, vtype: str) -> Value | None:
    """A start value as written in a modelDescription.xml (``text``) as the value of its type
    (``Real``: float, ``Integer``/``Enumeration``: int, ``Boolean``: ``true``/``1`` is True, else the
    text, as for FMI 3.0's types the master does not exchange); None for None. The one conversion of
    start strings: every reader of start values uses it.
    """
    if text is None:
        return None
    if vtype == "Real":
        return float(text)
    if vtype in ("Integer", "Enumeration"):
        return int(text)
    if vtype == "Boolean":
        return text.strip().lower() in ("true", "1")
    return text


# ------------------------------------------------------------------------------------- parsing
@functools.lru_cache(maxsize=64)
def _read_interface(path: str, size: int, mtime_ns: int) -> FMUInterface:
    try:
        with zipfile.ZipFile(path) as zf, zf.open("modelDescription.xml") as f:
            root = ET.parse(f).getroot()
    except FileNotFoundError as exc:
        raise FMULoadError(f"{path}: no such file") from exc
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError) as exc:
        raise FMULoadError(f"{path}: not a readable FMU (zip with modelDescription.xml): {exc}") from exc
    version = root.get("fmiVersion", "?")
    if version.startswith("3."):
        return _read_fmi3(root, version)
    fmi1 = version.startswith("1.")
    co_simulation, model_exchange = _interfaces(root, fmi1)
    scalars = list(root.iter("ScalarVariable"))
    names = [sv.get("name", "") for sv in scalars]
    variables: dict[str, FMUVariable] = {}
    for index, sv in enumerate(scalars, start=1):
        variable = _variable(sv, index, fmi1, names)
        if variable is not None:
            variables[variable.name] = variable
    structure = root.find("ModelStructure")
    return _interface(
        root,
        version,
        root.get("guid", ""),
        variables,
        co_simulation,
        model_exchange,
        types=_types(root),
        outputs=_unknowns(structure, "Outputs", names),
        derivatives=_unknowns(structure, "Derivatives", names),
        initial_unknowns=_unknowns(structure, "InitialUnknowns", names),
        event_indicators=_count(root.get("numberOfEventIndicators")),
    )


def _interface(
    root: ET.Element,
    version: str,
    token: str,
    variables: dict[str, FMUVariable],
    co_simulation: Capabilities | None,
    model_exchange: Capabilities | None,
    **structure: Any,
) -> FMUInterface:
    """The record of a description: what every FMI version declares alike (names, units, the default
    experiment, the interfaces it has), with what each version's reader read its own way (``token``: the
    GUID or instantiation token; ``structure``: the types, the model structure, the event indicators,
    the clocks)."""
    kinds = tuple(
        k for k, c in (("co-simulation", co_simulation), ("model exchange", model_exchange)) if c is not None
    )
    units, base_units = _units(root)
    return FMUInterface(
        version,
        kinds,
        root.get("modelName", ""),
        token,
        variables,
        units,
        root.get("generationTool"),
        description=root.get("description", ""),
        co_simulation=co_simulation,
        model_exchange=model_exchange,
        base_units=base_units,
        default_experiment=_experiment(root),
        **structure,
    )


def _capabilities(
    root: ET.Element, flags: tuple[tuple[str, str], ...]
) -> tuple[Capabilities | None, Capabilities | None]:
    """``(co-simulation, model exchange)``: the ``CoSimulation`` and ``ModelExchange`` elements (FMI 2.0
    and 3.0), None for one that is absent; ``flags``: the version's ``(attribute, field)`` of each flag."""
    found = []
    for tag in ("CoSimulation", "ModelExchange"):
        element = root.find(tag)
        if element is None:
            found.append(None)
            continue
        order = element.get("maxOutputDerivativeOrder", "0").strip()
        found.append(
            Capabilities(
                element.get("modelIdentifier", ""),
                max_output_derivative_order=int(order) if order.isdigit() else 0,
                **{field: _flag(element.get(attr)) for attr, field in flags},
            )
        )
    return found[0], found[1]


def _count(text: str | None) -> int:
    """A non-negative integer attribute; 0 when absent or not one (validation reports it)."""
    return int(text) if text is not None and text.strip().isdigit() else 0


def _units(root: ET.Element) -> tuple[dict[str, Mapping[str, str]], dict[str, BaseUnit]]:
    """The UnitDefinitions (the same elements in FMI 2.0 and 3.0): BaseUnit attributes and records."""
    units: dict[str, Mapping[str, str]] = {}
    base_units: dict[str, BaseUnit] = {}
    for unit in root.iter("Unit"):
        name = unit.get("name", "")
        base = unit.find("BaseUnit")
        units[name] = dict(base.attrib) if base is not None else {}
        parsed = _base_unit(base)
        if parsed is not None:
            base_units[name] = parsed
    return units, base_units


def _experiment(root: ET.Element) -> DefaultExperiment | None:
    experiment = root.find("DefaultExperiment")
    if experiment is None:
        return None
    return DefaultExperiment(
        experiment.get("startTime"),
        experiment.get("stopTime"),
        experiment.get("tolerance"),
        experiment.get("stepSize"),
    )


# ------------------------------------------------------------------------------------- FMI 3.0
def _read_fmi3(root: ET.Element, version: str) -> FMUInterface:
    """An FMI 3.0 description into the records (see the module docstring for the types)."""
    co_simulation, model_exchange = _capabilities(root, _CAPABILITY_FLAGS_3)
    container = root.find("ModelVariables")
    elements = [e for e in container if e.tag in FMI3_TYPES] if container is not None else []
    variables: dict[str, FMUVariable] = {}
    clocks: dict[str, ClockDeclaration] = {}
    by_reference: dict[int, str] = {}
    for index, element in enumerate(elements, start=1):
        variable = _variable3(element, index)
        variables[variable.name] = variable
        if variable.value_reference is not None:
            by_reference.setdefault(variable.value_reference, variable.name)
        if element.tag == "Clock" and variable.value_reference is not None:
            clocks[variable.name] = _clock(element, variable)
    # a derivative names its state by value reference (FMI 3.0), resolved once every variable is known
    variables = {
        name: replace(v, derivative=_by_reference(elements[v.index - 1].get("derivative"), by_reference))
        if v.type == "Real"
        else v
        for name, v in variables.items()
    }
    structure = root.find("ModelStructure")
    return _interface(
        root,
        version,
        root.get("instantiationToken", ""),
        variables,
        co_simulation,
        model_exchange,
        types=_types3(root),
        outputs=_unknowns3(structure, "Output", by_reference),
        derivatives=_unknowns3(structure, "ContinuousStateDerivative", by_reference),
        initial_unknowns=_unknowns3(structure, "InitialUnknown", by_reference),
        event_indicators=0 if structure is None else len(structure.findall("EventIndicator")),
        clocks=clocks,
    )


def _reference(text: str | None) -> int | None:
    return int(text) if text is not None and text.strip().isdigit() else None


def _variable3(element: ET.Element, index: int) -> FMUVariable:
    tag = element.tag
    floating = tag in _FMI3_FLOATS
    array = element.find("Dimension") is not None
    vtype = _FMI3_AS_MASTER.get(tag, tag)
    if array:
        vtype = f"{tag} array"
    start = element.get("start")
    if tag in ("String", "Binary"):
        first = element.find("Start")
        start = None if first is None else first.get("value", "")
    clocks = tuple(int(r) for r in (element.get("clocks") or "").split() if r.isdigit())
    return FMUVariable(
        element.get("name", ""),
        _reference(element.get("valueReference")),
        element.get("causality", "local"),
        element.get("variability") or ("continuous" if floating else "discrete"),
        vtype,
        element.get("unit") if floating else None,
        start,
        description=element.get("description", ""),
        initial=element.get("initial"),
        declared_type=element.get("declaredType"),
        quantity=element.get("quantity"),
        display_unit=element.get("displayUnit") if floating else None,
        min=element.get("min"),
        max=element.get("max"),
        nominal=element.get("nominal") if floating else None,
        index=index,
        fmi_type=tag,
        clocks=clocks,
    )


def _seconds(decimal: str | None, counter: str | None, resolution: str | None) -> float | None:
    """A clock's interval or shift [s]: the decimal, else counter / resolution (1 by default); None
    when neither is declared or a number is malformed (validation reports it)."""
    try:
        if decimal is not None:
            return float(decimal)
        if counter is not None:
            return int(counter) / int(resolution or "1")
    except (ValueError, ZeroDivisionError):
        return None
    return None


def _clock(element: ET.Element, variable: FMUVariable) -> ClockDeclaration:
    resolution = element.get("resolution")
    interval = _seconds(element.get("intervalDecimal"), element.get("intervalCounter"), resolution)
    shift = _seconds(element.get("shiftDecimal"), element.get("shiftCounter"), resolution)
    return ClockDeclaration(
        variable.name,
        int(variable.value_reference or 0),
        variable.causality,
        element.get("intervalVariability", ""),
        interval,
        0.0 if shift is None else shift,
    )


def _types3(root: ET.Element) -> dict[str, DeclaredType]:
    found: dict[str, DeclaredType] = {}
    definitions = root.find("TypeDefinitions")
    for element in () if definitions is None else definitions:
        tag = element.tag.removesuffix("Type")
        name = element.get("name", "")
        found[name] = _declared_type(name, _FMI3_AS_MASTER.get(tag, tag), element, element)
    return found


def _unknowns3(structure: ET.Element | None, tag: str, names: Mapping[int, str]) -> tuple[Unknown, ...]:
    """FMI 3.0's ModelStructure elements ``tag`` by variable name (their value references resolved)."""
    if structure is None:
        return ()
    return _unknowns_of(structure.findall(tag), "valueReference", lambda r: _by_reference(r, names))


def _flag(text: str | None) -> bool:
    return text is not None and text.strip() in ("true", "1")


def _interfaces(root: ET.Element, fmi1: bool) -> tuple[Capabilities | None, Capabilities | None]:
    """``(co-simulation, model exchange)`` of the description (FMI 1.0: one of them, by Implementation)."""
    if fmi1:
        identifier = root.get("modelIdentifier", "")
        if root.find("Implementation") is not None:
            return Capabilities(identifier), None
        return None, Capabilities(identifier)
    return _capabilities(root, _CAPABILITY_FLAGS)


def _variable(sv: ET.Element, index: int, fmi1: bool, names: list[str]) -> FMUVariable | None:
    element = next((child for child in sv if child.tag in VARIABLE_TYPES), None)
    if element is None:
        return None
    reference = sv.get("valueReference")
    real = element.tag == "Real"
    causality, variability = sv.get("causality", "local"), sv.get("variability") or "continuous"
    if fmi1:  # FMI 1.0's words for FMI 2.0's (as fmpy reads them)
        causality = "local" if causality == "internal" else causality
        if variability == "parameter":
            causality, variability = "parameter", "fixed"
    return FMUVariable(
        sv.get("name", ""),
        int(reference) if reference is not None and reference.strip().isdigit() else None,
        causality,
        variability,
        element.tag,
        element.get("unit") if real else None,
        element.get("start"),
        description=sv.get("description", ""),
        initial=sv.get("initial"),
        declared_type=element.get("declaredType"),
        quantity=element.get("quantity"),
        display_unit=element.get("displayUnit") if real else None,
        min=element.get("min"),
        max=element.get("max"),
        nominal=element.get("nominal") if real else None,
        index=index,
        derivative=_by_index(element.get("derivative"), names) if real else None,
        fmi_type=element.tag,
    )


def _base_unit(base: ET.Element | None) -> BaseUnit | None:
    """The BaseUnit's numbers; None without one, or when one is not a number (validation reports it)."""
    if base is None:
        return None
    try:
        exponents = {k: int(base.get(k, "0")) for k in BASE_UNIT_FIELDS[:8]}
        return BaseUnit(
            **exponents, factor=float(base.get("factor", "1")), offset=float(base.get("offset", "0"))
        )
    except ValueError:
        return None


def _types(root: ET.Element) -> dict[str, DeclaredType]:
    found: dict[str, DeclaredType] = {}
    for simple in root.iter("SimpleType"):
        element = next(iter(simple), None)
        if element is None:
            continue
        name = simple.get("name", "")
        found[name] = _declared_type(name, element.tag, element, simple)
    return found


def _declared_type(name: str, vtype: str, element: ET.Element, described: ET.Element) -> DeclaredType:
    """A type definition (FMI 2.0's SimpleType, FMI 3.0's ...Type) of the attributes of ``element``, the
    description of ``described`` (FMI 2.0: the SimpleType around the element)."""
    return DeclaredType(
        name,
        vtype,
        element.get("quantity"),
        element.get("unit"),
        element.get("displayUnit"),
        element.get("min"),
        element.get("max"),
        element.get("nominal"),
        described.get("description", ""),
    )


def _unknowns(structure: ET.Element | None, section: str, names: list[str]) -> tuple[Unknown, ...]:
    """FMI 2.0's ModelStructure section ``section`` by variable name (their indices resolved)."""
    if structure is None:
        return ()
    return _unknowns_of(structure.findall(f"{section}/Unknown"), "index", lambda i: _by_index(i, names))


def _unknowns_of(
    elements: list[ET.Element], key: str, name_of: Callable[[str | None], str | None]
) -> tuple[Unknown, ...]:
    """The unknowns ``elements`` of a ModelStructure by variable name: ``key`` the attribute that names
    the variable, ``name_of`` its name from a reference (an index, a value reference; None: no such
    variable, which validation reports); the dependencies the same way."""
    found = []
    for unknown in elements:
        name = name_of(unknown.get(key))
        if name is None:
            continue  # validation reports it
        text = unknown.get("dependencies")
        resolved = None if text is None else [name_of(r) for r in text.split()]
        dependencies = None if resolved is None or None in resolved else tuple(str(n) for n in resolved)
        kind = unknown.get("dependenciesKind")
        found.append(Unknown(name, dependencies, None if kind is None else tuple(kind.split())))
    return tuple(found)


def _by_reference(text: str | None, names: Mapping[int, str]) -> str | None:
    """The name of the FMI 3.0 variable with this value reference, or None (no such variable)."""
    reference = _reference(text)
    return None if reference is None else names.get(reference)


def _by_index(text: str | None, names: list[str]) -> str | None:
    """The name of the ScalarVariable with this 1-based index, or None (not a valid index)."""
    if text is None or not text.strip().isdigit():
        return None
    i = int(text)
    return names[i - 1] if 1 <= i <= len(names) else None
