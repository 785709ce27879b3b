"""SSP 1.0 export and import of a system (``softarm export-ssp``, ``softarm run X.ssp``).

FMI 3.0 components are written into the same SSP 1.0 archive: their Float64, Int32, Boolean and String
variables as ``ssc:Real``, ``ssc:Integer``, ``ssc:Boolean`` and ``ssc:String`` connectors (SSP 1.0's Real
is the IEEE 754 double that Float64 is), no connector for a clock (the FMU's description declares it;
SSP 2.0's ``ssc:Clock`` connectors are not written). So the archive validates against the SSP 1.0
schemas and runs in Ecos, which reads SSP 1.0 only (docs/guide/fmi3-master.md says why).

:func:`export_ssp` writes an archive that libcosim (``CosimExecution.from_ssp_file``) and Ecos
(``EcosSimulation(ssp_path=...)``) load as they are::

    SystemStructure.ssd     the system: components, connectors, connections, parameters, experiment
    resources/<name>.fmu    every FMU the system uses (one copy per distinct file)

``SystemStructure.ssd`` holds

* one ``ssd:Component`` per instance (``source="resources/<name>.fmu"``) with an ``ssd:Connector`` for
  every output of its FMU, every input a connection feeds and every parameter the system sets, each
  with its type (``ssc:Real`` ...) and, for Real variables, the FMU's unit; the units are defined once
  in ``ssd:Units`` (base-unit exponents copied from the FMUs' ``UnitDefinitions``). An input nothing
  feeds has no connector, so that every host leaves it at its start value: fmpy's ``simulate_ssp``
  writes every input connector before each step, and feeds one without a connection from the last
  connection it matched;
* the system's parameter values inline, ``ssd:ParameterBindings/ssd:ParameterBinding/
  ssd:ParameterValues/ssv:ParameterSet`` named :data:`PARAMETER_SET` in every component (Ecos applies
  a set only when ``init(parameter_set=...)`` names it; libcosim takes each component's first set);
* the connections (FMU variable names). A connection that converts units or has its own
  ``factor``/``offset`` carries one ``ssc:LinearTransformation`` holding the **whole** map from the start
  connector's value to the end connector's (the explicit transformation composed with the unit
  conversion, :mod:`orchestrator.units`) and ``suppressUnitConversion="true"``, so that a host converts
  nothing more. libcosim and Ecos apply ``ssc:LinearTransformation`` and ignore units
  (``tests/interop/test_ssp_transformations.py``), so this is the form both run right; a host that
  converts units itself reads the same map. The explicit part alone is kept in a softarm annotation on
  the connection (``softarm:Transformation factor offset``), so that :func:`load_ssp` gives back the
  system as it was. Without that annotation (an SSP from another tool) the ``ssc:LinearTransformation``
  is read as the connection's explicit ``factor``/``offset``, followed by the unit conversion unless
  ``suppressUnitConversion`` is true;
* ``ssd:DefaultExperiment`` with start and stop time, the fixed step as an OSP annotation
  (``osp:Algorithm/osp:FixedStepAlgorithm baseStepSize``), and a softarm annotation
  (:data:`SOFTARM_ANNOTATION`) with what SSP has no place for: the master algorithm, the Gauss-Seidel
  order, the recording settings and each component's contract-name renames. Other tools ignore it;
  :func:`load_ssp` reads it back so that an export/import round trip gives the same system. SSP 1.0
  allows one element per ``ssc:Annotation``: the experiment's is ``softarm:Experiment`` with the
  recorded variables as ``softarm:Record`` children, a component's is ``softarm:Renames`` holding
  ``softarm:Rename`` elements, a connection's is ``softarm:Transformation``.

Every SSD written is checked against the SSP 1.0 schemas (the XSDs fmpy ships, :func:`schema_issues`)
before the archive is written. :func:`load_ssp` checks the SSD it reads too: one that breaks the schemas
(an archive of an older softarm, which put several elements in one annotation, or another tool's) is
read as far as it can be, with an :class:`SSPSchemaWarning` naming line and element.

The literal prefixes ``ssd:``, ``ssc:``, ``ssv:`` (and ``osp:``) are kept: Ecos and libcosim match
element names textually, so the tags are written verbatim with their ``xmlns`` declarations on the root
element. The XML is built with :mod:`xml.etree.ElementTree`, never by string concatenation.

Jacobi hosts. libcosim's fixed-step algorithm and Ecos step every FMU on the values exchanged after the
previous step, so every coupling gets one step of delay. An FMU may have a parameter that compensates
it: ``jacobi_parameters`` of :func:`export_ssp` writes such values on every component whose FMU
declares the parameter, and then records the algorithm ``jacobi`` in the softarm annotation (so
``softarm run X.ssp`` runs the same loop as the other hosts). By default the archive is a faithful copy.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import math
import os
import shutil
import tempfile
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from .archive import MAX_EXTRACTED_BYTES, MAX_MEMBER_BYTES, unsafe_member
from .errors import FMULoadError, OrchestratorError
from .interface import FMUInterface, FMUVariable, fmu_interface
from .system import Connection, System, Value, system_from_dict
from .units import SI_NAMES, Transform, UnitConversionError, connection_transform

__all__ = [
    "NAMESPACES",
    "PARAMETER_SET",
    "SOFTARM_ANNOTATION",
    "SSD_NAME",
    "SSPError",
    "SSPSchemaWarning",
    "SchemaIssue",
    "connection_map",
    "export_ssp",
    "load_ssp",
    "load_ssp_data",
    "schema_issues",
]

SSD_NAME = "SystemStructure.ssd"
PARAMETER_SET = "softarm"
OSP_ANNOTATION = "com.opensimulationplatform"
SOFTARM_ANNOTATION = "org.softarm.system"
NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "softarm": "https://softarm.invalid/ssp/1",
}
FMU_MIME = "application/x-fmu-sharedlibrary"
_TYPES = ("Real", "Integer", "Boolean", "String")
_OTHER_TRANSFORMATIONS = (
    "BooleanMappingTransformation",
    "IntegerMappingTransformation",
    "EnumerationMappingTransformation",
)
_KINDS = {"input": "input", "output": "output", "parameter": "parameter"}


class SSPError(OrchestratorError):
    """An SSP archive cannot be written or read (the message names the file and the element)."""


class SSPSchemaWarning(UserWarning):
    """An SSD read by :func:`load_ssp` does not conform to the SSP 1.0 schemas; it was read anyway."""


# ------------------------------------------------------------------------------ schema validation


@dataclass(frozen=True)
class SchemaIssue:
    """One place where an SSD breaks the SSP 1.0 schemas.

    Attributes
    ----------
    line : int
        Line of the SSD (1-based).
    element : str
        The offending element with the document's prefix (``softarm:Record``).
    message : str
        The schema validator's explanation, namespaces written as prefixes.
    """

    line: int
    element: str
    message: str

    def __str__(self) -> str:
        return f"line {self.line}, element {self.element}: {self.message}"


def _ssp_schema() -> Any:
    """The SSP 1.0 SSD schema (with the common and parameter-value schemas it imports) shipped by fmpy."""
    from importlib import resources

    from lxml import etree

    xsd = resources.files("fmpy.ssp") / "schema" / "SystemStructureDescription.xsd"
    with resources.as_file(xsd) as path:
        return etree.XMLSchema(file=str(path))


def schema_issues(ssd: bytes) -> list[SchemaIssue]:
    """Check an SSD against the SSP 1.0 schemas (``SystemStructureDescription.xsd`` as fmpy ships it).

    Parameters
    ----------
    ssd
        The bytes of a ``SystemStructure.ssd``.

    Returns
    -------
    list of SchemaIssue
        Empty if the SSD is valid.

    Raises
    ------
    SSPError
        The bytes are not well-formed XML (the message gives line and column).
    """
    from lxml import etree

    try:
        document = etree.fromstring(ssd, parser=etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"{SSD_NAME} is not well-formed XML: {exc}") from exc
    schema = _ssp_schema()
    if schema.validate(document):
        return []
    # names with the standard's prefixes (ssd:, ssc:, ...) whatever prefixes the document binds
    prefixes = {uri: prefix for prefix, uri in document.nsmap.items() if prefix}
    prefixes.update({uri: prefix for prefix, uri in NAMESPACES.items()})
    standard = {doc: prefixes.get(uri, doc) for doc, uri in document.nsmap.items() if doc}
    issues = []
    for entry in schema.error_log:
        message = entry.message
        for uri, prefix in prefixes.items():
            message = message.replace(f"{{{uri}}}", f"{prefix}:")
        # the path's last step is the element (``/ssd:A/ssc:B[2]/softarm:C``), its index dropped
        element = (entry.path or "?").rsplit("/", 1)[-1].split("[", 1)[0] or "?"
        prefix, colon, local = element.partition(":")
        if colon:
            element = f"{standard.get(prefix, prefix)}:{local}"
        issues.append(SchemaIssue(entry.line, element, message))
    return issues


# ----------------------------------------------------------------------------------- FMU metadata


_FmuVariable, _FmuInterface = FMUVariable, FMUInterface  # the names this module's signatures use


def _read_interface(fmu: Path) -> FMUInterface:
    """The FMU's declared interface (:func:`orchestrator.interface.fmu_interface`), or an SSPError."""
    try:
        return fmu_interface(fmu)
    except FMULoadError as exc:
        raise SSPError(f"{fmu}: not a readable FMU: {exc.__cause__ or exc}") from exc


