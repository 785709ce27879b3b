"""The native FMUs are hardened as the pythonfmu FMUs are: the same bad-call suite (every case of
``tests/fmus/test_call_sequences.py``, same statuses and messages), the random-input draws of
``tests/fmus/test_random_inputs.py`` and memcheck, run here on the native FMUs."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path
from types import ModuleType

import fmpy
import pytest

FMU_TESTS = Path(__file__).resolve().parents[1] / "fmus"


def _module(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"native_{name}", FMU_TESTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


CALLS = _module("test_call_sequences")
RANDOM = _module("test_random_inputs")
PARAMS = [
    pytest.param(name, case, id=f"{name}-{case}")
    for case, (fmus, *_rest) in CALLS.CASES.items()
    for name in fmus
]


def _pair(which: str, native_fmus: dict[str, Path]) -> tuple[Path, Path]:
    plant, controller = native_fmus["SoftArmPlant"], native_fmus["SoftArmController"]
    return (plant, controller) if which == "plant" else (controller, plant)


@pytest.mark.parametrize(("which", "case"), PARAMS)
def test_bad_call_on_the_native_fmu(which: str, case: str, native_fmus: dict[str, Path]) -> None:
    fmu, other = _pair(which, native_fmus)
    assert_native_report(case, CALLS.run_case(fmu, other, case), fmu)


def assert_native_report(case: str, report: dict, fmu: Path) -> None:
    """``report`` (of ``call_sequence_child.py``) shows the status and the one message the C binary gives
    for ``case``, and an instance and process that live on (also used by ``platforms/``)."""
    _, status, _legacy, pattern = CALLS.CASES[case]
    highest = len(fmpy.read_model_description(str(fmu)).modelVariables) - 1
    assert report["status"] == status, report
    errors = [m for m in report["messages"] if re.search(pattern.format(n=highest), m)]
    assert len(errors) == 1, (pattern, report["messages"])
    assert report["after"] == CALLS.OK and report["reset"] == CALLS.OK, report
    assert report["rerun"] == report["second"], report
    if "unchanged" in report:
        assert report["unchanged"], report
    if case == "plant_tiny_h_max":
        assert report["then_do_step"][0] == CALLS.ERROR, report
        assert "fmi2DoStep is not allowed in state 'error' (exitInitializationMode failed" in str(report)
    if case == "wrong_guid":
        assert report["host_error"] == "Failed to instantiate model", report
    if case == "controller_huge_velocity":
        assert all(v == v for v in report["pressures"]), report


def test_the_native_suite_has_every_case() -> None:
    # the cases of the pythonfmu FMUs' suite, each on its FMUs (54 today)
    assert len(PARAMS) == sum(len(fmus) for fmus, *_ in CALLS.CASES.values()) >= 54


def test_native_plant_random_inputs(native_fmus: dict[str, Path], open_fmu) -> None:
    RANDOM.test_plant_outputs_are_finite_and_in_range_or_the_step_fails(native_fmus["SoftArmPlant"], open_fmu)


def test_native_controller_random_inputs(native_fmus: dict[str, Path], open_fmu) -> None:
    RANDOM.test_controller_pressures_stay_in_range_or_the_step_fails(
        native_fmus["SoftArmController"], open_fmu
    )


@pytest.mark.parametrize(("which", "case"), [*CALLS.VALGRIND_CASES, ("plant", "deserialize_garbage")])
def test_native_bad_calls_under_valgrind(
    which: str, case: str, native_fmus: dict[str, Path], memcheck, tmp_path: Path
) -> None:
    fmu, other = _pair(which, native_fmus)
    log = tmp_path / "memcheck.log"
    proc = memcheck.run([sys.executable, str(CALLS.CHILD), str(fmu), str(other), case], log)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-2])
    assert report["status"] in (CALLS.OK, CALLS.DISCARD, CALLS.ERROR) and report["messages"], report
    # no invalid read or write and no access to freed memory anywhere (the FMU's C included)
    assert CALLS.invalid_accesses(log) + memcheck.freed_memory_reports(log) == [], log.read_text()[-3000:]


_FREED_CALLS = r"""
import ctypes, json, sys
import fmpy
from fmpy.fmi2 import FMU2Slave

path = sys.argv[1]
md = fmpy.read_model_description(path)
identifier = md.coSimulation.modelIdentifier
folder = fmpy.extract(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=identifier, instanceName="freed")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
lib, component = fmu.dll, fmu.component
lib.fmi2FreeFMUstate.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_void_p)]
lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
state = fmu.getFMUstate()
address = state.value
fmu.freeFMUstate(state)
report = {"second state free": lib.fmi2FreeFMUstate(component, ctypes.byref(ctypes.c_void_p(address)))}
lib.fmi2FreeInstance(component)
lib.fmi2FreeInstance(component)  # FMI forbids it: ignored, not a second free
report["doStep after free"] = lib.fmi2DoStep(component, 0.0, 1e-3, 1)
print(json.dumps(report))
"""


@pytest.mark.parametrize("model", ["SoftArmPlant", "SoftArmController", "TorquePulse"])
def test_freed_instances_and_states_are_recognised_not_touched(
    model: str, native_fmus: dict[str, Path]
) -> None:
    """A second fmi2FreeFMUstate or fmi2FreeInstance, and a call after the free, are host errors FMI
    forbids: the binary keeps a registry of what it made and did not free, so it answers them (fmi2Error,
    or ignored) without reading the freed memory, and the process lives on (it aborted before)."""
    import subprocess

    proc = subprocess.run(
        [sys.executable, "-c", _FREED_CALLS, str(native_fmus[model])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.splitlines()[-1])
    assert report == {"second state free": 3, "doStep after free": 3}
    identifier = f"{model}Native"
    assert re.search(
        rf"^{identifier}: fmi2FreeInstance\(0x[0-9a-f]+\): not an instance of this FMU, or freed already; "
        "ignored$",
        proc.stderr,
        re.M,
    )
    assert re.search(
        rf"^{identifier}: fmi2DoStep\(0x[0-9a-f]+\): not an instance of this FMU, or freed already; refused$",
        proc.stderr,
        re.M,
    )
