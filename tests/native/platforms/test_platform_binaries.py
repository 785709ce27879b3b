"""What each native FMU carries: a binary for linux64, win64 and aarch64-linux and the C sources, listed
in ``<SourceFiles>``; the Windows DLL needs nothing but Windows and exports the FMI functions
undecorated; fmpy compiles the sources-only FMU into the binary the build ships."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from softarm.fmus.native_build import MODEL_FILES

MODELS = ("SoftArmPlant", "SoftArmController", "TorquePulse")
FMI_FUNCTIONS = 34  # every FMI 2.0 co-simulation entry point (fmi2Functions.h): 25 common, 9 of CS
ME_FUNCTIONS = 10  # and those of Model Exchange, for a model with continuous states (the plant)
#: the DLLs every Windows has: the kernel and the C runtime (msvcrt, or the UCRT's api sets)
WINDOWS_DLLS = {"KERNEL32.dll", "msvcrt.dll"}


def _tool(name: str, package: str, prerequisite) -> str:
    path = shutil.which(name)
    if path is None:
        prerequisite(name, f"apt-get install {package}")
    return path


@pytest.mark.parametrize("model", MODELS)
def test_three_binaries_and_the_sources(model: str, native_fmus: dict[str, Path]) -> None:
    from softarm.fmus.native_build import compiled_files

    identifier = f"{model}Native"
    with zipfile.ZipFile(native_fmus[model]) as archive:
        names = archive.namelist()
        root = ET.fromstring(archive.read("modelDescription.xml"))
    binaries = sorted(n for n in names if n.startswith("binaries/"))
    assert binaries == sorted(
        [
            f"binaries/linux64/{identifier}.so",
            f"binaries/win64/{identifier}.dll",
            f"binaries/aarch64-linux/{identifier}.so",
        ]
    )
    listed = [f.get("name") for f in root.findall("CoSimulation/SourceFiles/File")]
    # the files the build compiles, in its order; each one is in sources/ beside the headers it includes
    assert listed == [p.name for p in compiled_files(model)]
    assert {f"sources/{name}" for name in listed} <= set(names)
    for tag in ("ModelExchange", "CoSimulation"):
        for interface in root.findall(tag):
            assert [child.tag for child in interface] == ["SourceFiles"], tag


def test_every_interface_element_gets_the_source_files() -> None:
    from softarm.fmus.native_build import add_source_files

    root = ET.fromstring(
        '<fmiModelDescription><ModelExchange modelIdentifier="m"><SourceFiles><File name="old.c"/>'
        '</SourceFiles></ModelExchange><CoSimulation modelIdentifier="m"/><ModelVariables/>'
        "</fmiModelDescription>"
    )
    add_source_files(root, ["a.c", "b.c"])
    for tag in ("ModelExchange", "CoSimulation"):
        assert [f.get("name") for f in root.findall(f"{tag}/SourceFiles/File")] == ["a.c", "b.c"], tag
    assert root.find("ModelVariables") is not None and len(root.findall("*/SourceFiles")) == 2


def _unzipped(fmu: Path, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(dest)
    return dest


@pytest.mark.parametrize("model", MODELS)
def test_the_dll_needs_only_windows_and_exports_the_fmi_functions(
    model: str, native_fmus: dict[str, Path], prerequisite, tmp_path: Path
) -> None:
    objdump = _tool("x86_64-w64-mingw32-objdump", "binutils-mingw-w64-x86-64", prerequisite)
    dll = _unzipped(native_fmus[model], tmp_path) / "binaries" / "win64" / f"{model}Native.dll"
    header = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
    assert (
        "file format pei-x86-64"
        in subprocess.run([objdump, "-f", str(dll)], capture_output=True, text=True, check=True).stdout
    )
    imported = {line.split(":", 1)[1].strip() for line in header.splitlines() if "DLL Name:" in line}
    # no libgcc_s_seh-1.dll, no libwinpthread-1.dll: libgcc is linked in
    assert imported <= WINDOWS_DLLS | {n for n in imported if n.lower().startswith("api-ms-win-crt-")}, (
        imported
    )
    assert "KERNEL32.dll" in imported
    exports = header.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
    names = [line.split()[-1] for line in exports.splitlines() if line.strip().startswith("[")]
    # undecorated (no _name@bytes) and nothing but the FMI 2.0 functions of its interfaces
    expected = FMI_FUNCTIONS + (ME_FUNCTIONS if MODEL_FILES[model].model_exchange else 0)
    assert len(names) == expected and all(n.startswith("fmi2") and "@" not in n for n in names), names
    assert "fmi2DoStep" in names and "fmi2Instantiate" in names


@pytest.mark.parametrize("model", MODELS)
def test_the_aarch64_binary_needs_libc_and_libm_only(
    model: str, native_fmus: dict[str, Path], prerequisite, tmp_path: Path
) -> None:
    readelf = _tool("readelf", "binutils", prerequisite)
    so = _unzipped(native_fmus[model], tmp_path) / "binaries" / "aarch64-linux" / f"{model}Native.so"
    header = subprocess.run([readelf, "-h", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    assert "AArch64" in header
    needed = {line.split("[")[1].rstrip("]") for line in header.splitlines() if "(NEEDED)" in line}
    assert needed <= {"libc.so.6", "libm.so.6"}, needed


def test_a_platform_without_its_compiler_is_skipped_with_one_line(
    monkeypatch, tmp_path: Path, capsys
) -> None:
    from softarm.fmus.native_build import NoCompilerError, platform_compilers

    # a PATH with the machine's compiler only (as cc): no cross compiler, no $CC
    (tmp_path / "cc").symlink_to(shutil.which("cc") or shutil.which("gcc") or "/usr/bin/gcc")
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    import platform

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("written for an x86-64 machine (its cc builds linux64)")
    found = platform_compilers()
    assert [p.name for p in found] == ["linux64"]
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2, lines  # one per platform skipped
    assert "skipping win64" in lines[0] and "x86_64-w64-mingw32-gcc" in lines[0]
    assert "gcc-mingw-w64-x86-64" in lines[0]
    assert "skipping aarch64-linux" in lines[1] and "gcc-aarch64-linux-gnu" in lines[1]
    with pytest.raises(NoCompilerError, match="no C compiler for win64"):
        platform_compilers(("win64",))


def test_an_unknown_platform_is_refused() -> None:
    from softarm.fmus.platforms import UnknownPlatformError, select_platforms

    with pytest.raises(
        UnknownPlatformError, match=r"unknown platform 'darwin64'.*linux64, win64, aarch64-linux"
    ):
        select_platforms(["linux64", "darwin64"])
    assert [p.name for p in select_platforms(["aarch64-linux", "linux64"])] == ["linux64", "aarch64-linux"]


def test_fmpy_builds_the_sources_into_the_shipped_binary(
    native_fmus: dict[str, Path], run_both, prerequisite, tmp_path: Path
) -> None:
    """The FMU with its binaries removed (sources only), compiled by fmpy's ``build_platform_binary``
    (CMake and this machine's compiler), runs the default loop as the shipped linux64 binary does."""
    import fmpy
    from fmpy.build import build_platform_binary
    from softarm.orchestrator.master import simulate

    if shutil.which("cmake") is None:
        prerequisite("cmake (fmpy builds the sources with it)", "apt-get install cmake")
    folder = tmp_path / "fmus"
    folder.mkdir()
    for model in ("SoftArmPlant", "SoftArmController"):
        unzipped = tmp_path / model
        _unzipped(native_fmus[model], unzipped)
        shutil.rmtree(unzipped / "binaries")
        assert fmpy.supported_platforms(str(native_fmus[model]))[0] == "c-code"
        build = tmp_path / f"{model}_build"
        build.mkdir()
        build_platform_binary(unzipped, build)
        assert (
            unzipped / "binaries" / fmpy.platform / f"{model}Native{fmpy.sharedLibraryExtension}"
        ).is_file()
        with zipfile.ZipFile(folder / f"{model}Native.fmu", "w") as archive:
            for path in sorted(unzipped.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(unzipped).as_posix())
    system, _, shipped = run_both("default", ["experiment.stop=2.0"])
    from softarm.orchestrator.system import replace_fmu

    for comp in system.components:
        model = Path(comp.fmu).stem
        system = replace_fmu(system, comp.name, folder / f"{model}Native.fmu")
    rebuilt = simulate(system, validate=False)
    assert rebuilt.columns == shipped.columns
    # 1e-12 relative: fmpy's CMake build is -O3 without -ffp-contract=off; x86-64 has no fused
    # multiply-add in its baseline, so nothing is contracted and the numbers are in fact identical
    np.testing.assert_allclose(rebuilt.data, shipped.data, rtol=1e-12, atol=0.0)
    same = np.array_equal(rebuilt.data, shipped.data)
    print(f"fmpy's build of the sources: bit for bit the shipped binary's run: {same}")
    assert np.ptp(shipped["plant.q1"]) > 0.05  # the arm moved


@pytest.mark.parametrize("model", MODELS)
def test_the_fmi3_fmus_carry_a_binary_per_platform_tuple_each_self_contained(
    model: str, native3_fmus: dict[str, Path], prerequisite, tmp_path: Path
) -> None:
    """FMI 3.0's platform tuples: one FMU for every platform. The Windows DLL imports only what every
    Windows has and exports the FMI 3.0 functions undecorated; the ARM library needs libc and libm."""
    objdump = _tool("x86_64-w64-mingw32-objdump", "binutils-mingw-w64-x86-64", prerequisite)
    readelf = _tool("readelf", "binutils", prerequisite)
    identifier = f"{model}Native3"
    with zipfile.ZipFile(native3_fmus[model]) as archive:
        binaries = sorted(n for n in archive.namelist() if n.startswith("binaries/"))
    assert binaries == [
        f"binaries/aarch64-linux/{identifier}.so",
        f"binaries/x86_64-linux/{identifier}.so",
        f"binaries/x86_64-windows/{identifier}.dll",
    ]
    folder = _unzipped(native3_fmus[model], tmp_path)
    header = subprocess.run(
        [objdump, "-p", str(folder / "binaries" / "x86_64-windows" / f"{identifier}.dll")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    imported = {line.split(":", 1)[1].strip() for line in header.splitlines() if "DLL Name:" in line}
    assert imported <= WINDOWS_DLLS | {n for n in imported if n.lower().startswith("api-ms-win-crt-")}, (
        imported
    )
    exports = header.split("[Ordinal/Name Pointer] Table", 1)[1].split("\n\n", 1)[0]
    names = [line.split()[-1] for line in exports.splitlines() if line.strip().startswith("[")]
    assert names and all(n.startswith("fmi3") and "@" not in n for n in names), names
    assert {"fmi3InstantiateCoSimulation", "fmi3DoStep", "fmi3GetFloat64"} <= set(names)
    arm = subprocess.run(
        [readelf, "-h", "-d", str(folder / "binaries" / "aarch64-linux" / f"{identifier}.so")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "AArch64" in arm
    needed = {line.split("[")[1].rstrip("]") for line in arm.splitlines() if "(NEEDED)" in line}
    assert needed <= {"libc.so.6", "libm.so.6"}, needed