def _base_unit(attrib: Mapping[str, str] | None) -> tuple[float, ...] | None:
    """``(kg, ..., rad, factor, offset)`` of a BaseUnit's attributes (FMI defaults 0, 1, 0)."""
    if attrib is None:
        return None
    try:
        exponents = tuple(float(attrib.get(k, "0")) for k in SI_NAMES)
        return (*exponents, float(attrib.get("factor", "1")), float(attrib.get("offset", "0")))
    except ValueError as exc:
        raise SSPError(f"unreadable BaseUnit {dict(attrib)}: {exc}") from exc


def connection_map(
    conn: Connection, source: _FmuVariable, target: _FmuVariable, interfaces: Mapping[str, _FmuInterface]
) -> Transform:
    """The whole map of ``conn`` (explicit transformation, then unit conversion unless suppressed)."""
    try:
        explicit = Transform(conn.factor, conn.offset)
    except UnitConversionError as exc:
        raise SSPError(f"connection {conn}: {exc}") from exc
    if conn.suppress_unit_conversion or source.type != "Real":
        return explicit
    src_base = _base_unit(interfaces[conn.source].units.get(source.unit or ""))
    dst_base = _base_unit(interfaces[conn.target].units.get(target.unit or ""))
    total, _, message = connection_transform(source.unit, src_base, target.unit, dst_base, explicit)
    if total is None:
        raise SSPError(f"connection {conn}: {message}")
    return total


