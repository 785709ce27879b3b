"""Build ``ArmSim.fmu``, the worked example's plant from "another tool": ``python build.py [OUT_DIR]``.

Compiles ``armsim.c`` with the machine's C compiler (``cc``, or ``$CC``) against fmpy's bundled FMI 2.0
headers and zips it with its model description. Its interface, as another tool would declare it::

    inputs   p_shoulder_flexor, p_shoulder_extensor, p_elbow_flexor, p_elbow_extensor   [bar]
    outputs  shoulder_angle [deg], elbow_angle_cw [deg, clockwise],
             shoulder_speed [deg/s], elbow_speed_cw [deg/s, clockwise],
             shoulder_stiffness, elbow_stiffness [N.m/deg]

``scenario.toml`` beside this file wires it to our controller through renames, unit conversions and a
``factor = -1`` on the two clockwise signals.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

__all__ = ["GUID", "MODEL_IDENTIFIER", "VARIABLES", "build_armsim", "model_description"]

HERE = Path(__file__).resolve().parent
MODEL_IDENTIFIER = "ArmSim"
GUID = "{5b0f7d0e-2c1a-4a7e-9a51-armsim-000013}"  # must equal GUID in armsim.c
# name, causality, unit, description (value reference = position)
VARIABLES = (
    ("p_shoulder_flexor", "input", "bar", "gauge pressure, shoulder flexor (counter-clockwise agonist)"),
    ("p_shoulder_extensor", "input", "bar", "gauge pressure, shoulder extensor"),
    ("p_elbow_flexor", "input", "bar", "gauge pressure, elbow flexor (counter-clockwise agonist)"),
    ("p_elbow_extensor", "input", "bar", "gauge pressure, elbow extensor"),
    ("shoulder_angle", "output", "deg", "shoulder angle from the horizontal, counter-clockwise"),
    ("elbow_angle_cw", "output", "deg", "elbow angle relative to the upper arm, counted clockwise"),
    ("shoulder_speed", "output", "deg/s", "shoulder angular velocity, counter-clockwise"),
    ("elbow_speed_cw", "output", "deg/s", "elbow angular velocity, clockwise"),
    ("shoulder_stiffness", "output", "N.m/deg", "passive shoulder stiffness at the held pressures"),
    ("elbow_stiffness", "output", "N.m/deg", "passive elbow stiffness at the held pressures"),
)
DEG = 0.017453292519943295
# FMI 2.0 BaseUnit of each unit: exponents and factor (value in SI = factor * value)
UNITS = {
    "bar": ({"kg": "1", "m": "-1", "s": "-2"}, "100000.0"),
    "deg": ({"rad": "1"}, repr(DEG)),
    "deg/s": ({"s": "-1", "rad": "1"}, repr(DEG)),
    "N.m/deg": ({"kg": "1", "m": "2", "s": "-2", "rad": "-1"}, repr(1 / DEG)),
}


def model_description() -> bytes:
    """The FMI 2.0 modelDescription.xml (co-simulation; outputs with no direct feedthrough)."""
    root = ET.Element(
        "fmiModelDescription",
        fmiVersion="2.0",
        modelName=MODEL_IDENTIFIER,
        guid=GUID,
        generationTool="hand-written C (softarm worked example)",
        variableNamingConvention="flat",
        numberOfEventIndicators="0",
    )
    ET.SubElement(
        root,
        "CoSimulation",
        modelIdentifier=MODEL_IDENTIFIER,
        canHandleVariableCommunicationStepSize="true",
        canNotUseMemoryManagementFunctions="true",
    )
    units = ET.SubElement(root, "UnitDefinitions")
    for name, (exponents, factor) in UNITS.items():
        ET.SubElement(ET.SubElement(units, "Unit", name=name), "BaseUnit", {**exponents, "factor": factor})
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="40.0", stepSize="0.001")
    variables = ET.SubElement(root, "ModelVariables")
    for vr, (name, causality, unit, description) in enumerate(VARIABLES):
        sv = ET.SubElement(
            variables,
            "ScalarVariable",
            name=name,
            valueReference=str(vr),
            causality=causality,
            variability="continuous",
            description=description,
        )
        real = ET.SubElement(sv, "Real", unit=unit)
        if causality == "input":
            real.set("start", "0.0")
        else:
            sv.set("initial", "calculated")
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for index, (name, causality, _, _) in enumerate(VARIABLES, start=1):
        if causality == "output":
            ET.SubElement(outputs, "Unknown", index=str(index), dependencies="")
            # before the first step the stiffness follows its joint's pressure inputs (1-2 or 3-4)
            initial_deps = {"shoulder_stiffness": "1 2", "elbow_stiffness": "3 4"}.get(name, "")
            ET.SubElement(initial, "Unknown", index=str(index), dependencies=initial_deps)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_armsim(out_dir: str | Path) -> Path:
    """Compile and package ``ArmSim.fmu`` into ``out_dir``; return its path."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler found (cc or gcc; or set CC)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="armsim_") as tmp:
        lib = Path(tmp) / f"{MODEL_IDENTIFIER}.so"
        subprocess.run(
            [compiler, "-std=c99", "-O2", "-shared", "-fPIC", "-Wall", "-Werror", "-I", str(headers),
             "-o", str(lib), str(HERE / "armsim.c"), "-lm"],
            check=True,
        )  # fmt: skip
        fmu = out / f"{MODEL_IDENTIFIER}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("modelDescription.xml", model_description())
            archive.write(lib, f"binaries/linux64/{MODEL_IDENTIFIER}.so")
    return fmu


if __name__ == "__main__":
    print(build_armsim(sys.argv[1] if len(sys.argv) > 1 else HERE))
