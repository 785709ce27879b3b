"""The native FMUs' binaries hold the model in C: no libpython, no Py symbol, nothing but libc and libm;
and they run in a C host with an empty environment (no PATH, so no Python interpreter to be found)."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from softarm.fmus.native_build import MODEL_FILES

HOST_SOURCE = Path(__file__).resolve().parents[1] / "interop" / "fmu_host.c"
FMI_FUNCTIONS = 34  # every FMI 2.0 co-simulation entry point (fmi2Functions.h): 25 common, 9 of CS
ME_FUNCTIONS = 10  # and those of Model Exchange, for a model with continuous states (the plant)


def _binary(fmu: Path, dest: Path) -> Path:
    md = fmpy.read_model_description(str(fmu))
    fmpy.extract(str(fmu), str(dest))
    return dest / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"


@pytest.fixture(scope="module")
def tools(prerequisite) -> dict[str, str]:
    found = {name: shutil.which(name) for name in ("readelf", "nm")}
    for name, path in found.items():
        if path is None:
            prerequisite(name, "apt-get install binutils")
    return found


@pytest.mark.parametrize("model", ["SoftArmPlant", "SoftArmController", "TorquePulse"])
def test_the_binary_needs_libc_and_libm_only(
    model: str, native_fmus: dict[str, Path], tools: dict[str, str], tmp_path: Path
) -> None:
    binary = _binary(native_fmus[model], tmp_path)
    dynamic = subprocess.run(
        [tools["readelf"], "-d", str(binary)], capture_output=True, text=True, check=True
    )
    needed = {line.split("[")[1].rstrip("]") for line in dynamic.stdout.splitlines() if "(NEEDED)" in line}
    assert needed <= {"libc.so.6", "libm.so.6"}, needed
    undefined = subprocess.run(
        [tools["nm"], "-D", "--undefined-only", str(binary)], capture_output=True, text=True, check=True
    ).stdout.split()
    assert not [s for s in undefined if s.startswith("Py") or s.startswith("_Py")], undefined
    assert "dlopen" not in " ".join(undefined)  # nothing is loaded at run time either
    listing = subprocess.run(
        [tools["nm"], "-D", "--defined-only", str(binary)], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    functions = [line.split()[-1] for line in listing if line.split()[-2] in ("T", "t")]
    # the FMI functions and nothing else (the model's own functions are hidden)
    expected = FMI_FUNCTIONS + (ME_FUNCTIONS if model == "SoftArmPlant" else 0)
    assert len(functions) == expected and all(f.startswith("fmi2") for f in functions), functions
    with zipfile.ZipFile(native_fmus[model]) as archive:
        assert not [n for n in archive.namelist() if n.startswith("resources/")]  # no Python code inside


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory, prerequisite) -> Path:
    from softarm.fmus.build import c_compiler, fmi_headers

    compiler = c_compiler()
    if compiler is None:
        prerequisite("a C compiler", "apt-get install gcc")
    exe = tmp_path_factory.mktemp("host") / "fmu_host"
    argv = [compiler, "-std=c11", "-O2", f"-I{fmi_headers()}", "-o", str(exe), str(HOST_SOURCE), "-ldl"]
    subprocess.run(argv, check=True, capture_output=True, text=True)
    return exe


def test_the_closed_loop_runs_in_a_c_host_with_an_empty_environment(
    host: Path, native_fmus: dict[str, Path], run_both, tmp_path: Path
) -> None:
    steps = 200
    # the same loop through softarm's master with the pythonfmu FMUs; the host sets the scenario's
    # parameters as the master does (the arm starts on the trajectory, not at the FMU's rest start)
    system, python, _ = run_both("default", [f"experiment.stop={steps * 1e-3!r}"])
    infos = {}
    for name, model in (("controller", "SoftArmController"), ("plant", "SoftArmPlant")):
        fmu = native_fmus[model]
        md = fmpy.read_model_description(str(fmu))
        binary = _binary(fmu, tmp_path / name)
        infos[name] = (md, binary, {v.name: v.valueReference for v in md.modelVariables})
    lines = [f"experiment\t0.0\t0.001\t{steps}"]
    for name, (md, binary, _) in infos.items():
        uri = (binary.parents[2] / "resources").as_uri()
        lines.append(f"fmu\t{name}\t{md.coSimulation.modelIdentifier}\t{md.guid}\t{binary}\t{uri}")
    vr_p, vr_c = infos["plant"][2], infos["controller"][2]
    for out in ("q1", "q2", "q1dot", "q2dot", "S1", "S2"):
        lines.append(f"connect\tplant\t{vr_p[out]}\tcontroller\t{vr_c[out]}")
    for out in ("P1a", "P1b", "P2a", "P2b"):
        lines.append(f"connect\tcontroller\t{vr_c[out]}\tplant\t{vr_p[out]}")
    for comp in system.components:
        for name, value in comp.parameters.items():
            assert isinstance(value, float), (comp.name, name, value)  # the default study's are Real
            lines.append(f"real\t{comp.name}\t{infos[comp.name][2][name]}\t{value!r}")
    lines.append("order\tcontroller\tplant")
    lines += [f"output\tplant\t{vr_p[n]}\tplant.{n}" for n in ("q1", "q2")]
    lines.append(f"output\tcontroller\t{vr_c['P1a']}\tcontroller.P1a")
    plan = tmp_path / "plan.txt"
    plan.write_text("\n".join(lines) + "\n", encoding="utf-8")
    out = tmp_path / "out.csv"
    proc = subprocess.run(
        [str(host), str(plan), str(out)], env={}, capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    for j, name in enumerate(("plant.q1", "plant.q2"), start=1):
        # %.17g in the host's CSV round-trips: the SPEC's 1e-12 rad
        assert np.allclose(data[:, j], np.asarray(python[name], float), rtol=0.0, atol=1e-12), name
    # the host reads the controller before its doStep at t_k (P_k-1); the master records P_k
    p1a = np.asarray(python["controller.P1a"], float)
    assert np.allclose(data[1:, 3], p1a[:-1], rtol=1e-9, atol=0.0)  # the SPEC's 1e-9 relative in P


@pytest.mark.parametrize("model", ["SoftArmPlant", "SoftArmController", "TorquePulse"])
def test_the_interface_is_the_pythonfmu_fmus(model: str, native_fmus: dict[str, Path], fmu_dir: Path) -> None:
    from xml.etree import ElementTree as ET

    def description(path: Path) -> ET.Element:
        with zipfile.ZipFile(path) as archive:
            root = ET.fromstring(archive.read("modelDescription.xml"))
        for element in root.iter():  # the layout is no part of the comparison
            element.tail = None
            element.text = (element.text or "").strip() or None
        return root

    python, native = description(fmu_dir / f"{model}.fmu"), description(native_fmus[model])
    states = MODEL_FILES[model].states
    if states:  # Model Exchange adds the states' derivatives, their units and the structure of both
        variables = native.find("ModelVariables")
        added = list(variables)[len(python.find("ModelVariables")) :]
        assert [v.get("name") for v in added] == [f"der({s})" for s in states]
        for v in added:
            variables.remove(v)
        units = native.find("UnitDefinitions")
        for unit in [
            u for u in units if u.get("name") not in {p.get("name") for p in python.find("UnitDefinitions")}
        ]:
            units.remove(unit)
        outputs = [u.get("index") for u in native.find("ModelStructure/Outputs")]
        assert outputs == [u.get("index") for u in python.find("ModelStructure/Outputs")]
        tags = ("ModelVariables", "UnitDefinitions", "DefaultExperiment", "LogCategories")
    else:
        tags = ("ModelVariables", "ModelStructure", "UnitDefinitions", "DefaultExperiment", "LogCategories")
    # variables (names, value references, types, units, start values), structure, units, experiment
    for tag in tags:
        assert ET.tostring(python.find(tag)) == ET.tostring(native.find(tag)), tag
    assert native.get("modelName") == python.get("modelName") == model
    assert native.get("guid") != python.get("guid")
    cosim_python, cosim_native = python.find("CoSimulation").attrib, native.find("CoSimulation").attrib
    assert (
        cosim_native.pop("modelIdentifier") == f"{model}Native"
        and cosim_python.pop("modelIdentifier") == model
    )
    if states:  # and exact directional derivatives
        assert cosim_native.pop("providesDirectionalDerivative") == "true"
    assert cosim_native == cosim_python  # the same capability flags
