"""Session fixtures: FMUs built once per test session, and a minimal fmpy driver that keeps the log."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NoReturn

import fmpy
import pytest
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from softarm.orchestrator.slaves import free_instance


class FmuDriver:
    """One FMU instance driven by name through fmpy, with every log message kept in :attr:`log`."""

    def __init__(self, path: Path, instance_name: str = "instance") -> None:
        self.md = fmpy.read_model_description(str(path))
        self.unzipped = fmpy.extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.log: list[tuple[int, str, str]] = []

        def logger(env, name, status, category, message):
            self.log.append((status, (category or b"").decode(), (message or b"").decode()))

        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.slave = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.unzipped,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.slave.instantiate(loggingOn=True, callbacks=self._callbacks)

    def set(self, **values: float | str | int) -> None:
        for name, value in values.items():
            kind = self.types[name]
            if kind == "Real":
                self.slave.setReal([self.vr[name]], [float(value)])
            elif kind == "Integer":
                self.slave.setInteger([self.vr[name]], [int(value)])
            elif kind == "String":
                self.slave.setString([self.vr[name]], [str(value)])
            else:
                self.slave.setBoolean([self.vr[name]], [bool(value)])

    def get(self, *names: str) -> list[float]:
        return self.slave.getReal([self.vr[n] for n in names])

    def initialize(self, start_time: float = 0.0, **values: float | str | int) -> None:
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        self.set(**values)
        self.slave.exitInitializationMode()

    def close(self) -> None:
        self.slave.terminate()
        free_instance(self.slave)

    def messages(self, status: int | None = None) -> list[str]:
        return [m for s, _, m in self.log if status is None or s == status]


#: the signals a run, a sweep and the tests' Ctrl-C cases rely on
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@pytest.fixture(scope="session")
def session_dispositions() -> dict[int, object]:
    """How the stop signals were handled when the session started: Python's own handlers, or ignored
    (pytest started under nohup or as a background job)."""
    return {sig: signal.getsignal(sig) for sig in _STOP_SIGNALS}


@pytest.fixture(autouse=True)
def signal_dispositions(session_dispositions: dict[int, object]) -> Iterator[None]:
    """Each test starts with the stop signals as the session started with them: unblocked in the main
    thread and handled, in Python's table and in the kernel's, as then. A test or a library loaded
    into a test process (an FMU's binary, a co-simulation tool's) that changes them, underneath Python
    or not, would make every later Ctrl-C test of that process and of the processes it starts fail."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    for sig, handler in session_dispositions.items():
        if handler is not None:  # set again, always: a C library's own handler is not visible from here
            signal.signal(sig, handler)  # Python's table and the kernel's disposition as at the start
    yield


