"""The native FMUs on each of their platforms: the C test host (``tests/interop/fmu_host.c``) compiled for
the platform and run where the platform's binary runs (linux64 here, win64 under Wine, aarch64-linux under
qemu-user), and the default study's closed loop (runs A and B in one host process) once per platform per
session.

A missing cross compiler, Wine or qemu skips a platform's tests with ``missing prerequisite: ...``, which
fails them in CI (``.ci/run`` installs them: gcc-mingw-w64-x86-64, wine64, qemu-user,
gcc-aarch64-linux-gnu, libc6-dev-arm64-cross).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
import numpy as np
import pytest

HOST_SOURCE = Path(__file__).resolve().parents[2] / "interop" / "fmu_host.c"
PLATFORM_NAMES = ("linux64", "win64", "aarch64-linux")
#: Debian's wine64 installs its loader here, not on PATH
WINE_LOADER = Path("/usr/lib/wine/wine64")
#: the quiet Wine of the tests: no debug channels, no .NET or Gecko installer dialogs in a fresh prefix
WINE_ENVIRONMENT = {"WINEDEBUG": "-all", "WINEDLLOVERRIDES": "mscoree,mshtml="}
#: the recorded columns of each run (the exchange format's inputs: exchange_from_results)
PLANT_COLUMNS = ("q1", "q2", "q1dot", "q2dot")
CONTROLLER_COLUMNS = (
    "q1d",
    "q2d",
    "Sd1",
    "Sd2",
    "P1a",
    "P1b",
    "P2a",
    "P2b",
    *(f"pihat{j}" for j in range(1, 9)),
)
MEASURED = ("q1", "q2", "q1dot", "q2dot", "S1", "S2")
PRESSURES = ("P1a", "P1b", "P2a", "P2b")
#: the default study: run A and its constant-stiffness run B (AC7)
STUDY = {"A": "default", "B": "constant-stiffness"}


def dpkg_files(package: str) -> list[str]:
    """The files a Debian package installed (empty when it is not installed or there is no dpkg)."""
    if shutil.which("dpkg") is None:
        return []
    proc = subprocess.run(["dpkg", "-L", package], capture_output=True, text=True, check=False)
    return proc.stdout.splitlines() if proc.returncode == 0 else []


def wine_loader() -> str | None:
    """Wine's 64-bit loader: ``wine64`` on PATH, else where Debian's wine64 package put it."""
    found = shutil.which("wine64")
    if found is not None:
        return found
    for path in [*dpkg_files("wine64"), str(WINE_LOADER)]:
        if path.endswith("/wine64") and os.access(path, os.X_OK) and Path(path).is_file():
            return path
    return None


def aarch64_sysroot() -> Path | None:
    """The folder holding the aarch64 dynamic loader and C library (``libc6-arm64-cross``)."""
    for path in dpkg_files("libc6-arm64-cross"):
        if path.endswith("/lib/ld-linux-aarch64.so.1"):
            return Path(path).parents[1]
    default = Path("/usr/aarch64-linux-gnu")
    return default if (default / "lib" / "ld-linux-aarch64.so.1").is_file() else None


@dataclass(frozen=True)
class PlatformHost:
    """The C host compiled for one platform, and how to start it on this machine.

    Attributes
    ----------
    platform
        The ``binaries/`` folder it loads from.
    executable
        The compiled host.
    launcher
        The emulator's command line before the host (empty: run directly).
    env
        The host process's environment.
    """

    platform: str
    executable: Path
    launcher: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)

    @property
    def windows(self) -> bool:
        return self.platform == "win64"

    def path(self, path: Path) -> str:
        """``path`` as the host sees it (Wine maps the Unix root to drive Z:)."""
        return "Z:" + str(path).replace("/", "\\") if self.windows else str(path)

    def run(
        self, plan: Path, out: Path, timeout: float = 1800.0
    ) -> tuple[subprocess.CompletedProcess, float]:
        """Run the host on ``plan`` writing ``out``; the finished process and its wall time [s]."""
        argv = [*self.launcher, str(self.executable), self.path(plan), self.path(out)]
        started = time.perf_counter()
        proc = subprocess.run(
            argv, env=self.env, capture_output=True, text=True, timeout=timeout, check=False
        )
        return proc, time.perf_counter() - started


@pytest.fixture(scope="session")
def platform_host(tmp_path_factory: pytest.TempPathFactory, prerequisite) -> Callable[[str], PlatformHost]:
    """``platform_host(name)``: the C host for a platform, compiled once per session (with the compiler
    the FMU build uses for that platform) and ready to start."""
    from softarm.fmus.build import fmi_headers
    from softarm.fmus.platforms import platform_compiler, select_platforms

    made: dict[str, PlatformHost] = {}

    def get(name: str) -> PlatformHost:
        if name in made:
            return made[name]
        (target,) = select_platforms([name])
        compiler = platform_compiler(target)
        if compiler is None:
            prerequisite(
                f"a C compiler for {name} ({target.cross_compilers[0]})", f"apt-get install {target.package}"
            )
        folder = tmp_path_factory.mktemp(f"host_{name}")
        exe = folder / ("fmu_host.exe" if name == "win64" else "fmu_host")
        argv = [compiler, "-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{fmi_headers()}", "-pthread"]
        # Windows: winpthreads and libgcc linked in, so that the host needs nothing beside it in Wine
        argv += (
            ["-static", "-o", str(exe), str(HOST_SOURCE)]
            if name == "win64"
            else ["-o", str(exe), str(HOST_SOURCE), "-ldl"]
        )
        subprocess.run(argv, check=True, capture_output=True, text=True)
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin")}
        launcher: tuple[str, ...] = ()
        if name == "win64":
            loader = wine_loader()
            if loader is None:
                prerequisite("wine64 (to run the win64 binaries)", "apt-get install wine64")
            # a fresh prefix per session: its first start creates it (a few seconds)
            env |= {"WINEPREFIX": str(folder / "wineprefix"), "HOME": str(folder), **WINE_ENVIRONMENT}
            launcher = (loader,)
        elif name == "aarch64-linux" and not _runs_here(target):
            qemu, sysroot = shutil.which("qemu-aarch64"), aarch64_sysroot()
            if qemu is None:
                prerequisite("qemu-aarch64 (to run the aarch64-linux binaries)", "apt-get install qemu-user")
            if sysroot is None:
                prerequisite(
                    "the aarch64 C library (libc6-arm64-cross)", "apt-get install libc6-dev-arm64-cross"
                )
            launcher = (qemu, "-L", str(sysroot))
        made[name] = PlatformHost(name, exe, launcher, env)
        return made[name]

    return get


def _runs_here(target) -> bool:
    import platform

    return platform.machine().lower() in target.machines and platform.system() == target.system


@dataclass(frozen=True)
class UnzippedFmu:
    """An unzipped native FMU and its variables."""

    folder: Path
    identifier: str
    guid: str
    vr: dict[str, int]
    types: dict[str, str]

    def binary(self, platform: str) -> Path:
        suffix = ".dll" if platform == "win64" else ".so"
        return self.folder / "binaries" / platform / f"{self.identifier}{suffix}"


@pytest.fixture(scope="session")
def unzipped_native(
    native_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, UnzippedFmu]:
    """``class name -> UnzippedFmu`` of the session's native FMUs (every platform inside)."""
    out = {}
    for model, path in native_fmus.items():
        md = fmpy.read_model_description(str(path))
        folder = tmp_path_factory.mktemp(f"{model}_unzipped")
        with zipfile.ZipFile(path) as archive:
            archive.extractall(folder)
        out[model] = UnzippedFmu(
            folder,
            md.coSimulation.modelIdentifier,
            md.guid,
            {v.name: v.valueReference for v in md.modelVariables},
            {v.name: v.type for v in md.modelVariables},
        )
    return out


