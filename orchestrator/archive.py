"""A zip archive (an FMU, an SSP) read and unpacked within limits.

What an archive says about its members is checked from its central directory before a byte is
unpacked (:func:`directory_problem`): the number of members, each member's name (no absolute path, no
``..``, no backslash, no symbolic link: :func:`unsafe_member`), each member's size and their total. The
unpacking (:func:`unpack`) then writes at most the declared size of each member: ``zipfile`` stops
reading a member at its declared size and refuses it when its CRC does not match, so a member that lies
about its size (a "zip bomb" whose deflate stream inflates far beyond it) costs at most what it
declared.
"""

from __future__ import annotations

import shutil
import stat
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .errors import OrchestratorError

__all__ = [
    "MAX_EXTRACTED_BYTES",
    "MAX_MEMBERS",
    "MAX_MEMBER_BYTES",
    "ArchiveError",
    "ArchiveLimits",
    "directory_problem",
    "unpack",
    "unsafe_member",
]

#: the largest member of an archive softarm unpacks [bytes]
MAX_MEMBER_BYTES = 512 << 20
#: the most all members of an archive together may unpack to [bytes]
MAX_EXTRACTED_BYTES = 2 << 30
#: the most members an archive may have (our FMUs have about 40; each member costs a file on disk)
MAX_MEMBERS = 10_000


class ArchiveError(OrchestratorError, ValueError):
    """An archive that is refused (beyond a limit, an unsafe member, corrupt) or cannot be unpacked."""


@dataclass(frozen=True)
class ArchiveLimits:
    """The limits an archive must keep to be unpacked.

    Attributes
    ----------
    member_bytes
        The largest member [bytes].
    total_bytes
        All members together [bytes].
    members
        The number of members (folders included).
    """

    member_bytes: int = MAX_MEMBER_BYTES
    total_bytes: int = MAX_EXTRACTED_BYTES
    members: int = MAX_MEMBERS

    def __post_init__(self) -> None:
        for name in ("member_bytes", "total_bytes", "members"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ArchiveError(f"archive limit {name} = {value!r}: give a whole number >= 1")


def unsafe_member(info: zipfile.ZipInfo) -> str | None:
    """Why the member ``info`` may not be unpacked (None: it may): a path that is absolute or leads out of
    the folder it is unpacked into, a backslash (a Windows path, read otherwise elsewhere), or a symbolic
    link (it would point anywhere)."""
    name = info.filename
    path = PurePosixPath(name)
    if path.is_absolute():
        return "has an absolute path"
    if ".." in path.parts:
        return "leads out of the folder it is unpacked into (..)"
    if "\\" in name:
        return "has a backslash in its path"
    if stat.S_ISLNK(info.external_attr >> 16):
        return "is a symbolic link"
    return None


def directory_problem(infos: Sequence[zipfile.ZipInfo], limits: ArchiveLimits | None = None) -> str | None:
    """What the central directory ``infos`` breaks of ``limits`` (default :class:`ArchiveLimits`), one
    line without the archive's name; None when the archive may be unpacked."""
    limits = limits or ArchiveLimits()
    if len(infos) > limits.members:
        return f"has {len(infos)} members, more than the limit of {limits.members}"
    for info in infos:
        why = unsafe_member(info)
        if why is not None:
            return f"member {info.filename!r} {why}: an archive with such a member is refused"
    big = [i for i in infos if i.file_size > limits.member_bytes]
    if big:
        return (
            f"member {big[0].filename!r} unpacks to {big[0].file_size} bytes, more than the limit of "
            f"{limits.member_bytes}"
        )
    total = sum(i.file_size for i in infos)
    if total > limits.total_bytes:
        return f"unpacks to {total} bytes, more than the limit of {limits.total_bytes}"
    return None


def unpack(path: Path, folder: Path, limits: ArchiveLimits | None = None) -> Path:
    """Unpack every member of the archive ``path`` into the new folder ``folder``, within ``limits``.

    Parameters
    ----------
    path
        The archive (a zip file).
    folder
        Where to unpack; created, and must not exist yet. Removed again when the unpacking is refused
        or fails.
    limits
        Default :class:`ArchiveLimits`.

    Returns
    -------
    Path
        ``folder``.

    Raises
    ------
    ArchiveError
        Not a zip archive, a limit or an unsafe member (:func:`directory_problem`), a corrupt member
        (its CRC, a member that inflates beyond its declared size), or the folder cannot be written.
    """
    limits = limits or ArchiveLimits()
    folder.mkdir(parents=True)
    try:
        with zipfile.ZipFile(path) as archive:
            problem = directory_problem(archive.infolist(), limits)
            if problem is not None:
                raise ArchiveError(f"{path}: {problem}")
            for info in archive.infolist():
                target = folder.joinpath(*PurePosixPath(info.filename).parts)
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                # zipfile yields at most file_size bytes of a member, then checks its CRC
                with archive.open(info) as source, target.open("wb") as sink:
                    shutil.copyfileobj(source, sink, 1 << 20)
    except BaseException as exc:  # a Ctrl-C too: nothing half unpacked stays
        shutil.rmtree(folder, ignore_errors=True)
        if isinstance(exc, ArchiveError) or not isinstance(exc, Exception):
            raise
        raise ArchiveError(f"{path}: {_failure(exc, folder)}") from exc
    return folder


def _failure(exc: Exception, folder: Path) -> str:
    if isinstance(exc, zipfile.BadZipFile):
        return f"not a zip archive, or a corrupt one ({exc})"
    if isinstance(exc, OSError):
        return f"cannot be unpacked into {folder}: {exc.strerror or exc}"
    # EOFError, zlib.error, NotImplementedError (a compression method zipfile lacks), ...
    return f"a corrupt zip archive ({type(exc).__name__}: {' '.join(str(exc).split())})"
