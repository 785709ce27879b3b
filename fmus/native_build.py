"""Build the native softarm FMUs: the same models in plain C, no Python in the binary.

Each native FMU is generated from its Python FMU class, which stays the one source of truth: the
pythonfmu FMU is built and repaired as usual (:func:`softarm.fmus.build.build_fmu`), its
modelDescription.xml gets its own model identifier (``<Class>Native``) and GUID, and a C header of the
class's variables (names, value references, types, causality, variability, start values) and of the
limits the Python code checks is written next to the C sources of ``fmus/c/models/`` (the model files and
the FMI 2.0 layer over them, ``fmi2_functions.c``), which are compiled with ``fmus/c/common/`` (shared
with the pythonfmu FMUs' binary) and the call-state header generated from ``slave_base.CALL_STATES``. The
binary links libc and libm only. Each FMU carries a binary per platform of :mod:`fmus.platforms` that
this machine has a compiler for (``linux64``, ``win64``, ``aarch64-linux``; the others are skipped, one
line each) and the C sources it was compiled from, in ``sources/``, listed in ``<SourceFiles>``
(:func:`compiled_files` is the one list of them). Usage: ``softarm build --native [--platform NAME]``.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import uuid
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from .build import (
    FMUS,
    BuildError,
    FmuSpec,
    build_command,
    build_fmu,
    default_fmu_dir,
    fmi_headers,
)
from .c_sources import (
    CALL_STATES_HEADER,
    COMMON_HEADER,
    COMMON_SOURCE,
    MODELS_DIR,
    call_states_header,
)
from .platforms import PLATFORMS, Platform, platform_compiler, select_platforms

#: the FMI 2.0 layer over every C model, what the layers share, and the models' interface (in
#: :data:`~fmus.c_sources.MODELS_DIR`)
FMI2_LAYER = "fmi2_functions.c"
INSTANCE_SOURCE = "instance.c"
MODEL_HEADER = "model.h"
#: appended to a Python FMU's model identifier (the binary's and the file's name)
NATIVE_SUFFIX = "Native"


@dataclass(frozen=True)
class NativeModel:
    """What the C layer needs to know of one model beyond its Python class's variables.

    Attributes
    ----------
    sources
        The model's C files in :data:`~fmus.c_sources.MODELS_DIR` (compiled with the FMI layer).
    n_extra
        Length of the model's own state (``extra``) in the FMU state.
    states
        Names of the output variables that are its continuous states (Model Exchange), in order; their
        derivatives are the variables ``der(<state>)``.
    nominals
        Nominal value of each state (in its unit), for the host's error control.
    event_indicators
        Number of event indicators (Model Exchange).
    headers
        The model's own C headers (shared by its sources), packed into the FMU's ``sources/`` with them.
    """

    sources: tuple[str, ...]
    n_extra: int
    states: tuple[str, ...] = ()
    nominals: tuple[float, ...] = ()
    event_indicators: int = 0
    headers: tuple[str, ...] = ()

    @property
    def model_exchange(self) -> bool:
        """Whether the model also offers Model Exchange (it has continuous states)."""
        return bool(self.states)


#: the C model of each Python FMU class
MODEL_FILES = {
    "SoftArmPlant": NativeModel(
        ("plant.c", "plant_derivatives.c"),
        8,
        states=("q1", "q2", "q1dot", "q2dot"),
        nominals=(1.0, 1.0, 1.0, 1.0),
        event_indicators=4,
        headers=("plant.h",),
    ),
    "SoftArmController": NativeModel(("controller.c",), 29),
    "TorquePulse": NativeModel(("pulse.c",), 0),
}
#: compiler flags: no fused multiply-add, so that every operation rounds as Python's does
#: (and the flags of each platform: :attr:`fmus.platforms.Platform.link_flags`)
CFLAGS = (
    "-shared",
    "-O2",
    "-ffp-contract=off",
    "-std=c11",
    "-Wall",
    "-Werror=implicit-function-declaration",
    "-Wno-format-truncation",
    "-fvisibility=hidden",
)

_KINDS = {"Real": "SA_REAL", "Integer": "SA_INTEGER", "Boolean": "SA_BOOLEAN", "String": "SA_STRING"}
_CAUSALITIES = {"parameter": "SA_PARAMETER", "input": "SA_INPUT", "output": "SA_OUTPUT", "local": "SA_LOCAL"}
_VARIABILITIES = {
    "fixed": "SA_FIXED",
    "tunable": "SA_TUNABLE",
    "continuous": "SA_CONTINUOUS",
    "discrete": "SA_DISCRETE",
    "constant": "SA_CONSTANT",
}


class NoCompilerError(BuildError):
    """No C compiler on this machine: native FMUs cannot be built (nothing was written)."""


@dataclass(frozen=True)
class NativeVariable:
    """One variable of a Python FMU class, as the C table needs it."""

    value_reference: int
    name: str
    kind: str
    causality: str
    variability: str
    start: Any


def native_identifier(spec: FmuSpec) -> str:
    """Model identifier (and file stem) of the native twin of ``spec``: ``SoftArmPlantNative``."""
    return spec.class_name + NATIVE_SUFFIX


def native_fmu_name(class_name: str) -> str:
    """File name of the native FMU of a Python FMU class: ``SoftArmPlantNative.fmu``."""
    return f"{class_name}{NATIVE_SUFFIX}.fmu"


def class_variables(spec: FmuSpec) -> tuple[list[NativeVariable], int]:
    """The variables of ``spec``'s Python class in value-reference order, and its FMU-state tag checksum."""
    import importlib

    module = importlib.import_module(f"softarm.fmus.{Path(spec.script).stem}")
    slave = getattr(module, spec.class_name)(instance_name="softarm_build")
    kinds = {"Real": None, "Integer": None, "Boolean": None, "String": None}
    out = []
    for vr, var in sorted(slave.vars.items()):
        kind = next(k for k in kinds if any(c.__name__ == k for c in type(var).__mro__))
        out.append(
            NativeVariable(
                vr, var.name, kind, var.causality.name, var.variability.name, slave._start_values[var.name]
            )
        )
    if [v.value_reference for v in out] != list(range(len(out))):
        raise BuildError(f"{spec.class_name}: value references are not 0..{len(out) - 1}")
    # the same tag as SoftArmSlave._model_tag, so that a state names the model it belongs to
    crc = zlib.crc32("\0".join(slave._start_values).encode())
    return out, crc


