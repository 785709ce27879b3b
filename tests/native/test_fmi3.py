"""The FMI 3.0 native FMUs against fmpy and against their FMI 2.0 twins: fmpy's validation finds no
problem, fmpy simulates each alone to the end of its default experiment (co-simulation, and Model Exchange
for the plant), and, driven call by call with the same inputs, each gives the FMI 2.0 native FMU's numbers
bit for bit (the same model files behind two FMI layers: no tolerance)."""

from __future__ import annotations

import ctypes
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

MODELS = ("SoftArmPlant", "SoftArmController", "TorquePulse")


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_finds_no_problem(model: str, native3_fmus: dict[str, Path]) -> None:
    assert validate_fmu(str(native3_fmus[model])) == []


@pytest.mark.parametrize("model", MODELS)
def test_the_variables_are_the_fmi2_ones(model: str, native3_fmus, native_fmus) -> None:
    """Names, value references, causality, variability, units, start values and descriptions of the
    class's variables are the FMI 2.0 FMU's; the additions come after them; the token is its own."""
    md2 = fmpy.read_model_description(str(native_fmus[model]))
    md3 = fmpy.read_model_description(str(native3_fmus[model]))
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    keys = ("name", "valueReference", "causality", "variability", "unit", "min", "max", "description")
    v2 = [(types[v.type], v.start, *(getattr(v, k) for k in keys)) for v in md2.modelVariables]
    v3 = [(v.type, v.start, *(getattr(v, k) for k in keys)) for v in md3.modelVariables[: len(v2)]]
    assert v3 == v2
    extra = [(v.name, v.type, v.causality) for v in md3.modelVariables[len(v2) :]]
    assert extra[-2 if model == "SoftArmController" else -1] == ("time", "Float64", "independent")
    assert [v.valueReference for v in md3.modelVariables] == list(range(len(md3.modelVariables)))
    assert md3.guid != md2.guid and md3.fmiVersion == "3.0"
    assert md3.defaultExperiment.stopTime == md2.defaultExperiment.stopTime
    assert {u.name for u in md3.unitDefinitions} == {u.name for u in md2.unitDefinitions}


def test_the_fmus_carry_their_sources_and_binaries(native3_fmus: dict[str, Path], tmp_path: Path) -> None:
    """``sources/`` with a buildDescription.xml that compiles, with nothing but the FMI 3.0 headers, into
    a binary exporting the same calls as the shipped one."""
    from softarm.fmus.build import c_compiler
    from softarm.fmus.native_build import fmi3_headers

    fmu = native3_fmus["SoftArmController"]
    with zipfile.ZipFile(fmu) as archive:
        names = archive.namelist()
        assert "binaries/x86_64-linux/SoftArmControllerNative3.so" in names
        archive.extractall(tmp_path)
    build = ET.parse(tmp_path / "sources" / "buildDescription.xml").getroot()
    sources = [s.get("name") for s in build.iter("SourceFile")]
    defines = [f"-D{d.get('name')}={d.get('value')}" for d in build.iter("PreprocessorDefinition")]
    out = tmp_path / "rebuilt.so"
    argv = [c_compiler(), "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-std=c11", *defines]
    argv += [f"-I{tmp_path / 'sources'}", f"-I{fmi3_headers()}", "-o", str(out)]
    argv += [str(tmp_path / "sources" / s) for s in sources] + ["-lm"]
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr

    def exported(path: Path) -> set[str]:
        text = subprocess.run(
            ["nm", "-D", "--defined-only", str(path)], capture_output=True, text=True
        ).stdout
        return {line.split()[-1] for line in text.splitlines()}

    shipped = exported(tmp_path / "binaries" / "x86_64-linux" / "SoftArmControllerNative3.so")
    # the 75 calls fmi3Functions.h declares, and nothing else of the binary
    assert len(shipped) == 75 and all(name.startswith("fmi3") for name in shipped), sorted(shipped)
    assert {n for n in exported(out) if n.startswith("fmi3")} == shipped


