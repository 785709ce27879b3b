"""Every binary a pythonfmu FMU carries is one the build produced and the tests run: Linux x86-64 only.
(The native FMUs carry linux64, win64 and aarch64-linux binaries: ``tests/native/platforms/``.)"""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import pytest
from softarm.fmus.build import c_compiler, compile_python_host


@pytest.fixture(scope="module")
def pulse_fmu(fmu_dir: Path) -> Path:
    from softarm.fmus.build import build_fmu, fmu_spec

    return build_fmu(fmu_spec("TorquePulse"), fmu_dir)


@pytest.mark.parametrize("name", ["plant_fmu", "controller_fmu", "pulse_fmu"])
def test_only_the_linux64_binary_the_build_compiled(name: str, request) -> None:
    path: Path = request.getfixturevalue(name)
    with zipfile.ZipFile(path) as archive:
        binaries = sorted(n for n in archive.namelist() if n.startswith("binaries/") and not n.endswith("/"))
        xml = archive.read("modelDescription.xml")
        root = ET.fromstring(xml)
        identifier = root.find("CoSimulation").get("modelIdentifier")
        # one platform, one file: pythonfmu's win64 DLL (never built nor run here) is not shipped
        assert binaries == [f"binaries/linux64/{identifier}.so"]
        assert fmpy.supported_platforms(str(path)) == ["linux64"]
        shipped = archive.read(binaries[0])
    compiler = c_compiler()
    if compiler is None:
        pytest.skip("no C compiler: the FMU carries pythonfmu's repaired Linux binary (build warns)")
    # the very binary this build compiles from fmus/c/python_host/ (the compile is deterministic),
    # the one every FMU test in this session loads through fmpy
    assert shipped == compile_python_host(identifier, root.get("guid"), compiler)


def test_the_shipped_binary_runs_in_this_session(plant_fmu: Path) -> None:
    # the platform listed is the one exercised: fmpy loads binaries/linux64 and runs a step
    result = fmpy.simulate_fmu(str(plant_fmu), stop_time=0.01, output_interval=1e-3)
    assert result["time"][-1] == pytest.approx(0.01, abs=1e-12)  # fmpy's grid n*h: rounding only