# ----------------------------------------------------------------------------------------- writing


def _q(prefix: str, tag: str) -> str:
    """A literal prefixed tag (``ssd:Component``): written verbatim, as Ecos and libcosim expect."""
    return f"{prefix}:{tag}"


def _format_value(value: Value, vtype: str, where: str) -> str:
    if vtype == "Real":
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise SSPError(f"{where}: a Real parameter needs a finite number, got {value!r}")
        return repr(float(value))
    if vtype == "Integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise SSPError(f"{where}: an Integer parameter needs an integer, got {value!r}")
        return str(value)
    if vtype == "Boolean":
        if not isinstance(value, bool):
            raise SSPError(f"{where}: a Boolean parameter needs true/false, got {value!r}")
        return "true" if value else "false"
    if vtype == "String":
        if not isinstance(value, str):
            raise SSPError(f"{where}: a String parameter needs a string, got {value!r}")
        return value
    raise SSPError(f"{where}: variables of type {vtype} cannot be written to an SSP parameter set")


def _connector(parent: ET.Element, var: _FmuVariable, kind: str) -> None:
    if var.type not in _TYPES:
        return  # Enumerations have no SSP connector type that both hosts read
    node = ET.SubElement(parent, _q("ssd", "Connector"), name=var.name, kind=kind)
    type_node = ET.SubElement(node, _q("ssc", var.type))
    if var.type == "Real" and var.unit:
        type_node.set("unit", var.unit)


def _fmu_entries(system: System) -> tuple[dict[str, str], dict[str, Path]]:
    """Archive name ``resources/<file>`` per component, and the file behind each archive name."""
    by_digest: dict[str, str] = {}
    sources: dict[str, Path] = {}
    names: dict[str, str] = {}
    for comp in system.components:
        if comp.fmu is None:
            raise SSPError(f"component '{comp.name}' has no FMU file: only FMU components can be exported")
        path = Path(comp.fmu)
        if not path.is_file():
            raise SSPError(f"component '{comp.name}': FMU {path} does not exist")
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if digest not in by_digest:
            stem, n = path.stem, 1
            entry = f"resources/{path.name}"
            while entry in sources:
                n += 1
                entry = f"resources/{stem}_{n}.fmu"
            by_digest[digest] = entry
            sources[entry] = path
        names[comp.name] = by_digest[digest]
    return names, sources