def study_plan(host: PlatformHost, fmus: dict[str, UnzippedFmu], systems: dict, n_steps: int) -> str:
    """The host plan of runs A and B side by side (instances ``<role><run>``), each wired as its
    scenario, with the scenario's parameters, recording the plant state and the controller's outputs."""
    models = {"plant": fmus["SoftArmPlant"], "controller": fmus["SoftArmController"]}
    lines = [f"experiment\t0.0\t0.001\t{n_steps}"]
    order = []
    for run, system in systems.items():
        for role in ("controller", "plant"):  # the scenarios' order: controller first
            fmu = models[role]
            uri = (fmu.folder / "resources").as_uri()
            name = f"{role}{run}"
            lines.append(
                f"fmu\t{name}\t{fmu.identifier}\t{fmu.guid}\t{host.path(fmu.binary(host.platform))}\t{uri}"
            )
            order.append(name)
        p, c = models["plant"], models["controller"]
        lines += [f"connect\tplant{run}\t{p.vr[v]}\tcontroller{run}\t{c.vr[v]}" for v in MEASURED]
        lines += [f"connect\tcontroller{run}\t{c.vr[v]}\tplant{run}\t{p.vr[v]}" for v in PRESSURES]
        for comp in system.components:
            fmu = models[comp.name]
            for key, value in comp.parameters.items():
                kind = fmu.types[key].lower()
                text = repr(float(value)) if kind == "real" else str(int(value))
                lines.append(f"{kind}\t{comp.name}{run}\t{fmu.vr[key]}\t{text}")
        lines += [f"output\tplant{run}\t{p.vr[v]}\tplant{run}.{v}" for v in PLANT_COLUMNS]
        lines += [f"output\tcontroller{run}\t{c.vr[v]}\tcontroller{run}.{v}" for v in CONTROLLER_COLUMNS]
    lines.append("order\t" + "\t".join(order))
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class PlatformStudy:
    """The default study's runs on one platform: exchange tables (``"A"``, ``"B"``) and the host's wall
    time [s] (start-up, loading and 2 x 40 s of closed loop)."""

    platform: str
    exchange: dict[str, np.ndarray]
    wall: float


