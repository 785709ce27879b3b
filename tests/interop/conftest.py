"""Interop fixtures: a native C host built with the machine's compiler, and an fmpy twin of its loop.

``fmu_host.c`` (beside this file) and :func:`run_fmpy` run the same call sequence on the same plan
(instantiate all, setupExperiment, enterInitializationMode, start values, exitInitializationMode, then
Gauss-Seidel in the plan's order, rows read at each t_k before any doStep), so their CSVs are comparable
value for value. Test modules reach the helpers through fixtures (``--import-mode=importlib`` does not
let test modules import each other).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from softarm.orchestrator.hostenv import host_process_environment
from softarm.orchestrator.slaves import free_instance

HERE = Path(__file__).resolve().parent
Value = float | int | bool | str


@dataclass(frozen=True)
class FmuInfo:
    """An unzipped FMU: what a host needs to load it and to address its variables by name."""

    path: Path
    unzipped: Path
    model_identifier: str
    guid: str
    vr: dict[str, int]
    types: dict[str, str]

    @classmethod
    def extract(cls, path: Path, dest: Path) -> FmuInfo:
        """Unzip ``path`` into ``dest`` (created) and read its model description."""
        md = fmpy.read_model_description(str(path))
        fmpy.extract(str(path), str(dest))
        return cls(
            path=path,
            unzipped=dest,
            model_identifier=md.coSimulation.modelIdentifier,
            guid=md.guid,
            vr={v.name: v.valueReference for v in md.modelVariables},
            types={v.name: v.type for v in md.modelVariables},
        )

    @property
    def binary(self) -> Path:
        """The Linux shared library of the FMU."""
        return self.unzipped / "binaries" / "linux64" / f"{self.model_identifier}.so"

    @property
    def resource_uri(self) -> str:
        """``file://`` URI of ``resources/`` as passed to fmi2Instantiate."""
        return (self.unzipped / "resources").as_uri()


@dataclass
class HostPlan:
    """One fixed-step run: instances, start values, connections, Gauss-Seidel order, recorded outputs.

    Attributes
    ----------
    t0, h, n_steps
        Grid ``t_k = t0 + k h``, k = 0 ... n_steps [s].
    fmus
        Instance name -> unzipped FMU (instantiated in this order).
    starts
        ``(instance, variable, value)`` set after fmi2EnterInitializationMode, in this order.
    connections
        ``(source, output, target, input)`` Real connections, transferred just before the target steps.
    order
        Gauss-Seidel order (default: as listed in ``fmus``).
    outputs
        ``(instance, variable)`` Real values recorded at every t_k; columns ``instance.variable``.
    directives
        Further plan lines, written as given (``threads``, ``rename``, ``probe``: see ``fmu_host.c``).
    """

    t0: float
    h: float
    n_steps: int
    fmus: dict[str, FmuInfo]
    starts: list[tuple[str, str, Value]] = field(default_factory=list)
    connections: list[tuple[str, str, str, str]] = field(default_factory=list)
    order: list[str] = field(default_factory=list)
    outputs: list[tuple[str, str]] = field(default_factory=list)
    directives: list[str] = field(default_factory=list)

    @property
    def columns(self) -> list[str]:
        """CSV header: ``time`` then ``instance.variable`` per output."""
        return ["time", *(f"{i}.{v}" for i, v in self.outputs)]

    def sweep(self) -> list[str]:
        """The Gauss-Seidel order actually used."""
        return list(self.order or self.fmus)

    def write(self, path: Path) -> Path:
        """Write the plan file read by ``fmu_host`` (tab-separated directives)."""
        lines = [f"experiment\t{self.t0!r}\t{self.h!r}\t{self.n_steps}"]
        for name, info in self.fmus.items():
            lines.append(
                f"fmu\t{name}\t{info.model_identifier}\t{info.guid}\t{info.binary}\t{info.resource_uri}"
            )
        for inst, var, value in self.starts:
            kind = self.fmus[inst].types[var].lower()
            if kind == "boolean":
                text = str(int(bool(value)))
            elif kind == "real":
                text = repr(float(value))
            else:
                text = str(value)
            lines.append(f"{kind}\t{inst}\t{self.fmus[inst].vr[var]}\t{text}")
        for src, out, dst, inp in self.connections:
            lines.append(f"connect\t{src}\t{self.fmus[src].vr[out]}\t{dst}\t{self.fmus[dst].vr[inp]}")
        lines.append("order\t" + "\t".join(self.sweep()))
        for inst, var in self.outputs:
            lines.append(f"output\t{inst}\t{self.fmus[inst].vr[var]}\t{inst}.{var}")
        lines.extend(self.directives)
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return path