def _system_structure(
    system: System,
    sources: Mapping[str, str],
    interfaces: Mapping[str, _FmuInterface],
    *,
    jacobi_parameters: Mapping[str, Value] | None = None,
    name: str = "softarm",
    transformed: list[str] | None = None,
) -> ET.Element:
    """The ``ssd:SystemStructureDescription`` element of ``system`` (see the module docstring).

    Parameters
    ----------
    system
        The system to describe.
    sources
        Instance name -> archive path of its FMU (``resources/X.fmu``).
    interfaces
        Instance name -> FMU interface (as read from its modelDescription.xml).
    jacobi_parameters
        Parameter values written for every component whose FMU declares that parameter (then the
        softarm annotation records the algorithm ``jacobi``); None keeps the system's values.
    name
        System name (also of the root element).
    transformed
        If given, one line is appended per connection written with an ``ssc:LinearTransformation``.

    Raises
    ------
    SSPError
        A parameter, connection or rename names a variable the FMU does not have, a value does not
        fit its type, or a connection's units cannot be converted.
    """
    root = ET.Element(_q("ssd", "SystemStructureDescription"))
    for prefix, uri in NAMESPACES.items():
        root.set(f"xmlns:{prefix}", uri)
    root.set("version", "1.0")
    root.set("name", name)
    root.set("generationTool", "softarm")
    sys_node = ET.SubElement(root, _q("ssd", "System"), name=name)
    elements = ET.SubElement(sys_node, _q("ssd", "Elements"))
    used_units: set[str] = set()
    algorithm = system.experiment.algorithm
    for comp in system.components:
        iface = interfaces[comp.name]
        parameters = dict(comp.parameters)
        for parameter, value in (jacobi_parameters or {}).items():
            if parameter in iface.variables:
                parameters[parameter] = value
                algorithm = "jacobi"
        for contract, fmu_name in comp.rename.items():
            if fmu_name not in iface.variables:
                raise SSPError(
                    f"components.{comp.name}.rename.{contract}: the FMU has no variable {fmu_name!r}"
                )
        node = ET.SubElement(
            elements, _q("ssd", "Component"), name=comp.name, source=sources[comp.name], type=FMU_MIME
        )
        connectors = ET.SubElement(node, _q("ssd", "Connectors"))
        bound = {comp.fmu_name(p) for p in parameters}
        # an input nothing feeds gets no connector: it keeps its start value in every host (fmpy's
        # simulate_ssp would otherwise wire it to the last connection it matched, and write 0.0 into it)
        fed = {comp.fmu_name(c.target_var) for c in system.connections if c.target == comp.name}
        for var in iface.variables.values():
            if (
                var.causality == "output"
                or (var.causality == "input" and var.name in fed)
                or (var.causality == "parameter" and var.name in bound)
            ):
                _connector(connectors, var, _KINDS[var.causality])
                if var.type == "Real" and var.unit:
                    used_units.add(var.unit)
        if parameters:
            values = ET.SubElement(
                ET.SubElement(
                    ET.SubElement(node, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding")
                ),
                _q("ssd", "ParameterValues"),
            )
            pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name=PARAMETER_SET)
            plist = ET.SubElement(pset, _q("ssv", "Parameters"))
            for contract, value in parameters.items():
                fmu_name = comp.fmu_name(contract)
                var = iface.variables.get(fmu_name)
                where = f"components.{comp.name}.parameters.{contract}"
                if var is None:
                    raise SSPError(f"{where}: the FMU has no variable {fmu_name!r}")
                param = ET.SubElement(plist, _q("ssv", "Parameter"), name=fmu_name)
                ET.SubElement(param, _q("ssv", var.type), value=_format_value(value, var.type, where))
        if comp.rename:
            annotation = ET.SubElement(
                ET.SubElement(node, _q("ssd", "Annotations")),
                _q("ssc", "Annotation"),
                type=SOFTARM_ANNOTATION,
            )
            # SSP 1.0 allows exactly one element in an ssc:Annotation: the renames sit in one wrapper
            renames = ET.SubElement(annotation, _q("softarm", "Renames"))
            for contract, fmu_name in comp.rename.items():
                ET.SubElement(renames, _q("softarm", "Rename"), contract=contract, variable=fmu_name)
    connections = ET.SubElement(sys_node, _q("ssd", "Connections"))
    for conn in system.connections:
        ends = []
        for inst, var in ((conn.source, conn.source_var), (conn.target, conn.target_var)):
            comp = system.component(inst)
            fmu_name = comp.fmu_name(var)
            if fmu_name not in interfaces[inst].variables:
                raise SSPError(f"connection {conn}: {inst} has no variable {fmu_name!r}")
            ends.append((inst, fmu_name))
        node = ET.SubElement(
            connections,
            _q("ssd", "Connection"),
            startElement=ends[0][0],
            startConnector=ends[0][1],
            endElement=ends[1][0],
            endConnector=ends[1][1],
        )
        source, target = (interfaces[i].variables[v] for i, v in ends)
        if (conn.transformed or conn.suppress_unit_conversion) and source.type != "Real":
            raise SSPError(f"connection {conn}: a transformation needs a Real connection, not {source.type}")
        total = connection_map(conn, source, target, interfaces)
        if not total.identity or conn.suppress_unit_conversion:
            node.set("suppressUnitConversion", "true")  # the transformation below includes the conversion
            ET.SubElement(
                node,
                _q("ssc", "LinearTransformation"),
                factor=repr(float(total.factor)),
                offset=repr(float(total.offset)),
            )
            if transformed is not None:
                transformed.append(f"{conn}: {total}")
        if not total.identity or conn.transformed or conn.suppress_unit_conversion:
            annotations = ET.SubElement(node, _q("ssd", "Annotations"))
            ours = ET.SubElement(annotations, _q("ssc", "Annotation"), type=SOFTARM_ANNOTATION)
            attrib = {"factor": repr(float(conn.factor)), "offset": repr(float(conn.offset))}
            if conn.suppress_unit_conversion:
                attrib["suppressUnitConversion"] = "true"
            ET.SubElement(ours, _q("softarm", "Transformation"), attrib)
    units_node = ET.SubElement(root, _q("ssd", "Units"))
    for unit in sorted(used_units):
        base = next((i.units[unit] for i in interfaces.values() if unit in i.units), {})
        ET.SubElement(ET.SubElement(units_node, _q("ssc", "Unit"), name=unit), _q("ssc", "BaseUnit"), base)
    exp = system.experiment
    experiment = ET.SubElement(
        root, _q("ssd", "DefaultExperiment"), startTime=repr(float(exp.start)), stopTime=repr(float(exp.stop))
    )
    annotations = ET.SubElement(experiment, _q("ssd", "Annotations"))
    osp = ET.SubElement(annotations, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
    ET.SubElement(
        ET.SubElement(osp, _q("osp", "Algorithm")),
        _q("osp", "FixedStepAlgorithm"),
        baseStepSize=repr(exp.step),
    )
    ours = ET.SubElement(annotations, _q("ssc", "Annotation"), type=SOFTARM_ANNOTATION)
    attrib = {"algorithm": algorithm, "recordEvery": str(exp.record_every), "finalRow": exp.final_row}
    if exp.order is not None:
        attrib["order"] = " ".join(exp.order)
    # one element per ssc:Annotation (SSP 1.0): the recorded variables are children of softarm:Experiment
    settings = ET.SubElement(ours, _q("softarm", "Experiment"), attrib)
    for ref in system.record:
        ET.SubElement(settings, _q("softarm", "Record"), variables=ref)
    return root


def export_ssp(
    system: System,
    out_path: str | Path,
    *,
    jacobi_parameters: Mapping[str, Value] | None = None,
    name: str = "softarm",
    transformed: list[str] | None = None,
) -> Path:
    """Write ``system`` as an SSP 1.0 archive (see the module docstring).

    Parameters
    ----------
    system
        The system; every component needs an FMU file.
    out_path
        The ``.ssp`` file to write (replaced if it exists).
    jacobi_parameters
        ``{parameter: value}`` for Jacobi hosts such as libcosim and Ecos: written on every component
        whose FMU declares the parameter, and the algorithm recorded as ``jacobi``; None (default)
        keeps the system's values.
    name
        System name written into the SSD.
    transformed
        If given, receives one line per connection written with an ``ssc:LinearTransformation``
        (``softarm export-ssp`` prints them: a host that ignores the element would run them wrong).

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    SSPError
        A component without an FMU, a missing FMU file, a name the FMU does not have, a value that does
        not fit its variable's type.
    """
    out = Path(out_path)
    entries, sources = _fmu_entries(system)
    interfaces = {c.name: _read_interface(sources[entries[c.name]]) for c in system.components}
    root = _system_structure(
        system, entries, interfaces, jacobi_parameters=jacobi_parameters, name=name, transformed=transformed
    )
    ET.indent(root)
    ssd = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    issues = schema_issues(ssd)
    if issues:  # a defect of this writer, never of the user's system: refuse to write it
        raise SSPError(
            f"{out}: the SSD written for this system breaks the SSP 1.0 schema at "
            + "; ".join(str(i) for i in issues)
        )
    _write_archive(out, ssd, sources)
    return out


def _write_archive(out: Path, ssd: bytes, sources: Mapping[str, Path]) -> None:
    """Write the archive through a temporary file beside ``out``, then rename it over ``out``.

    Only a regular file is replaced (never a device, FIFO or folder); a failed write leaves no
    temporary file, and its message names the file.
    """
    import stat

    with contextlib.suppress(FileNotFoundError):
        if not stat.S_ISREG(os.stat(out).st_mode):
            raise SSPError(
                f"{out} exists and is not a regular file: softarm replaces only a file; give a file name"
            )
    tmp: Path | None = None
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
        tmp = Path(name)
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # as a plain open() would create it (mkstemp makes it private)
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr(SSD_NAME, ssd)
            for entry, path in sources.items():
                archive.write(path, entry)
        os.replace(tmp, out)
        tmp = None
    except OSError as exc:
        full = (
            " (the disk is full or a file size limit is set)"
            if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
            else ""
        )
        raise SSPError(f"cannot write {out}: {exc.strerror or exc}{full}") from exc
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)


