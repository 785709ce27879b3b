"""The output-folder transaction's parts in-process: lock, target check, staging, swap, completeness."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from softarm.orchestrator import outdir
from softarm.orchestrator.outdir import (
    OutputBusyError,
    OutputFolderError,
    check_replaceable,
    commit,
    create_staging,
    finalize_partial,
    output_lock,
    require_complete,
)

RUN_FILES = ("results.csv", "units.json", "exchange.csv", "metadata.json")
RUN_DIRS = ("constant-stiffness",)


def _meta(folder: Path) -> dict:
    return json.loads((folder / "metadata.json").read_text())


def _finish(staging: Path, rows: str) -> None:
    """What the runs do in their folders: their files, then metadata.json saying ok."""
    for folder in (staging, staging / "constant-stiffness"):
        (folder / "results.csv").write_text(rows)
        meta = _meta(folder) | {"status": "ok"}
        (folder / "metadata.json").write_text(json.dumps(meta))


def test_the_lock_refuses_a_second_holder_with_the_pid_and_is_free_afterwards(tmp_path: Path) -> None:
    out = tmp_path / "results"
    with output_lock(out) as lock:
        assert lock.read_text() == f"{os.getpid()}\n"
        # flock locks belong to the open file: a second open, even in this process, is refused
        with pytest.raises(OutputBusyError, match=rf"in use by another softarm run \(pid {os.getpid()}\)"):
            with output_lock(out):
                pass
    with output_lock(out):  # released when the holder closed it (or died)
        pass
    assert not out.exists()  # the lock lives beside the folder, not in it


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_commit_replaces_the_whole_folder_and_leaves_nothing_beside_it(
    tmp_path: Path, monkeypatch, exchange: bool
) -> None:
    if not exchange:  # a filesystem without RENAME_EXCHANGE: the documented fallback
        monkeypatch.setattr(outdir, "_rename_exchange", lambda a, b: False)
    out = tmp_path / "results"
    for rows in ("old\n", "new\n"):
        staging = create_staging(out, {"": {"scenario": "default"}, "constant-stiffness": {"scenario": "b"}})
        assert _meta(staging)["status"] == "running" and _meta(staging)["complete"] is False
        _finish(staging, rows)
        if rows == "old\n":
            (staging / "extra-from-this-run.txt").write_text("x")
        commit(staging, out)
        assert (out / "results.csv").read_text() == rows
        assert (out / "constant-stiffness" / "results.csv").read_text() == rows
        assert _meta(out)["complete"] is True and _meta(out / "constant-stiffness")["complete"] is True
    assert not (out / "extra-from-this-run.txt").exists()  # the older folder is gone as a whole
    assert [p.name for p in tmp_path.iterdir()] == ["results"]  # no partial or replaced folder left
    require_complete(out)
    require_complete(out / "constant-stiffness")


def test_a_partial_folder_is_recognisable_and_refused(tmp_path: Path) -> None:
    out = tmp_path / "results"
    staging = create_staging(out, {"": {"scenario": "default"}, "constant-stiffness": {"scenario": "b"}})
    assert staging.name.startswith("results.partial-")
    with pytest.raises(OutputFolderError, match="still says 'running'"):
        require_complete(staging)  # killed: the first metadata.json stays
    _finish(staging, "rows\n")  # both runs finished, the study was not committed
    finalize_partial(staging, "interrupted", "stopped by SIGTERM")
    for folder in (staging, staging / "constant-stiffness"):
        meta = _meta(folder)
        assert meta["status"] == "ok" and meta["complete"] is False
        assert meta["study_error"] == "stopped by SIGTERM"
        with pytest.raises(OutputFolderError, match="is a partial run, not a complete run"):
            require_complete(folder)
    meta = _meta(staging) | {"complete": True}  # a kill between marking complete and the swap
    (staging / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(OutputFolderError, match="partial run"):
        require_complete(staging)  # refused by its name
    (staging / "metadata.json").write_text(json.dumps(meta | {"status": "error", "error": {"message": "m"}}))
    with pytest.raises(OutputFolderError, match=r"did not finish \(status 'error': m\)"):
        require_complete(staging)


def test_only_an_empty_or_softarm_folder_may_be_replaced(tmp_path: Path) -> None:
    out = tmp_path / "results"
    check_replaceable(out, RUN_FILES, RUN_DIRS)  # absent
    out.mkdir()
    check_replaceable(out, RUN_FILES, RUN_DIRS)  # empty
    (out / "results.csv").write_text("1\n")
    with pytest.raises(OutputFolderError, match="softarm did not write them"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)  # run files without softarm metadata
    (out / "metadata.json").write_text(json.dumps({"scenario": "default", "status": "ok"}))
    (out / "constant-stiffness").mkdir()
    (out / "constant-stiffness" / "results.csv").write_text("1\n")
    check_replaceable(out, RUN_FILES, RUN_DIRS)
    (out / "constant-stiffness" / "mine.txt").write_text("x")
    with pytest.raises(OutputFolderError, match=r"holds constant-stiffness/mine\.txt"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)
    file = tmp_path / "file"
    file.write_text("x")
    with pytest.raises(OutputFolderError, match="is not a folder"):
        check_replaceable(file, RUN_FILES, RUN_DIRS)


def test_a_companion_run_of_its_own_leaves_a_folder_the_main_run_may_replace(tmp_path: Path) -> None:
    """``softarm run constant-stiffness --out OUT/constant-stiffness`` then ``softarm run --out OUT``.

    The companion's own run leaves its lock (and, if it failed, its partial folder) in OUT: softarm wrote
    them, so they do not make OUT foreign (the worked example of the README runs its run B this way).
    """
    out = tmp_path / "results"
    companion = out / "constant-stiffness"
    with output_lock(companion):
        staging = create_staging(companion, {"": {"scenario": "constant-stiffness"}})
    (staging / "metadata.json").write_text(json.dumps({"scenario": "b", "status": "ok"}))
    commit(staging, companion)
    create_staging(companion, {"": {"scenario": "constant-stiffness"}})  # a later one that did not finish
    assert {p.name for p in out.iterdir()} >= {".constant-stiffness.lock", "constant-stiffness"}
    assert any(p.name.startswith("constant-stiffness.partial-") for p in out.iterdir())
    check_replaceable(out, RUN_FILES, RUN_DIRS)  # only the companion's folder, lock and partial: accepted
    (companion / "metadata.json").write_text(json.dumps({"written by": "another program"}))
    with pytest.raises(OutputFolderError, match="no softarm run there wrote them"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)  # a companion folder without softarm metadata
    (out / ".notes.lock").write_text("")
    with pytest.raises(OutputFolderError, match=r"\.notes\.lock"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)  # a lock of no companion is foreign