def _c_double(x: float) -> str:
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return float(x).hex()


def _c_string(text: str) -> str:
    escaped = "".join(ch if 32 <= ord(ch) < 127 and ch not in '"\\' else f"\\{ord(ch):03o}" for ch in text)
    return f'"{escaped}"'


def _limits() -> dict[str, str]:
    """The limits the Python FMUs check, as C constants (the Python modules are their source)."""
    from ..controller import step
    from ..plant import equilibrium, simulate
    from . import controller_fmu, slave_base

    lo, hi = simulate.H_MAX_RANGE
    s1, s2 = equilibrium.HOLD_STIFFNESS
    return {
        "SA_HOLD_STIFFNESS_1": _c_double(s1),
        "SA_HOLD_STIFFNESS_2": _c_double(s2),
        "SA_MAX_SUBSTEPS": str(int(simulate.MAX_SUBSTEPS)),
        "SA_H_MAX_LO": _c_double(lo),
        "SA_H_MAX_HI": _c_double(hi),
        "SA_INPUT_LIMIT": _c_double(step.INPUT_LIMIT),
        "SA_SATURATION_TOL": _c_double(step._SATURATION_TOL),
        "SA_MAX_SWITCHES": str(int(controller_fmu.MAX_SWITCHES)),
        "SA_MAX_SAMPLES_PER_STEP": str(int(controller_fmu.MAX_SAMPLES_PER_STEP)),
        "SA_TIME_TOLERANCE": _c_double(slave_base.TIME_TOLERANCE),
        "SA_PI": _c_double(math.pi),
    }


