"""The guarded unpacking of an archive (:mod:`orchestrator.archive`): its limits, checked from the zip
directory before a byte is written; members that lie about their size; unsafe member names, refused for
an FMU as for an SSP. The zip bombs here are small on disk (a few hundred kB at most) and bounded."""

from __future__ import annotations

import stat
import struct
import zipfile
from pathlib import Path

import pytest
from softarm.orchestrator.archive import (
    MAX_MEMBERS,
    ArchiveError,
    ArchiveLimits,
    directory_problem,
    unpack,
    unsafe_member,
)
from softarm.orchestrator.preflight import fmu_file_problems
from softarm.orchestrator.ssp import SSPError, load_ssp

ZEROS = 50 << 20  # bytes: 50 MiB of zeros, about 50 kB deflated


def _zeros(path: Path, size: int = ZEROS, name: str = "resources/zeros.bin") -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf, zf.open(name, "w") as f:
        block = bytes(1 << 20)
        for _ in range(size >> 20):
            f.write(block)
    return path


def _declare_size(path: Path, size: int) -> Path:
    """Make the only member of ``path`` declare ``size`` bytes (local header and central directory),
    whatever its deflate stream inflates to."""
    data = bytearray(path.read_bytes())
    local, central = data.index(b"PK\x03\x04"), data.index(b"PK\x01\x02")
    struct.pack_into("<I", data, local + 22, size)  # uncompressed size of the local file header
    struct.pack_into("<I", data, central + 24, size)  # ... and of the central directory entry
    path.write_bytes(bytes(data))
    return path


def test_a_member_beyond_the_limit_is_refused_before_anything_is_unpacked(tmp_path: Path) -> None:
    bomb = _zeros(tmp_path / "bomb.zip")
    assert bomb.stat().st_size < 200_000  # small on disk
    limits = ArchiveLimits(member_bytes=10 << 20)
    with pytest.raises(ArchiveError, match=rf"'resources/zeros.bin' unpacks to {ZEROS} bytes, more than the "
                       rf"limit of {10 << 20}"):  # fmt: skip
        unpack(bomb, tmp_path / "out", limits)
    assert not (tmp_path / "out").exists()
    # the same archive within the limits unpacks to the same bytes (the positive control)
    out = unpack(bomb, tmp_path / "ok", ArchiveLimits(member_bytes=ZEROS))
    assert (out / "resources" / "zeros.bin").stat().st_size == ZEROS


def test_the_total_of_the_members_has_its_limit(tmp_path: Path) -> None:
    archive = tmp_path / "two.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("a.bin", bytes(600))
        zf.writestr("b.bin", bytes(600))
    with pytest.raises(ArchiveError, match="unpacks to 1200 bytes, more than the limit of 1000"):
        unpack(archive, tmp_path / "out", ArchiveLimits(member_bytes=1000, total_bytes=1000))


def test_a_member_that_inflates_beyond_its_declared_size_is_refused(tmp_path: Path) -> None:
    # 50 MiB of zeros declaring 1000 bytes: zipfile stops at the declared size, whose CRC does not match
    liar = _declare_size(_zeros(tmp_path / "liar.zip"), 1000)
    assert zipfile.ZipFile(liar).infolist()[0].file_size == 1000
    with pytest.raises(ArchiveError, match="corrupt"):
        unpack(liar, tmp_path / "out", ArchiveLimits(member_bytes=1000))
    assert not (tmp_path / "out").exists()  # nothing half unpacked stays


def test_the_number_of_members_has_a_limit(tmp_path: Path) -> None:
    many = tmp_path / "many.zip"
    with zipfile.ZipFile(many, "w") as zf:
        for k in range(60):
            zf.writestr(f"resources/{k}.txt", b"")
    with pytest.raises(ArchiveError, match="has 60 members, more than the limit of 50"):
        unpack(many, tmp_path / "out", ArchiveLimits(members=50))
    assert len(list(unpack(many, tmp_path / "ok", ArchiveLimits(members=60)).rglob("*.txt"))) == 60


def test_an_fmu_with_more_members_than_the_default_limit_is_refused_by_the_preflight(tmp_path: Path) -> None:
    # the limit softarm run, check and qualify apply (an FMU of 200 000 members took > 15 s per case)
    many = tmp_path / "many.fmu"
    with zipfile.ZipFile(many, "w") as zf:
        zf.writestr("modelDescription.xml", b"<fmiModelDescription/>")
        for k in range(MAX_MEMBERS):
            zf.writestr(f"resources/{k}", b"")
    problems, binary = fmu_file_problems(many)
    assert [(p.kind, p.message) for p in problems] == [
        ("file", f"has {MAX_MEMBERS + 1} members, more than the limit of {MAX_MEMBERS}")
    ]
    assert binary is None


def _with_member(path: Path, info: zipfile.ZipInfo, data: bytes = b"x") -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", b"<fmiModelDescription/>")
        zf.writestr(info, data)
    return path


def _link(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.create_system = 3  # Unix: the mode is in the high bits of external_attr
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info


@pytest.mark.parametrize(
    ("info", "why"),
    [
        (zipfile.ZipInfo("../outside.txt"), "leads out of the folder it is unpacked into"),
        (zipfile.ZipInfo("resources/../../outside.txt"), "leads out of the folder it is unpacked into"),
        (zipfile.ZipInfo("/etc/outside.txt"), "has an absolute path"),
        (zipfile.ZipInfo("resources\\win.txt"), "has a backslash in its path"),
        (_link("resources/link"), "is a symbolic link"),
    ],
    ids=["dotdot", "dotdot-inside", "absolute", "backslash", "symlink"],
)
def test_unsafe_members_are_refused_in_an_fmu_as_in_an_ssp(
    tmp_path: Path, info: zipfile.ZipInfo, why: str
) -> None:
    assert why in (unsafe_member(info) or "")
    fmu = _with_member(tmp_path / "evil.fmu", info, b"/etc/passwd")
    problems, _ = fmu_file_problems(fmu)
    assert [p.kind for p in problems] == ["file"] and why in problems[0].message, problems
    with pytest.raises(ArchiveError, match=why):
        unpack(fmu, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with pytest.raises(SSPError, match=f"unsafe entry .*{why}"):
        load_ssp(_with_member(tmp_path / "evil.ssp", info), extract_dir=tmp_path / "ssp")


def test_ordinary_members_are_safe_and_unpack_to_their_bytes(tmp_path: Path) -> None:
    archive = tmp_path / "fine.zip"
    contents = {"modelDescription.xml": b"<x/>", "binaries/linux64/m.so": bytes(range(256)) * 40,
                "resources/a/b.txt": b"b", "documentation/": b""}  # fmt: skip
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in contents.items():
            zf.writestr(name, data)
    with zipfile.ZipFile(archive) as zf:
        assert directory_problem(zf.infolist()) is None
        assert all(unsafe_member(i) is None for i in zf.infolist())
    out = unpack(archive, tmp_path / "out")
    for name, data in contents.items():  # what unpack wrote against what zipfile reads: identical
        target = out / name
        assert target.is_dir() if name.endswith("/") else target.read_bytes() == data


def test_archive_limits_are_whole_numbers_of_at_least_one() -> None:
    for bad in ({"members": 0}, {"member_bytes": -1}, {"total_bytes": 1.5}, {"members": True}):
        with pytest.raises(ArchiveError, match="give a whole number >= 1"):
            ArchiveLimits(**bad)
