"""The native FMUs in the ``ecos`` command-line host of the ecospy wheel, started as its users start it:
on an SSP exported with the native FMUs, from an environment holding nothing but a ``PATH`` with the one
program Ecos runs (``unzip``, which unpacks the archive) and no Python interpreter on it.

The glibc loader lists every shared object it initialises (``LD_DEBUG=libs``): the native run loads the
FMUs' binaries, libc, libm and Ecos's own libraries and no libpython; a short run of the pythonfmu export
under the same environment loads libpython (the check can tell them apart).

Ecos is a Jacobi master, so its CSV is compared with softarm's master in Jacobi mode on the same native
FMUs over the whole 40 s default study. Ecos's CSV holds every value with six decimals (``%f``): the
tolerance is half a unit of the sixth decimal (5e-7 in rad, Pa and N.m/rad) plus 1e-10 for the rounding
of a printed ~1e5 Pa back to a double (ulp 1.5e-11) and Ecos's own arithmetic of the transfer; a shifted
sample or a different coupling moves q by more than 1e-4 rad and P by more than 1 Pa within 5 s.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.interop

STOP = 40.0  # s: the default study, at the SSP's 1 ms step
STEP = 1e-3
JACOBI = ("experiment.algorithm=jacobi", "controller.delay_compensation=model")
COMPARED = (
    "plant.q1", "plant.q2", "plant.S1", "plant.S2",
    *(f"controller.{p}" for p in ("P1a", "P1b", "P2a", "P2b")),
)  # fmt: skip
PRINTED = 5e-7  # half a unit of the sixth decimal that Ecos's CSV writes
TRANSFER = 1e-10  # reading a printed ~1e5 Pa back, and Ecos's transfer of the values


@pytest.fixture(scope="module")
def ecos(prerequisite) -> Path:
    """The ``ecos`` binary of the ecospy wheel, made executable (the wheel ships it without +x)."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or spec.origin is None:
        prerequisite("ecospy", 'pip install -e ".[test]"')
    listed = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, check=False).stdout
    if "libtbb.so.12" not in listed:
        prerequisite("libtbb.so.12 for Ecos", "apt-get install libtbb12; .ci/run installs it")
    folder = Path(spec.origin).parent / "binaries"
    for exe in ("ecos", "proxyfmu"):
        path = folder / exe
        if path.is_file() and not os.access(path, os.X_OK):
            path.chmod(path.stat().st_mode | 0o111)
    return folder / "ecos"


@pytest.fixture(scope="module")
def bare_environment(tmp_path_factory: pytest.TempPathFactory, prerequisite) -> dict[str, str]:
    """``{"PATH": a folder holding only unzip}``: no interpreter can be found on it."""
    unzip = shutil.which("unzip")
    if unzip is None:
        prerequisite("unzip (Ecos unpacks SSP archives with it)", "apt-get install unzip")
    tools = tmp_path_factory.mktemp("bare_path")
    (tools / "unzip").symlink_to(unzip)
    for name in ("python", "python3", "python3.11", "python3.12", "python3.13"):
        assert shutil.which(name, path=str(tools)) is None, name
    return {"PATH": str(tools)}


def read_ecos_csv(path: Path) -> dict[str, np.ndarray]:
    """The Real columns of Ecos's CSV as ``instance.variable``, and ``time``."""
    with path.open(encoding="utf-8") as f:
        rows = [row for row in csv.reader(f) if row]
    header = [h.strip() for h in rows[0]]
    keep = [j for j, h in enumerate(header) if h == "time" or h.endswith("[REAL]")]
    data = np.array([[float(row[j]) for j in keep] for row in rows[1:]])
    return {header[j].replace("::", ".").removesuffix("[REAL]"): data[:, i] for i, j in enumerate(keep)}


def run_ecos(ecos: Path, ssp: Path, stop: float, env: dict[str, str], cwd: Path) -> tuple[Path, set[str]]:
    """Ecos's CLI on ``ssp`` in ``cwd``: its CSV and the shared objects the loader initialised."""
    argv = [str(ecos), "simulate", "--path", str(ssp), "--stepSize", repr(STEP), "--stopTime", repr(stop)]
    from softarm.orchestrator.ssp import PARAMETER_SET

    argv += ["--noParallel", "--parameterSet", PARAMETER_SET]
    cwd.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        argv, cwd=cwd, env={**env, "LD_DEBUG": "libs"}, capture_output=True, text=True, timeout=1800
    )
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    loaded = set(re.findall(r"calling init: (\S+)", proc.stderr))
    assert loaded, proc.stderr[-3000:]  # the loader's list is there: an empty set would prove nothing
    (out,) = cwd.glob("*.csv")
    return out, loaded


