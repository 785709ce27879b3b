"""The master with an FMI 3.0 member on a periodic clock: a small sampler FMU (``fmi3_sampler.c``, built
here) whose clocked output sums its clocked input at each activation of its clock.

The source gives ``u = k`` at ``t_k``: integers, so every sum is exact and the expected values are
computed here in closed form (no tolerance). The sampler refuses (fmi3Error) a step over an activation
or over its announced time event, and clocked reads while its clock is inactive, so a run that
completes made the calls FMI 3.0 asks for. With Event Mode off the FMU makes the same activations inside
``fmi3DoStep``: both runs give the same numbers.
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from softarm.fmus.build import fmi_headers
from softarm.orchestrator.fmi3 import FMI3Slave
from softarm.orchestrator.loader import fmu_slave
from softarm.orchestrator.master import simulate
from softarm.orchestrator.slaves import FunctionSlave
from softarm.orchestrator.system import system_from_dict
from softarm.orchestrator.toolchain import c_compiler

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "fmi3_sampler.c"

DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Sampler" instantiationToken="{{sampler-fmi3-test}}"
    generationTool="softarm tests">
  <CoSimulation modelIdentifier="{identifier}" canHandleVariableCommunicationStepSize="true"
      hasEventMode="true"/>
  <TypeDefinitions>
    <EnumerationType name="Gain">
      <Item name="one" value="1"/><Item name="two" value="2"/><Item name="three" value="3"/>
    </EnumerationType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="0.01" stepSize="{interval}"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Clock name="tick" valueReference="9" causality="input" intervalVariability="constant"
        intervalDecimal="{interval}" shiftDecimal="{shift}"/>
    <Float64 name="u" valueReference="1" causality="input" variability="discrete" clocks="9" start="0"/>
    <Float64 name="y" valueReference="2" causality="output" variability="discrete" clocks="9"/>
    <Int32 name="n" valueReference="4" causality="output" clocks="9"/>
    <Float64 name="x" valueReference="10" causality="output"/>
    <Float64 name="w" valueReference="11" causality="input" start="0"/>
    <Int32 name="hits" valueReference="12" causality="output"/>
    <Float64 name="t_event" valueReference="13" causality="parameter" variability="fixed" start="-1"/>
    <Int32 name="events" valueReference="14" causality="output"/>
    <Boolean name="odd" valueReference="15" causality="output"/>
    <Enumeration name="gain" declaredType="Gain" valueReference="16" causality="input" start="1"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2" dependencies="1 9"/>
    <Output valueReference="4" dependencies="9"/>
    <Output valueReference="10" dependencies=""/>
    <Output valueReference="12" dependencies=""/>
    <Output valueReference="14" dependencies=""/>
    <Output valueReference="15" dependencies=""/>
    <InitialUnknown valueReference="10"/>
    <InitialUnknown valueReference="12"/>
    <InitialUnknown valueReference="14"/>
    <InitialUnknown valueReference="15"/>
  </ModelStructure>
</fmiModelDescription>
"""


def build_sampler(folder: Path, interval: float = 1e-3, shift: float = 0.0) -> Path:
    """The sampler FMU with its clock's interval and shift [s] (compiled into it and declared)."""
    import fmpy

    compiler = c_compiler()
    if compiler is None:
        pytest.fail("no C compiler (cc, gcc or $CC): the FMI 3.0 test FMU cannot be built")
    identifier = f"Sampler{abs(hash((interval, shift))) % 10**8}"
    folder.mkdir(parents=True, exist_ok=True)
    library = folder / f"{identifier}{fmpy.sharedLibraryExtension}"
    subprocess.run(
        [compiler, "-std=c11", "-shared", "-fPIC", "-O1", f"-I{fmi_headers()}",
         f"-DSAMPLER_INTERVAL={interval!r}", f"-DSAMPLER_SHIFT={shift!r}", "-o", str(library), str(SOURCE),
         "-lm"],
        check=True, capture_output=True,
    )  # fmt: skip
    fmu = folder / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as archive:
        text = DESCRIPTION.format(identifier=identifier, interval=repr(interval), shift=repr(shift))
        archive.writestr("modelDescription.xml", text)
        archive.write(library, f"binaries/{fmpy.platform_tuple}/{library.name}")
    return fmu