def variables_header(
    spec: FmuSpec, guid: str, identifier: str | None = None, extra: tuple[str, ...] = ()
) -> str:
    """``softarm_variables.h`` of one native FMU, generated from its Python class.

    ``identifier`` is the model identifier compiled in (default: the FMI 2.0 one, :func:`native_identifier`),
    ``guid`` the GUID or instantiation token the instantiation checks, and ``extra`` lines go at the end
    (the FMI 3.0 build's value references and clock).
    """
    variables, crc = class_variables(spec)
    model = MODEL_FILES[spec.class_name]
    by_name = {v.name: v.value_reference for v in variables}
    lines = [
        f"/* generated by `softarm build --native` from the Python class {spec.class_name}: do not edit */",
        "#ifndef SOFTARM_VARIABLES_H",
        "#define SOFTARM_VARIABLES_H",
        "#include <math.h>",
        f"#define SA_MODEL_NAME {_c_string(spec.class_name)}",
        f"#define SA_MODEL_IDENTIFIER {_c_string(identifier or native_identifier(spec))}",
        f"#define SA_GUID {_c_string(guid)}",
        f"#define SA_NVARS {len(variables)}",
        f"#define SA_MODEL_CRC {crc}u",
        f"#define SA_N_EXTRA {model.n_extra}",
        f"#define SA_N_STATES {len(model.states)}",
        f"#define SA_N_EVENT_INDICATORS {model.event_indicators}",
    ]
    if model.states:
        vrs = ", ".join(str(by_name[name]) for name in model.states)
        nominals = ", ".join(_c_double(x) for x in model.nominals)
        lines.append(f"static const unsigned SA_STATE_VRS[SA_N_STATES] = {{{vrs}}};")
        lines.append(f"static const double SA_STATE_NOMINALS[SA_N_STATES] = {{{nominals}}};")
    lines += [f"#define {name} {value}" for name, value in _limits().items()]
    lines += [f"#define SA_VR_{v.name} {v.value_reference}" for v in variables]
    lines.append("static const SaVariable SA_VARIABLES[SA_NVARS] = {")
    for v in variables:
        real = _c_double(float(v.start)) if v.kind == "Real" else "0.0"
        integer = str(int(v.start)) if v.kind in ("Integer", "Boolean") else "0"
        string = _c_string(v.start) if v.kind == "String" else "NULL"
        lines.append(
            f"    {{{_c_string(v.name)}, {_KINDS[v.kind]}, {_CAUSALITIES[v.causality]}, "
            f"{_VARIABILITIES[v.variability]}, {real}, {integer}, {string}}},"
        )
    lines += ["};", *extra, "#endif", ""]
    return "\n".join(lines)


def native_model_description(xml: bytes, spec: FmuSpec) -> tuple[bytes, str]:
    """The pythonfmu FMU's repaired modelDescription.xml with the native identifier and its own GUID.

    The GUID is derived from the Python FMU's GUID (a name-based UUID), so that it differs from it and
    changes with it.
    """
    root = ET.fromstring(xml)
    guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"softarm-native:{root.get('guid', '')}"))
    root.set("guid", guid)
    root.set("generationTool", "softarm build --native")
    root.set("description", (root.get("description") or "") + " (native C binary, no Python)")
    cosim = root.find("CoSimulation")
    cosim.set("modelIdentifier", native_identifier(spec))
    cosim.set("needsExecutionTool", "false")
    model = MODEL_FILES[spec.class_name]
    if model.model_exchange:
        add_model_exchange(root, model, native_identifier(spec))
    for element in root.iter():
        element.tail = None
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True), guid


#: the unit of a state's derivative, by the state's unit
_DERIVATIVE_UNITS = {"rad": "rad/s", "rad/s": "rad/s2", "m": "m/s", "m/s": "m/s2"}
_BASE_UNITS = {"rad/s": {"rad": "1", "s": "-1"}, "rad/s2": {"rad": "1", "s": "-2"}}