# ----------------------------------------------------------------------------------------- reading


def _tag(prefix: str, tag: str) -> str:
    return f"{{{NAMESPACES[prefix]}}}{tag}"


#: the parameter value elements read, and the type each is read as (SSP 2.0's Float64 and Int32 are the
#: Real and Integer of SSP 1.0)
_VALUE_TYPES = (
    ("Real", "Real"),
    ("Float64", "Real"),
    ("Integer", "Integer"),
    ("Int32", "Integer"),
    ("Boolean", "Boolean"),
    ("String", "String"),
)


def _parse_value(node: ET.Element, where: str) -> Value:
    for element, vtype in _VALUE_TYPES:
        typed = node.find(_tag("ssv", element))
        if typed is None:
            continue
        text = typed.get("value")
        if text is None:
            raise SSPError(f"{where}: ssv:{element} has no value attribute")
        try:
            if vtype == "Real":
                return float(text)
            if vtype == "Integer":
                return int(text)
            if vtype == "Boolean":
                if text.strip().lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                return text.strip().lower() in ("true", "1")
        except ValueError as exc:
            raise SSPError(f"{where}: {text!r} is not a valid {vtype}") from exc
        return text
    raise SSPError(
        f"{where}: no ssv:Real, ssv:Integer, ssv:Boolean or ssv:String value (nor SSP 2.0's ssv:Float64 or "
        "ssv:Int32)"
    )


def _annotation(parent: ET.Element | None, kind: str) -> ET.Element | None:
    if parent is None:
        return None
    for node in parent.findall(f"{_tag('ssd', 'Annotations')}/{_tag('ssc', 'Annotation')}"):
        if node.get("type") == kind:
            return node
    return None


def _number(node: ET.Element, key: str, default: float, where: str) -> float:
    text = node.get(key)
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError as exc:
        raise SSPError(f"{where}: {key}={text!r} is not a number") from exc
    if not math.isfinite(value):
        raise SSPError(f"{where}: {key}={text!r} is not finite")
    return value


