"""The master's three stepping loops (generic, bare FMI calls in Python, compiled) give the same runs.

Every comparison is bit for bit (``np.array_equal``, no tolerance): the loops make the same FMI calls on
the same memory, and the compiled loop computes each communication point as ``t0 + k * h`` in double
precision as Python does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator import master, stepping
from softarm.orchestrator.stopping import StopToken

LOOPS = ("generic", "python", "compiled")


@pytest.fixture(scope="module")
def native_dir(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path, prerequisite) -> Path:
    """The tests' FMU folder with the native FMUs built beside the pythonfmu ones."""
    from softarm.fmus.build import build_fmu, c_compiler, fmu_spec
    from softarm.fmus.native_build import build_native

    if c_compiler() is None:
        prerequisite("a C compiler (cc, gcc or $CC)", "apt-get install gcc")
    build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    build_native(fmu_dir)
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


def test_pythonfmu_fmus_run_alike_in_both_python_loops(native_dir, monkeypatch):
    system = _system(native_dir, False, ["experiment.stop=0.3"])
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