def _structural_dependencies(model: NativeModel, variables: dict[str, int]) -> dict[str, list[str]]:
    """Per output and state derivative of the plant, the knowns (states, inputs) it depends on.

    These follow the equations (docs: the model): an angle and a velocity are states; der(q) is the
    velocity; the accelerations couple both joints through the mass matrix and gravity, so they depend
    on every state and every input. A joint's stiffness and muscle torque depend on its angle and on the
    pressures *applied*: in co-simulation those of the last step, in Model Exchange those sampled at the
    last completed integrator step or event (as a sampled controller sets them). So they depend on no
    input directly, in both interfaces alike (FMI 2.0 has one ModelStructure for both), and a master
    that orders its instances by feedthrough keeps the plant after the controller.
    """
    states = list(model.states)
    inputs = ["P1a", "P1b", "P2a", "P2b", "tau_ext1", "tau_ext2"]
    missing = [name for name in states + inputs if name not in variables]
    if missing:
        raise BuildError(f"the Model Exchange structure names variables the class does not have: {missing}")
    return {
        **{q: [q] for q in states},
        "S1": ["q1"],
        "tau1": ["q1"],
        "S2": ["q2"],
        "tau2": ["q2"],
        "der(q1)": ["q1dot"],
        "der(q2)": ["q2dot"],
        "der(q1dot)": states + inputs,
        "der(q2dot)": states + inputs,
    }


def add_model_exchange(root: ET.Element, model: NativeModel, identifier: str) -> None:
    """Add the Model Exchange interface to a native modelDescription.xml (in place).

    The states' derivatives become variables ``der(<state>)`` (local, continuous, value references after
    the class's own), the ModelStructure lists them with the exact dependencies of the outputs and
    derivatives on the states and inputs, and both interfaces provide directional derivatives.
    """
    cosim = root.find("CoSimulation")
    me = ET.Element(
        "ModelExchange",
        {
            "modelIdentifier": identifier,
            "needsExecutionTool": "false",
            # the outputs S and tau sample the pressures at each completed step: the host must call it
            "completedIntegratorStepNotNeeded": "false",
            "canGetAndSetFMUstate": cosim.get("canGetAndSetFMUstate", "false"),
            "canSerializeFMUstate": cosim.get("canSerializeFMUstate", "false"),
            "canNotUseMemoryManagementFunctions": "true",
            "providesDirectionalDerivative": "true",
        },
    )
    root.insert(list(root).index(cosim), me)
    cosim.set("providesDirectionalDerivative", "true")
    root.set("numberOfEventIndicators", str(model.event_indicators))
    variables = root.find("ModelVariables")
    scalars = list(variables)
    index = {sv.get("name"): k + 1 for k, sv in enumerate(scalars)}
    by_name = {sv.get("name"): sv for sv in scalars}
    units = root.find("UnitDefinitions")
    known_units = {u.get("name") for u in units} if units is not None else set()
    next_vr = 1 + max(int(sv.get("valueReference")) for sv in scalars)
    for k, state in enumerate(model.states):
        unit = _DERIVATIVE_UNITS[by_name[state].find("Real").get("unit")]
        if unit not in known_units and units is not None:
            ET.SubElement(ET.SubElement(units, "Unit", {"name": unit}), "BaseUnit", _BASE_UNITS[unit])
            known_units.add(unit)
        sv = ET.SubElement(
            variables,
            "ScalarVariable",
            {
                "name": f"der({state})",
                "valueReference": str(next_vr + k),
                "description": f"time derivative of {state}",
                "causality": "local",
                "variability": "continuous",
                "initial": "calculated",
            },
        )
        ET.SubElement(sv, "Real", {"unit": unit, "derivative": str(index[state])})
        index[f"der({state})"] = len(scalars) + k + 1
    if units is not None:  # the schema's order: sorted by name, as the rest
        units[:] = sorted(units, key=lambda u: u.get("name"))
    dependencies = _structural_dependencies(model, index)
    structure = root.find("ModelStructure")
    structure.clear()
    outputs = ET.SubElement(structure, "Outputs")
    for sv in scalars:
        if sv.get("causality") == "output":
            name = sv.get("name")
            deps = " ".join(str(index[d]) for d in dependencies[name])
            ET.SubElement(outputs, "Unknown", {"index": str(index[name]), "dependencies": deps})
    derivatives = ET.SubElement(structure, "Derivatives")
    for state in model.states:
        name = f"der({state})"
        deps = " ".join(str(index[d]) for d in dependencies[name])
        ET.SubElement(derivatives, "Unknown", {"index": str(index[name]), "dependencies": deps})
    # at initialization every one of them depends on the parameters and inputs (no dependency list: all)
    initial = ET.SubElement(structure, "InitialUnknowns")
    ordered = sorted(
        [index[sv.get("name")] for sv in scalars if sv.get("causality") == "output"]
        + [index[f"der({state})"] for state in model.states]
    )
    for k in ordered:
        ET.SubElement(initial, "Unknown", {"index": str(k)})


