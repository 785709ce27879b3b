"""The output folder as a transaction: one run per folder (an OS lock), a staging folder, an atomic swap.

A ``softarm run --out DIR`` never writes into ``DIR``. It

1. takes an exclusive ``flock`` on ``.DIR.lock`` beside ``DIR`` (released by the kernel when the process
   ends, however it ends; the file is removed when the command is done) and looks at the locks of the
   folders above and below ``DIR``: a second run or sweep into ``DIR``, into a folder holding it or
   into one inside it is refused at once with the holder's pid (one lock per tree, :func:`output_lock`),
2. checks that ``DIR`` is absent, empty or a softarm result folder of its kind, known by its marker file
   (:class:`FolderKind`, :func:`check_folder`; anything else is refused, never replaced),
3. creates the staging folder ``DIR.partial-<UTC time>`` beside ``DIR`` with a ``metadata.json`` in every run
   folder saying ``"status": "running"`` (written and fsynced before anything else),
4. lets the runs write there; each run replaces its ``metadata.json`` last,
5. and only when every run finished: marks every ``metadata.json`` ``"complete": true`` with the list of
   the files written (size, sha256: :func:`written_files`, checked by :func:`require_complete`), fsyncs
   every file and folder, and swaps the staging folder with ``DIR`` in one
   ``renameat2(RENAME_EXCHANGE)`` (a plain ``rename`` when ``DIR`` does not exist; where the file
   system has no such swap, the entries are exchanged, recorded first in ``.DIR.exchange`` beside it,
   and metadata.json replaced last, so ``DIR`` never goes missing; a process killed in the middle
   leaves the record, and the next run, sweep, ``verify``, ``plot`` or ``clean`` of ``DIR`` completes
   the exchange and says so: :func:`repair_exchange`), then removes the previous run.

A ``softarm sweep --out DIR`` does the same (its journal is its marker, and it writes one folder): both
go through :class:`OutputTransaction`. So at every instant ``DIR`` holds the previous complete run or
the new complete run. A run that did not finish stays in ``DIR.partial-<time>`` with its rows, its
``metadata.json`` saying why (status ``"running"`` if the process was killed), ``"complete": false``;
``softarm verify`` and ``softarm plot`` refuse it (:func:`require_complete`).

Test hook (for the signal tests, not for users): with ``SOFTARM_TEST_PAUSE=<phase>`` and
``SOFTARM_TEST_PAUSE_FILE=<path>`` in the environment, the process that reaches ``<phase>`` writes
``<path>`` (its pid and the phase) and waits there until it gets SIGINT, SIGTERM or SIGHUP, which it
then handles as it would have without the pause, or until ``<path>`` is deleted (at most
:data:`PAUSE_LIMIT_S`). Phases: ``start`` (the first instruction of ``softarm run``), ``prepare``
(before the lock: nothing touched yet), ``load``, ``step``,
``write:<file name>`` (``write:figures`` for the figures), ``commit``, ``exchange`` (in the exchange of
entries, with part of each result in ``DIR``; with ``SOFTARM_TEST_NO_SWAP=1``, which makes
:func:`commit` take that path); ``<phase>@<sub-folder>``
pauses the companion run (e.g. ``step@constant-stiffness``).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import fnmatch
import glob
import json
import os
import shutil
import signal
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .errors import OrchestratorError
from .stopping import STOP_SIGNALS

__all__ = [
    "FolderKind",
    "OutputBusyError",
    "OutputFolderError",
    "OutputTransaction",
    "check_folder",
    "check_replaceable",
    "check_written",
    "clean",
    "commit",
    "create_staging",
    "discard_target",
    "finalize_partial",
    "is_softarm_journal",
    "is_softarm_run",
    "is_softarm_sweep",
    "leftovers",
    "output_lock",
    "pause_point",
    "record_written",
    "recover_exchange",
    "repair_exchange",
    "require_complete",
    "require_folder",
    "run_folder",
    "running_metadata",
    "write_json_atomic",
    "written_files",
]

METADATA_NAME = "metadata.json"
#: metadata.json's list of the files the run wrote: ``{relative path: {"bytes": size, "sha256": hex}}``
WRITTEN_KEY = "written"
PAUSE_ENV, PAUSE_FILE_ENV = "SOFTARM_TEST_PAUSE", "SOFTARM_TEST_PAUSE_FILE"
PAUSE_LIMIT_S = 120.0
NO_SWAP_ENV = "SOFTARM_TEST_NO_SWAP"
PARTIAL_TAG, REPLACED_TAG = ".partial-", ".replaced-"
_AT_FDCWD, _RENAME_EXCHANGE = -100, 2


class OutputFolderError(OrchestratorError):
    """The output folder cannot be used (not creatable, not writable, holds files softarm did not write)."""


class OutputBusyError(OutputFolderError):
    """Another softarm run holds the output folder's lock."""


# --------------------------------------------------------------------------------- lock
def lock_path(out: Path) -> Path:
    """The lock file of output folder ``out``: ``.NAME.lock`` beside it (it survives the folder swap,
    and is removed when its holder is done)."""
    return out.parent / f".{out.name}.lock"


