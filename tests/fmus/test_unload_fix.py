"""The build's repair of pythonfmu 0.7's exit-time double release (``fmus.unload_fix``).

The FMUs normally carry our own binary (``fmus/c/python_host/``); pythonfmu's binary, repaired, is what
a build without a C compiler ships. Static checks compare that fallback binary with the one pythonfmu
ships; the memcheck runs show the defect itself: under valgrind the unrepaired binary touches its freed
``shared_ptr`` control block at exit, while the repaired one and ours touch no freed memory.
"""

from __future__ import annotations

import struct
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import pythonfmu
from softarm.fmus.unload_fix import UNLOAD_HOOK, BinaryPatchError, _function_location, patch_unload_hook

SHIPPED = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64" / "libpythonfmu-export.so"

# fmpy's own call sequence with an FMU state round trip, freeInstance included (it dlcloses), N times
# (argv[2]); then the interpreter exits normally
FMPY_CYCLES = """
import gc, sys, fmpy
from fmpy.fmi2 import FMU2Slave
path, cycles = sys.argv[1], int(sys.argv[2])
md = fmpy.read_model_description(path)
unzipped = fmpy.extract(path)
for i in range(cycles):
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


def linux_binary(fmu: Path) -> bytes:
    with zipfile.ZipFile(fmu) as archive:
        (name,) = [n for n in archive.namelist() if n.startswith("binaries/linux64/")]
        return archive.read(name)


def test_repair_changes_only_the_jump_of_the_unload_hook() -> None:
    image = SHIPPED.read_bytes()
    offset, size = _function_location(image, UNLOAD_HOOK, "shipped")
    repaired, changed = patch_unload_hook(image)
    assert changed and len(repaired) == len(image)
    changed_at = [i for i, (a, b) in enumerate(zip(image, repaired, strict=True)) if a != b]
    assert changed_at and set(changed_at) <= set(range(offset + 4, offset + 9))  # after endbr64, in the hook
    assert size == 9 and repaired[offset + 4] == 0xC3  # the hook is now endbr64; ret
    assert patch_unload_hook(repaired) == (repaired, False)  # idempotent


@pytest.fixture(scope="module")
def fallback_plant_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The plant built as on a machine without a C compiler: pythonfmu's binary, repaired."""
    from softarm.fmus import build

    original = build.c_compiler
    build.c_compiler = lambda: None  # module-scoped: restored below, before any other build
    try:
        with pytest.warns(build.NoCompilerWarning, match="softarm env.* in native FMI hosts"):
            return build.build_fmu(build.fmu_spec("SoftArmPlant"), tmp_path_factory.mktemp("fallback"))
    finally:
        build.c_compiler = original


def test_fallback_binary_is_the_shipped_binary_repaired(fallback_plant_fmu: Path) -> None:
    assert linux_binary(fallback_plant_fmu) == patch_unload_hook(SHIPPED.read_bytes())[0]
    with zipfile.ZipFile(fallback_plant_fmu) as archive:  # no interpreter record: pythonfmu reads none
        assert "resources/softarm_python.txt" not in archive.namelist()


@pytest.mark.parametrize("fmu_fixture", ["plant_fmu", "controller_fmu"])
def test_built_binary_is_ours_not_pythonfmus(fmu_fixture: str, request: pytest.FixtureRequest) -> None:
    image = linux_binary(request.getfixturevalue(fmu_fixture))
    assert image[:4] == b"\x7fELF" and UNLOAD_HOOK.encode() not in image and b"fmi2DoStep" in image


def test_repair_refuses_a_binary_it_was_not_written_for() -> None:
    image = SHIPPED.read_bytes()
    with pytest.raises(BinaryPatchError, match="not a 64-bit little-endian ELF"):
        patch_unload_hook(b"MZ" + image[2:], "dll")
    with pytest.raises(BinaryPatchError, match="cut: not a readable ELF shared library"):
        patch_unload_hook(image[:4096], "cut")  # a truncated download
    aarch64 = image[:0x12] + struct.pack("<H", 183) + image[0x14:]
    with pytest.raises(BinaryPatchError, match="ELF machine 183, expected x86-64"):
        patch_unload_hook(aarch64, "arm")
    renamed = image.replace(UNLOAD_HOOK.encode() + b"\0", UNLOAD_HOOK[:-1].encode() + b"X\0")
    with pytest.raises(BinaryPatchError, match=f"renamed: no symbol {UNLOAD_HOOK}"):
        patch_unload_hook(renamed, "renamed")
    offset, _ = _function_location(image, UNLOAD_HOOK, "shipped")
    other_code = image[: offset + 4] + b"\x55" + image[offset + 5 :]  # push %rbp: not the tail call
    with pytest.raises(BinaryPatchError, match="not endbr64; jmp rel32"):
        patch_unload_hook(other_code, "changed")


def test_fmpy_exit_touches_freed_memory_only_without_the_repair(
    plant_fmu: Path, fallback_plant_fmu: Path, memcheck, unrepair_fmu, tmp_path: Path
) -> None:
    broken = unrepair_fmu(plant_fmu, tmp_path / "Unrepaired.fmu")
    runs = {}

    def run(name: str, fmu: Path) -> None:
        log = tmp_path / f"{name}.valgrind"
        proc = memcheck.run([sys.executable, "-c", FMPY_CYCLES, str(fmu), "2"], log)
        assert proc.stdout.strip() == "clean", proc.stderr[-2000:]
        runs[name] = memcheck.freed_memory_reports(log)

    jobs = {"ours": plant_fmu, "repaired": fallback_plant_fmu, "unrepaired": broken}
    with ThreadPoolExecutor(2) as pool:  # two valgrind processes, one per core
        for job in [pool.submit(run, name, fmu) for name, fmu in jobs.items()]:
            job.result()
    assert runs["ours"] == [] and runs["repaired"] == []
    # the check can fail: valgrind sees the second release of the freed control block
    assert any("finalizePythonInterpreter" in r and "size 128 free'd" in r for r in runs["unrepaired"]), runs


@pytest.mark.parametrize("fmu_fixture", ["plant_fmu", "controller_fmu", "fallback_plant_fmu"])
def test_state_serialize_free_cycles_leave_a_clean_heap(
    fmu_fixture: str, request: pytest.FixtureRequest
) -> None:
    """60 cycles without valgrind: a corrupted heap aborts the child ("corrupted double-linked list")."""
    fmu = request.getfixturevalue(fmu_fixture)
    proc = subprocess.run(
        [sys.executable, "-c", FMPY_CYCLES, str(fmu), "60"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0 and proc.stdout.strip().endswith("clean"), proc.stderr[-2000:]