@pytest.mark.parametrize(
    ("model", "interface"), [(m, "CoSimulation") for m in MODELS] + [("SoftArmPlant", "ModelExchange")]
)
def test_fmpy_simulates_each_alone_to_its_end_as_the_fmi2_twin(
    model: str, interface: str, native3_fmus, native_fmus
):
    """fmpy's simulate_fmu to the default experiment's stop time; the result table equals the FMI 2.0
    native FMU's under the same fmpy settings (identity: the same model code, the same steps)."""
    kw = {"fmi_type": interface, "output_interval": 0.01}
    r3 = fmpy.simulate_fmu(str(native3_fmus[model]), **kw)
    r2 = fmpy.simulate_fmu(str(native_fmus[model]), **kw)
    stop = fmpy.read_model_description(str(native3_fmus[model])).defaultExperiment.stopTime
    assert r3["time"][-1] == pytest.approx(float(stop), abs=1e-9)  # fmpy's grid t0 + k*h, rounding only
    assert r3.dtype.names == r2.dtype.names
    for name in r2.dtype.names:
        assert np.array_equal(r3[name], r2[name]), name


def _open(path: Path, slave: bool, fmi3: bool, unzipped: Path, **instantiate):
    md = fmpy.read_model_description(str(path))
    part = md.coSimulation if slave else md.modelExchange
    kind = {
        (True, False): FMU2Slave,
        (True, True): FMU3Slave,
        (False, False): FMU2Model,
        (False, True): FMU3Model,
    }
    fmu = kind[(slave, fmi3)](
        guid=md.guid,
        unzipDirectory=fmpy.extract(str(path), unzipdir=str(unzipped / path.stem)),
        modelIdentifier=part.modelIdentifier,
        instanceName="x",
    )
    fmu.instantiate(**instantiate)
    return md, fmu


class Twins:
    """An FMI 2.0 and an FMI 3.0 instance of one model, driven by the same calls."""

    def __init__(self, fmi2: Path, fmi3: Path, unzipped: Path, slave: bool = True) -> None:
        self.md2, self.f2 = _open(fmi2, slave, False, unzipped)
        self.md3, self.f3 = _open(fmi3, slave, True, unzipped)
        self.vr = {v.name: v.valueReference for v in self.md2.modelVariables}
        self.types = {v.name: v.type for v in self.md2.modelVariables}

    def set(self, values: dict[str, float]) -> None:
        for name, value in values.items():
            if self.types[name] == "Real":
                self.f2.setReal([self.vr[name]], [value])
                self.f3.setFloat64([self.vr[name]], [value])
            else:
                self.f2.setInteger([self.vr[name]], [int(value)])
                self.f3.setInt32([self.vr[name]], [int(value)])

    def start(self, t0: float = 0.0) -> None:
        self.f2.setupExperiment(startTime=t0)
        self.f2.enterInitializationMode()
        self.f3.enterInitializationMode(startTime=t0)

    def outputs(self) -> tuple[list, list]:
        real = [
            v.valueReference for v in self.md2.modelVariables if v.causality == "output" and v.type == "Real"
        ]
        ints = [
            v.valueReference
            for v in self.md2.modelVariables
            if v.causality == "output" and v.type == "Integer"
        ]
        a = self.f2.getReal(real) + (self.f2.getInteger(ints) if ints else [])
        b = self.f3.getFloat64(real) + (self.f3.getInt32(ints) if ints else [])
        return a, b

    def close(self) -> None:
        self.f2.fmi2FreeInstance(self.f2.component)
        self.f3.fmi3FreeInstance(self.f3.component)