def compiled_files(class_name: str) -> list[Path]:
    """The C files compiled into the native binary of ``class_name``: the FMI layer, the model's files and
    the common code. The one list: the build compiles these, ships them in ``sources/`` and names them in
    ``<SourceFiles>``."""
    model = MODEL_FILES[class_name]
    return [
        MODELS_DIR / FMI2_LAYER,
        MODELS_DIR / INSTANCE_SOURCE,
        *(MODELS_DIR / name for name in model.sources),
        COMMON_SOURCE,
    ]


def shipped_headers(class_name: str) -> list[Path]:
    """The headers in ``sources/`` beside the compiled files (with the two generated at build time)."""
    return [
        MODELS_DIR / MODEL_HEADER,
        *(MODELS_DIR / name for name in MODEL_FILES[class_name].headers),
        COMMON_HEADER,
    ]


def add_source_files(root: ET.Element, files: list[str]) -> None:
    """List ``files`` (names in ``sources/``) as ``<SourceFiles>`` of every interface element of a
    modelDescription (``CoSimulation``, ``ModelExchange``), replacing a list already there.

    In FMI 2.0, ``<SourceFiles>`` is the only child an interface element may have; fmpy's
    ``fmpy.build.build_platform_binary`` compiles the files it lists (with ``sources/`` as include path).
    """
    for tag in ("ModelExchange", "CoSimulation"):
        for interface in root.findall(tag):
            for old in interface.findall("SourceFiles"):
                interface.remove(old)
            listing = ET.Element("SourceFiles")
            for name in files:
                ET.SubElement(listing, "File", name=name)
            interface.insert(0, listing)


def write_sources(spec: FmuSpec, header: str, folder: Path) -> list[str]:
    """Write the C sources of ``spec``'s native binary into ``folder`` (flat: every ``#include`` is by file
    name) and return the names of the files to compile, in order."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "softarm_variables.h").write_text(header, encoding="ascii")
    (folder / CALL_STATES_HEADER).write_text(call_states_header(), encoding="ascii")
    compiled = compiled_files(spec.class_name)
    for path in (*shipped_headers(spec.class_name), *compiled):
        (folder / path.name).write_bytes(path.read_bytes())
    return [path.name for path in compiled]


def compile_model(
    spec: FmuSpec,
    sources: Path,
    files: list[str],
    compiler: str,
    out: Path,
    target: Platform = PLATFORMS[0],
    definitions: Mapping[str, str] | None = None,
) -> None:
    """Compile the native binary of ``spec`` for ``target`` from the folder ``sources`` (as
    :func:`write_sources` wrote it) into ``out``: a shared library that links the C library and libm
    only (and, on Windows, KERNEL32); ``definitions``: preprocessor names (the FMI 3.0 build's)."""
    argv = [
        compiler,
        *CFLAGS,
        *target.link_flags,
        *(f"-D{name}={value}" for name, value in (definitions or {}).items()),
        f"-I{sources}",
        f"-I{fmi_headers()}",
        "-o",
        str(out),
        *(str(sources / name) for name in files),
        "-lm",
    ]
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or not out.is_file():
        raise BuildError(
            f"compiling the native {spec.class_name} for {target.name} failed ({' '.join(argv)}):\n"
            f"{proc.stderr}"
        )


def build_native_fmu(spec: FmuSpec, dest_dir: Path, compilers: dict[Platform, str]) -> Path:
    """Build the native twin of one Python FMU, with a binary per platform of ``compilers``
    (platform -> its compiler) and its sources, into ``dest_dir``; return its path."""
    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="softarm_native_fmu_") as tmp:
        python_fmu = build_fmu(spec, Path(tmp))
        with zipfile.ZipFile(python_fmu) as archive:
            xml = archive.read("modelDescription.xml")
        description, guid = native_model_description(xml, spec)
        header = variables_header(spec, guid)
        identifier = native_identifier(spec)
        sources = Path(tmp) / "sources"
        files = write_sources(spec, header, sources)
        description = with_source_files(description, files)
        binaries = {}
        for target, compiler in compilers.items():
            binary = Path(tmp) / target.name / f"{identifier}{target.suffix}"
            binary.parent.mkdir()
            compile_model(spec, sources, files, compiler, binary, target)
            binaries[target.binary_name(identifier)] = binary
        target = dest_dir / native_fmu_name(spec.class_name)
        partial = target.with_name(f".{target.name}.{os.getpid()}.tmp")  # two builds at once: two names
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", description)
            for name, binary in binaries.items():
                archive.write(binary, name)
            # the sources, so that other platforms can compile the same binary
            for path in sorted(sources.iterdir()):
                archive.write(path, f"sources/{path.name}")
        partial.replace(target)
    return target


