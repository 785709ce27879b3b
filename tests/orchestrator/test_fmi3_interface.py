"""The reader on FMI 3.0 descriptions: the same records as fmpy's reading of the same file, the types the
master exchanges mapped onto its own, the clocks read, and what the FMI 3.0 slave refuses, said by name.

The descriptions are written here (no binary is needed to read one or to refuse one); the runs of real
FMI 3.0 FMUs are in tests/native/test_fmi3_master.py.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from softarm.orchestrator.errors import FMULoadError, WiringError
from softarm.orchestrator.fmi3 import FMI3Slave, PeriodicClock
from softarm.orchestrator.interface import fmu_interface
from softarm.orchestrator.loader import fmu_slave
from softarm.orchestrator.slaves import FunctionSlave
from softarm.orchestrator.system import system_from_dict
from softarm.orchestrator.wiring import resolve

#: FMI 3.0 type -> the master's type (the others keep their FMI 3.0 name)
MASTER_TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String"}

DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="sampler" instantiationToken="{{3f7a0c2e-fmi3-test}}"
    description="a sampled gain" generationTool="hand">
  <CoSimulation modelIdentifier="sampler" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUState="true" hasEventMode="{event}" providesDirectionalDerivatives="false"/>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <Float64Type name="Pressure" quantity="Pressure" unit="Pa" min="0" max="6e5"/>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="1" stepSize="0.001"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Clock name="tick" valueReference="9" causality="input" intervalVariability="{clock}"
        intervalDecimal="0.001"{shift}/>
    <Float64 name="q" valueReference="1" causality="input" start="0.25" unit="rad"/>
    <Float64 name="P" valueReference="2" causality="output" declaredType="Pressure" clocks="9"
        variability="discrete"/>
    <Float64 name="gain" valueReference="3" causality="parameter" variability="fixed" start="2"/>
    <Int32 name="n" valueReference="4" causality="output" clocks="9"/>
    <Boolean name="on" valueReference="5" causality="parameter" variability="fixed" start="true"/>
    <String name="label" valueReference="6" causality="parameter" variability="fixed">
      <Start value="arm"/>
    </String>
    <Float32 name="f32" valueReference="7" causality="output"/>
    <Float64 name="v" valueReference="8" causality="output">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="x" valueReference="10" causality="output"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies="1 9 3" dependenciesKind="dependent dependent fixed"/>
    <Output valueReference="4" dependencies="9"/>
    <Output valueReference="7"/>
    <Output valueReference="8" dependencies=""/>
    <Output valueReference="10" dependencies=""/>
    <InitialUnknown valueReference="2"/>
  </ModelStructure>
</fmiModelDescription>
"""


def write_fmu(path: Path, *, event: str = "true", clock: str = "constant", shift: str = "") -> Path:
    """An FMU holding only the description (enough to read it and to be refused)."""
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml", DESCRIPTION.format(event=event, clock=clock, shift=shift))
    return path


@pytest.fixture
def sampler(tmp_path: Path) -> Path:
    return write_fmu(tmp_path / "sampler.fmu")


def test_the_reading_equals_fmpys(sampler: Path) -> None:
    """Names, value references, causalities, variabilities (FMI 3.0's defaults filled in), starts and the
    Output dependencies (value references resolved to names) as fmpy reads them; the types mapped."""
    from fmpy import read_model_description

    mine, theirs = fmu_interface(sampler), read_model_description(str(sampler), validate=False)
    assert (mine.fmi_version, mine.guid, mine.model_name, mine.fmi3) == (
        "3.0",
        theirs.instantiationToken,
        theirs.modelName,
        True,
    )
    assert list(mine.variables) == [v.name for v in theirs.modelVariables]
    for v in theirs.modelVariables:
        got = mine.variables[v.name]
        expected_type = f"{v.type} array" if v.dimensions else MASTER_TYPES.get(v.type, v.type)
        assert (got.value_reference, got.causality, got.variability, got.fmi_type, got.type) == (
            v.valueReference,
            v.causality,
            v.variability,
            v.type,
            expected_type,
        ), v.name
        assert got.start == v.start, v.name
    assert [(u.name, u.dependencies) for u in mine.outputs] == [
        (u.variable.name, None if u.dependencies is None else tuple(d.name for d in u.dependencies))
        for u in theirs.outputs
    ]
    assert [u.name for u in mine.initial_unknowns] == [u.variable.name for u in theirs.initialUnknowns]
    assert mine.co_simulation.has_event_mode and mine.co_simulation.can_get_and_set_fmu_state
    assert mine.declared(mine.variables["P"], "unit") == "Pa"  # through its declared type
    assert mine.variables["P"].clocks == (9,) and mine.variables["q"].clocks == ()