@pytest.fixture(scope="session", autouse=True)
def session_temp(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Every temporary file of the session in a folder of its own, which pytest removes with its older
    runs: the FMUs fmpy unpacks for the drivers of these tests (which free their instances and leave
    the folders), and those of every process a test starts (``TMPDIR`` is inherited)."""
    folder = tmp_path_factory.mktemp("tmp")
    saved = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"] = tempfile.tempdir = str(folder)
    try:
        yield folder
    finally:
        if saved[0] is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = saved[0]
        tempfile.tempdir = saved[1]


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where this session builds its FMUs."""
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def write_study() -> Callable[..., tuple[int, list[str]]]:
    """``write_study(out, [(system, label, rel), ...], draw=False, csv=False) -> (exit status, lines
    printed)``; ``csv``: the CSV text too (``softarm run --csv``).

    The runs (the main run first, ``rel == ""``) written as ``softarm run`` writes them: the study's
    products, child processes, a staging folder committed in place of ``out`` when every run finished
    (:func:`softarm.orchestrator.runner.run_study`); an unfinished study leaves its partial folder.
    """

    def write(out: Path, runs: list, draw: bool = False, csv: bool = False) -> tuple[int, list[str]]:
        from softarm.orchestrator.runner import StudyRun, run_study
        from softarm.orchestrator.study.app.cli import report_study
        from softarm.orchestrator.study.products import REF
        from softarm.orchestrator.study.runs import COMPANIONS, RUN_FILES

        lines: list[str] = []
        outcome = run_study(
            [StudyRun(system, label, rel) for system, label, rel in runs],
            out,
            draw=draw,
            run_files=RUN_FILES,
            run_dirs=tuple(c.directory for c in COMPANIONS.values()),
            echo=lines.append,
            products=REF,
            csv=csv,
        )
        return report_study(outcome, lines.append), lines  # as `softarm run` prints it

    return write


@pytest.fixture(scope="session")
def plant_fmu(fmu_dir: Path) -> Path:
    """``SoftArmPlant.fmu`` built once per session by the project's own build."""
    from softarm.fmus.build import build_fmu, fmu_spec

    return build_fmu(fmu_spec("SoftArmPlant"), fmu_dir)


@pytest.fixture(scope="session")
def controller_fmu(fmu_dir: Path) -> Path:
    """``SoftArmController.fmu`` built once per session by the project's own build."""
    from softarm.fmus.build import build_fmu, fmu_spec

    return build_fmu(fmu_spec("SoftArmController"), fmu_dir)


@pytest.fixture(scope="session")
def native_builds(
    fmu_dir: Path, plant_fmu: Path, controller_fmu: Path, prerequisite: Callable[[str, str], NoReturn]
) -> list[Path]:
    """Every native FMU (FMI 2.0 and FMI 3.0), built by ``softarm build --native``'s function into the
    session's FMU folder, beside the pythonfmu FMUs (``plant_fmu``, ``controller_fmu``, and the pulse
    built here). Once per session: a second build into the same folder would give the files new
    GUIDs under binaries a test process may have loaded already."""
    from softarm.fmus.build import build_fmu, c_compiler, fmu_spec
    from softarm.fmus.native_build import build_native

    if c_compiler() is None:
        prerequisite("a C compiler (cc, gcc or $CC)", "apt-get install gcc")
    build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    return build_native(fmu_dir)


@pytest.fixture
def open_fmu() -> Iterator:
    """Factory ``open_fmu(path, name)`` of :class:`FmuDriver`; every instance is freed at teardown."""
    drivers: list[FmuDriver] = []

    def factory(path: Path, instance_name: str = "instance") -> FmuDriver:
        drivers.append(FmuDriver(path, instance_name))
        return drivers[-1]

    yield factory
    for driver in drivers:
        try:
            driver.close()
        except Exception:
            free_instance(driver.slave)


class Memcheck:
    """valgrind's memcheck around a subprocess, reporting only accesses to freed memory.

    An embedded CPython and the dynamic loader produce reports that are not ours (uninitialised reads in
    ``strncmp`` of ld.so, pymalloc arenas); ``--undef-value-errors=no`` and ``PYTHONMALLOC=malloc`` remove
    most of them, and :meth:`freed_memory_reports` keeps the reports that name a freed block.
    """

    def __init__(self, executable: str) -> None:
        self.executable = executable

    def run(
        self, argv: list[str], log: Path, env: dict[str, str] | None = None
    ) -> subprocess.CompletedProcess:
        """Run ``argv`` under memcheck with its report in ``log``."""
        command = [
            self.executable,
            "--tool=memcheck",
            "--undef-value-errors=no",
            "--leak-check=no",
            "--num-callers=16",
            f"--log-file={log}",
            *argv,
        ]
        environment = {**(os.environ if env is None else env), "PYTHONMALLOC": "malloc"}
        return subprocess.run(
            command, env=environment, capture_output=True, text=True, timeout=600, check=False
        )

    @staticmethod
    def freed_memory_reports(log: Path) -> list[str]:
        """The error reports in ``log`` about an address inside a block that was freed."""
        reports, current = [], []
        for line in log.read_text(encoding="utf-8", errors="replace").splitlines():
            text = re.sub(r"^==\d+== ?", "", line)
            if text.strip():
                current.append(text)
                continue
            if current and any("free'd" in t for t in current):
                reports.append("\n".join(current))
            current = []
        if current and any("free'd" in t for t in current):
            reports.append("\n".join(current))
        return reports


#: start of the reason of every skip for a missing interop prerequisite (``.ci/run`` counts them)
MISSING_PREREQUISITE = "missing prerequisite:"


def interop_required() -> bool:
    """Whether a missing interop prerequisite fails instead of skipping: in CI (``CI=true``, as CI sets
    it) or with ``SOFTARM_REQUIRE_INTEROP=1`` (``SOFTARM_REQUIRE_VALGRIND=1``, the older name, too)."""
    env = os.environ
    return (
        env.get("CI", "").lower() in ("true", "1")
        or env.get("SOFTARM_REQUIRE_INTEROP") == "1"
        or env.get("SOFTARM_REQUIRE_VALGRIND") == "1"
    )


def missing_prerequisite(what: str, how: str) -> NoReturn:
    """Skip the test for a missing interop prerequisite (libtbb, ecospy, libcosimpy, a C compiler,
    valgrind), or fail it where :func:`interop_required`."""
    if interop_required():
        pytest.fail(f"{MISSING_PREREQUISITE} {what} is required (CI, SOFTARM_REQUIRE_INTEROP=1): {how}")
    pytest.skip(f"{MISSING_PREREQUISITE} {what} ({how})")


@pytest.fixture(scope="session")
def prerequisite() -> Callable[[str, str], NoReturn]:
    """:func:`missing_prerequisite`, for the conftest files below this one."""
    return missing_prerequisite


@pytest.fixture(scope="session")
def memcheck() -> Memcheck:
    """:class:`Memcheck`; a missing valgrind skips, or fails in CI (:func:`interop_required`)."""
    executable = shutil.which("valgrind")
    if executable is None:
        missing_prerequisite("valgrind", "apt-get install valgrind; .ci/run installs it")
    return Memcheck(executable)


@pytest.fixture(scope="session")
def unrepair_fmu() -> Callable[[Path, Path], Path]:
    """``unrepair_fmu(fmu, dest)``: a copy of ``fmu`` whose Linux binary is the one pythonfmu ships,
    without the build's exit-time repair (:mod:`fmus.unload_fix`), to show what the repair prevents."""
    import pythonfmu

    shipped = (
        Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"
    )

    def factory(fmu: Path, dest: Path) -> Path:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as out:
            for info in src.infolist():
                is_binary = info.filename.startswith("binaries/linux64/")
                out.writestr(info, shipped.read_bytes() if is_binary else src.read(info))
        return dest

    return factory
