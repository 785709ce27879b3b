"""A build in a process that already runs softarm FMUs: the FMUs it writes are complete, and the FMUs it
runs keep running.

Every pythonfmu FMU carries pythonfmu's Python files in ``resources/pythonfmu`` and its binary puts
``resources/`` first on ``sys.path``; an FMU instantiated before pythonfmu was imported leaves that copy
in ``sys.modules``. The child starts that way (fmpy first, no pythonfmu import), so the test can fail.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

CHILD = r"""
import json, sys, zipfile
from pathlib import Path
import fmpy
from fmpy.fmi2 import FMU2Slave

fmu, out = sys.argv[1], Path(sys.argv[2])
md = fmpy.read_model_description(fmu)
slave = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(fmu),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="before")
slave.instantiate()
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()
shadowed = sys.modules["pythonfmu"].__file__

from softarm.fmus.build import build_fmu, fmu_spec

built = build_fmu(fmu_spec("SoftArmPlant"), out)
slave.doStep(0.0, 1e-3)  # the running instance, after the build
q = slave.getReal([md.modelVariables[0].valueReference])
slave.terminate()
slave.freeInstance()
print(json.dumps({"shadowed": shadowed, "built": str(built), "after": sys.modules["pythonfmu"].__file__,
                  "entries": zipfile.ZipFile(built).namelist()}))
"""


def test_a_build_beside_a_running_fmu_packs_the_installed_pythonfmu(plant_fmu: Path, tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(plant_fmu), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    # the precondition that made builds lose their binary: the FMU's own copy of pythonfmu was loaded
    assert "resources" in Path(report["shadowed"]).parts, report["shadowed"]
    assert report["after"] == report["shadowed"], "the running FMU's modules are put back"
    entries = report["entries"]
    assert f"binaries/linux64/{Path(report['built']).stem}.so" in entries
    assert any(e.startswith("resources/pythonfmu/") and e.endswith(".py") for e in entries), entries
    with zipfile.ZipFile(report["built"]) as built, zipfile.ZipFile(plant_fmu) as reference:
        assert sorted(built.namelist()) == sorted(reference.namelist())


def test_a_build_replaces_an_fmu_in_one_rename(tmp_path: Path, monkeypatch) -> None:
    """A sweep or run reading ``fmus/`` while ``softarm build`` runs sees the previous FMU until the new
    one is repaired (pythonfmu's own output lacks the repairs: fmpy validation fails on it)."""
    from softarm.fmus import build

    previous = tmp_path / "SoftArmPlant.fmu"
    previous.write_bytes(b"the previous FMU")
    seen: list[bytes] = []
    repair = build._repair_archive

    def watching(fmu: Path, *args, **kwargs) -> None:
        seen.append(previous.read_bytes())  # while pythonfmu's unrepaired FMU exists
        repair(fmu, *args, **kwargs)
        seen.append(previous.read_bytes())  # repaired, not yet renamed into place

    monkeypatch.setattr(build, "_repair_archive", watching)
    built = build.build_fmu(build.fmu_spec("SoftArmPlant"), tmp_path)
    assert built == previous
    assert seen == [b"the previous FMU"] * 2
    with zipfile.ZipFile(built) as archive:
        assert "binaries/linux64/SoftArmPlant.so" in archive.namelist()
    assert [p.name for p in tmp_path.iterdir()] == ["SoftArmPlant.fmu"]  # nothing left beside it