def _connection_entry(conn: ET.Element, ends: list[str], src: Path) -> str | dict[str, Any]:
    """The system-description form of an ``ssd:Connection`` (a string, or a table if transformed)."""
    where = f"{src}: ssd:Connection {ends[0]} -> {ends[1]}"
    for kind in _OTHER_TRANSFORMATIONS:
        if conn.find(_tag("ssc", kind)) is not None:
            raise SSPError(f"{where}: ssc:{kind} is not supported (only ssc:LinearTransformation)")
    suppress_text = conn.get("suppressUnitConversion", "false").strip().lower()
    if suppress_text not in ("true", "false", "1", "0"):
        raise SSPError(f"{where}: suppressUnitConversion={suppress_text!r} is not a boolean")
    suppress = suppress_text in ("true", "1")
    ours = _annotation(conn, SOFTARM_ANNOTATION)
    mine = None if ours is None else ours.find(_tag("softarm", "Transformation"))
    linear = conn.find(_tag("ssc", "LinearTransformation"))
    if mine is not None:  # written by export_ssp: the explicit part (the ssc element holds the whole map)
        factor = _number(mine, "factor", 1.0, where + " softarm:Transformation")
        offset = _number(mine, "offset", 0.0, where + " softarm:Transformation")
        suppress = mine.get("suppressUnitConversion", "false").strip().lower() in ("true", "1")
    elif linear is not None:
        if linear.get("unit"):
            raise SSPError(
                f"{where}: ssc:LinearTransformation with a unit attribute ({linear.get('unit')!r}) is not "
                "supported; give factor and offset in the start connector's unit"
            )
        factor = _number(linear, "factor", 1.0, where + " ssc:LinearTransformation")
        offset = _number(linear, "offset", 0.0, where + " ssc:LinearTransformation")
    else:
        factor, offset = 1.0, 0.0
    if factor == 1.0 and offset == 0.0 and not suppress:
        return f"{ends[0]} -> {ends[1]}"
    entry: dict[str, Any] = {"from": ends[0], "to": ends[1], "factor": factor, "offset": offset}
    if suppress:
        entry["suppress_unit_conversion"] = True
    return entry


def _required(node: ET.Element, key: str, where: str) -> str:
    value = node.get(key)
    if value is None:
        raise SSPError(f"{where}: attribute {key!r} is missing")
    return value


def load_ssp(
    path: str | Path,
    *,
    extract_dir: str | Path | None = None,
    step: float | None = None,
    parameter_set: str | None = None,
    allow_outside: bool = False,
    overrides: Iterable[str] = (),
) -> System:
    """Read an SSP archive (or an unpacked SSP folder) into a :class:`~orchestrator.system.System`.

    Parameters
    ----------
    path
        The ``.ssp`` file, or a folder holding ``SystemStructure.ssd`` and the FMUs.
    extract_dir
        Where the archive's FMUs are unpacked (they must outlive the returned system); default a new
        temporary folder, which the caller removes (``softarm run`` removes it when the run ends).
        Not used for a folder ``path``.
    step
        Communication step [s] if the SSD gives none (no OSP fixed-step annotation).
    parameter_set
        Name of the parameter set to apply per component; default :data:`PARAMETER_SET` if present,
        else each component's first set.
    allow_outside
        Accept a component ``source`` that names a file outside the archive (an absolute path, or one
        leading out with ``..``); refused by default.
    overrides
        ``instance.name=value`` overrides applied before the form check
        (:func:`orchestrator.system.override_data`), so they may supply what the SSD lacks.

    Returns
    -------
    System
        Components with absolute FMU paths, parameters by contract name (renames from the softarm
        annotation), the connections, and the experiment (algorithm, order and recording from the
        softarm annotation if present, else the :class:`~orchestrator.system.Experiment` defaults).

    Raises
    ------
    SSPError
        Not an SSP, too large (:data:`MAX_ARCHIVE_BYTES`, :data:`MAX_MEMBER_BYTES`,
        :data:`MAX_EXTRACTED_BYTES`), a malformed SSD (the message names the element and value), a
        missing FMU or one outside the archive, no step size.
    SystemDescriptionError
        The resulting system fails the form check of :func:`orchestrator.system.system_from_dict`.
    """
    from .system import override_data

    data = load_ssp_data(
        path, extract_dir=extract_dir, step=step, parameter_set=parameter_set, allow_outside=allow_outside
    )
    data = override_data(data, overrides)
    if "stop" not in data["experiment"]:
        raise SSPError(f"{path}: ssd:DefaultExperiment gives no stopTime")
    if "step" not in data["experiment"]:
        raise SSPError(
            f"{path}: no fixed step (OSP FixedStepAlgorithm annotation); pass load_ssp(..., step=...) "
            "or --set experiment.step=..."
        )
    return system_from_dict(data)


#: limits of an archive ``softarm run`` unpacks: the .ssp file, each member, and all members together
#: (:data:`MAX_MEMBER_BYTES` and :data:`MAX_EXTRACTED_BYTES` are those of every archive, from
#: :mod:`orchestrator.archive`)
MAX_ARCHIVE_BYTES = 1 << 30


