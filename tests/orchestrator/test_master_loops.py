"""The master's three stepping loops (generic, bare FMI calls in Python, compiled) give the same runs.

Every comparison is bit for bit (``np.array_equal``, no tolerance): the loops make the same FMI calls on
the same memory, the compiled loop computes each communication point as ``t0 + k * h`` in double
precision as Python does, and it converts an input as ``factor * y + offset`` with one rounding per
operation as numpy does (compiled with ``-ffp-contract=off``). So Jacobi, systems loaded from an SSP,
unit conversions and linear transforms, three components and recording subsets all take the compiled
loop and give the generic stepper's table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator import master, stepping
from softarm.orchestrator.stopping import StopToken

LOOPS = ("generic", "python", "compiled")


@pytest.fixture(scope="module")
def native_dir(fmu_dir: Path, native_builds: list[Path]) -> Path:
    """The tests' FMU folder with the native FMUs built beside the pythonfmu ones (once per session)."""
    return fmu_dir


def _system(fmu_dir: Path, native: bool, overrides: list[str]):
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides, replace_fmu

    system, _ = load_scenario("default", fmu_dir)
    system = apply_overrides(system, overrides)
    if native:
        for comp in system.components:
            path = Path(comp.fmu)
            system = replace_fmu(system, comp.name, path.with_name(f"{path.stem}Native.fmu"))
    return system


def _variant(name: str, fmu_dir: Path, tmp_path: Path):
    """A system of the named kind, all of its FMUs in C (so that the compiled loop can serve it)."""
    import dataclasses

    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.study.ssp import export_ssp
    from softarm.orchestrator.system import apply_overrides, replace_fmu

    stop = "experiment.stop=1.5"
    base = _system(fmu_dir, True, [stop])
    if name == "jacobi":
        return apply_overrides(base, ["experiment.algorithm=jacobi", "controller.delay_compensation=model"])
    if name == "jacobi-every-7":
        return apply_overrides(base, ["experiment.algorithm=jacobi", "experiment.record_every=7"])
    if name == "ssp":  # the exported archive: Jacobi, the delay compensation set by its parameter set
        ssp = export_ssp(base, tmp_path / "native.ssp")
        system, _ = load_scenario(str(ssp), tmp_path)
        assert system.experiment.algorithm == "jacobi"
        return apply_overrides(system, [stop])
    if name == "three-components":  # the pulse's and the controller's outputs both feed the plant
        system, _ = load_scenario("disturbance", fmu_dir)
        system = apply_overrides(system, ["experiment.stop=1.2", "pulse.start=1.0", "pulse.duration=0.05"])
        for comp in system.components:
            path = Path(comp.fmu)
            system = replace_fmu(system, comp.name, path.with_name(f"{path.stem}Native.fmu"))
        return system
    if name == "subset":  # outputs read only where connected or recorded, inputs recorded converted
        return dataclasses.replace(base, record=("plant.q2", "controller.P1b", "plant.P2a", "controller.S1"))
    if name in ("transforms", "transforms-jacobi"):  # factor and offset on the pressures, factor on q2
        changed = {"P1a": (1.01, 1000.0), "P2b": (0.99, -500.0), "q2": (1.0 + 2**-40, 0.0)}
        connections = tuple(
            dataclasses.replace(c, factor=changed[c.target_var][0], offset=changed[c.target_var][1])
            if c.target_var in changed
            else c
            for c in base.connections
        )
        system = dataclasses.replace(base, connections=connections)
        return apply_overrides(system, ["experiment.algorithm=jacobi"]) if name.endswith("jacobi") else system
    raise AssertionError(name)


def _run(system, loop: str, monkeypatch: pytest.MonkeyPatch, **kwargs):
    """``simulate`` through one loop; also how many times the compiled loop ran."""
    used = []
    with monkeypatch.context() as patch:
        if loop == "generic":
            patch.setattr(stepping, "bare_plan", lambda plan: None)
        elif loop == "python":
            patch.setattr(stepping, "compiled_plan", lambda plan, bare: None)
        compiled = stepping.CompiledStepper.steps

        def counted(self, *args, **kw):
            used.append(1)
            return compiled(self, *args, **kw)

        patch.setattr(stepping.CompiledStepper, "steps", counted)
        result = master.simulate(system, validate=False, raise_on_error=False, **kwargs)
    return result, len(used)


def _same(a, b) -> None:
    assert a.status == b.status and a.columns == b.columns and a.messages == b.messages
    assert np.array_equal(a.data, b.data)  # bit for bit: see the module docstring
    assert str(a.error) == str(b.error)
    if a.error is not None:
        where = (a.error.instance, a.error.call, a.error.time)
        assert where == (b.error.instance, b.error.call, b.error.time)
        assert a.error.log == b.error.log