def exchange_tables(csv: Path, systems: dict, n_steps: int) -> dict[str, np.ndarray]:
    """The exchange tables of the host's CSV (``n_steps + 1`` rows of ``study_plan``'s outputs).

    The host writes row k before any doStep at t_k: the plant's outputs at t_k, the controller's from
    its doStep at t_k-1. The exchange format's row k has the controller's values computed at t_k, so
    they are taken from row k + 1 (the host runs one step beyond the study's last row for that).
    """
    from softarm.orchestrator.results import Results
    from softarm.orchestrator.study.runs import exchange_from_results

    header = csv.read_text(encoding="utf-8").split("\n", 1)[0].split(",")
    data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    out = {}
    for run, system in systems.items():
        names = [f"plant.{v}" for v in PLANT_COLUMNS] + [f"controller.{v}" for v in CONTROLLER_COLUMNS]
        columns = [data[:-1, header.index(f"plant{run}.{v}")] for v in PLANT_COLUMNS]
        columns += [data[1:, header.index(f"controller{run}.{v}")] for v in CONTROLLER_COLUMNS]
        table = np.column_stack([np.arange(n_steps) * 1e-3, *columns])
        results = Results(("time", *names), ("s", *(None for _ in names)), table)
        out[run] = exchange_from_results(results, system)
    return out


@pytest.fixture(scope="session")
def platform_study(
    platform_host, unzipped_native, fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> Callable[[str], PlatformStudy]:
    """``platform_study(name)``: the default study (runs A and B, 40 s each) in the platform's C host,
    run once per session per platform."""
    from softarm.orchestrator.study.runs import load_scenario

    done: dict[str, PlatformStudy] = {}

    def get(name: str) -> PlatformStudy:
        if name not in done:
            host = platform_host(name)
            if not unzipped_native["SoftArmPlant"].binary(name).is_file():
                pytest.fail(
                    f"the native FMUs carry no {name} binary (was its compiler missing at build time?)"
                )
            systems = {run: load_scenario(scenario, fmu_dir)[0] for run, scenario in STUDY.items()}
            rows = round(systems["A"].experiment.stop / systems["A"].experiment.step) + 1
            work = tmp_path_factory.mktemp(f"study_{name}")
            plan = work / "plan.txt"
            plan.write_text(study_plan(host, unzipped_native, systems, rows), encoding="utf-8")
            out = work / "out.csv"
            proc, wall = host.run(plan, out)
            assert proc.returncode == 0, proc.stderr[-3000:]
            done[name] = PlatformStudy(name, exchange_tables(out, systems, rows), wall)
            print(f"{name}: default study (A and B, 40 s each) in the C host: {wall:.2f} s wall")
        return done[name]

    return get