def _extract(src: Path, base: Path) -> None:
    """Unpack ``src`` into ``base`` within the size limits, refusing entries that leave ``base``."""
    try:
        size = src.stat().st_size
    except OSError as exc:
        raise SSPError(f"{src}: cannot be read: {exc.strerror or exc}") from exc
    if size > MAX_ARCHIVE_BYTES:
        raise SSPError(f"{src}: the archive has {size} bytes, more than the limit of {MAX_ARCHIVE_BYTES}")
    try:
        with zipfile.ZipFile(src) as archive:
            infos = archive.infolist()
            total = 0
            for info in infos:
                unsafe = unsafe_member(info)  # the rule of every archive softarm unpacks
                if unsafe is not None:
                    raise SSPError(f"{src}: unsafe entry {info.filename!r}: it {unsafe}")
                if info.file_size > MAX_MEMBER_BYTES:
                    raise SSPError(
                        f"{src}: member {info.filename!r} unpacks to {info.file_size} bytes, more than the "
                        f"limit of {MAX_MEMBER_BYTES} per member"
                    )
                total += info.file_size
            if total > MAX_EXTRACTED_BYTES:
                raise SSPError(
                    f"{src}: the members unpack to {total} bytes, more than the limit of "
                    f"{MAX_EXTRACTED_BYTES}"
                )
            _refuse_overwrite(src, base, archive, infos)
            base.mkdir(parents=True, exist_ok=True)
            for info in infos:
                archive.extract(info, base)  # zipfile reads at most file_size bytes of a member
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError, ValueError) as exc:
        raise SSPError(f"{src}: a corrupt SSP archive: {exc}") from exc
    except OSError as exc:
        raise SSPError(f"{src}: cannot be unpacked into {base}: {exc.strerror or exc}") from exc


def _refuse_overwrite(src: Path, base: Path, archive: zipfile.ZipFile, infos: list[zipfile.ZipInfo]) -> None:
    """Refuse to unpack over a file in ``base`` that differs from the archive's (e.g. the user's own).

    A file equal to the member (an earlier unpacking of the same archive) is simply written again.
    """
    import zlib

    differing = []
    for info in infos:
        target = base / info.filename
        if info.is_dir() or not (target.exists() or target.is_symlink()):
            continue
        if target.is_symlink() or not target.is_file() or target.stat().st_size != info.file_size:
            differing.append(info.filename)
            continue
        with target.open("rb") as fh:
            crc = 0
            while chunk := fh.read(1 << 20):
                crc = zlib.crc32(chunk, crc)
        if crc != info.CRC:
            differing.append(info.filename)
    if differing:
        shown = ", ".join(differing[:5]) + (", ..." if len(differing) > 5 else "")
        raise SSPError(
            f"{src}: {base} already holds {shown}, different from the archive's: softarm will not overwrite "
            "them; give an empty or new folder"
        )


def _float(text: str | None, where: str) -> float:
    try:
        value = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SSPError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise SSPError(f"{where}: {text!r} is not a finite number")
    return value