@dataclass(frozen=True)
class HostRun:
    """Outcome of one ``fmu_host`` process."""

    returncode: int
    stderr: str
    data: np.ndarray | None
    columns: list[str]


class NativeHost:
    """The compiled ``fmu_host`` executable, run as a subprocess with :mod:`orchestrator.hostenv`'s
    environment."""

    def __init__(self, executable: Path) -> None:
        self.executable = executable

    def run(
        self,
        plan: HostPlan,
        workdir: Path,
        *,
        env: dict[str, str] | None = None,
        timeout: float = 300.0,
        runner: Callable[[list[str], dict[str, str]], subprocess.CompletedProcess] | None = None,
    ) -> HostRun:
        """Run ``plan``; return the exit status, stderr and the CSV (None if not written completely).

        ``runner(argv, env)`` replaces ``subprocess.run`` (e.g. to run the host under valgrind).
        """
        workdir.mkdir(parents=True, exist_ok=True)
        plan_file = plan.write(workdir / "plan.txt")
        out = workdir / "out.csv"
        out.unlink(missing_ok=True)
        argv = [str(self.executable), str(plan_file), str(out)]
        environment = host_process_environment() if env is None else env
        if runner is not None:
            proc = runner(argv, environment)
        else:
            proc = subprocess.run(
                argv, env=environment, capture_output=True, text=True, timeout=timeout, check=False
            )
        data, columns = None, []
        if proc.returncode == 0:
            columns = out.read_text(encoding="utf-8").splitlines()[0].split(",")
            data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
        return HostRun(proc.returncode, proc.stderr, data, columns)


def run_fmpy(plan: HostPlan) -> np.ndarray:
    """Run ``plan`` in this process through fmpy with the same call sequence as ``fmu_host``.

    Returns
    -------
    numpy.ndarray, shape (n_steps + 1, 1 + len(plan.outputs))
        Columns as :attr:`HostPlan.columns`.
    """
    log: list[str] = []

    def logger(env, name, status, category, message):
        log.append((message or b"").decode())

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
    slaves: dict[str, FMU2Slave] = {}
    try:
        for name, info in plan.fmus.items():
            slave = FMU2Slave(
                guid=info.guid,
                unzipDirectory=str(info.unzipped),
                modelIdentifier=info.model_identifier,
                instanceName=name,
            )
            slave.instantiate(loggingOn=True, callbacks=callbacks)
            slaves[name] = slave
            slave.setupExperiment(startTime=plan.t0, stopTime=plan.t0 + plan.n_steps * plan.h)
        for slave in slaves.values():
            slave.enterInitializationMode()
        for inst, var, value in plan.starts:
            slave, vr, kind = slaves[inst], [plan.fmus[inst].vr[var]], plan.fmus[inst].types[var]
            if kind == "Real":
                slave.setReal(vr, [float(value)])
            elif kind == "Integer":
                slave.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                slave.setBoolean(vr, [bool(value)])
            else:
                slave.setString(vr, [str(value)])
        for slave in slaves.values():
            slave.exitInitializationMode()
        rows = np.empty((plan.n_steps + 1, 1 + len(plan.outputs)))
        inbound: dict[str, list[tuple[str, int, int]]] = {name: [] for name in plan.fmus}
        for src, out, dst, inp in plan.connections:
            inbound[dst].append((src, plan.fmus[src].vr[out], plan.fmus[dst].vr[inp]))
        for k in range(plan.n_steps + 1):
            t = plan.t0 + k * plan.h
            rows[k, 0] = t
            for j, (inst, var) in enumerate(plan.outputs, start=1):
                rows[k, j] = slaves[inst].getReal([plan.fmus[inst].vr[var]])[0]
            if k == plan.n_steps:
                break
            for name in plan.sweep():
                for src, src_vr, dst_vr in inbound[name]:
                    slaves[name].setReal([dst_vr], slaves[src].getReal([src_vr]))
                slaves[name].doStep(currentCommunicationPoint=t, communicationStepSize=plan.h)
        for slave in slaves.values():
            slave.terminate()
    finally:
        for slave in slaves.values():
            free_instance(slave)
    return rows


