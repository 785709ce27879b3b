"""SSP files and the user's files: an export replaces only a regular file and leaves no temporary
behind; unpacking into ``--ssp-extract-dir`` never overwrites a file of the user's."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from softarm.orchestrator import ssp
from softarm.orchestrator.ssp import SSPError, load_ssp
from softarm.orchestrator.study.ssp import export_ssp
from softarm.orchestrator.system import load_system

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def system(plant_fmu: Path, controller_fmu: Path):
    path = REPO / "orchestrator" / "study" / "scenarios" / "default.toml"
    return load_system(path, {"fmus": plant_fmu.parent})


def test_an_export_onto_a_fifo_is_refused_and_the_fifo_stays(system, tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.ssp"
    os.mkfifo(fifo)
    with pytest.raises(SSPError, match=rf"{fifo} exists and is not a regular file"):
        export_ssp(system, fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)  # before: replaced by a zip file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.ssp"]


def test_a_failed_export_leaves_no_temporary_file_and_names_the_file(
    system, tmp_path: Path, monkeypatch
) -> None:
    out = tmp_path / "a.ssp"
    out.write_bytes(b"the previous archive")

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")  # ENOSPC, as a full disk reports it

    monkeypatch.setattr(ssp.zipfile.ZipFile, "writestr", disk_full)
    with pytest.raises(SSPError, match=rf"cannot write {out}: No space left on device \(the disk is full"):
        export_ssp(system, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.ssp"]  # no a.ssp.tmp or other temporary
    assert out.read_bytes() == b"the previous archive"


def test_an_export_keeps_the_usual_file_mode(system, tmp_path: Path) -> None:
    out = export_ssp(system, tmp_path / "a.ssp")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o666 & ~umask  # as a plain open() creates it


def test_unpacking_never_overwrites_a_different_file_of_the_user(system, tmp_path: Path) -> None:
    archive = export_ssp(system, tmp_path / "a.ssp")
    kept = tmp_path / "kept"
    load_ssp(archive, extract_dir=kept)  # into a new folder
    load_ssp(archive, extract_dir=kept)  # again: the same files, written again
    mine = next(p for p in kept.rglob("*") if p.is_file())
    mine.write_bytes(b"the user's own file")
    with pytest.raises(
        SSPError, match=rf"already holds {mine.relative_to(kept)}, different from the archive"
    ):
        load_ssp(archive, extract_dir=kept)
    assert mine.read_bytes() == b"the user's own file"