#: appended to the file stem of a model-exchange-only copy (:func:`model_exchange_only`)
MODEL_EXCHANGE_SUFFIX = "ME"


def model_exchange_only(fmu: Path, dest: Path | None = None) -> Path:
    """Write a copy of a native FMU that offers Model Exchange only; return its path.

    The copy is the same archive (the same binary, GUID and sources) with the ``CoSimulation`` element
    removed from its modelDescription.xml: a host sees a model-exchange FMU and integrates it itself
    (the softarm master with the component's solver, ``softarm run --plant THAT.fmu``).

    Parameters
    ----------
    fmu
        A native FMU that offers Model Exchange (``SoftArmPlantNative.fmu``).
    dest
        The copy; default ``<stem>ME.fmu`` beside ``fmu``.

    Raises
    ------
    BuildError
        ``fmu`` offers no Model Exchange, or ``dest`` is ``fmu`` itself.
    """
    from ..orchestrator.interface import fmu_interface

    fmu = Path(fmu)
    dest = fmu.with_name(f"{fmu.stem}{MODEL_EXCHANGE_SUFFIX}.fmu") if dest is None else Path(dest)
    if dest.resolve() == fmu.resolve():
        raise BuildError(f"model_exchange_only: the copy of {fmu} cannot replace it; give another dest")
    if fmu_interface(fmu).model_exchange is None:
        raise BuildError(f"{fmu} offers no Model Exchange (its modelDescription.xml has no ModelExchange)")
    with zipfile.ZipFile(fmu) as archive:
        xml = archive.read("modelDescription.xml")
        root = ET.fromstring(xml)  # edited, not read: the reader is orchestrator.interface
        cosim = root.find("CoSimulation")
        if cosim is not None:
            root.remove(cosim)
        description = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
        dest.parent.mkdir(parents=True, exist_ok=True)
        partial = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as copy:
            for info in archive.infolist():
                data = description if info.filename == "modelDescription.xml" else archive.read(info)
                copy.writestr(info, data, zipfile.ZIP_DEFLATED)
    partial.replace(dest)
    return dest


def with_source_files(xml: bytes, files: list[str]) -> bytes:
    """``xml`` (a modelDescription) with ``files`` listed by :func:`add_source_files`."""
    root = ET.fromstring(xml)
    add_source_files(root, files)
    for element in root.iter():
        element.tail = None
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def platform_compilers(platforms: tuple[str, ...] | None = None) -> dict[Platform, str]:
    """The platforms among ``platforms`` (default: all) that this machine can compile for, with their
    compiler; each one without a compiler is named on stderr, one line.

    Raises
    ------
    softarm.fmus.platforms.UnknownPlatformError
        A name is not a platform of :data:`~fmus.platforms.PLATFORMS`.
    NoCompilerError
        No platform asked for has a compiler here; nothing is built.
    """
    wanted = select_platforms(platforms)
    found = {}
    for target in wanted:
        compiler = platform_compiler(target)
        if compiler is None:
            names = " or ".join(("$CC, cc, gcc", *target.cross_compilers)) if target.machines else None
            names = names or " or ".join(target.cross_compilers)
            print(
                f"softarm build --native: skipping {target.name}: no compiler for it ({names}) on PATH "
                f"(apt-get install {target.package})",
                file=sys.stderr,
            )
        else:
            found[target] = compiler
    if not found:
        raise NoCompilerError(
            f"no C compiler for {', '.join(t.name for t in wanted)} found: the native FMUs are compiled C; "
            "install gcc (or a cross compiler named above) and run `softarm build --native` again "
            "(nothing was built)"
        )
    return found


