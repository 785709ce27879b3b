"""The FMI 3.0 modelDescription.xml of a native FMU, made from its FMI 2.0 one.

The FMI 3.0 FMU (``SoftArmPlantNative3.fmu`` ...) has the FMI 2.0 native FMU's variables with the same
names, value references, units, ranges, start values and descriptions, as FMI 3.0 types (``Float64``,
``Int32``, ``Boolean``, ``String``), so that a system can mix both versions; what FMI 3.0 adds comes after
the class's value references, in this order (:func:`extra_variables`):

- ``der(<state>)`` for each continuous state (Model Exchange: the plant), as in the FMI 2.0 FMU;
- an event indicator variable per event indicator (FMI 3.0 lists them in the ModelStructure by value
  reference): the distances of the joint angles to the ends of their ranges;
- ``time``, the independent variable FMI 3.0 requires;
- the controller's clock ``sample_clock``: a periodic time-based input clock (``intervalVariability =
  "constant"``, one tick per sample period, the first at the start time) that clocks every output.

The ModelStructure's dependencies name value references. FMI 3.0 counts the parameters and the
independent variable among the knowns after initialization (FMI 2.0 does not), so the FMI 2.0
dependencies of each output and state derivative get every parameter (an output listing a known it does
not depend on is allowed; leaving out one it depends on is not), the pulse's outputs the time too (they
are functions of time) and a clocked output its clock. Clocked outputs are no initial unknowns (FMI 3.0
section 2.4.8: optional, and their first tick computes them).
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from xml.etree import ElementTree as ET

#: FMI 2.0 type element -> FMI 3.0 variable element
_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
#: attributes of an FMI 2.0 type element that FMI 3.0 keeps on the variable (Real/Integer ones)
_KEPT = (
    "declaredType",
    "quantity",
    "unit",
    "displayUnit",
    "relativeQuantity",
    "min",
    "max",
    "nominal",
    "unbounded",
)
#: the clock's name (the controller)
CLOCK_NAME = "sample_clock"


class Fmi3DescriptionError(ValueError):
    """The FMI 2.0 modelDescription.xml cannot be made into an FMI 3.0 one (the message says why)."""


@dataclass(frozen=True)
class Fmi3Model:
    """What an FMI 3.0 native FMU has beyond its FMI 2.0 twin.

    Attributes
    ----------
    event_indicators
        ``(name, description, state)`` of each event indicator variable, in the order of the model's
        ``sa_model_event_indicators`` (the state is the variable it depends on).
    clock_period
        Name of the parameter whose start value is the sample period of a periodic input clock that clocks
        every output (the controller's ``T``, s), or None: no clock.
    time_dependent
        The outputs are functions of time (the pulse): their dependencies list the independent variable.
    """

    event_indicators: tuple[tuple[str, str, str], ...] = ()
    clock_period: str | None = None
    time_dependent: bool = False


#: the FMI 3.0 additions of each native model (by Python FMU class)
FMI3_MODELS: dict[str, Fmi3Model] = {
    "SoftArmPlant": Fmi3Model(
        event_indicators=tuple(
            (
                f"q{j}_{side}",
                f"event indicator: {what} of joint {j}'s range (rad); the arm stops at 0",
                f"q{j}",
            )
            for j in (1, 2)
            for side, what in (
                ("above_min", f"q{j} minus the lower end"),
                ("below_max", f"the upper end minus q{j}"),
            )
        ),
    ),
    "SoftArmController": Fmi3Model(clock_period="T"),
    "TorquePulse": Fmi3Model(time_dependent=True),
}


@dataclass(frozen=True)
class ExtraVariable:
    """A variable of the FMI 3.0 FMU that the Python class does not have (value reference after its own)."""

    value_reference: int
    name: str
    kind: str  # "derivative", "event indicator", "time", "clock"


def instantiation_token(fmi2_guid: str) -> str:
    """The FMI 3.0 FMU's own instantiation token: a name-based UUID of its FMI 2.0 twin's GUID (so that
    it differs from it and changes with it)."""
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"softarm-native3:{fmi2_guid}")) + "}"


def extra_variables(n_vars: int, states: tuple[str, ...], model: Fmi3Model) -> list[ExtraVariable]:
    """The FMI 3.0 additions in value-reference order, from ``n_vars`` (the class's variables) on."""
    names = [(f"der({s})", "derivative") for s in states]
    names += [(name, "event indicator") for name, _, _ in model.event_indicators]
    names.append(("time", "time"))
    if model.clock_period is not None:
        names.append((CLOCK_NAME, "clock"))
    return [ExtraVariable(n_vars + k, name, kind) for k, (name, kind) in enumerate(names)]


def _start(sv: ET.Element, typ: ET.Element, out: ET.Element, kind: str) -> None:
    start = typ.get("start")
    if start is None:
        return
    if kind == "String":
        ET.SubElement(out, "Start", {"value": start})
    else:
        out.set("start", start)


def _variable(sv: ET.Element, vr_of_index: dict[int, int]) -> ET.Element:
    """One FMI 2.0 ScalarVariable as an FMI 3.0 variable element (attributes in the schema's order)."""
    typ = next(iter(sv))
    kind = _TYPES.get(typ.tag)
    if kind is None:
        raise Fmi3DescriptionError(
            f"variable {sv.get('name')}: FMI 2.0 type {typ.tag} has no FMI 3.0 counterpart here"
        )
    attrs = {"name": sv.get("name"), "valueReference": sv.get("valueReference")}
    for key in ("description", "causality", "variability", "initial"):
        if sv.get(key) is not None:
            attrs[key] = sv.get(key)
    if kind in ("Float64", "Int32"):
        attrs.update({k: typ.get(k) for k in _KEPT if typ.get(k) is not None})
    if typ.get("derivative") is not None:
        attrs["derivative"] = str(vr_of_index[int(typ.get("derivative"))])
    if kind != "String" and typ.get("start") is not None:
        attrs["start"] = typ.get("start")
    out = ET.Element(kind, attrs)
    if kind == "String":
        _start(sv, typ, out, kind)
    return out


def _unknowns(structure: ET.Element, tag: str) -> list[ET.Element]:
    """The Unknown elements of one list of an FMI 2.0 ModelStructure (none if it is absent)."""
    element = structure.find(tag)
    return [] if element is None else list(element)


def fmi3_model_description(fmi2_xml: bytes, identifier: str, model: Fmi3Model) -> tuple[bytes, str]:
    """The FMI 3.0 modelDescription.xml made from a native FMU's FMI 2.0 one, and its instantiation token.

    Parameters
    ----------
    fmi2_xml
        The FMI 2.0 native FMU's modelDescription.xml (with its Model Exchange part, if any).
    identifier
        The FMI 3.0 FMU's model identifier (``SoftArmPlantNative3``).
    model
        Its FMI 3.0 additions (:data:`FMI3_MODELS`).

    Raises
    ------
    Fmi3DescriptionError
        A variable or an element has no FMI 3.0 form here.
    """
    old = ET.fromstring(fmi2_xml)
    token = instantiation_token(old.get("guid", ""))
    scalars = list(old.find("ModelVariables"))
    vr_of_index = {k + 1: int(sv.get("valueReference")) for k, sv in enumerate(scalars)}
    by_name = {sv.get("name"): sv for sv in scalars}
    class_scalars = [sv for sv in scalars if not sv.get("name", "").startswith("der(")]
    n_vars = len(class_scalars)
    states = tuple(sv.get("name")[4:-1] for sv in scalars if sv.get("name", "").startswith("der("))
    extras = extra_variables(n_vars, states, model)
    if [int(sv.get("valueReference")) for sv in scalars] != list(range(len(scalars))):
        raise Fmi3DescriptionError("the FMI 2.0 value references are not 0..n-1 in document order")
    derivative_vrs = [int(by_name[f"der({s})"].get("valueReference")) for s in states]
    if derivative_vrs != [e.value_reference for e in extras if e.kind == "derivative"]:
        raise Fmi3DescriptionError("the FMI 2.0 state derivatives do not follow the class's variables")

    root = ET.Element(
        "fmiModelDescription",
        {
            "fmiVersion": "3.0",
            "modelName": old.get("modelName"),
            "description": (old.get("description") or "").replace(
                "(native C binary", "(native C binary, FMI 3.0"
            ),
            "author": old.get("author", ""),
            "generationTool": "softarm build --native",
            "generationDateAndTime": old.get("generationDateAndTime", ""),
            "variableNamingConvention": old.get("variableNamingConvention", "flat"),
            "instantiationToken": token,
        },
    )
    for key in [k for k, v in root.attrib.items() if v == ""]:
        del root.attrib[key]
    me2, cs2 = old.find("ModelExchange"), old.find("CoSimulation")
    common = {
        "modelIdentifier": identifier,
        "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": cs2.get("canGetAndSetFMUstate", "false"),
        "canSerializeFMUState": cs2.get("canSerializeFMUstate", "false"),
        "providesDirectionalDerivatives": cs2.get("providesDirectionalDerivative", "false"),
    }
    if me2 is not None:
        ET.SubElement(root, "ModelExchange", {**common, "needsCompletedIntegratorStep": "true"})
    cs = {
        **common,
        "canHandleVariableCommunicationStepSize": cs2.get("canHandleVariableCommunicationStepSize", "false"),
    }
    if model.clock_period is not None:
        cs["hasEventMode"] = "true"
    ET.SubElement(root, "CoSimulation", cs)
    units = old.find("UnitDefinitions")
    if units is not None:
        root.append(units)
    categories = old.find("LogCategories")
    if categories is not None:
        for category in categories:
            if category.get("description"):
                category.set("description", category.get("description").replace("fmi2", "fmi3"))
        root.append(categories)
    experiment = old.find("DefaultExperiment")
    if experiment is not None:
        root.append(experiment)

    variables = ET.SubElement(root, "ModelVariables")
    clock_vr = next((e.value_reference for e in extras if e.kind == "clock"), None)
    outputs = []
    for sv in class_scalars:
        element = _variable(sv, vr_of_index)
        if clock_vr is not None and sv.get("causality") == "output":
            if sv.get("variability") != "discrete":
                raise Fmi3DescriptionError(f"output {sv.get('name')} is clocked, so it must be discrete")
            element.set("clocks", str(clock_vr))
        variables.append(element)
        if sv.get("causality") == "output":
            outputs.append(int(sv.get("valueReference")))
    for extra in extras:
        if extra.kind == "derivative":
            variables.append(_variable(by_name[extra.name], vr_of_index))
        elif extra.kind == "event indicator":
            name, description, state = next(e for e in model.event_indicators if e[0] == extra.name)
            ET.SubElement(
                variables,
                "Float64",
                {
                    "name": name,
                    "valueReference": str(extra.value_reference),
                    "description": description,
                    "causality": "local",
                    "variability": "continuous",
                    "initial": "calculated",
                    "unit": "rad",
                },
            )
        elif extra.kind == "time":
            ET.SubElement(
                variables,
                "Float64",
                {
                    "name": "time",
                    "valueReference": str(extra.value_reference),
                    "description": "simulation time",
                    "causality": "independent",
                    "variability": "continuous",
                    "unit": "s",
                },
            )
        else:
            period = by_name[model.clock_period].find("Real").get("start")
            ET.SubElement(
                variables,
                "Clock",
                {
                    "name": extra.name,
                    "valueReference": str(extra.value_reference),
                    "description": (
                        f"the controller's samples: a periodic clock ticking every {model.clock_period} = "
                        f"{period} s from the start time (one sample per tick; the outputs are clocked by "
                        "it). Without event mode the controller steps as plain co-simulation"
                    ),
                    "causality": "input",
                    "variability": "discrete",
                    "intervalVariability": "constant",
                    "intervalDecimal": period,
                    "shiftDecimal": "0",
                },
            )

    parameters = [int(sv.get("valueReference")) for sv in class_scalars if sv.get("causality") == "parameter"]
    time_vr = next(e.value_reference for e in extras if e.kind == "time")
    structure = ET.SubElement(root, "ModelStructure")
    old_structure = old.find("ModelStructure")

    def dependencies(unknown: ET.Element, clocked: bool) -> str:
        deps = unknown.get("dependencies")
        if deps is None:
            return None
        listed = [vr_of_index[int(k)] for k in deps.split()]
        listed += [p for p in parameters if p not in listed]
        if model.time_dependent:
            listed.append(time_vr)
        if clocked:
            listed.append(clock_vr)
        return " ".join(str(v) for v in listed)

    def unknown(tag: str, vr: int, deps: str | None) -> None:
        attrs = {"valueReference": str(vr)}
        if deps is not None:
            attrs["dependencies"] = deps
        ET.SubElement(structure, tag, attrs)

    for u in _unknowns(old_structure, "Outputs"):
        vr = vr_of_index[int(u.get("index"))]
        unknown("Output", vr, dependencies(u, clock_vr is not None))
    for u in _unknowns(old_structure, "Derivatives"):
        unknown("ContinuousStateDerivative", vr_of_index[int(u.get("index"))], dependencies(u, False))
    for u in _unknowns(old_structure, "InitialUnknowns"):
        vr = vr_of_index[int(u.get("index"))]
        if clock_vr is not None and vr in outputs:
            continue  # clocked: computed by the first tick
        unknown("InitialUnknown", vr, None)
    state_vr = {s: int(by_name[s].get("valueReference")) for s in states}
    for extra in extras:
        if extra.kind == "event indicator":
            state = next(e[2] for e in model.event_indicators if e[0] == extra.name)
            deps = [state_vr[state], *parameters]
            unknown("EventIndicator", extra.value_reference, " ".join(map(str, deps)))

    for element in root.iter():
        element.tail = None
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True), token


def build_description(identifier: str, sources: list[str], definitions: dict[str, str]) -> bytes:
    """``sources/buildDescription.xml`` (FMI 3.0 section 2.5.1.2): one C build configuration of the
    model identifier, its source files and preprocessor definitions (the headers sit beside them)."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": identifier})
    files = ET.SubElement(config, "SourceFileSet", {"language": "C11"})
    for name in sources:
        ET.SubElement(files, "SourceFile", {"name": name})
    for name, value in definitions.items():
        ET.SubElement(files, "PreprocessorDefinition", {"name": name, "value": value})
    ET.SubElement(files, "IncludeDirectory", {"name": "."})
    ET.SubElement(config, "Library", {"name": "m", "external": "true"})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