@contextlib.contextmanager
def output_lock(out: Path) -> Iterator[Path]:
    """Hold the exclusive OS lock (``flock``) of ``out`` and of its tree while the block runs.

    One lock per tree: besides its own lock, a run or sweep into ``out`` is refused while a run or sweep
    holds the lock of a folder above ``out`` (which would replace ``out``) or below it (which ``out``'s
    run would replace). Each holder takes its own lock first and then looks at the others' (a lock
    file that another holds is busy), so of two that start at the same moment at least one sees the
    other. The holder removes its lock file when the block ends, still holding the lock; one that takes
    a lock file which was removed meanwhile (its inode is no longer the path's) takes the path's anew.
    The kernel drops the lock when the process ends (also on SIGKILL), so a lock file a killed process
    left behind is never stale: it only holds that process's pid, and the next run takes it and
    removes it.

    Raises
    ------
    OutputBusyError
        Another process holds the lock of ``out``, of a folder above it or of one below it; the message
        names the folder and the pid.
    OutputFolderError
        The parent folder cannot be created or the lock file cannot be opened.
    """
    out = Path(os.path.abspath(out))
    path = lock_path(out)
    fd = _take_lock(out, path)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        _refuse_held_tree(out)
        yield path
    finally:
        with contextlib.suppress(OSError):  # removed while held: no other holder can have it
            path.unlink()
        os.close(fd)  # releases the lock