def test_ecos_cli_runs_the_native_fmus_without_python(
    ecos: Path,
    bare_environment: dict[str, str],
    fmu_dir: Path,
    native_fmus,
    to_native,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.app.cli import main
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    # the archive as a user writes it: softarm export-ssp default X.ssp --native
    monkeypatch.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
    ssp = tmp_path / "default.ssp"
    assert main(["export-ssp", "default", str(ssp), "--native"]) == 0
    with zipfile.ZipFile(ssp) as zf:
        fmus = sorted(Path(n).name for n in zf.namelist() if n.endswith(".fmu"))
    assert fmus == ["SoftArmControllerNative.fmu", "SoftArmPlantNative.fmu"]
    native = to_native(load_scenario("default", fmu_dir)[0])
    out, loaded = run_ecos(ecos, ssp, STOP, bare_environment, tmp_path / "native")
    assert not [lib for lib in loaded if "python" in Path(lib).name.lower()], sorted(loaded)
    assert any(Path(lib).name == "SoftArmPlantNative.so" for lib in loaded), sorted(loaded)

    run = read_ecos_csv(out)
    # sample 0 after init, then one per step; Ecos accumulates time in floats and may stop one step
    # short of stopTime
    n = len(run["time"])
    assert n in (round(STOP / STEP), round(STOP / STEP) + 1), n
    np.testing.assert_allclose(run["time"], np.arange(n) * STEP, rtol=0, atol=PRINTED)
    master = simulate(apply_overrides(native, [*JACOBI, f"experiment.stop={STOP!r}"]), validate=False)
    assert master.error is None
    worst = {}
    for column in COMPARED:
        # sample 0 of S is the stiffness of the pressures the plant left initialisation with: softarm's
        # master lets the plant leave first, with the controller's start values (0 Pa, so S = 0), Ecos
        # shows 5.0004 N.m/rad; from sample 1 on both are the stiffness of the pressures held over the
        # last step, the trajectories the same
        first = 1 if column in ("plant.S1", "plant.S2") else 0
        ours = np.asarray(master[column], float)[first:n]
        worst[column] = float(np.max(np.abs(run[column][first:] - ours)))
        np.testing.assert_allclose(run[column][first:], ours, rtol=0, atol=PRINTED + TRANSFER, err_msg=column)
    print("Ecos CLI against softarm's master, max |difference| per column:", worst)
    assert np.ptp(run["plant.q1"]) > 0.1  # the arm moved: the comparison is not of constants


def test_the_library_check_sees_python_in_a_pythonfmu_run(
    ecos: Path, bare_environment: dict[str, str], fmu_dir: Path, plant_fmu: Path, tmp_path: Path
) -> None:
    # the same environment and check on the pythonfmu export (0.01 s is enough to load the FMUs): its
    # binaries start an interpreter, and libpython is among the loaded objects
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.study.ssp import export_ssp

    system, _ = load_scenario("default", fmu_dir)
    ssp = export_ssp(system, tmp_path / "default.ssp")
    _, loaded = run_ecos(ecos, ssp, 0.01, bare_environment, tmp_path / "python")
    assert [lib for lib in loaded if Path(lib).name.startswith("libpython")], sorted(loaded)


def test_ecos_cli_runs_the_fmi3_fmus(
    ecos: Path, bare_environment: dict[str, str], fmu_dir: Path, native_fmus, tmp_path: Path
) -> None:
    """Ecos takes FMI 3.0 FMUs (through fmi4c), as plain co-simulation (``eventModeUsed = false``): the
    SSP 1.0 export of the FMI 3.0 pair runs to softarm's Jacobi master's numbers on the same FMUs.

    fmi4c frees the ``clocks`` array of each clocked variable twice (once after reading the variable,
    once in ``fmi4c_freeFmu``), so with the clocked controller Ecos aborts (SIGABRT, "double free or
    corruption") after it has written its CSV; with the FMI 3.0 plant alone (no clocks) it exits 0.
    Either way the CSV it wrote is checked."""
    import signal

    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.ssp import PARAMETER_SET
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.study.ssp import export_ssp
    from softarm.orchestrator.system import apply_overrides, replace_fmu

    stop = 10.0
    system, _ = load_scenario("default", fmu_dir)
    for label, models in (
        ("fmi3", ("SoftArmPlantNative3", "SoftArmControllerNative3")),
        ("fmi3-plant", ("SoftArmPlantNative3", "SoftArmControllerNative")),
    ):
        swapped = replace_fmu(system, "plant", fmu_dir / f"{models[0]}.fmu")
        swapped = replace_fmu(swapped, "controller", fmu_dir / f"{models[1]}.fmu")
        ssp = export_ssp(swapped, tmp_path / f"{label}.ssp")
        cwd = tmp_path / label
        cwd.mkdir()
        argv = [str(ecos), "simulate", "--path", str(ssp), "--stepSize", repr(STEP), "--stopTime", repr(stop)]
        argv += ["--noParallel", "--parameterSet", PARAMETER_SET]
        proc = subprocess.run(
            argv, cwd=cwd, env=bare_environment, capture_output=True, text=True, timeout=1800
        )
        clocked = label == "fmi3"
        if clocked and proc.returncode == -signal.SIGABRT:
            assert "double free or corruption" in proc.stderr + proc.stdout, proc.stderr[-3000:]
            assert "Wrote CSV data" in proc.stdout + proc.stderr  # the run itself completed
        else:
            assert proc.returncode == 0, (label, proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
        (out,) = cwd.glob("*.csv")
        run = read_ecos_csv(out)
        n = len(run["time"])
        assert n in (round(stop / STEP), round(stop / STEP) + 1), n
        master = simulate(apply_overrides(swapped, [*JACOBI, f"experiment.stop={stop!r}"]), validate=False)
        assert master.error is None
        for column in COMPARED:
            first = 1 if column in ("plant.S1", "plant.S2") else 0  # see the test above
            ours = np.asarray(master[column], float)[first:n]
            np.testing.assert_allclose(
                run[column][first:], ours, rtol=0, atol=PRINTED + TRANSFER, err_msg=f"{label} {column}"
            )
        assert np.ptp(run["plant.q1"]) > 0.1