#: the inputs each model is driven with: name -> (centre, spread of the uniform noise)
INPUTS = {
    "SoftArmPlant": {
        "P1a": (2.5e5, 2e5),
        "P1b": (1.5e5, 2e5),
        "P2a": (2e5, 2e5),
        "P2b": (2e5, 2e5),
        "tau_ext1": (0, 0.2),
    },
    "SoftArmController": {
        "q1": (0.85, 0.02),
        "q2": (1.3, 0.02),
        "q1dot": (0.0, 0.1),
        "q2dot": (0.0, 0.1),
        "S1": (5.0, 0.5),
        "S2": (3.0, 0.5),
    },
    "TorquePulse": {},
}
#: parameters set before initialization (off their start values, so that the parameter path counts)
PARAMETERS = {
    "SoftArmPlant": {"m1": 1.3, "h_max": 2.5e-4},
    "SoftArmController": {"Lambda1": 22.0, "geom_predict": 0},
    "TorquePulse": {"start": 0.02, "duration": 0.013, "period": 0.05, "amplitude1": 0.4, "amplitude2": -0.3},
}


@pytest.mark.parametrize("model", MODELS)
def test_step_by_step_the_numbers_are_the_fmi2_fmus_bit_for_bit(
    model: str, native_fmus, native3_fmus, tmp_path: Path
) -> None:
    """The same parameters, random inputs and steps (one and two samples long) on both twins: every output
    after every step is the same float (identity: the same C model behind both layers)."""
    twins = Twins(native_fmus[model], native3_fmus[model], tmp_path)
    rng = np.random.default_rng(20261224)
    try:
        twins.set(PARAMETERS[model])
        twins.start()
        twins.f2.exitInitializationMode()
        twins.f3.exitInitializationMode()
        a, b = twins.outputs()
        assert a == b
        m, h = 0, 1e-3  # the communication points are t0 + m*h
        for k in range(400):
            twins.set({n: c + w * rng.uniform(-1, 1) for n, (c, w) in INPUTS[model].items()})
            n = 2 if k % 3 == 0 else 1
            twins.f2.doStep(m * h, n * h)
            twins.f3.doStep(m * h, n * h)
            m += n
            a, b = twins.outputs()
            assert a == b, (k, [(x, y) for x, y in zip(a, b, strict=True) if x != y])
    finally:
        twins.close()


def test_model_exchange_is_the_fmi2_plants_bit_for_bit(native_fmus, native3_fmus, tmp_path: Path) -> None:
    """Euler steps by hand on both Model Exchange twins: derivatives, outputs and event indicators (the
    FMI 3.0 variables too) after the same calls are the same floats."""
    twins = Twins(native_fmus["SoftArmPlant"], native3_fmus["SoftArmPlant"], tmp_path, slave=False)
    f2, f3 = twins.f2, twins.f3
    rng = np.random.default_rng(7)
    z_vrs = [
        twins.md3.modelVariables[k].valueReference
        for k, v in enumerate(twins.md3.modelVariables)
        if v.name.endswith(("_above_min", "_below_max"))
    ]
    try:
        twins.start()
        f2.exitInitializationMode()
        f3.exitInitializationMode()
        f2.newDiscreteStates()
        f3.updateDiscreteStates()
        f2.enterContinuousTimeMode()
        f3.enterContinuousTimeMode()
        x2, x3 = (ctypes.c_double * 4)(), (ctypes.c_double * 4)()
        f2.getContinuousStates(x2, 4)
        f3.getContinuousStates(x3, 4)
        assert list(x2) == list(x3)
        h = 1e-3
        for k in range(300):
            twins.set({n: c + w * rng.uniform(-1, 1) for n, (c, w) in INPUTS["SoftArmPlant"].items()})
            d2, d3 = (ctypes.c_double * 4)(), (ctypes.c_double * 4)()
            f2.getDerivatives(d2, 4)
            f3.getContinuousStateDerivatives(d3, 4)
            assert list(d2) == list(d3), k
            x = [x2[i] + h * d2[i] for i in range(4)]
            t = (k + 1) * h
            for f, setx in ((f2, f2.setContinuousStates), (f3, f3.setContinuousStates)):
                f.setTime(t)
                setx((ctypes.c_double * 4)(*x), 4)
            f2.completedIntegratorStep()
            f3.completedIntegratorStep()
            a, b = twins.outputs()
            assert a == b, k
            z2, z3 = (ctypes.c_double * 4)(), (ctypes.c_double * 4)()
            f2.getEventIndicators(z2, 4)
            f3.getEventIndicators(z3, 4)
            assert list(z2) == list(z3) == f3.getFloat64(z_vrs)
            x2 = (ctypes.c_double * 4)(*x)
    finally:
        twins.close()