# ---------------------------------------------------------------------- FMI 3.0
#: the FMI 3.0 layer over the same model files, its header, and the generated state table's header
FMI3_LAYER = "fmi3_functions.c"
FMI3_LAYER_HEADER = "fmi3_layer.h"
FMI3_CALL_STATES_HEADER = "fmi3_call_states.h"
#: appended to a Python FMU's model identifier for the FMI 3.0 FMU
NATIVE3_SUFFIX = "Native3"


def native3_identifier(spec: FmuSpec) -> str:
    """Model identifier (and file stem) of the FMI 3.0 native FMU of ``spec``: ``SoftArmPlantNative3``."""
    return spec.class_name + NATIVE3_SUFFIX


def native3_fmu_name(class_name: str) -> str:
    """File name of the FMI 3.0 native FMU of a Python FMU class: ``SoftArmPlantNative3.fmu``."""
    return f"{class_name}{NATIVE3_SUFFIX}.fmu"


def fmi3_headers() -> Path:
    """The folder of the FMI 3.0 C headers that fmpy ships (``fmi3Functions.h``, the standard's own)."""
    folder = fmi_headers()
    if not (folder / "fmi3Functions.h").is_file():
        raise BuildError(f"fmpy's FMI 3.0 headers are missing in {folder}")
    return folder


def fmi3_header_lines(spec: FmuSpec, fmi2_xml: bytes) -> tuple[str, ...]:
    """The FMI 3.0 additions to ``softarm_variables.h``: the value references after the class's (der(),
    event indicators, time, the clock), their names, the clock and which variables it clocks."""
    from .fmi3_description import FMI3_MODELS, extra_variables

    variables, _ = class_variables(spec)
    model = MODEL_FILES[spec.class_name]
    fmi3 = FMI3_MODELS[spec.class_name]
    if len(fmi3.event_indicators) != model.event_indicators:
        raise BuildError(
            f"{spec.class_name}: {model.event_indicators} event indicators, but FMI 3.0 names "
            f"{len(fmi3.event_indicators)}"
        )
    extras = extra_variables(len(variables), model.states, fmi3)
    by_kind = {e.kind: e.value_reference for e in extras}
    lines = [
        "/* FMI 3.0: the value references after the class's, in this order: der(<state>), the event",
        " * indicators, time, the clock (fmus/fmi3_description.py) */",
        "#define SA_FMI3_VR_EVENT_INDICATORS (SA_NVARS + SA_N_STATES)",
        f"#define SA_FMI3_VR_TIME {by_kind['time']}",
        f"#define SA_FMI3_N_VRS {len(variables) + len(extras)}",
        "static const char *const SA_FMI3_EXTRA_NAMES[] = {"
        + ", ".join(_c_string(e.name) for e in extras)
        + "};",
        f"#define SA_HAS_EVENT_MODE {int(fmi3.clock_period is not None)}",
        f"#define SA_N_CLOCKS {int(fmi3.clock_period is not None)}",
    ]
    if fmi3.clock_period is not None:
        period = next(v for v in variables if v.name == fmi3.clock_period)
        clocked = ", ".join("1" if v.causality == "output" else "0" for v in variables)
        lines += [
            f"#define SA_FMI3_VR_CLOCK {by_kind['clock']}",
            f"/* the clock's constant interval: the start value of {fmi3.clock_period} (s) */",
            f"#define SA_CLOCK_INTERVAL {_c_double(float(period.start))}",
            f"static const unsigned char SA_CLOCKED[SA_NVARS] = {{{clocked}}};",
        ]
    return tuple(lines)


#: the preprocessor definitions of an FMI 3.0 build (model.h takes the FMI 3.0 layer's header)
FMI3_DEFINITIONS = {"SA_FMI_VERSION": "3"}


