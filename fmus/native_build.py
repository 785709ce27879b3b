"""Build the native softarm FMUs: the same models in plain C, no Python in the binary.

Each native FMU is generated from its Python FMU class, which stays the one source of truth: the
pythonfmu FMU is built and repaired as usual (:func:`softarm.fmus.build.build_fmu`), its
modelDescription.xml gets its own model identifier (``<Class>Native``) and GUID, and a C header of the
class's variables (names, value references, types, causality, variability, start values) and of the
limits the Python code checks is written next to the C sources of ``fmus/c/models/`` (the model files and
the FMI 2.0 layer over them, ``fmi2_functions.c``), which are compiled with ``fmus/c/common/`` (shared
with the pythonfmu FMUs' binary) and the call-state header generated from ``slave_base.CALL_STATES``. The
binary links libc and libm only. Usage: ``softarm build --native``.
"""

from __future__ import annotations

import math
import os
import subprocess
import tempfile
import uuid
import zipfile
import zlib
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
    c_compiler,
    default_fmu_dir,
    fmi_headers,
)
from .c_sources import (
    CALL_STATES_HEADER,
    COMMON_DIR,
    COMMON_HEADER,
    COMMON_SOURCE,
    MODELS_DIR,
    call_states_header,
)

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
CFLAGS = (
    "-shared",
    "-fPIC",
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


def compile_model(spec: FmuSpec, header: str, compiler: str, out: Path) -> None:
    """Compile the native binary of ``spec`` into ``out`` (a shared library linking libc and libm only)."""
    sources = [MODELS_DIR / name for name in MODEL_FILES[spec.class_name].sources]
    with tempfile.TemporaryDirectory(prefix="softarm_native_") as tmp:
        (Path(tmp) / "softarm_variables.h").write_text(header, encoding="ascii")
        (Path(tmp) / CALL_STATES_HEADER).write_text(call_states_header(), encoding="ascii")
        argv = [
            compiler,
            *CFLAGS,
            f"-I{tmp}",
            f"-I{MODELS_DIR}",
            f"-I{COMMON_DIR}",
            f"-I{fmi_headers()}",
            "-Wl,-Bsymbolic",
            "-Wl,-z,defs",  # every symbol resolved at link time: libc and libm, nothing else
            "-o",
            str(out),
            str(MODELS_DIR / FMI2_LAYER),
            str(MODELS_DIR / INSTANCE_SOURCE),
            *map(str, sources),
            str(COMMON_SOURCE),
            "-lm",
        ]
        proc = subprocess.run(argv, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not out.is_file():
            raise BuildError(
                f"compiling the native {spec.class_name} failed ({' '.join(argv)}):\n{proc.stderr}"
            )


def build_native_fmu(spec: FmuSpec, dest_dir: Path, compiler: str) -> Path:
    """Build the native twin of one Python FMU into ``dest_dir``; return its path."""
    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="softarm_native_fmu_") as tmp:
        python_fmu = build_fmu(spec, Path(tmp))
        with zipfile.ZipFile(python_fmu) as archive:
            xml = archive.read("modelDescription.xml")
        description, guid = native_model_description(xml, spec)
        header = variables_header(spec, guid)
        identifier = native_identifier(spec)
        binary = Path(tmp) / f"{identifier}.so"
        compile_model(spec, header, compiler, binary)
        target = dest_dir / native_fmu_name(spec.class_name)
        partial = target.with_name(f".{target.name}.{os.getpid()}.tmp")  # two builds at once: two names
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", description)
            archive.write(binary, f"binaries/linux64/{identifier}.so")
            # the sources, so that other platforms can compile the same binary (one folder: every
            # #include is by file name)
            archive.writestr("sources/softarm_variables.h", header)
            archive.writestr(f"sources/{CALL_STATES_HEADER}", call_states_header())
            model = MODEL_FILES[spec.class_name]
            for name in (MODEL_HEADER, *model.headers, FMI2_LAYER, INSTANCE_SOURCE, *model.sources):
                archive.write(MODELS_DIR / name, f"sources/{name}")
            for path in (COMMON_HEADER, COMMON_SOURCE):
                archive.write(path, f"sources/{path.name}")
        partial.replace(target)
    return target


# ---------------------------------------------------------------------- FMI 3.0
#: the FMI 3.0 layer over the same model files, its header, and the generated state table's header
FMI3_LAYER = "fmi3_functions.c"
FMI3_LAYER_HEADER = "fmi3_layer.h"
FMI3_CALL_STATES_HEADER = "fmi3_call_states.h"
#: appended to a Python FMU's model identifier for the FMI 3.0 FMU
NATIVE3_SUFFIX = "Native3"
#: the FMI 3.0 platform tuple of the binary compiled here (FMI 3.0 section 2.5.1.1)
FMI3_PLATFORM = "x86_64-linux"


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


def compile_model3(spec: FmuSpec, header: str, compiler: str, out: Path) -> None:
    """Compile the FMI 3.0 native binary of ``spec`` into ``out`` (libc and libm only, as the FMI 2.0
    one)."""
    from .fmi3_states import fmi3_call_states_header

    sources = [MODELS_DIR / name for name in MODEL_FILES[spec.class_name].sources]
    with tempfile.TemporaryDirectory(prefix="softarm_native3_") as tmp:
        (Path(tmp) / "softarm_variables.h").write_text(header, encoding="ascii")
        (Path(tmp) / FMI3_CALL_STATES_HEADER).write_text(fmi3_call_states_header(), encoding="ascii")
        argv = [
            compiler,
            *CFLAGS,
            *(f"-D{name}={value}" for name, value in FMI3_DEFINITIONS.items()),
            f"-I{tmp}",
            f"-I{MODELS_DIR}",
            f"-I{fmi3_headers()}",
            "-Wl,-Bsymbolic",
            "-Wl,-z,defs",
            "-o",
            str(out),
            str(MODELS_DIR / FMI3_LAYER),
            str(MODELS_DIR / INSTANCE_SOURCE),
            *map(str, sources),
            "-lm",
        ]
        proc = subprocess.run(argv, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not out.is_file():
            raise BuildError(
                f"compiling the FMI 3.0 native {spec.class_name} failed ({' '.join(argv)}):\n{proc.stderr}"
            )


def build_native3_fmu(spec: FmuSpec, fmi2_fmu: Path, dest_dir: Path, compiler: str) -> Path:
    """Build the FMI 3.0 native FMU of one Python FMU class from its FMI 2.0 native FMU ``fmi2_fmu``
    (whose modelDescription.xml it converts, :func:`~fmus.fmi3_description.fmi3_model_description`)
    into ``dest_dir``; return its path."""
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
        binary = Path(tmp) / f"{identifier}.so"
        compile_model3(spec, header, compiler, binary)
        target = dest_dir / native3_fmu_name(spec.class_name)
        partial = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", description)
            archive.write(binary, f"binaries/{FMI3_PLATFORM}/{identifier}.so")
            # the sources and how to compile them (FMI 3.0 section 2.5.1.2): one folder, every #include by
            # file name; the FMI 3.0 headers are the importer's
            archive.writestr(
                "sources/buildDescription.xml", build_description(identifier, c_sources, FMI3_DEFINITIONS)
            )
            archive.writestr("sources/softarm_variables.h", header)
            archive.writestr(f"sources/{FMI3_CALL_STATES_HEADER}", fmi3_call_states_header())
            for name in (MODEL_HEADER, FMI3_LAYER_HEADER, *model.headers, *c_sources):
                archive.write(MODELS_DIR / name, f"sources/{name}")
        partial.replace(target)
    return target


def build_native(
    dest_dir: Path | None = None, models: tuple[str, ...] | None = None, fmi3: bool = True
) -> list[Path]:
    """Build the native FMUs (default: every softarm FMU) into ``dest_dir`` (default: the FMU folder):
    the FMI 2.0 ones (``SoftArmPlantNative.fmu`` ...) and, unless ``fmi3`` is false, the FMI 3.0 ones
    (``SoftArmPlantNative3.fmu`` ...), FMI 2.0 first.

    Raises
    ------
    NoCompilerError
        No C compiler (``$CC``, ``cc``, ``gcc``) on this machine; nothing is built.
    """
    compiler = c_compiler()
    if compiler is None:
        raise NoCompilerError(
            "no C compiler (cc, gcc or $CC) found: the native FMUs are compiled C; install gcc and run "
            "`softarm build --native` again (nothing was built)"
        )
    dest = default_fmu_dir() if dest_dir is None else dest_dir
    specs = [s for s in FMUS if models is None or s.class_name in models]
    fmi2 = [build_native_fmu(spec, dest, compiler) for spec in specs]
    if not fmi3:
        return fmi2
    return fmi2 + [
        build_native3_fmu(spec, path, dest, compiler) for spec, path in zip(specs, fmi2, strict=True)
    ]


def main(argv: list[str] | None = None) -> int:
    """Command line: build the native FMUs (``python -m softarm.fmus.native_build [--out DIR]``)."""
    description = "Build the native softarm FMUs (the models in C)."
    return build_command(build_native, "softarm build --native", description, argv)


if __name__ == "__main__":
    raise SystemExit(main())