def test_directional_derivatives_are_the_fmi2_plants(native_fmus, native3_fmus, tmp_path: Path) -> None:
    """The same seeds in initialization mode and after it, co-simulation and Model Exchange: the same
    derivatives (the same forward-mode code behind both layers)."""
    for slave in (True, False):
        twins = Twins(
            native_fmus["SoftArmPlant"], native3_fmus["SoftArmPlant"], tmp_path / f"cs{slave}", slave=slave
        )
        vr, md = twins.vr, twins.md2
        unknowns = [vr[n] for n in ("q1", "q2", "S1", "S2", "tau1", "tau2")] + [
            vr[f"der({s})"] for s in ("q1dot", "q2dot")
        ]
        parameters = [
            v.valueReference for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"
        ]
        inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
        try:
            twins.start()
            seed = list(np.linspace(0.1, 1.0, len(parameters + inputs)))
            a = twins.f2.getDirectionalDerivative(unknowns, parameters + inputs, seed)
            b = twins.f3.getDirectionalDerivative(unknowns, parameters + inputs, seed)
            assert a == b
            twins.f2.exitInitializationMode()
            twins.f3.exitInitializationMode()
            knowns = inputs + [vr[s] for s in ("q1", "q2", "q1dot", "q2dot")]
            seed = list(np.linspace(-1.0, 1.0, len(knowns)))
            a = twins.f2.getDirectionalDerivative(unknowns, knowns, seed)
            b = twins.f3.getDirectionalDerivative(unknowns, knowns, seed)
            assert a == b and any(x != 0.0 for x in a)
        finally:
            twins.close()


@pytest.mark.parametrize("interface", ["CoSimulation", "ModelExchange"])
def test_fmu_states_restore_and_serialize_exactly(interface: str, open_fmi3) -> None:
    """A state taken mid-run, serialized, deserialized and set, continues with the same numbers as the
    run that was not interrupted (identity)."""
    d = open_fmi3("SoftArmPlant", interface)
    f = d.fmu
    d.to("step mode" if interface == "CoSimulation" else "continuous time mode")
    outs = [d.vr[n] for n in ("q1", "q2", "q1dot", "q2dot", "S1", "tau1")]

    def advance(k0: int, n: int) -> list[list[float]]:
        rows = []
        for k in range(k0, k0 + n):
            f.setFloat64([d.vr["P1a"]], [2.0e5 + 1e3 * k])
            if interface == "CoSimulation":
                f.doStep(k * 1e-3, 1e-3)
            else:
                dx = (ctypes.c_double * 4)()
                x = (ctypes.c_double * 4)()
                f.getContinuousStateDerivatives(dx, 4)
                f.getContinuousStates(x, 4)
                f.setTime((k + 1) * 1e-3)
                f.setContinuousStates((ctypes.c_double * 4)(*[x[i] + 1e-3 * dx[i] for i in range(4)]), 4)
                f.completedIntegratorStep()
            rows.append(f.getFloat64(outs))
        return rows

    advance(0, 20)
    state = f.getFMUState()
    data = f.serializeFMUState(state)
    straight = advance(20, 30)
    restored = f.deserializeFMUState(data)
    f.setFMUState(restored)
    assert advance(20, 30) == straight
    f.setFMUState(state)
    assert advance(20, 30) == straight
    f.freeFMUState(state)
    f.freeFMUState(restored)
    assert d.log == []  # nothing refused, nothing warned
