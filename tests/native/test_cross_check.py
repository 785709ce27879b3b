"""``softarm cross-check OUT``: the native FMUs as an FMI cross-check vendor folder.

The folder is written once per module, as a user writes it (``python -m softarm cross-check``), from the
session's native FMUs, and checked as a user checks it: ``python -m fmpy.cross_check.validate_vendor_repo``.
An independent run of each FMU alone in FMPy, from its ``_in.csv``, is compared with its ``_ref.csv``,
which softarm's master computed in the closed loop.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.util import read_csv, read_ref_opt_file
from softarm.orchestrator.study.crosscheck import (
    MAX_CSV_BYTES,
    MAX_VARIABLES,
    CrossCheckError,
    validate_entries,
    write_cross_check,
)

pytestmark = pytest.mark.interop

FMI2_PLATFORMS = {"linux64": "linux64", "win64": "win64", "aarch64-linux": "aarch64-linux"}
FMI3_PLATFORMS = {
    "x86_64-linux": "x86_64-linux",
    "x86_64-windows": "x86_64-windows",
    "aarch64-linux": "aarch64-linux",
}


@pytest.fixture(scope="module")
def written(native_builds: list[Path], fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    """``(folder, the command's finished process)``: ``softarm cross-check`` run as a user runs it."""
    out = tmp_path_factory.mktemp("xcheck") / "vendor"
    proc = subprocess.run(
        [sys.executable, "-m", "softarm", "cross-check", str(out), "--fmus", str(fmu_dir)],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, proc


def _model_dirs(out: Path) -> list[Path]:
    return sorted(p.parent for p in (out / "fmus").glob("*/*/*/*/*/*/*.fmu"))


def _result_dirs(out: Path) -> list[Path]:
    return sorted(p.parent for p in (out / "results").glob("*/*/*/*/*/*/*/*/passed"))


def test_fmpys_validator_accepts_the_folder(written) -> None:
    out, command = written
    proc = subprocess.run(
        [sys.executable, "-m", "fmpy.cross_check.validate_vendor_repo", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    models, results = _model_dirs(out), list((out / "results").glob("*/*/*/*/*/*/*/*"))
    assert proc.returncode == 0, proc.stdout  # its exit status is the number of problems
    assert f"0 problems found in {out}" in proc.stdout, proc.stdout
    assert f"Validated {len(models)} FMUs and {len(results)} results" in proc.stdout, proc.stdout
    # it counts, but does not check, FMI 3.0 and aarch64-linux: its per-FMU check on each of them too
    assert validate_entries(out) == []
    # every result that was run here passed, and the command said so, one line each
    assert len(_result_dirs(out)) == len(results) == command.stdout.count("passed ") > 0, command.stdout
    assert not list((out / "results").rglob("failed"))


def test_every_fmi_version_type_and_platform_is_there(written, native_fmus, native3_fmus) -> None:
    """Each model under every platform whose binary it carries; Model Exchange for the plant alone."""
    out, _ = written
    found = {(*p.relative_to(out / "fmus").parts[:3], p.name) for p in _model_dirs(out)}
    expected = set()
    for version, fmus, names in (("2.0", native_fmus, FMI2_PLATFORMS), ("3.0", native3_fmus, FMI3_PLATFORMS)):
        for fmu in fmus.values():
            with zipfile.ZipFile(fmu) as archive:
                carried = {n.split("/")[1] for n in archive.namelist() if n.startswith("binaries/")}
            md = fmpy.read_model_description(str(fmu))
            types = ["cs"] + (["me"] if md.modelExchange is not None else [])
            expected |= {(version, t, names[b], fmu.stem) for t in types for b in carried if b in names}
    assert found == expected
    me = {(v, name) for v, t, _, name in found if t == "me"}
    assert me == {("2.0", "SoftArmPlantNative"), ("3.0", "SoftArmPlantNative3")}
    platforms = {(v, p) for v, _, p, _ in found}
    assert {("2.0", "linux64"), ("3.0", "x86_64-linux")} <= platforms
    assert (out / "README.md").is_file()


def test_sizes_and_columns_keep_to_the_rules(written) -> None:
    """Every CSV within 1 MB (an FMU within 10 MB), at most 10 reference variables, the inputs exactly the
    FMU's (its clock aside), the reference's variables the FMU's outputs, from start to stop time."""
    out, _ = written
    for path in (p for p in out.rglob("*") if p.is_file()):
        assert path.stat().st_size <= (10 * MAX_CSV_BYTES if path.suffix == ".fmu" else MAX_CSV_BYTES), path
    for folder in _model_dirs(out):
        md = fmpy.read_model_description(str(folder / f"{folder.name}.fmu"))
        outputs = {v.name for v in md.modelVariables if v.causality == "output"}
        inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type != "Clock"]
        ref = read_csv(str(folder / f"{folder.name}_ref.csv"))
        opts = read_ref_opt_file(str(folder / f"{folder.name}_ref.opt"))
        names = ref.dtype.names[1:]
        assert 1 <= len(names) <= MAX_VARIABLES and set(names) <= outputs, names
        assert ref["time"][0] == opts["StartTime"] and ref["time"][-1] == opts["StopTime"]
        in_file = folder / f"{folder.name}_in.csv"
        assert in_file.is_file() == bool(inputs)
        if inputs:
            assert list(read_csv(str(in_file)).dtype.names[1:]) == inputs


def test_the_files_are_one_closed_loop(written) -> None:
    """The controller's inputs are the plant's reference and the plant's inputs the controller's
    reference, number for number (identity: the same run, written with 17 digits)."""
    out, _ = written
    base = next(p for p in _model_dirs(out) if p.parts[-6:-3] == ("2.0", "cs", "linux64")).parent
    plant_ref = read_csv(str(base / "SoftArmPlantNative" / "SoftArmPlantNative_ref.csv"))
    plant_in = read_csv(str(base / "SoftArmPlantNative" / "SoftArmPlantNative_in.csv"))
    ctrl_ref = read_csv(str(base / "SoftArmControllerNative" / "SoftArmControllerNative_ref.csv"))
    ctrl_in = read_csv(str(base / "SoftArmControllerNative" / "SoftArmControllerNative_in.csv"))
    for name in ("q1", "q2", "q1dot", "q2dot"):
        np.testing.assert_array_equal(ctrl_in[name], plant_ref[name])
    # the plant's pressures: held over each step, the value after each step time (rows 0, 2, 4, ...)
    # is what the controller's outputs are one communication point later
    for name in ("P1a", "P1b", "P2a", "P2b"):
        np.testing.assert_array_equal(plant_in[name][0::2][:-1], ctrl_ref[name][1:])
    assert np.ptp(plant_ref["q1"]) > 0.1  # the arm moved: the comparison is not of constants


def _simulate(folder: Path, interface: str, rel_tol: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """FMPy runs the FMU of ``folder`` alone from its ``_in.csv``: (its result, the reference)."""
    name = folder.name
    opts = read_ref_opt_file(str(folder / f"{name}_ref.opt"))
    ref = read_csv(str(folder / f"{name}_ref.csv"))
    in_file = folder / f"{name}_in.csv"
    result = fmpy.simulate_fmu(
        str(folder / f"{name}.fmu"),
        fmi_type=interface,
        stop_time=opts["StopTime"],
        step_size=opts["StepSize"] if interface == "CoSimulation" else None,
        output_interval=opts["StepSize"],
        relative_tolerance=opts["RelTol"] if rel_tol is None else rel_tol,
        input=read_csv(str(in_file)) if in_file.is_file() else None,
        output=list(ref.dtype.names[1:]),
    )
    return result, ref


def _at_reference_times(result: np.ndarray, ref: np.ndarray, name: str) -> np.ndarray:
    """``result[name]`` at the reference's times (Model Exchange adds a row at each input event: the
    value after it, the last of the rows of a time, is the value at that time)."""
    t = result["time"]
    last = np.flatnonzero(np.append(np.diff(t) > 0, True))
    index = np.searchsorted(t[last], ref["time"])
    assert np.allclose(t[last][index], ref["time"], rtol=0, atol=1e-12)
    return result[name][last][index]


@pytest.mark.parametrize(
    ("version", "platform", "model"),
    [
        ("2.0", "linux64", "SoftArmPlantNative"),
        ("2.0", "linux64", "SoftArmControllerNative"),
        ("3.0", "x86_64-linux", "SoftArmPlantNative3"),
        ("3.0", "x86_64-linux", "SoftArmControllerNative3"),
        ("2.0", "linux64", "TorquePulseNative"),
    ],
)
def test_fmpy_alone_reproduces_the_co_simulation_reference(written, version, platform, model) -> None:
    """FMPy's own run of the FMU alone equals the reference the master computed in the closed loop, to
    1e-12 relative to each signal's range: the same binary, the same inputs at the same communication
    points, so only the time stamps' rounding differs (FMPy computes its communication points itself and
    interpolates its input table at them; measured 5e-14 rad/s at most, on the plant's q2dot)."""
    out, _ = written
    (folder,) = [
        p for p in _model_dirs(out) if p.parts[-6:-3] == (version, "cs", platform) and p.name == model
    ]
    result, ref = _simulate(folder, "CoSimulation")
    np.testing.assert_allclose(result["time"], ref["time"], rtol=0, atol=1e-12)
    for name in ref.dtype.names[1:]:
        scale = max(np.ptp(ref[name]), np.max(np.abs(ref[name])), 1.0)
        diff = np.max(np.abs(result[name] - ref[name]))
        assert diff <= 1e-12 * scale, (name, diff, scale)


@pytest.mark.parametrize(
    ("version", "platform", "model"),
    [("2.0", "linux64", "SoftArmPlantNative"), ("3.0", "x86_64-linux", "SoftArmPlantNative3")],
)
def test_the_model_exchange_plant_converges_to_its_reference(written, version, platform, model) -> None:
    """Model Exchange: FMPy's CVODE integrates the plant from the held pressures (an input event at each
    step). At the reference's RelTol 1e-6 it stays within 1e-3 rad and 1e-2 rad/s of the reference
    (measured 1.2e-4 rad, 2.4e-3 rad/s: CVODE's error, summed over 2000 restarts); at 1e-9 within 1e-5
    rad and 1e-4 rad/s (measured 5e-7, 1.2e-5): the reference is the solution CVODE converges to, an
    independent integrator, not a copy of the co-simulation's."""
    out, _ = written
    (folder,) = [
        p for p in _model_dirs(out) if p.parts[-6:-3] == (version, "me", platform) and p.name == model
    ]
    for rel_tol, q_tol, qdot_tol in ((None, 1e-3, 1e-2), (1e-9, 1e-5, 1e-4)):
        result, ref = _simulate(folder, "ModelExchange", rel_tol)
        for name in ref.dtype.names[1:]:
            diff = np.max(np.abs(_at_reference_times(result, ref, name) - ref[name]))
            assert diff <= (qdot_tol if name.endswith("dot") else q_tol), (rel_tol, name, diff)


def test_the_command_refuses_a_folder_with_files_and_a_long_run(tmp_path: Path, fmu_dir: Path) -> None:
    (tmp_path / "kept.txt").write_text("x", encoding="utf-8")
    with pytest.raises(CrossCheckError, match=r"exists and is not an empty folder"):
        write_cross_check(tmp_path, fmu_dir)
    assert [p.name for p in tmp_path.iterdir()] == ["kept.txt"]
    with pytest.raises(CrossCheckError, match=r"stop = 40\.0 s is not allowed: it must lie in \(0, 2\] s"):
        write_cross_check(tmp_path / "new", fmu_dir, stop=40.0)
    assert not (tmp_path / "new").exists()


def test_the_command_says_why_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from softarm.orchestrator.study.app.cli import main

    (tmp_path / "kept.txt").write_text("x", encoding="utf-8")
    assert main(["cross-check", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err == f"softarm cross-check: {tmp_path}: exists and is not an empty folder (give a new one)"