@pytest.mark.parametrize("every", [1, 7])
def test_native_fmus_run_alike_in_every_loop(native_dir, monkeypatch, every):
    system = _system(native_dir, True, ["experiment.stop=1.5", f"experiment.record_every={every}"])
    runs = {loop: _run(system, loop, monkeypatch) for loop in LOOPS}
    assert runs["compiled"][1] >= 1 and runs["python"][1] == runs["generic"][1] == 0
    rows = master.recorded_steps(1500, every).size
    assert runs["generic"][0].status == "ok" and len(runs["generic"][0]) == rows
    for loop in LOOPS[1:]:
        _same(runs["generic"][0], runs[loop][0])


VARIANTS = (
    "jacobi",
    "jacobi-every-7",
    "ssp",
    "three-components",
    "subset",
    "transforms",
    "transforms-jacobi",
)


@pytest.mark.parametrize("name", VARIANTS)
def test_every_algorithm_and_system_takes_the_compiled_loop_with_the_same_numbers(
    native_dir, monkeypatch, tmp_path, name
):
    system = _variant(name, native_dir, tmp_path)
    runs = {loop: _run(system, loop, monkeypatch) for loop in LOOPS}
    assert runs["compiled"][1] >= 1 and runs["python"][1] == runs["generic"][1] == 0
    generic = runs["generic"][0]
    rows = master.recorded_steps(system.experiment.n_steps, system.experiment.record_every).size
    assert generic.status == "ok" and len(generic) == rows
    for loop in LOOPS[1:]:
        _same(generic, runs[loop][0])


def test_unit_conversions_of_a_foreign_plant_run_alike_in_every_loop(native_dir, monkeypatch, tmp_path):
    """ArmSim (examples/foreign_plant, plain C): pressures in bar, angles in degrees, the elbow counted
    clockwise (factor -1 before the unit conversion), renamed variables; with the native controller."""
    import importlib.util

    from softarm.orchestrator.system import apply_overrides, load_system, replace_fmu

    example = Path(__file__).resolve().parents[2] / "examples" / "foreign_plant"
    spec = importlib.util.spec_from_file_location("armsim_build", example / "build.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    armsim = module.build_armsim(tmp_path)
    system = load_system(example / "scenario.toml", {"fmus": native_dir})
    system = replace_fmu(system, "plant", armsim)
    system = replace_fmu(system, "controller", native_dir / "SoftArmControllerNative.fmu")
    for algorithm in ("gauss-seidel", "jacobi"):
        run = apply_overrides(system, ["experiment.stop=1.0", f"experiment.algorithm={algorithm}"])
        runs = {loop: _run(run, loop, monkeypatch) for loop in LOOPS}
        assert runs["compiled"][1] >= 1, algorithm
        assert runs["generic"][0].status == "ok" and runs["generic"][0].conversions
        for loop in LOOPS[1:]:
            _same(runs["generic"][0], runs[loop][0])


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_pythonfmu_fmus_run_alike_in_both_python_loops(native_dir, monkeypatch, algorithm):
    system = _system(native_dir, False, ["experiment.stop=0.3", f"experiment.algorithm={algorithm}"])
    generic, _ = _run(system, "generic", monkeypatch)
    python, _ = _run(system, "python", monkeypatch)
    assert generic.status == "ok"
    _same(generic, python)


def test_a_failing_step_is_reported_alike_by_every_loop(native_dir, monkeypatch):
    # joint 1's muscles 750 times as strong: the plant's state leaves the finite numbers within 0.2 s
    system = _system(native_dir, True, ["experiment.stop=1.0", "plant.K1=30"])
    runs = {loop: _run(system, loop, monkeypatch)[0] for loop in LOOPS}
    failed = runs["generic"]
    assert failed.status == "error" and failed.error.instance == "plant" and failed.error.call == "doStep"
    assert 0.0 < failed.error.time < 1.0 and failed.time[-1] < failed.error.time  # rows before it kept
    for loop in LOOPS[1:]:
        _same(failed, runs[loop])


def test_a_stop_requested_at_a_progress_call_ends_the_run_alike_in_every_loop(native_dir, monkeypatch):
    system = _system(native_dir, True, ["experiment.stop=1.0"])
    results = []
    for loop in LOOPS:
        token = StopToken()
        seen: list[int] = []

        def progress(k, n, t, token=token, seen=seen):
            seen.append(k)
            if k == 300:
                token.request()

        result, _ = _run(system, loop, monkeypatch, stop=token, progress=progress, progress_every=100)
        assert seen == [0, 100, 200, 300] and result.status == "interrupted"
        assert len(result) == 301 and result.error.time == system.experiment.time(301)
        results.append(result)
    for result in results[1:]:
        _same(results[0], result)


def test_without_a_c_compiler_there_is_no_compiled_loop(monkeypatch, tmp_path):
    monkeypatch.setattr(stepping, "kernel_path", lambda: tmp_path / "missing" / "steps.so")
    monkeypatch.setattr(stepping, "c_compiler", lambda: None)
    stepping.load_kernel.cache_clear()
    try:
        assert stepping.load_kernel() is None
    finally:
        stepping.load_kernel.cache_clear()