def _int(text: str, where: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise SSPError(f"{where}: {text!r} is not an integer") from None


def load_ssp_data(
    path: str | Path,
    *,
    extract_dir: str | Path | None = None,
    step: float | None = None,
    parameter_set: str | None = None,
    allow_outside: bool = False,
) -> dict[str, Any]:
    """The system of an SSP as an unchecked dict (see :func:`load_ssp`, which checks it)."""
    src = Path(path)
    if src.is_dir():
        base = src
    else:
        if not src.is_file():
            raise SSPError(f"{src}: no such file")
        if not zipfile.is_zipfile(src):
            raise SSPError(f"{src}: not an SSP archive (zip)")
        temporary = extract_dir is None
        base = Path(tempfile.mkdtemp(prefix="softarm_ssp_")) if temporary else Path(extract_dir)
        try:
            _extract(src, base)
            return _ssp_data(src, base, step, parameter_set, allow_outside)
        except BaseException:
            if temporary:  # nothing refers to it yet
                shutil.rmtree(base, ignore_errors=True)
            raise
    return _ssp_data(src, base, step, parameter_set, allow_outside)


def _ssp_data(
    src: Path, base: Path, step: float | None, parameter_set: str | None, allow_outside: bool
) -> dict[str, Any]:
    ssd_path = base / SSD_NAME
    try:
        ssd = ssd_path.read_bytes()
        root = ET.fromstring(ssd)
    except (OSError, ET.ParseError) as exc:
        raise SSPError(f"{src}: cannot read {SSD_NAME}: {exc}") from exc
    issues = schema_issues(ssd)
    if root.tag != _tag("ssd", "SystemStructureDescription"):
        raise SSPError(f"{src}: root element is {root.tag}, expected ssd:SystemStructureDescription")
    system_node = root.find(_tag("ssd", "System"))
    if system_node is None:
        raise SSPError(f"{src}: no ssd:System")

    components: dict[str, Any] = {}
    for node in system_node.iterfind(f"{_tag('ssd', 'Elements')}/{_tag('ssd', 'Component')}"):
        cname = _required(node, "name", f"{src}: ssd:Component")
        where = f"{src}: component '{cname}'"
        source = _required(node, "source", where)
        fmu = Path(os.path.normpath(base.absolute() / source))  # an absolute source replaces base
        inside = fmu.is_relative_to(Path(os.path.normpath(base.absolute())))
        if not inside and not allow_outside:
            raise SSPError(
                f"{where}: source {source!r} is outside the archive ({fmu}); refused unless allowed "
                "(softarm run --ssp-allow-outside)"
            )
        if not fmu.is_file():
            raise SSPError(f"{where}: source {source!r} is not {'in the archive' if inside else 'a file'}")
        rename: dict[str, str] = {}
        ours = _annotation(node, SOFTARM_ANNOTATION)
        if ours is not None:
            for item in ours.iter(_tag("softarm", "Rename")):
                rename[_required(item, "contract", where)] = _required(item, "variable", where)
        contract_of = {v: k for k, v in rename.items()}
        sets = node.findall(
            f"{_tag('ssd', 'ParameterBindings')}/{_tag('ssd', 'ParameterBinding')}/"
            f"{_tag('ssd', 'ParameterValues')}/{_tag('ssv', 'ParameterSet')}"
        )
        if (
            node.find(f"{_tag('ssd', 'ParameterBindings')}/{_tag('ssd', 'ParameterBinding')}[@source]")
            is not None
        ):
            raise SSPError(f"{where}: parameter bindings from separate .ssv files are not supported")
        wanted = parameter_set or (
            PARAMETER_SET if any(s.get("name") == PARAMETER_SET for s in sets) else None
        )
        chosen = next((s for s in sets if wanted is None or s.get("name") == wanted), None)
        parameters: dict[str, Value] = {}
        if chosen is not None:
            for param in chosen.iterfind(f"{_tag('ssv', 'Parameters')}/{_tag('ssv', 'Parameter')}"):
                pname = _required(param, "name", f"{where}: ssv:Parameter")
                parameters[contract_of.get(pname, pname)] = _parse_value(param, f"{where}: parameter {pname}")
        components[cname] = {"fmu": str(fmu), "parameters": parameters, "rename": rename}
    if not components:
        raise SSPError(f"{src}: the system has no ssd:Component")

    connections = []
    for conn in system_node.iterfind(f"{_tag('ssd', 'Connections')}/{_tag('ssd', 'Connection')}"):
        ends = []
        for element, connector in (("startElement", "startConnector"), ("endElement", "endConnector")):
            inst = _required(conn, element, f"{src}: ssd:Connection")
            var = _required(conn, connector, f"{src}: ssd:Connection")
            if inst not in components:
                raise SSPError(f"{src}: connection names unknown component '{inst}'")
            contract = {v: k for k, v in components[inst]["rename"].items()}.get(var, var)
            ends.append(f"{inst}.{contract}")
        connections.append(_connection_entry(conn, ends, src))

    experiment_node = root.find(_tag("ssd", "DefaultExperiment"))
    experiment: dict[str, Any] = {}
    record: list[str] = []
    if experiment_node is not None:
        if experiment_node.get("startTime") is not None:
            experiment["start"] = _float(experiment_node.get("startTime"), f"{src}: startTime")
        if experiment_node.get("stopTime") is not None:
            experiment["stop"] = _float(experiment_node.get("stopTime"), f"{src}: stopTime")
        osp = _annotation(experiment_node, OSP_ANNOTATION)
        fixed = None if osp is None else osp.find(f".//{_tag('osp', 'FixedStepAlgorithm')}")
        if fixed is not None:
            where = f"{src}: osp:FixedStepAlgorithm baseStepSize"
            experiment["step"] = _float(_required(fixed, "baseStepSize", where), where)
        ours = _annotation(experiment_node, SOFTARM_ANNOTATION)
        if ours is not None:
            node = ours.find(_tag("softarm", "Experiment"))
            if node is not None:
                experiment["algorithm"] = node.get("algorithm", "gauss-seidel")
                experiment["record_every"] = _int(node.get("recordEvery", "1"), f"{src}: recordEvery")
                experiment["final_row"] = node.get("finalRow", "step")
                if node.get("order"):
                    experiment["order"] = node.get("order", "").split()
            record = [
                _required(r, "variables", f"{src}: softarm:Record")
                for r in ours.iter(_tag("softarm", "Record"))
            ]
    if step is not None:
        experiment.setdefault("step", float(step))
    data: dict[str, Any] = {"experiment": experiment, "components": components, "connections": connections}
    if record:
        data["record"] = {"variables": record}
    if issues:  # older softarm archives and other tools' SSPs: read as far as possible, and say so
        shown = "; ".join(str(i) for i in issues[:3])
        if len(issues) > 3:
            shown += f" (and {len(issues) - 3} more)"
        warnings.warn(
            f"{src}: {SSD_NAME} does not conform to the SSP 1.0 schema ({shown}); read anyway",
            SSPSchemaWarning,
            stacklevel=3,
        )
    return data