def build_native3_fmu(spec: FmuSpec, fmi2_fmu: Path, dest_dir: Path, compilers: dict[Platform, str]) -> Path:
    """Build the FMI 3.0 native FMU of one Python FMU class from its FMI 2.0 native FMU ``fmi2_fmu``
    (whose modelDescription.xml it converts, :func:`~fmus.fmi3_description.fmi3_model_description`),
    with a binary per platform of ``compilers`` (in ``binaries/<platform tuple>/``) and its sources, into
    ``dest_dir``; return its path."""
    from .fmi3_description import FMI3_MODELS, build_description, fmi3_model_description
    from .fmi3_states import fmi3_call_states_header

    with zipfile.ZipFile(fmi2_fmu) as archive:
        fmi2_xml = archive.read("modelDescription.xml")
    identifier = native3_identifier(spec)
    description, token = fmi3_model_description(fmi2_xml, identifier, FMI3_MODELS[spec.class_name])
    header = variables_header(spec, token, identifier, fmi3_header_lines(spec, fmi2_xml))
    model = MODEL_FILES[spec.class_name]
    c_sources = [FMI3_LAYER, INSTANCE_SOURCE, *model.sources]
    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="softarm_native3_fmu_") as tmp:
        # the sources, flat (every #include by file name; the FMI 3.0 headers are the importer's), and how
        # to compile them (FMI 3.0 section 2.5.1.2); every platform is compiled from this one folder
        sources = Path(tmp) / "sources"
        sources.mkdir()
        (sources / "buildDescription.xml").write_bytes(
            build_description(identifier, c_sources, FMI3_DEFINITIONS)
        )
        (sources / "softarm_variables.h").write_text(header, encoding="ascii")
        (sources / FMI3_CALL_STATES_HEADER).write_text(fmi3_call_states_header(), encoding="ascii")
        for name in (MODEL_HEADER, FMI3_LAYER_HEADER, *model.headers, *c_sources):
            (sources / name).write_bytes((MODELS_DIR / name).read_bytes())
        fmi3_headers()  # fmpy's FMI 3.0 headers are there (compile_model includes fmi_headers())
        binaries = {}
        for target, compiler in compilers.items():
            binary = Path(tmp) / target.name / f"{identifier}{target.suffix}"
            binary.parent.mkdir()
            compile_model(spec, sources, c_sources, compiler, binary, target, FMI3_DEFINITIONS)
            binaries[target.binary_name(identifier, fmi3=True)] = binary
        target_fmu = dest_dir / native3_fmu_name(spec.class_name)
        partial = target_fmu.with_name(f".{target_fmu.name}.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", description)
            for name, binary in binaries.items():
                archive.write(binary, name)
            for path in sorted(sources.iterdir()):
                archive.write(path, f"sources/{path.name}")
        partial.replace(target_fmu)
    return target_fmu


def build_native(
    dest_dir: Path | None = None,
    models: tuple[str, ...] | None = None,
    platforms: tuple[str, ...] | None = None,
    fmi3: bool = True,
) -> list[Path]:
    """Build the native FMUs (default: every softarm FMU) into ``dest_dir`` (default: the FMU folder):
    the FMI 2.0 ones (``SoftArmPlantNative.fmu`` ...), each with a binary for every platform of
    ``platforms`` (default: all of :data:`~fmus.platforms.PLATFORMS`) this machine has a compiler for,
    and its sources; and, unless ``fmi3`` is false, the FMI 3.0 ones (``SoftArmPlantNative3.fmu`` ...,
    the native platform's binary), FMI 2.0 first.

    Raises
    ------
    NoCompilerError
        No C compiler for any platform asked for; nothing is built.
    softarm.fmus.platforms.UnknownPlatformError
        A platform name is unknown.
    """
    compilers = platform_compilers(platforms)
    dest = default_fmu_dir() if dest_dir is None else dest_dir
    specs = [s for s in FMUS if models is None or s.class_name in models]
    fmi2 = [build_native_fmu(spec, dest, compilers) for spec in specs]
    if not fmi3:
        return fmi2
    return fmi2 + [
        build_native3_fmu(spec, path, dest, compilers) for spec, path in zip(specs, fmi2, strict=True)
    ]


def main(argv: list[str] | None = None) -> int:
    """Command line: build the native FMUs
    (``python -m softarm.fmus.native_build [--out DIR] [--platform NAME ...]``)."""
    description = "Build the native softarm FMUs (the models in C)."
    names = tuple(p.name for p in PLATFORMS)
    return build_command(build_native, "softarm build --native", description, argv, platforms=names)


if __name__ == "__main__":
    raise SystemExit(main())