@pytest.fixture(scope="session")
def native_host(tmp_path_factory: pytest.TempPathFactory, prerequisite) -> NativeHost:
    """``fmu_host`` compiled once per session with ``$CC`` (default ``cc``) against fmpy's FMI 2.0 headers."""
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        prerequisite(f"a C compiler ({os.environ.get('CC', 'cc')})", "apt-get install gcc, or set CC")
    headers = Path(fmpy.__file__).parent / "c-code"
    assert (headers / "fmi2Functions.h").is_file(), f"fmpy ships no FMI 2.0 headers in {headers}"
    exe = tmp_path_factory.mktemp("native_host") / "fmu_host"
    cmd = [compiler, "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{headers}"]
    cmd += ["-pthread", "-o", str(exe), str(HERE / "fmu_host.c"), "-ldl"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return NativeHost(exe)


@pytest.fixture(scope="session")
def plant_info(plant_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> FmuInfo:
    """The session's plant FMU, unzipped once."""
    return FmuInfo.extract(plant_fmu, tmp_path_factory.mktemp("plant_unzipped"))


@pytest.fixture(scope="session")
def controller_info(controller_fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> FmuInfo:
    """The session's controller FMU, unzipped once."""
    return FmuInfo.extract(controller_fmu, tmp_path_factory.mktemp("controller_unzipped"))


@pytest.fixture(scope="session")
def fmpy_host() -> Callable[[HostPlan], np.ndarray]:
    """:func:`run_fmpy`, the in-process twin of ``fmu_host``."""
    return run_fmpy


@pytest.fixture(scope="session")
def fmu_info_factory(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[Path], FmuInfo]]:
    """``factory(path)``: unzip any FMU (e.g. a deliberately broken copy) into a fresh folder."""

    def factory(path: Path) -> FmuInfo:
        return FmuInfo.extract(path, tmp_path_factory.mktemp(path.stem + "_unzipped"))

    yield factory


@pytest.fixture(scope="session")
def make_plan() -> type[HostPlan]:
    """The :class:`HostPlan` class, to build plans in test modules."""
    return HostPlan


MEASURED = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")  # plant outputs -> controller inputs (S12)
PRESSURE_NAMES = ("P1a", "P1b", "P2a", "P2b")  # controller outputs -> plant inputs


class Instance:
    """One fmpy instance of an already unzipped FMU, addressed by variable name.

    Parameters
    ----------
    info
        The unzipped FMU (no extraction per instance: 300 instantiations stay cheap).
    name
        Instance name.
    """

    def __init__(self, info: FmuInfo, name: str) -> None:
        self.info = info
        self.slave = FMU2Slave(
            guid=info.guid,
            unzipDirectory=str(info.unzipped),
            modelIdentifier=info.model_identifier,
            instanceName=name,
        )
        self.slave.instantiate(loggingOn=False)
        self.freed = False

    def vrs(self, names: tuple[str, ...]) -> list[int]:
        """Value references of ``names``."""
        return [self.info.vr[n] for n in names]

    def initialize(self, **values: Value) -> None:
        """setupExperiment(0), enterInitializationMode, set ``values``, exitInitializationMode."""
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()
        for name, value in values.items():
            vr = [self.info.vr[name]]
            kind = self.info.types[name]
            if kind == "String":
                self.slave.setString(vr, [str(value)])
            elif kind == "Integer":
                self.slave.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                self.slave.setBoolean(vr, [bool(value)])
            else:
                self.slave.setReal(vr, [float(value)])
        self.slave.exitInitializationMode()

    def free(self) -> None:
        """fmi2Terminate (if possible) and fmi2FreeInstance, once."""
        if not self.freed:
            self.freed = True
            try:
                self.slave.terminate()
            finally:
                free_instance(self.slave)


class ClosedLoop:
    """Plant and controller instances wired as in the FMU contract, stepped in the S13 order (controller
    first).

    Parameters
    ----------
    plant, controller
        Initialised instances.
    """

    def __init__(self, plant: Instance, controller: Instance) -> None:
        self.plant, self.controller = plant, controller
        self._y = plant.vrs(MEASURED)
        self._u = controller.vrs(MEASURED)
        self._p_out = controller.vrs(PRESSURE_NAMES)
        self._p_in = plant.vrs(PRESSURE_NAMES)

    def run(self, k0: int, k1: int, h: float = 1e-3) -> np.ndarray:
        """Steps k0 ... k1-1; rows ``(q..S at t_k, P_k)`` for each k (shape (k1 - k0, 10))."""
        rows = np.empty((k1 - k0, 10))
        p, c = self.plant.slave, self.controller.slave
        for i, k in enumerate(range(k0, k1)):
            y = p.getReal(self._y)
            c.setReal(self._u, y)
            c.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            pressures = c.getReal(self._p_out)
            p.setReal(self._p_in, pressures)
            p.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
            rows[i, :6], rows[i, 6:] = y, pressures
        return rows


@pytest.fixture
def instance_factory() -> Iterator[Callable[[FmuInfo, str], Instance]]:
    """``factory(info, name)`` of :class:`Instance`; every instance still alive is freed at teardown."""
    made: list[Instance] = []

    def factory(info: FmuInfo, name: str) -> Instance:
        made[:] = [inst for inst in made if not inst.freed]  # freed ones need no teardown: let them go
        made.append(Instance(info, name))
        return made[-1]

    yield factory
    for inst in made:
        with contextlib.suppress(Exception):  # terminate may fail for an instance left in error
            inst.free()


@pytest.fixture(scope="session")
def closed_loop() -> type[ClosedLoop]:
    """The :class:`ClosedLoop` class."""
    return ClosedLoop


# ------------------------------------------------------------------------ libcosim and Ecos hosts
JACOBI_OVERRIDES = ("experiment.algorithm=jacobi", "controller.delay_compensation=model")
HOST_RECORD = {
    "plant": ["q1", "q2", "q1dot", "q2dot", "S1", "S2", *PRESSURE_NAMES],
    "controller": [*PRESSURE_NAMES, "q1d", "q2d", "Sd1", "Sd2", *(f"pihat{j}" for j in range(1, 9))],
}


def fmu_types(path: Path) -> dict[str, str]:
    """Variable name -> FMI type of an FMU."""
    return {v.name: v.type for v in fmpy.read_model_description(str(path)).modelVariables}


def host_request(host: str, system, n_steps: int, out: Path, ssp: Path | None = None) -> dict:
    """The JSON request of ``host_runner.py`` for ``system`` (API set-up), or for an SSP archive."""
    parameters = []
    for comp in system.components:
        types = fmu_types(comp.fmu)
        parameters += [
            [comp.name, comp.fmu_name(k), types[comp.fmu_name(k)], v] for k, v in comp.parameters.items()
        ]
    return {
        "host": host,
        "ssp": None if ssp is None else str(ssp),
        "fmus": {c.name: str(c.fmu) for c in system.components},
        "parameters": parameters,
        "connections": [[c.source, c.source_var, c.target, c.target_var] for c in system.connections],
        "parameter_set": "softarm",
        "step": system.experiment.step,
        "n_steps": n_steps,
        "record": HOST_RECORD,
        "out": str(out),
    }


@dataclass(frozen=True)
class HostResult:
    """Samples of one host run: ``"instance.variable"`` -> array (sample j after j steps), the wall time
    of the stepping loop and of the whole subprocess (start-up, loading, stepping) [s]."""

    name: str
    samples: dict[str, np.ndarray]
    wall: float
    n_steps: int
    process_wall: float

    def __getitem__(self, key: str) -> np.ndarray:
        return self.samples[key]


class HostJobs:
    """``host_runner.py`` subprocesses started at once and collected by name (they run in parallel)."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.jobs: dict[str, tuple[subprocess.Popen, dict, float]] = {}

    def start(self, name: str, request: dict) -> None:
        """Launch ``request`` as job ``name``."""
        path = self.workdir / f"{name}.json"
        path.write_text(json.dumps(request), encoding="utf-8")
        proc = subprocess.Popen(
            [sys.executable, str(HERE / "host_runner.py"), str(path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.jobs[name] = (proc, request, time.perf_counter())

    def result(self, name: str, timeout: float = 600.0) -> HostResult:
        """Wait for job ``name``; fail the test with the host's stderr if it did not succeed."""
        proc, request, started = self.jobs[name]
        _, err = proc.communicate(timeout=timeout)
        process_wall = time.perf_counter() - started  # an upper bound when collected late
        if proc.returncode != 0:
            pytest.fail(f"{name}: host_runner exited with {proc.returncode}\n{err[-4000:]}")
        with np.load(request["out"]) as data:
            samples = {k: data[k] for k in data.files if k != "wall"}
            wall = float(data["wall"])
        return HostResult(name, samples, wall, request["n_steps"], process_wall)

    def kill(self) -> None:
        """Stop every job still running."""
        for proc, _, _ in self.jobs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


@pytest.fixture(scope="session")
def ecos_ready(prerequisite, libcosim_ready) -> None:
    """Ecos needs Debian's libtbb12; its wheel ships the ``ecos``/``proxyfmu`` binaries without +x.

    The libcosim runs share a fixture with Ecos (one study), so libcosimpy is checked here as well."""
    if not any("libtbb.so.12" in line for line in _ldconfig()):
        prerequisite("libtbb.so.12 for Ecos", "apt-get install libtbb12; .ci/run installs it")
    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        prerequisite("ecospy", 'pip install -e ".[test]"')
    for exe in ("ecos", "proxyfmu"):
        path = Path(spec.origin).parent / "binaries" / exe
        if path.is_file() and not os.access(path, os.X_OK):
            path.chmod(path.stat().st_mode | 0o111)


@pytest.fixture(scope="session")
def libcosim_ready(prerequisite) -> None:
    """libcosimpy importable (its wheel carries libcosim)."""
    if importlib.util.find_spec("libcosimpy") is None:
        prerequisite("libcosimpy", 'pip install -e ".[test]"')


def _ldconfig() -> list[str]:
    try:
        return subprocess.run(
            ["ldconfig", "-p"], capture_output=True, text=True, check=False
        ).stdout.splitlines()
    except OSError:
        return []


@pytest.fixture(scope="session")
def scenario(plant_fmu: Path, controller_fmu: Path) -> Callable[..., object]:
    """``scenario(name, *overrides)``: a shipped scenario with the session's FMUs, overrides applied."""
    from softarm.orchestrator.system import apply_overrides, load_system

    assert plant_fmu.parent == controller_fmu.parent

    def load(name: str, *overrides: str):
        path = Path(__file__).resolve().parents[2] / "orchestrator" / "study" / "scenarios" / f"{name}.toml"
        return apply_overrides(load_system(path, {"fmus": plant_fmu.parent}), overrides)

    return load


@pytest.fixture(scope="session")
def host_jobs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[HostJobs]:
    """A :class:`HostJobs` for the session; jobs still running at the end are killed."""
    jobs = HostJobs(tmp_path_factory.mktemp("host_jobs"))
    yield jobs
    jobs.kill()


@pytest.fixture(scope="session")
def make_host_request() -> Callable[..., dict]:
    """:func:`host_request`."""
    return host_request


@pytest.fixture(scope="session")
def plant_init_mode_outputs(plant_info: FmuInfo) -> tuple[list[float], list[float]]:
    """The plant's ``q1, q2, q1dot, q2dot`` read in initialization mode, and its ``q1_0 ... q2dot_0``."""
    plant = Instance(plant_info, "plant")
    try:
        plant.slave.setupExperiment(startTime=0.0)
        plant.slave.enterInitializationMode()
        got = plant.slave.getReal(plant.vrs(("q1", "q2", "q1dot", "q2dot")))
        start = plant.slave.getReal(plant.vrs(("q1_0", "q2_0", "q1dot_0", "q2dot_0")))
        plant.slave.exitInitializationMode()
    finally:
        plant.free()
    return got, start