def test_the_clock_is_read(tmp_path: Path) -> None:
    clock = fmu_interface(write_fmu(tmp_path / "a.fmu", shift=' shiftDecimal="0.0005"')).clocks["tick"]
    assert (clock.value_reference, clock.causality, clock.interval_variability) == (9, "input", "constant")
    assert (clock.interval, clock.shift, clock.periodic) == (0.001, 0.0005, True)  # parsed, no arithmetic


def test_the_slave_leaves_the_clock_out_of_its_variables_and_dependencies(sampler: Path) -> None:
    slave = FMI3Slave(sampler, "s", validate=False)
    assert "tick" not in slave.variables and slave.event_mode
    assert slave.variables["P"].depends_on == ("q", "gain")  # the clock is no input the master connects
    assert slave.variables["n"].depends_on == ()
    assert slave.periodic_clocks == (PeriodicClock("tick", 9, 0.001, 0.0),)
    assert slave.clocks_of == {"P": (9,), "n": (9,)}
    assert slave.variables["P"].unit == "Pa" and slave.variables["P"].base_unit[:3] == (1.0, -1.0, -2.0)
    assert isinstance(fmu_slave(sampler, "s", validate=False), FMI3Slave)


@pytest.mark.parametrize("clock", ["triggered", "countdown", "changing", "tunable", "fixed"])
def test_a_clock_the_master_cannot_activate_is_refused_by_name(tmp_path: Path, clock: str) -> None:
    path = write_fmu(tmp_path / "c.fmu", clock=clock)
    with pytest.raises(FMULoadError, match=rf"tick \(input, intervalVariability={clock}\)"):
        FMI3Slave(path, "s", validate=False)
    plain = FMI3Slave(path, "s", validate=False, event_mode=False)  # plain co-simulation: the FMU's affair
    assert plain.periodic_clocks == () and not plain.event_mode


def test_event_mode_needs_has_event_mode(tmp_path: Path) -> None:
    path = write_fmu(tmp_path / "e.fmu", event="false")
    with pytest.raises(FMULoadError, match='hasEventMode="false"'):
        FMI3Slave(path, "s", validate=False)


def test_an_fmi2_slave_and_other_versions(tmp_path: Path, sampler: Path) -> None:
    from softarm.orchestrator.slaves import FMUSlave

    with pytest.raises(FMULoadError, match=r"FMUSlave runs FMI 2\.0 co-simulation FMUs only"):
        FMUSlave(sampler, "s", validate=False)
    old = tmp_path / "old.fmu"
    with zipfile.ZipFile(old, "w") as archive:
        archive.writestr(
            "modelDescription.xml",
            '<fmiModelDescription fmiVersion="2.0" modelName="m"><ModelExchange modelIdentifier="m"/>'
            "<ModelVariables/></fmiModelDescription>",
        )
    with pytest.raises(FMULoadError, match=r"FMI 2\.0 FMU \(model exchange\)"):
        FMI3Slave(old, "s", validate=False)


def _system(sampler: Path, target: str) -> dict:
    return {
        "experiment": {"stop": 0.01, "step": 0.001},
        "components": {"dut": {"fmu": str(sampler)}, "probe": {}},
        "connections": [f"dut.{target} -> probe.u"],
        "record": {"variables": ["probe.u"]},
    }


@pytest.mark.parametrize(("variable", "named"), [("f32", "Float32"), ("v", "Float64 array")])
def test_a_type_the_master_does_not_exchange_is_refused_by_its_fmi3_name(
    sampler: Path, variable: str, named: str
) -> None:
    slaves = {
        "dut": FMI3Slave(sampler, "dut", validate=False),
        "probe": FunctionSlave("probe", {}, lambda t, h, u: {}, inputs={"u": 0.0}),
    }
    with pytest.raises(WiringError, match=f"{named} variables cannot be exchanged"):
        resolve(system_from_dict(_system(sampler, variable)), slaves)
    with pytest.raises(FMULoadError, match=f"{variable} is a {named} variable"):
        slaves["dut"].bind((), (variable,))