def _take_lock(out: Path, path: Path) -> int:
    """The descriptor of ``path``, created if needed, with its exclusive lock taken; the file is the
    path's (a holder that removed it between our open and our lock leaves us an orphan: taken again)."""
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputFolderError(f"output folder {out} cannot be created: {exc.strerror or exc}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            busy = _busy(out, out, fd)
            os.close(fd)
            raise busy from None
        except BaseException:
            os.close(fd)
            raise
        try:
            held, named = os.fstat(fd), os.stat(path)
            if (held.st_dev, held.st_ino) == (named.st_dev, named.st_ino):
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


def _busy(out: Path, holder_folder: Path, fd: int) -> OutputBusyError:
    holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
    if holder_folder == out:
        where = f"output folder {out} is in use by another softarm run (pid {holder})"
    else:
        relation = "holds it" if out.is_relative_to(holder_folder) else "lies inside it"
        where = (
            f"output folder {out} is in use: another softarm run or sweep (pid {holder}) writes "
            f"{holder_folder}, which {relation}"
        )
    return OutputBusyError(f"{where}; wait for it to end or choose another --out")


def _refuse_held_tree(out: Path) -> None:
    """Raise :class:`OutputBusyError` if a lock of a folder above or below ``out`` is held."""
    candidates = [lock_path(folder) for folder in out.parents if folder.parent != folder]
    if out.is_dir() and not out.is_symlink():
        for root, dirs, files in os.walk(out):
            dirs[:] = [d for d in dirs if not os.path.islink(os.path.join(root, d))]
            candidates += [Path(root) / f for f in files if f.startswith(".") and f.endswith(".lock")]
    for candidate in candidates:
        try:
            fd = os.open(candidate, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:  # no lock file (or none we may read): no run holds that folder
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                folder = candidate.parent / candidate.name[1 : -len(".lock")]
                raise _busy(out, folder, fd) from None
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


# --------------------------------------------------------------------------------- target check
#: the statuses of a softarm result folder's metadata.json (a run's, a sweep's): "running" while it is
#: being written (or when its process was killed), then how it ended
RUN_STATUSES = ("running", "ok", "error", "interrupted")
#: how a run or a sweep ended (a run's report): every status but "running"
ENDED_STATUSES = RUN_STATUSES[1:]
#: what every metadata.json softarm writes for a run holds, from its first ("running") version on
_RUN_KEYS = frozenset({"scenario", "status", "complete", "created", "pid"})


@dataclass(frozen=True)
class FolderKind:
    """What one kind of softarm result folder holds, and how softarm knows that it wrote one.

    The one rule of "is this folder ours" (:func:`check_folder`), for a study's runs and for a sweep
    alike: each kind is recognised by its own marker file.

    Attributes
    ----------
    noun
        What writes such a folder, in the messages: ``"run"`` or ``"sweep"``.
    marker
        The file whose content says that softarm wrote the folder (a run's ``metadata.json``, a sweep's
        journal).
    owns
        ``owns(path of the marker) -> bool``: the marker holds what softarm writes there.
    files
        Names (or ``fnmatch`` patterns) of the files it writes in the folder.
    folders
        Sub-folders it writes whole (a sweep's kept results).
    companions
        Sub-folders that are folders of the same kind (a study's companion runs): they hold its files
        and their own marker; the lock, exchange record, partial and replaced folders a command into one
        of them leaves beside it are ours too.
    example
        A folder name to suggest (``--out results``).
    option
        The command's option that names the folder, in the messages (``--out``).
    error
        The exception a refusal raises.
    """

    noun: str
    marker: str
    owns: Callable[[Path], bool]
    files: tuple[str, ...]
    folders: tuple[str, ...] = ()
    companions: tuple[str, ...] = ()
    example: str = "results"
    option: str = "--out"
    error: type[OutputFolderError] = OutputFolderError

    def writes(self, entry: Path) -> bool:
        """``entry`` is a file of a name this kind writes."""
        return entry.is_file() and any(fnmatch.fnmatchcase(entry.name, f) for f in self.files)

    def left_by_companion(self, name: str) -> bool:
        """``name`` is what a command into a companion folder D leaves beside D (its lock, its exchange
        record, its partial and replaced folders)."""
        return any(
            name in (lock_path(Path(d)).name, exchange_path(Path(d)).name)
            or name.startswith(f"{d}{PARTIAL_TAG}")
            or name.startswith(f"{d}{REPLACED_TAG}")
            for d in self.companions
        )


def run_folder(run_files: tuple[str, ...], run_dirs: tuple[str, ...] = ()) -> FolderKind:
    """The folder of a study's runs: the files ``run_files``, companion runs in ``run_dirs``, each known by
    a softarm run's ``metadata.json`` (:func:`is_softarm_run`)."""
    return FolderKind("run", METADATA_NAME, _softarm_metadata, run_files, companions=run_dirs)


def check_folder(out: Path, kind: FolderKind) -> None:
    """Refuse ``out`` unless it is absent, empty, or holds only what a softarm ``kind`` wrote there.

    Raises
    ------
    OutputFolderError
        (``kind.error``) ``out`` is a symbolic link or not a folder, it or its parent folder is not
        writable, it holds anything softarm did not write, or files of ``kind`` without its marker
        (e.g. another program's ``results.csv``).
    """
    fail = kind.error
    if out.is_symlink():  # the swap would replace the link, not the folder it points to
        raise fail(f"output folder {out} is a symbolic link; give the folder it points to ({out.resolve()})")
    if out.exists() and not out.is_dir():
        raise fail(f"output folder {out} exists and is not a folder; choose another {kind.option}")
    # (a parent that is a file is said by the lock: the folder "cannot be created")
    if out.parent.is_dir() and not os.access(out.parent, os.W_OK | os.X_OK):
        raise fail(f"output folder {out}: its parent folder is not writable")
    if not out.exists():
        return
    if not os.access(out, os.W_OK | os.X_OK):
        raise fail(f"output folder {out} is not writable")
    present = sorted(out.iterdir())
    foreign: list[str] = []
    for entry in present:
        if kind.left_by_companion(entry.name):
            continue
        folder = entry.is_dir() and not entry.is_symlink()
        if entry.name in kind.companions and folder:
            foreign += [f"{entry.name}/{e.name}" for e in sorted(entry.iterdir()) if not kind.writes(e)]
        elif not (entry.name in kind.folders and folder) and not kind.writes(entry):
            foreign.append(entry.name)
    # what it wrote needs its marker beside it: OUT's own, or each companion folder's
    if not foreign:
        mine = [e for e in present if e.name in kind.folders or kind.writes(e)]
        companions = [e for e in present if e.name in kind.companions and e.is_dir() and any(e.iterdir())]
        marked = [out] if mine else companions
        if not all(kind.owns(folder / kind.marker) for folder in marked):
            foreign = [e.name for e in present]
    if foreign:
        shown = ", ".join(foreign[:8]) + (", ..." if len(foreign) > 8 else "")
        raise fail(
            f"output folder {out} holds {shown} but no softarm {kind.noun} there wrote them: softarm did not "
            f"write them and will not overwrite them (a {kind.noun} replaces the whole folder); choose "
            "another folder"
        )


def check_replaceable(out: Path, run_files: tuple[str, ...], run_dirs: tuple[str, ...]) -> None:
    """:func:`check_folder` of a study's runs (:func:`run_folder`)."""
    check_folder(out, run_folder(run_files, run_dirs))


def is_softarm_run(meta: object) -> bool:
    """``meta`` (a parsed metadata.json) is one softarm wrote for a run: its keys and a known status.

    A file with only ``scenario`` and ``status`` (easily written by anyone) is not enough.
    """
    return (
        isinstance(meta, dict)
        and _RUN_KEYS <= set(meta)
        and meta["status"] in RUN_STATUSES
        and isinstance(meta["complete"], bool)
        and isinstance(meta["scenario"], str)
    )


def is_softarm_journal(journal: Path) -> bool:
    """``journal`` is a softarm sweep's journal: its first line is the header a sweep writes."""
    try:
        with journal.open(encoding="utf-8") as fh:
            first = fh.readline()
    except (OSError, UnicodeDecodeError):
        return False
    try:
        header = json.loads(first)
    except ValueError:
        return False
    return isinstance(header, dict) and isinstance(header.get("sweep"), str)


def is_softarm_sweep(folder: Path, journal_name: str = "rows.jsonl") -> bool:
    """``folder`` holds a softarm sweep: its journal is one (:func:`is_softarm_journal`)."""
    return is_softarm_journal(folder / journal_name)


def _softarm_metadata(path: Path) -> bool:
    return is_softarm_run(read_json(path))


# --------------------------------------------------------------------------------- files
def fsync_path(path: Path) -> None:
    """fsync a file or a folder (a renamed or created entry is durable only once its folder is synced)."""
    fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | (os.O_DIRECTORY if path.is_dir() else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as JSON to ``path`` through a temporary file, fsync, rename: never a half file."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(json.dumps(data, indent=1) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_path(path.parent)
    return path


def written_files(folder: Path) -> dict[str, dict[str, Any]]:
    """Size and sha256 of every file in ``folder`` and below, by path relative to it (for metadata.json).

    Left out: metadata.json itself, hidden files (locks, temporaries) and sub-folders holding a
    metadata.json of their own (a companion run lists its own files).
    """
    import hashlib

    listed: dict[str, dict[str, Any]] = {}
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        dirs[:] = sorted(
            d for d in dirs if not d.startswith(".") and not (here / d / METADATA_NAME).is_file()
        )
        for name in sorted(files):
            if name.startswith(".") or (here == folder and name == METADATA_NAME):
                continue
            with (here / name).open("rb") as f:
                digest = hashlib.file_digest(f, "sha256").hexdigest()
            listed[(here / name).relative_to(folder).as_posix()] = {
                "bytes": (here / name).stat().st_size,
                "sha256": digest,
            }
    return listed


def check_written(folder: Path, meta: Mapping[str, Any] | None = None, redrawn: tuple[str, ...] = ()) -> None:
    """Refuse ``folder`` if a file its metadata.json lists is missing or differs from what was written.

    A metadata.json without the list (written by an older softarm) is not checked, nor are the files
    whose names end with one of ``redrawn`` (e.g. ``".png"`` for ``softarm plot``, which draws them anew).

    Raises
    ------
    OutputFolderError
        A listed file is missing, or its size or sha256 differs; the message names the file.
    """
    import hashlib

    meta = read_json(folder / METADATA_NAME) if meta is None else meta
    listed = (meta or {}).get(WRITTEN_KEY)
    if not isinstance(listed, dict):
        return
    for rel, expected in sorted(listed.items()):
        if redrawn and rel.endswith(redrawn):
            continue
        path = folder / rel
        try:
            size = path.stat().st_size
            if size == expected.get("bytes"):
                with path.open("rb") as f:
                    digest = hashlib.file_digest(f, "sha256").hexdigest()
        except OSError:
            raise OutputFolderError(
                f"{path} is missing: the run wrote it ({expected.get('bytes')} bytes) and its metadata.json "
                "lists it; the folder is not as the run left it"
            ) from None
        if size != expected.get("bytes") or digest != expected.get("sha256"):
            what = (
                f"{size} bytes, the run wrote {expected.get('bytes')}"
                if size != expected.get("bytes")
                else ("same size, other content")
            )
            raise OutputFolderError(
                f"{path} changed after the run wrote it ({what}; sha256 differs from its metadata.json): "
                "the folder is not as the run left it"
            )


def record_written(folder: Path, paths: Sequence[Path]) -> None:
    """Update metadata.json's list for ``paths`` rewritten in ``folder`` (e.g. figures ``softarm plot``
    redrew); a metadata.json without the list is left as it is."""
    meta = read_json(folder / METADATA_NAME)
    if meta is None or not isinstance(meta.get(WRITTEN_KEY), dict):
        return
    current = written_files(folder)
    for path in paths:
        rel = Path(path).resolve().relative_to(folder.resolve()).as_posix()
        if rel in current:
            meta[WRITTEN_KEY][rel] = current[rel]
    write_json_atomic(folder / METADATA_NAME, meta)


def read_json(path: Path) -> dict[str, Any] | None:
    """A JSON object from ``path`` (None: missing or unreadable)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _stamp() -> str:
    return datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")


# --------------------------------------------------------------------------------- staging
def create_staging(
    out: Path, run_dirs: Mapping[str, Mapping[str, Any]], kind: FolderKind | None = None
) -> Path:
    """Create ``OUT.partial-<time>`` with one sub-folder per run and its ``"running"`` metadata.json.

    Parameters
    ----------
    out
        The target folder.
    run_dirs
        ``{relative folder ("" for the main run): first metadata entries (e.g. the scenario)}``.
    kind
        What is written there (its noun, its error; default: a study's runs).

    Returns
    -------
    Path
        The staging folder.

    Raises
    ------
    OutputFolderError
        (``kind.error``) The staging folder cannot be created.
    """
    stamp = _stamp()
    staging = out.parent / f"{out.name}{PARTIAL_TAG}{stamp}"
    try:
        staging.mkdir()
    except OSError as exc:
        fail = kind.error if kind is not None else OutputFolderError
        raise fail(f"cannot create {staging}: {exc.strerror or exc}") from exc
    started = datetime.now(UTC).isoformat(timespec="seconds")
    noun = kind.noun if kind is not None else "run"
    for rel, first in run_dirs.items():
        folder = staging / rel
        folder.mkdir(parents=True, exist_ok=True)
        target = out / rel if rel else out
        write_json_atomic(folder / METADATA_NAME, running_metadata(first, started, target, noun))
    fsync_path(out.parent)
    return staging


def running_metadata(
    first: Mapping[str, Any], created: str | None = None, target: Path | None = None, noun: str = "run"
) -> dict[str, Any]:
    """The metadata.json of a folder being written: ``first`` (e.g. the scenario), ``"running"``,
    this process and ``created`` (default: now); with the ``target`` of a staging folder, also the
    command and a note for whoever finds it after a kill (which names the ``noun`` writing it). A
    run's final metadata.json replaces it (:func:`orchestrator.provenance.run_metadata`)."""
    meta = {
        **first,
        "status": "running",
        "complete": False,
        "pid": os.getpid(),
        "created": created or datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if target is not None:
        meta["command"] = sys.argv
        meta["target"] = str(target)
        meta["note"] = f"a softarm {noun} is writing this folder, or was killed while writing it"
    return meta


def _run_folders(staging: Path) -> list[Path]:
    return [staging, *(p.parent for p in sorted(staging.glob(f"*/{METADATA_NAME}")))]


def finalize_partial(staging: Path, status: str, cause: str) -> None:
    """Leave ``staging`` as a recognisable partial run: every metadata.json ``complete: false`` with
    ``study_error``; a run still marked ``running`` (its process never finished) gets ``status`` and the
    cause."""
    target = staging.parent / staging.name.split(PARTIAL_TAG)[0]
    for folder in _run_folders(staging):
        meta = read_json(folder / METADATA_NAME) or {"status": "running"}
        meta["target"] = str(target / folder.relative_to(staging))
        if meta.get("status") in (None, "running", "ok"):
            if meta.get("status") != "ok":
                meta["status"] = status
                meta.setdefault("error", None)
                meta["error"] = meta["error"] or {"message": cause}
            meta["complete"] = False
            meta["study_error"] = cause
        meta.pop("note", None)
        with contextlib.suppress(OSError):  # the rows kept, listed: an export or plot later can trust them
            meta[WRITTEN_KEY] = written_files(folder)
        with contextlib.suppress(OSError):  # a full disk: the "running" status stays, also recognisable
            write_json_atomic(folder / METADATA_NAME, meta)


def _rename_exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` atomically (Linux ``renameat2``); False where the system cannot (or the test
    hook ``SOFTARM_TEST_NO_SWAP=1`` says so)."""
    if os.environ.get(NO_SWAP_ENV) == "1":
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _blocked_signals() -> contextlib.AbstractContextManager[None]:
    @contextlib.contextmanager
    def block() -> Iterator[None]:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    return block()


def commit(staging: Path, out: Path) -> None:
    """Mark every run in ``staging`` complete, make it durable, and put it in place of ``out``.

    With ``out`` present the two folders are swapped by one atomic rename and the previous run, now
    at a ``OUT.replaced-<time>`` name, is removed. Stop signals are blocked meanwhile (they are handled
    right after).
    """
    pause_point("commit")
    for folder in _run_folders(staging):
        meta = read_json(folder / METADATA_NAME) or {}
        meta["complete"] = True  # a kill from here to the rename: the folder's partial name still says it
        meta[WRITTEN_KEY] = written_files(folder)
        write_json_atomic(folder / METADATA_NAME, meta)
    for root, dirs, files in os.walk(staging):
        for name in files:
            fsync_path(Path(root) / name)
        for name in dirs:
            fsync_path(Path(root) / name)
    fsync_path(staging)
    with _blocked_signals():
        if out.exists() and _rename_exchange(staging, out):
            old = out.parent / f"{out.name}{REPLACED_TAG}{_stamp()}"
            os.rename(staging, old)  # staging's name now holds the previous run: give it its own name
            fsync_path(out.parent)
            shutil.rmtree(old, ignore_errors=True)
        else:
            if out.exists():  # no atomic swap here: exchange the entries, DIR itself stays (documented)
                old = out.parent / f"{out.name}{REPLACED_TAG}{_stamp()}"
                _exchange_entries(staging, out, old)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.rename(staging, out)
        fsync_path(out.parent)


def exchange_path(out: Path) -> Path:
    """The record of an exchange of entries in progress into ``out``: ``.NAME.exchange`` beside it."""
    return out.parent / f".{out.name}.exchange"


def _exchange_entries(staging: Path, out: Path, old: Path) -> None:
    """Put ``staging``'s entries in place of ``out``'s, which go to the new folder ``old``; ``out`` stays.

    The exchange is recorded first in :func:`exchange_path` (the three folders and the names of the
    entries on each side), so that a process killed in the middle leaves what the next command into
    ``out`` needs to finish it (:func:`repair_exchange`). metadata.json is replaced last, in one atomic
    rename.
    """
    record = exchange_path(out)
    write_json_atomic(
        record,
        {
            "staging": staging.name,
            "replaced": old.name,
            "previous": sorted(e.name for e in out.iterdir() if e.name != METADATA_NAME),
            "new": sorted(e.name for e in staging.iterdir() if e.name != METADATA_NAME),
        },
    )
    old.mkdir()
    for entry in sorted(out.iterdir()):
        if entry.name != METADATA_NAME:
            os.rename(entry, old / entry.name)
    for n, entry in enumerate(sorted(staging.iterdir())):
        if entry.name != METADATA_NAME:
            os.rename(entry, out / entry.name)
        if n == 0:
            pause_point("exchange")  # test hook: DIR holds part of each run here
    _finish_exchange(staging, out, record)


def _finish_exchange(staging: Path, out: Path, record: Path) -> None:
    if (staging / METADATA_NAME).exists():
        os.rename(staging / METADATA_NAME, out / METADATA_NAME)
    fsync_path(out)
    with contextlib.suppress(FileNotFoundError):
        staging.rmdir()
    record.unlink()
    fsync_path(out.parent)


def repair_exchange(out: Path) -> str | None:
    """Finish an exchange of entries into ``out`` that a killed process left half done; what was done.

    Only where the file system has no atomic swap (:func:`commit`'s fallback): the process was killed
    after the new result was complete and marked so, and before its last rename, so the exchange is
    completed (never rolled back): the previous result's entries still in ``out`` go to its replaced
    folder (then removed), the new result's entries still in the staging folder go to ``out``, and its
    metadata.json last. Call it holding the lock of ``out`` (:func:`output_lock`); without a record of
    an exchange it does nothing.

    Returns
    -------
    str or None
        One line saying what was repaired (None: nothing to repair).

    Raises
    ------
    OutputFolderError
        The record cannot be read, or an entry cannot be moved (the folders are left as they are).
    """
    out = Path(os.path.abspath(out))
    record = exchange_path(out)
    if not record.exists():
        return None
    plan = read_json(record)
    try:
        if plan is None:
            raise OSError(errno.EINVAL, "not a readable exchange record", str(record))
        staging, old = out.parent / plan["staging"], out.parent / plan["replaced"]
        previous, new = set(plan["previous"]), set(plan["new"])
        if (staging / METADATA_NAME).exists():  # the new result is not in place yet: finish moving
            out.mkdir(exist_ok=True)
            old.mkdir(exist_ok=True)
            for entry in sorted(out.iterdir()):
                # all of the previous entries moved out before the first new one moved in: an entry of
                # out is the previous result's unless it is a new one no longer in the staging folder
                if entry.name == METADATA_NAME:
                    continue
                still_staged = (staging / entry.name).exists() or (staging / entry.name).is_symlink()
                if entry.name in previous and (still_staged or entry.name not in new):
                    os.rename(entry, old / entry.name)
            if (out / METADATA_NAME).exists():
                os.rename(out / METADATA_NAME, old / METADATA_NAME)
            for name in sorted(new):
                if (staging / name).exists() or (staging / name).is_symlink():
                    os.rename(staging / name, out / name)
        _finish_exchange(staging, out, record)
    except (OSError, KeyError, TypeError) as exc:
        raise OutputFolderError(
            f"{out}: an interrupted exchange of results ({record}) cannot be completed: {exc}; the new "
            f"result is in {out} and its staging folder, the previous one in its replaced folder"
        ) from exc
    shutil.rmtree(old, ignore_errors=True)
    return (
        f"{out}: completed the exchange of results that a killed process left half done (no atomic "
        f"swap on this file system): {out} now holds the new complete result; the previous one was removed"
    )


def recover_exchange(out: Path) -> str | None:
    """:func:`repair_exchange` under the lock of ``out``, for commands that read ``out`` (``verify``,
    ``plot``); None when there is nothing to repair or a run or sweep holds ``out`` (it repairs)."""
    out = Path(os.path.abspath(out))
    if not exchange_path(out).exists():
        return None
    try:
        with output_lock(out):
            return repair_exchange(out)
    except OutputBusyError:
        return None


def discard_target(out: Path) -> None:
    """Remove the previous run in ``out`` (``--discard-previous`` after a run that did not finish)."""
    if out.is_dir():
        old = out.parent / f"{out.name}{REPLACED_TAG}{_stamp()}"
        os.rename(out, old)
        fsync_path(out.parent)
        shutil.rmtree(old, ignore_errors=True)


# --------------------------------------------------------------------------------- the transaction
class OutputTransaction:
    """One command's output folder as a transaction: lock, repair, check, staging, then commit or partial.

    The one way runs and sweeps write their results (the module docstring says how)::

        with OutputTransaction(out, kind) as output:  # the lock; a half-done exchange finished; the check
            staging = output.stage({"": first})  # OUT.partial-<time>
            ...  # write into staging
            output.commit()  # or output.partial(status, cause): staging stays, recognisable

    It is opened once per command: made early (the path's own checks, nothing touched), opened where the
    command begins to write; an open transaction entered again is not checked again. The block's end, or
    :meth:`close`, releases the lock.

    Parameters
    ----------
    out
        The output folder (made absolute).
    kind
        What it holds (:class:`FolderKind`: the rule of "is this folder ours").
    say
        Where the line about a repaired exchange goes (default: stderr).

    Raises
    ------
    OutputFolderError
        (``kind.error``) ``out`` holds the current folder (it is replaced as a whole, so it needs a name
        of its own).
    """

    def __init__(self, out: Path, kind: FolderKind, say: Callable[[str], None] | None = None) -> None:
        out = Path(os.path.abspath(out))  # "." and ".." resolved: the folder is renamed, it needs a name
        if out.parent == out or Path.cwd().is_relative_to(out):
            raise kind.error(
                f"output folder {out} holds the current folder: a {kind.noun} replaces the whole folder, so "
                f"give a folder below the current one (e.g. {kind.option} {kind.example})"
            )
        self.out, self.kind, self._say = out, kind, say
        self.staging: Path | None = None
        self._held: contextlib.ExitStack | None = None

    def open(self) -> OutputTransaction:
        """Take the tree lock (:func:`output_lock`), finish an exchange a killed process left half done
        (:func:`repair_exchange`, said) and check the folder (:func:`check_folder`); an open
        transaction is returned as it is.

        Raises
        ------
        OutputBusyError
            Another run or sweep holds the folder's tree.
        OutputFolderError
            The folder may not be replaced, or the exchange cannot be completed.
        """
        if self._held is not None:
            return self
        pause_point("prepare")  # test hook: nothing touched yet, a signal here stops before any run
        with contextlib.ExitStack() as held:
            held.enter_context(output_lock(self.out))
            repaired = repair_exchange(self.out)
            if repaired:
                _say(self._say, repaired)
            check_folder(self.out, self.kind)
            self._held = held.pop_all()
        return self

    def close(self) -> None:
        """Release the lock (the staging folder, if any, stays as it is); idempotent."""
        if self._held is not None:
            held, self._held = self._held, None
            held.close()

    def __enter__(self) -> OutputTransaction:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def stage(self, folders: Mapping[str, Mapping[str, Any]]) -> Path:
        """Create the staging folder (:func:`create_staging`): ``{relative folder: first metadata}``."""
        self.staging = create_staging(self.out, folders, self.kind)
        return self.staging

    def _staged(self) -> Path:
        if self.staging is None:
            raise OutputFolderError(f"no staging folder of {self.out} was created")
        return self.staging

    def commit(self) -> None:
        """Put the staging folder in place of the output folder, complete (:func:`commit`)."""
        commit(self._staged(), self.out)

    def partial(self, status: str, cause: str) -> Path:
        """Leave the staging folder as a recognisable partial result (:func:`finalize_partial`); its path."""
        staging = self._staged()
        finalize_partial(staging, status, cause)
        return staging

    def abandon(self) -> None:
        """Remove the staging folder (nothing was written there worth keeping)."""
        shutil.rmtree(self._staged(), ignore_errors=True)

    def discard_previous(self) -> None:
        """Remove the previous result in the output folder (:func:`discard_target`)."""
        discard_target(self.out)


# --------------------------------------------------------------------------------- housekeeping
#: a run says how many partial and replaced folders its output folder has beyond this many
LEFTOVERS_SHOWN = 3


def leftovers(out: Path) -> list[Path]:
    """The partial and replaced folders of output folder ``out``: beside it, and those of the runs into
    its sub-folders (e.g. a companion run of its own), oldest first by name."""
    out = Path(os.path.abspath(out))
    found = [
        p
        for p in out.parent.glob(f"{glob.escape(out.name)}.*")
        if p.is_dir() and not p.is_symlink() and _leftover_of(p.name, out.name)
    ]
    if out.is_dir() and not out.is_symlink():
        found += [
            p
            for p in out.iterdir()
            if p.is_dir() and not p.is_symlink() and any(tag in p.name for tag in (PARTIAL_TAG, REPLACED_TAG))
        ]
    return sorted(found)


def _leftover_of(name: str, target: str) -> bool:
    return any(name.startswith(f"{target}{tag}") for tag in (PARTIAL_TAG, REPLACED_TAG))


def describe_leftover(folder: Path) -> str:
    """A partial or replaced folder: a line with its name, kind, status and size, and, when its
    metadata.json says why it did not finish, a second line (indented) with the reason in one line: the
    error's first line and the last message the FMUs logged."""
    meta = read_json(folder / METADATA_NAME) or {}
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    kind = "replaced (a previous run being removed)" if REPLACED_TAG in folder.name else "partial"
    error = meta.get("error") if isinstance(meta.get("error"), dict) else {}
    said = f"status {meta['status']}" if "status" in meta else "no metadata.json"
    line = f"{folder} ({kind}, {said}, {size / 1e6:.1f} MB)"
    cause = meta.get("study_error") or error.get("message")
    if not isinstance(cause, str) or not cause.strip():
        return line
    why = " ".join(cause.strip().splitlines()[0].split())
    log = error.get("log")
    if isinstance(log, list) and log and isinstance(log[-1], str):
        why += f"; last FMU message: {' '.join(log[-1].split())}"
    return f"{line}\n  why: {why}"


def clean(out: Path, remove: bool, say: Callable[[str], None] | None = None) -> list[str]:
    """Describe the partial and replaced folders of ``out`` (:func:`leftovers`); remove them if ``remove``.

    Done under the tree lock of ``out``, so a run or sweep writing there is never touched. An exchange
    into ``out`` that a killed process left half done is completed first (:func:`repair_exchange`), and
    ``say`` (default: stderr) tells so.

    Returns
    -------
    list of str
        One :func:`describe_leftover` line per folder (written before it was removed).

    Raises
    ------
    OutputBusyError
        A run or sweep holds ``out`` or a folder above or below it.
    """
    out = Path(os.path.abspath(out))
    with output_lock(out):
        repaired = repair_exchange(out)
        if repaired:
            _say(say, repaired)
        found = leftovers(out)
        lines = [describe_leftover(folder) for folder in found]
        if remove:
            for folder in found:
                shutil.rmtree(folder)
            if found:
                fsync_path(out.parent)
    return lines


# --------------------------------------------------------------------------------- completeness
def _say(say: Callable[[str], None] | None, line: str) -> None:
    if say is None:
        print(line, file=sys.stderr, flush=True)
    else:
        say(line)


def require_folder(directory: Path) -> None:
    """Refuse a file given where a result folder is wanted, pointing to the folder that holds it when
    that one is a result folder (a path that does not exist is left to the caller, which says what it
    looked for there).

    Raises
    ------
    OutputFolderError
        ``directory`` is a file (or anything but a folder).
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        parent = directory.parent
        hint = f": give the folder it is in, {parent}" if (parent / METADATA_NAME).is_file() else ""
        raise OutputFolderError(f"{directory} is a file, not a result folder{hint}")


def require_complete(
    directory: Path, redrawn: tuple[str, ...] = (), say: Callable[[str], None] | None = None
) -> None:
    """Refuse a folder that is not a complete run, or whose files changed since (for ``softarm verify``
    and ``softarm plot``).

    A folder without ``metadata.json`` (e.g. another tool's exchange.csv) is taken as it is, unless its
    name marks it as a partial run. Files ending with one of ``redrawn`` are not compared with the list
    of written files (:func:`check_written`). An exchange into the folder (or the folder holding it)
    that a killed process left half done is completed first (:func:`recover_exchange`), and ``say``
    (default: stderr) tells so.

    Raises
    ------
    OutputFolderError
        The folder is a file (:func:`require_folder`), a partial run, a run still being written (or
        killed), or a run that did not finish.
    """
    directory = Path(directory)
    require_folder(directory)
    for folder in (directory, directory.parent):
        repaired = recover_exchange(folder)
        if repaired:
            _say(say, repaired)
    staged = next((p for p in (directory, *directory.parents) if PARTIAL_TAG in p.name), None)
    meta = read_json(directory / METADATA_NAME)
    if (directory / METADATA_NAME).is_file() and meta is None:
        raise OutputFolderError(f"{directory / METADATA_NAME} cannot be read: not a complete softarm run")
    if meta is None:
        if staged is not None:
            raise OutputFolderError(f"{directory} is a partial run ({staged.name}), not a complete run")
        return
    if not is_softarm_run(meta):
        missing = ", ".join(sorted(_RUN_KEYS - set(meta))) or "a known status"
        raise OutputFolderError(
            f"{directory / METADATA_NAME} was not written by a softarm run (it lacks {missing}): not taken "
            "for a softarm run"
        )
    status = meta.get("status")
    if status == "running":
        raise OutputFolderError(
            f"the run in {directory} never finished: its metadata.json still says 'running' (pid "
            f"{meta.get('pid')} was killed, or is still writing): not a complete run"
        )
    if status != "ok":
        error = meta.get("error") if isinstance(meta.get("error"), dict) else {}
        last = meta.get("last_row_time")
        stop = meta.get("stop")
        rows = "it recorded no row" if last is None else f"its rows end at t = {last} s of {stop} s"
        raise OutputFolderError(
            f"the run in {directory} did not finish (status {status!r}: "
            f"{error.get('message', 'no message')}); {rows}: not a complete run"
        )
    if meta.get("complete") is False or staged is not None:
        cause = meta.get("study_error") or "the study stopped before its folder was put in place"
        raise OutputFolderError(
            f"{directory} is a partial run, not a complete run ({cause}); the previous complete run, if "
            f"any, is in {meta.get('target', 'the target folder')}"
        )
    check_written(directory, meta, redrawn)
    for companion in sorted(p.parent for p in directory.glob(f"*/{METADATA_NAME}")):
        check_written(companion, redrawn=redrawn)


# --------------------------------------------------------------------------------- test hook
def pause_point(phase: str) -> None:
    """Test hook: pause at ``phase`` when ``SOFTARM_TEST_PAUSE`` names it (see the module docstring)."""
    if os.environ.get(PAUSE_ENV) != phase or not os.environ.get(PAUSE_FILE_ENV):
        return
    arrived: list[int] = []
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}

    def note(signum: int, frame: object) -> None:
        arrived.append(signum)
        handler = previous[signum]
        if callable(handler):
            handler(signum, frame)
        elif handler == signal.SIG_DFL and signum != signal.SIGINT:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    for sig in STOP_SIGNALS:
        signal.signal(sig, note)
    try:
        ready = Path(os.environ[PAUSE_FILE_ENV])
        tmp = ready.with_name(ready.name + ".tmp")
        tmp.write_text(f"{os.getpid()} {phase}\n", encoding="ascii")
        os.replace(tmp, ready)
        deadline = time.monotonic() + PAUSE_LIMIT_S
        while not arrived and ready.exists() and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
