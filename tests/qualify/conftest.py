"""Negative controls for ``softarm qualify``: small C FMUs with one flaw each, and patched copies of ours."""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from collections.abc import Callable
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from softarm.fmus.build import default_fmu_dir, fmi_headers

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "flawed_fmu.c"
GUID = "{0c1d6d52-71f4-4a8e-9d1a-qualify-flawed}"
# name, causality, unit (value reference = position; matches flawed_fmu.c)
VARIABLES = (
    ("P1a", "input", "Pa"), ("P1b", "input", "Pa"), ("P2a", "input", "Pa"), ("P2b", "input", "Pa"),
    ("q1", "output", "rad"), ("q2", "output", "rad"), ("q1dot", "output", "rad/s"),
    ("q2dot", "output", "rad/s"), ("S1", "output", "N.m/rad"), ("S2", "output", "N.m/rad"),
)  # fmt: skip


_BASE_UNITS = {
    "Pa": {"kg": "1", "m": "-1", "s": "-2"},
    "rad": {"rad": "1"},
    "rad/s": {"rad": "1", "s": "-1"},
    "N.m/rad": {"kg": "1", "m": "2", "s": "-2", "rad": "-1"},
}


#: the flaws built with an FMU state (fmi2GetFMUstate/fmi2SetFMUstate), declared in the description
STATEFUL = frozenset({"NAN_OUTPUT"})


def _model_description(identifier: str, stateful: bool = False) -> bytes:
    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName=identifier, guid=GUID,
                      variableNamingConvention="flat", numberOfEventIndicators="0")  # fmt: skip
    ET.SubElement(
        root, "CoSimulation", modelIdentifier=identifier, canHandleVariableCommunicationStepSize="true",
        **({"canGetAndSetFMUstate": "true"} if stateful else {}),
    )  # fmt: skip
    units = ET.SubElement(root, "UnitDefinitions")
    for name, exponents in _BASE_UNITS.items():
        ET.SubElement(ET.SubElement(units, "Unit", name=name), "BaseUnit", exponents)
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="1.0", stepSize="0.001")
    variables = ET.SubElement(root, "ModelVariables")
    for vr, (name, causality, unit) in enumerate(VARIABLES):
        sv = ET.SubElement(variables, "ScalarVariable", name=name, valueReference=str(vr),
                           causality=causality, variability="continuous")  # fmt: skip
        ET.SubElement(sv, "Real", {"unit": unit, **({"start": "0.0"} if causality == "input" else {})})
    structure = ET.SubElement(root, "ModelStructure")
    for element in ("Outputs", "InitialUnknowns"):
        listed = ET.SubElement(structure, element)
        for vr, (_, causality, _) in enumerate(VARIABLES):
            if causality == "output":
                ET.SubElement(listed, "Unknown", index=str(vr + 1), dependencies="")
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def build_flawed(out_dir: Path, flaw: str | None) -> Path:
    """Compile ``flawed_fmu.c`` with ``-DFLAW_<flaw>`` (None: no flaw) into ``out_dir/<Name>.fmu``."""
    import fmpy

    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler")
    identifier = "Flawed" + "".join(p.capitalize() for p in (flaw or "none").split("_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    library = out_dir / f"{identifier}{fmpy.sharedLibraryExtension}"
    defines = [f"-DFLAW_{flaw}"] if flaw else []
    subprocess.run([compiler, "-shared", "-fPIC", "-O1", f"-I{fmi_headers()}", *defines,
                    "-DFMI2_FUNCTION_PREFIX=", "-o", str(library), str(SOURCE), "-lm"],
                   check=True, capture_output=True)  # fmt: skip
    fmu = out_dir / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", _model_description(identifier, flaw in STATEFUL))
        zf.write(library, f"binaries/{fmpy.platform}/{library.name}")
    return fmu


def patched_copy(source: Path, out: Path, edits: dict[str, tuple[str, str]]) -> Path:
    """A copy of one of our FMUs whose bundled source files ending in each key get ``old -> new``."""
    done = set()
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            for suffix, (old, new) in edits.items():
                if info.filename.endswith(suffix):
                    text = data.decode("utf-8")
                    assert old in text, f"{suffix}: the text to patch is not there any more"
                    data = text.replace(old, new).encode("utf-8")
                    done.add(suffix)
            dst.writestr(info, data)
    assert done == set(edits), f"not patched: {set(edits) - done}"
    return out


@pytest.fixture(scope="session")
def our_fmus() -> Path:
    """Our built FMUs (``softarm build``)."""
    folder = default_fmu_dir()
    if not (folder / "SoftArmPlant.fmu").is_file():
        from softarm.fmus.build import build_all

        build_all(folder)
    return folder


@pytest.fixture(scope="session")
def flawed() -> Callable[[Path, str | None], Path]:
    """:func:`build_flawed`, for the tests (conftest modules are not importable by name)."""
    return build_flawed


@pytest.fixture(scope="session")
def patched() -> Callable[[Path, Path, dict[str, tuple[str, str]]], Path]:
    """:func:`patched_copy`, for the tests."""
    return patched_copy
