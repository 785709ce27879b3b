"""The min/max the FMUs declare are ranges they enforce: a parameter value just outside its declared range
is refused when the FMU is initialised, by the pythonfmu FMU (the Python model's checks) and by the
native one (the C model's own checks) alike, with a message that names the parameter.

"Just outside" is the next double beyond the bound (``math.nextafter``), or the next integer; for a
declared min of the smallest positive normal double (the declaration of "> 0") it is 0 itself, the value
the open bound excludes. A stiffness switch that is not in use is not read by the controller, so its
slots are left out.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import fmpy
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from softarm.orchestrator.slaves import free_instance

MODELS = ("SoftArmPlant", "SoftArmController", "TorquePulse")


def _outside(md: fmpy.model_description.ModelDescription) -> list[tuple[str, str, float | int]]:
    """``(name, type, value)``: for every declared min and max of a parameter, a value just beyond it."""
    starts = {v.name: v.start for v in md.modelVariables}
    cases = []
    for v in md.modelVariables:
        if v.causality != "parameter" or v.type not in ("Real", "Integer"):
            continue
        slot = re.fullmatch(r"Sd([12])_[tv](\d)", v.name)
        if slot and int(slot.group(2)) > int(starts[f"Sd{slot.group(1)}_switches"]):
            continue  # a switch slot not in use: not read
        for bound, outward in ((v.min, -math.inf), (v.max, math.inf)):
            if bound is None:
                continue
            if v.type == "Integer":
                value: float | int = int(bound) + (1 if outward > 0 else -1)
            elif float(bound) == sys.float_info.min and outward < 0:
                value = 0.0  # "> 0": the excluded bound itself
            else:
                value = math.nextafter(float(bound), outward)
            cases.append((v.name, v.type, value))
    return cases


def _refusal(fmu: Path, unzipped: str, name: str, vtype: str, value: float | int) -> list[str]:
    """The error messages the FMU logs when ``name`` is set to ``value`` and it is initialised (an empty
    list: it was accepted)."""
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}[name]
    log: list[str] = []

    def logger(env, instance, status, category, message):
        if status >= 3:  # fmi2Error
            log.append((message or b"").decode())

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzipped,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="ranges",
    )
    slave.instantiate(loggingOn=True, callbacks=callbacks)
    try:
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        if vtype == "Real":
            slave.setReal([vr], [float(value)])
        else:
            slave.setInteger([vr], [int(value)])
        try:
            slave.exitInitializationMode()
        except FMICallException:
            return log or ["(refused, no message)"]
        return []
    finally:
        free_instance(slave)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_a_value_just_outside_a_declared_range_is_refused_by_the_fmu(
    model: str, kind: str, fmu_dir: Path, native_fmus: dict[str, Path], tmp_path: Path
) -> None:
    fmu = fmu_dir / f"{model}.fmu" if kind == "pythonfmu" else native_fmus[model]
    md = fmpy.read_model_description(str(fmu))
    cases = _outside(md)
    assert cases, "no declared range at all"
    unzipped = fmpy.extract(str(fmu), str(tmp_path / "fmu"))
    accepted = []
    for name, vtype, value in cases:
        messages = _refusal(fmu, unzipped, name, vtype, value)
        if not any(name in m for m in messages):
            accepted.append((name, value, messages))
    assert not accepted, accepted


def test_the_ranges_cover_the_parameters_the_models_limit(fmu_dir: Path, native_fmus) -> None:
    """Every parameter the models hold to a sign or an interval declares it (a few are only finite)."""
    md = fmpy.read_model_description(str(fmu_dir / "SoftArmPlant.fmu"))
    declared = {v.name for v in md.modelVariables if v.min is not None or v.max is not None}
    limited = {"m1", "m2", "l1", "l2", "I1", "I2", "g", "P_max", "h_max"}
    limited |= {f"{n}{i}" for n in ("K", "lmax", "lmin", "R") for i in (1, 2)}
    assert limited <= declared
    md = fmpy.read_model_description(str(fmu_dir / "SoftArmController.fmu"))
    declared = {v.name for v in md.modelVariables if v.min is not None or v.max is not None}
    assert {"T", "P_max", "Lambda1", "K_d2", "Gamma8", "S_init1", "Sd1_switches", "geom_predict"} <= declared
    assert not {"pihat0_1", "q1d_offset", "q_off1"} & declared  # finite, any sign: no range to declare
