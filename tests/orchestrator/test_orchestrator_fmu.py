"""FMUSlave: refusal of unsupported FMUs (no binaries needed) and one run with a tiny pythonfmu FMU."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from softarm.fmus.unload_fix import patch_unload_hook
from softarm.orchestrator.errors import FMULoadError, SimulationError
from softarm.orchestrator.master import simulate
from softarm.orchestrator.slaves import FMUSlave, FunctionSlave
from softarm.orchestrator.system import system_from_dict

ECHO = """
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class Echo(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.gain = 2.0
        self.count = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Integer("count", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))

    def do_step(self, current_time, step_size):
        if self.u > 100:
            # log and return False (fmi2Discard): an exception raised into pythonfmu 0.7 corrupts the
            # host's heap (seen as later segfaults in Python's garbage collector)
            self.log(f"u too large: {self.u}", Fmi2Status.error)
            return False
        self.y = self.gain * self.u
        self.count += 1
        return True
"""


def _fake_fmu(path: Path, version: str, body: str) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(
            "modelDescription.xml",
            f'<fmiModelDescription fmiVersion="{version}" modelName="m">'
            f"{body}<ModelVariables/></fmiModelDescription>",
        )
    return path


@pytest.mark.parametrize(
    ("version", "body", "message"),
    [
        ("1.0", "", "is an FMI 1.0 FMU (model exchange)"),
        ("3.0", '<CoSimulation modelIdentifier="m"/>', "is an FMI 3.0 FMU (co-simulation)"),
        ("2.0", '<ModelExchange modelIdentifier="m"/>', "is an FMI 2.0 FMU (model exchange)"),
    ],
)
def test_unsupported_fmus_are_refused_with_file_and_kind(tmp_path, version, body, message):
    path = _fake_fmu(tmp_path / "m.fmu", version, body)
    with pytest.raises(FMULoadError, match=r"FMI 2\.0 co-simulation FMUs only") as info:
        FMUSlave(path, "m")
    assert str(path) in str(info.value) and message in str(info.value)


def test_missing_or_broken_file(tmp_path):
    with pytest.raises(FMULoadError, match="no such file"):
        FMUSlave(tmp_path / "nope.fmu", "m")
    (tmp_path / "x.fmu").write_text("not a zip")
    with pytest.raises(FMULoadError, match="not a readable FMU"):
        FMUSlave(tmp_path / "x.fmu", "m")


@pytest.fixture(scope="module")
def echo_fmus(tmp_path_factory) -> tuple[Path, Path]:
    """(as built by pythonfmu, post-processed with InitialUnknowns, units and dependencies).

    Both get the build's exit-time repair of the pythonfmu binary (fmus.unload_fix): without it the
    test session itself may abort at exit ("corrupted double-linked list").
    """
    root = tmp_path_factory.mktemp("echo")
    (root / "echo_fmu.py").write_text(ECHO)
    subprocess.run(
        [sys.executable, "-m", "pythonfmu", "build", "-f", "echo_fmu.py", "-d", "out"],
        cwd=root,
        check=True,
        capture_output=True,
    )
    built = root / "out" / "Echo.fmu"
    raw, fixed = root / "EchoRaw.fmu", root / "EchoFixed.fmu"
    for dest, post_process in ((raw, False), (fixed, True)):
        with zipfile.ZipFile(built) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                data = src.read(item.filename)
                if item.filename == "modelDescription.xml" and post_process:
                    data = _post_process(data)
                elif item.filename.startswith("binaries/linux64/"):
                    data, _ = patch_unload_hook(data, item.filename)
                dst.writestr(item, data)
    return raw, fixed


def _post_process(xml: bytes) -> bytes:
    """What our build step does to pythonfmu's XML: InitialUnknowns, dependencies, a unit."""
    root = ET.fromstring(xml)
    units = ET.Element("UnitDefinitions")
    ET.SubElement(units, "Unit", name="m")
    root.insert(list(root).index(root.find("LogCategories")), units)
    variables = root.find("ModelVariables")
    index = {v.get("name"): str(i) for i, v in enumerate(variables, start=1)}
    variables[int(index["u"]) - 1][0].set("unit", "m")
    structure = root.find("ModelStructure")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for unknown in structure.find("Outputs"):
        unknown.set("dependencies", index["u"])
        ET.SubElement(initial, "Unknown", index=unknown.get("index"))
    return ET.tostring(root, xml_declaration=True, encoding="UTF-8")


def _system(fmu: Path) -> object:
    return system_from_dict(
        {
            "experiment": {"stop": 1.0, "step": 0.125},
            "components": {"src": {}, "echo": {"fmu": str(fmu), "parameters": {"gain": 3}}},
            "connections": ["src.x -> echo.u"],
        }
    )


def _source(jump_at: float = 10.0) -> FunctionSlave:
    return FunctionSlave(
        "src",
        outputs={"x": 0.0},
        feedthrough=False,
        step=lambda t, h, i: {"x": 1000.0 if t + h > jump_at else t + h},
    )


def test_validation_problems_are_reported(echo_fmus):
    raw, _ = echo_fmus
    with pytest.raises(FMULoadError, match="InitialUnknowns does not contain the expected set"):
        FMUSlave(raw, "echo")


def test_run_with_a_real_fmu(echo_fmus):
    _, fmu = echo_fmus
    slave = FMUSlave(fmu, "echo")
    assert slave.variables["u"].unit == "m" and slave.variables["y"].depends_on == ("u",)
    res = simulate(_system(fmu), {"src": _source()})
    t = np.arange(9) * 0.125
    # src is recorded at t_k; echo (feedthrough) after its doStep at t_k: y_k = 3 u_k, dyadic -> exact
    np.testing.assert_array_equal(res["src.x"], t)
    np.testing.assert_array_equal(res["echo.y"], 3 * t)
    np.testing.assert_array_equal(res["echo.count"], np.arange(1, 10))  # Integer output, after its doStep
    assert res.units == ("s", None, "m", None, None)


def test_fmu_exception_is_reported_with_its_log(echo_fmus):
    _, fmu = echo_fmus
    with pytest.raises(SimulationError) as info:
        simulate(_system(fmu), {"src": _source(jump_at=0.5)})
    err = info.value
    assert err.instance == "echo" and err.call == "doStep" and err.time == 0.625  # x(t_5) = 1000: t_5 exact
    assert "fmi2DoStep returned status" in str(err) and "u too large: 1000.0" in str(err)
    np.testing.assert_array_equal(err.result.time, np.arange(5) * 0.125)  # rows before t_5, exact
