"""Our own FMU binary (``fmus/c/python_host/fmi2_python_host.c``): linkage, GUID check, exceptions
never escape.

The binary is driven through fmpy in this process (fmpy is a Python host, so the binary reuses this
interpreter). A slave method that raises must give a logged message and a status, never an exception
in the host or a crash; the contract is in the C file's and ``fmus/slave_base.py``'s docstrings.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from collections.abc import Iterator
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

FMI2_WARNING, FMI2_DISCARD, FMI2_ERROR = 1, 2, 3

# appended to a copy of resources/plant_fmu.py: slave methods that raise, one with an fmi2_status
RAISING = """

class _Discarded(Exception):
    fmi2_status = 2


def _terminate(self):
    raise _Discarded("terminate: asked to discard by the test")


def _setup(self, start_time, stop_time=None, tolerance=None):
    raise RuntimeError("setupExperiment: a bare exception from the test")


# a subclass under the model's name: the binary takes it, the bundle's class (shared by name in this
# process) stays as it is
class SoftArmPlant(SoftArmPlant):
    terminate = _terminate
    setup_experiment = _setup
"""


class Session:
    """One fmpy instance of an unzipped FMU with every logged message kept as (status, text)."""

    def __init__(self, unzipped: Path, guid: str | None = None) -> None:
        md = fmpy.read_model_description(str(unzipped / "modelDescription.xml"))
        self.messages: list[tuple[int, str]] = []

        def logger(env, name, status, category, message) -> None:
            self.messages.append((status, (message or b"").decode()))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.slave = FMU2Slave(
            guid=md.guid if guid is None else guid,
            unzipDirectory=str(unzipped),
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="native",
        )

    def instantiate(self) -> None:
        self.slave.instantiate(loggingOn=True, callbacks=self.callbacks)

    def text(self) -> str:
        return "\n".join(m for _, m in self.messages)


@pytest.fixture
def unzipped_plant(plant_fmu: Path, tmp_path: Path) -> Path:
    return Path(fmpy.extract(str(plant_fmu), str(tmp_path / "plant")))


@pytest.fixture
def session(unzipped_plant: Path) -> Iterator[Session]:
    s = Session(unzipped_plant)
    yield s
    free_instance(s.slave)


@pytest.mark.parametrize("fmu_fixture", ["plant_fmu", "controller_fmu"])
def test_binary_has_no_undefined_python_symbol(
    fmu_fixture: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    nm = shutil.which("nm")
    assert nm is not None, "nm (binutils) is needed to inspect the FMU binary"
    with zipfile.ZipFile(request.getfixturevalue(fmu_fixture)) as archive:
        (name,) = [n for n in archive.namelist() if n.startswith("binaries/linux64/")]
        binary = tmp_path / Path(name).name
        binary.write_bytes(archive.read(name))
    undefined = subprocess.run([nm, "-D", "--undefined-only", str(binary)], capture_output=True, text=True)
    assert undefined.returncode == 0, undefined.stderr
    symbols = [line.split()[-1] for line in undefined.stdout.splitlines() if line.strip()]
    assert symbols and "dlsym" in " ".join(symbols)  # the listing is real: the loader's dlsym is there
    assert [s for s in symbols if s.startswith(("Py", "_Py"))] == []
    exported = subprocess.run([nm, "-D", "--defined-only", str(binary)], capture_output=True, text=True)
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SerializeFMUstate"} <= set(
        exported.stdout.split()
    )
    # the Python built-ins for hosts like ours, and its own FMI functions bound inside it (DT_SYMBOLIC):
    # a built-in never calls another FMU's fmi2GetReal loaded into the process with RTLD_GLOBAL
    assert {"softarm_fmu_python_api", "softarm_fmu_keeps_gil"} <= set(exported.stdout.split())
    readelf = shutil.which("readelf")
    assert readelf is not None, "readelf (binutils) is needed to inspect the FMU binary"
    dynamic = subprocess.run([readelf, "-d", str(binary)], capture_output=True, text=True)
    # GNU ld writes a DT_SYMBOLIC entry, lld only the DF_SYMBOLIC flag
    flags = [line for line in dynamic.stdout.splitlines() if "(FLAGS)" in line]
    assert "(SYMBOLIC)" in dynamic.stdout or any("SYMBOLIC" in line for line in flags), dynamic.stdout


def test_wrong_guid_is_refused_with_a_log_line(unzipped_plant: Path) -> None:
    s = Session(unzipped_plant, guid="{00000000-0000-0000-0000-000000000000}")
    with pytest.raises(Exception, match="Failed to instantiate"):
        s.instantiate()
    assert len(s.messages) == 1 and s.messages[0][0] == FMI2_ERROR
    assert "GUID '{00000000-0000-0000-0000-000000000000}' does not match" in s.messages[0][1]


def test_missing_resources_is_refused_with_a_log_line(unzipped_plant: Path) -> None:
    (unzipped_plant / "resources" / "slavemodule.txt").unlink()
    s = Session(unzipped_plant)
    with pytest.raises(Exception, match="Failed to instantiate"):
        s.instantiate()
    assert "slavemodule.txt" in s.text() and s.messages[-1][0] == FMI2_ERROR


def test_unknown_value_reference_is_an_error_not_an_exception(session: Session) -> None:
    session.instantiate()
    session.slave.setupExperiment(startTime=0.0)
    session.slave.enterInitializationMode()  # values are readable from here on
    with pytest.raises(FMICallException) as err:
        session.slave.getReal([99999])
    assert err.value.status == FMI2_ERROR  # fmi2Error, not fmi2Fatal
    assert (
        FMI2_ERROR,
        "fmi2GetReal: value reference 99999 does not exist (this FMU has 0..36)",
    ) in session.messages
    # the instance still works after the failed call
    assert session.slave.getReal([session.vr["q1"]]) == [pytest.approx(0.85, abs=0.0)]


def test_raising_slave_methods_give_their_message_and_status(unzipped_plant: Path) -> None:
    resources = unzipped_plant / "resources"
    source = resources / f"{(resources / 'slavemodule.txt').read_text().strip()}.py"
    source.write_text(source.read_text(encoding="utf-8") + RAISING, encoding="utf-8")
    s = Session(unzipped_plant)
    try:
        s.instantiate()
        with pytest.raises(FMICallException) as err:
            s.slave.setupExperiment(startTime=0.0)
        assert err.value.status == FMI2_ERROR
        assert (FMI2_ERROR, "setupExperiment: a bare exception from the test") in s.messages
        # (the slave's state machine: a failed call changes nothing, the instance goes on)
        s.slave.enterInitializationMode()
        s.slave.exitInitializationMode()
        s.slave.doStep(0.0, 1e-3)  # the instance keeps working
        with pytest.raises(FMICallException) as err:
            s.slave.terminate()
        assert err.value.status == FMI2_DISCARD  # the exception's fmi2_status
        assert (FMI2_DISCARD, "terminate: asked to discard by the test") in s.messages
    finally:
        free_instance(s.slave)


def test_state_round_trip_and_reset(session: Session) -> None:
    session.instantiate()
    slave, q1 = session.slave, session.vr["q1"]
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    state = slave.getFMUstate()
    for k in range(20):
        slave.doStep(k * 1e-3, 1e-3)
    after = slave.getReal([q1])
    blob = slave.serializeFMUstate(state)
    copy = slave.deSerializeFMUstate(blob)
    slave.setFMUstate(copy)
    for k in range(20):
        slave.doStep(k * 1e-3, 1e-3)
    assert slave.getReal([q1]) == after  # exact: the same steps from the same state
    slave.freeFMUstate(copy)
    slave.freeFMUstate(state)
    slave.reset()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()  # values are readable from here on
    assert slave.getReal([q1]) == [0.85]  # the start value again (exact: a parameter's copy)
