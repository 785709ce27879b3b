"""Regression: freeing deserialized FMU states must not corrupt the heap (pythonfmu 0.7 refcount bug)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = """
import gc, sys, fmpy
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = fmpy.read_model_description(path)
unzipped = fmpy.extract(path)
for i in range(60):
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"i{i}")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 1e-3)
    state = s.getFMUstate()
    copy = s.deSerializeFMUstate(s.serializeFMUstate(state))
    s.setFMUstate(copy)
    s.freeFMUstate(copy)
    s.freeFMUstate(state)
    s.terminate()
    s.freeInstance()
    gc.collect()
print("clean")
"""


def _cycles(fmu: Path) -> subprocess.CompletedProcess:
    # a child process: a corrupted heap aborts it ("corrupted double-linked list"), not the test session
    return subprocess.run(
        [sys.executable, "-c", SCRIPT, str(fmu)], capture_output=True, text=True, timeout=300
    )


def test_plant_state_serialize_free_cycles_leave_a_clean_heap(plant_fmu: Path) -> None:
    proc = _cycles(plant_fmu)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-2000:]


def test_controller_state_serialize_free_cycles_leave_a_clean_heap(controller_fmu: Path) -> None:
    proc = _cycles(controller_fmu)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-2000:]