@pytest.fixture(scope="module")
def sampler(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_sampler(tmp_path_factory.mktemp("sampler"))


def source() -> FunctionSlave:
    """``s = k`` at ``t_k = k * 1 ms`` (its output after the step that ends there)."""

    def step(t: float, h: float, u: object) -> dict[str, float]:
        return {"s": float(round((t + h) / 1e-3))}

    return FunctionSlave("src", {"s": 0.0}, step, feedthrough=False)


def run(fmu: Path, step: float, *, stop: float = 0.01, event_mode: bool | None = None, **parameters: float):
    data = {
        "experiment": {"stop": stop, "step": step},
        "components": {"dut": {"fmu": str(fmu), "parameters": parameters}, "src": {}},
        "connections": ["src.s -> dut.u"],
        "record": {"variables": ["dut.y", "dut.n", "dut.x", "dut.hits", "dut.events", "src.s"]},
    }
    dut = FMI3Slave(fmu, "dut", event_mode=event_mode)
    return simulate(system_from_dict(data), {"dut": dut, "src": source()})


def test_the_fmu_is_valid_and_taken_as_fmi3(sampler: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(sampler)) == []
    slave = fmu_slave(sampler, "dut")
    assert isinstance(slave, FMI3Slave) and slave.event_mode  # it declares a clock


@pytest.mark.parametrize("event_mode", [None, False])
def test_an_activation_at_every_communication_point(sampler: Path, event_mode: bool | None) -> None:
    """Clock interval = step: the sampler is stepped after its source's outputs at t_k (it depends on
    them), so row k holds y_k = 0 + 1 + ... + k and n_k = k + 1."""
    r = run(sampler, 1e-3, event_mode=event_mode)
    k = np.arange(len(r.data)) * 1.0
    assert np.array_equal(r["time"], k * 1e-3)  # t_k = k * h exactly
    assert np.array_equal(r["src.s"], k)
    assert np.array_equal(r["dut.y"], k * (k + 1) / 2)  # exact: sums of small integers
    assert np.array_equal(r["dut.n"], k + 1)
    # with Event Mode one per communication point (the first begins at the end of initialisation)
    assert np.array_equal(r["dut.events"], (k + 1) if event_mode is None else 0 * k)


def test_two_activations_per_step_hold_the_inputs(tmp_path: Path, sampler: Path) -> None:
    """Step 2 ms, clock 1 ms: both activations of a step see its input (held), in Event Mode as without
    it: y gains 2 k per step, n 2."""
    with_events, plain = run(sampler, 2e-3), run(sampler, 2e-3, event_mode=False)
    k = np.arange(len(with_events.data)) * 1.0
    s = 2 * k  # the source's value at t_k = 2 k ms
    assert np.array_equal(with_events["src.s"], s)
    assert np.array_equal(with_events["dut.y"], 2 * np.cumsum(s))
    assert np.array_equal(with_events["dut.n"], 2 * (k + 1))
    assert np.array_equal(with_events["dut.x"], plain["dut.x"])  # the time reached, each step
    for column in ("dut.y", "dut.n"):
        assert np.array_equal(with_events[column], plain[column]), column
    assert np.array_equal(with_events["dut.events"], 2 * (k + 1))  # one per activation


def test_a_shifted_clock_activates_inside_the_steps(tmp_path: Path) -> None:
    """Shift 0.5 ms: activation j at (j + 0.5) ms, inside step j, with the input of t_j."""
    fmu = build_sampler(tmp_path / "shifted", shift=5e-4)
    with_events, plain = run(fmu, 1e-3), run(fmu, 1e-3, event_mode=False)
    k = np.arange(len(with_events.data)) * 1.0
    assert np.array_equal(with_events["dut.y"], k * (k + 1) / 2)
    assert np.array_equal(with_events["dut.n"], k + 1)
    for column in ("dut.y", "dut.n", "dut.x"):
        assert np.array_equal(with_events[column], plain[column]), column


def test_an_announced_time_event_is_not_stepped_over(sampler: Path) -> None:
    """nextEventTime 2.5 ms (inside step 2): the step is cut there; the event counts once, from step 2."""
    r = run(sampler, 1e-3, t_event=2.5e-3)
    assert r.status == "ok"
    assert np.array_equal(r["dut.hits"], (np.arange(len(r.data)) >= 2).astype(float))
    plain = run(sampler, 1e-3, event_mode=False, t_event=2.5e-3)
    assert np.array_equal(r["dut.hits"], plain["dut.hits"])


def test_an_fmi3_member_beside_function_slaves_takes_the_generic_stepper(sampler: Path) -> None:
    """No bare calls are offered for an FMI 3.0 slave: the master's choice falls back to its generic
    stepper (the system above completes with it; here the choice itself)."""
    from softarm.orchestrator.plan import build_plan
    from softarm.orchestrator.stepping import GenericStepper, choose_stepper
    from softarm.orchestrator.wiring import resolve

    data = {
        "experiment": {"stop": 0.01, "step": 1e-3},
        "components": {"dut": {"fmu": str(sampler)}, "src": {}},
        "connections": ["src.s -> dut.u"],
    }
    system = system_from_dict(data)
    slaves = {"dut": FMI3Slave(sampler, "dut"), "src": source()}
    plan = build_plan(system, resolve(system, slaves), slaves)
    generic = GenericStepper(plan)
    assert choose_stepper(plan, generic) is generic


def test_qualifys_fmi3_cases_on_the_sampler(sampler: Path, tmp_path: Path) -> None:
    """The fmi level's FMI 3.0 cases, each in its own process: Event Mode at the activations equals
    plain co-simulation; the refusals the sampler makes are seen; its NaN passed on to y is a FAIL."""
    from softarm.orchestrator.study.qualify import levels as lv
    from softarm.orchestrator.study.qualify.checks import parse_tolerances
    from softarm.orchestrator.study.qualify.children import Children

    cand = lv.Candidate(sampler, "controller", sampler.parent)
    admission = lv.admit(sampler, tmp_path / "fmu")  # the one unpacked copy every level uses
    verdicts = {
        c.id: (c.verdict, c.value) for c in lv.fmi_level(cand, parse_tolerances(None), admission, Children())
    }
    assert verdicts["fmi.event-mode"] == ("PASS", "identical")
    assert verdicts["fmi.lifecycle"][0] == "PASS" and verdicts["fmi.reset"] == ("PASS", "identical")
    assert verdicts["fmi.unknown-vr"][0] == "PASS" and verdicts["fmi.wrong-type"][0] == "PASS"
    assert verdicts["fmi.fixed-after-init"] == ("PASS", "fmi3Error")
    assert verdicts["fmi.step-mode"] == ("PASS", "refused")  # it refuses every Event Mode call there
    assert verdicts["fmi.nan-input"] == ("FAIL", "NaN output, fmi3OK")  # y = y + u passes NaN on
    assert verdicts["fmi.fmu-state"][0] == "N/A"  # canGetAndSetFMUState is not declared
    assert verdicts["fmi.determinism"][0] == "PASS"


def test_enumeration_and_boolean_variables_cross_as_numbers(sampler: Path) -> None:
    """An Enumeration input (FMI 3.0: an Int64, set from a float64 array) and a Boolean output (0.0 or
    1.0): gain 3 from a source triples every activation's addition, odd follows n."""
    gain = FunctionSlave(
        "g", {"k": 3.0}, lambda t, h, u: {"k": 3.0}, types={"k": "Enumeration"}, feedthrough=False
    )
    data = {
        "experiment": {"stop": 0.01, "step": 1e-3},
        "components": {"dut": {"fmu": str(sampler)}, "src": {}, "g": {}},
        "connections": ["src.s -> dut.u", "g.k -> dut.gain"],
        "record": {"variables": ["dut.y", "dut.n", "dut.odd"]},
    }
    r = simulate(system_from_dict(data), {"dut": FMI3Slave(sampler, "dut"), "src": source(), "g": gain})
    k = np.arange(len(r.data)) * 1.0
    assert np.array_equal(r["dut.y"], 3 * k * (k + 1) / 2)  # exact: small integers
    assert np.array_equal(r["dut.odd"], (k + 1) % 2)  # n = k + 1 after the activation at t_k
