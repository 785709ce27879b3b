"""The output-folder transaction's parts in-process: lock, target check, staging, swap, completeness."""

from __future__ import annotations

import hashlib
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


#: what a softarm run's metadata.json holds at least (a file with only scenario and status is not one)
RUN_META = {
    "scenario": "default",
    "status": "ok",
    "complete": True,
    "created": "2026-12-18T00:00:00+00:00",
    "pid": 1,
}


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


def test_the_lock_file_is_removed_when_its_holder_is_done(tmp_path: Path) -> None:
    """No ``.DIR.lock`` stays beside a folder after the command; one a killed process left (its lock
    released by the kernel) is taken and removed by the next holder."""
    out = tmp_path / "results"
    with output_lock(out) as lock:
        assert lock.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    outdir.lock_path(out).write_text("12345\n")  # left by a process killed while it held it
    with output_lock(out) as lock:
        assert lock.read_text() == f"{os.getpid()}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_lock_file_removed_between_open_and_lock_is_taken_anew(tmp_path: Path, monkeypatch) -> None:
    """A holder that is done removes its file: a second process that opened the old file just before
    must not hold a lock nobody else can see (the file is no longer the path's), so it takes the path's
    own file instead."""
    out = tmp_path / "results"
    path = outdir.lock_path(out)
    real_flock = outdir.fcntl.flock
    taken: list[int] = []

    def flock(fd: int, operation: int) -> None:
        if operation & outdir.fcntl.LOCK_EX:
            taken.append(fd)
            if len(taken) == 1:  # the first lock taken: another holder removes its file meanwhile
                path.unlink()
        real_flock(fd, operation)

    monkeypatch.setattr(outdir.fcntl, "flock", flock)
    with output_lock(out) as lock:
        assert len(taken) == 2 and lock.is_file()  # the orphan let go, the path's own file taken
        monkeypatch.setattr(outdir.fcntl, "flock", real_flock)
        with pytest.raises(OutputBusyError):  # the path's file is the one held
            with output_lock(out):
                pass
    assert not path.exists()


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
    with pytest.raises(OutputFolderError, match="softarm did not write them"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)  # only scenario and status: anyone may write that
    (out / "metadata.json").write_text(json.dumps(RUN_META))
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

    The companion's own run may leave its lock (a killed one) and, if it failed, its partial folder in
    OUT: softarm wrote them, so they do not make OUT foreign (the worked example of the README runs its
    run B this way).
    """
    out = tmp_path / "results"
    companion = out / "constant-stiffness"
    with output_lock(companion):
        staging = create_staging(companion, {"": {"scenario": "constant-stiffness"}})
    (staging / "metadata.json").write_text(json.dumps(_meta(staging) | {"status": "ok"}))
    commit(staging, companion)
    create_staging(companion, {"": {"scenario": "constant-stiffness"}})  # a later one that did not finish
    outdir.lock_path(companion).write_text("12345\n")  # the lock file of a process killed holding it
    assert {p.name for p in out.iterdir()} >= {".constant-stiffness.lock", "constant-stiffness"}
    assert any(p.name.startswith("constant-stiffness.partial-") for p in out.iterdir())
    check_replaceable(out, RUN_FILES, RUN_DIRS)  # only the companion's folder, lock and partial: accepted
    (companion / "metadata.json").write_text(json.dumps({"written by": "another program"}))
    with pytest.raises(OutputFolderError, match="no softarm run there wrote them"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)  # a companion folder without softarm metadata
    (out / ".notes.lock").write_text("")
    with pytest.raises(OutputFolderError, match=r"\.notes\.lock"):
        check_replaceable(out, RUN_FILES, RUN_DIRS)  # a lock of no companion is foreign


def test_one_rule_knows_runs_and_sweeps_each_by_its_marker(tmp_path: Path) -> None:
    """The same rule refuses a sweep's folder to a run and a run's folder to a sweep (each by its own
    marker file), with the same message but for the noun."""
    sweep = outdir.FolderKind(
        "sweep", "rows.jsonl", outdir.is_softarm_journal, ("rows.jsonl", "metadata.json", "fig_*.png"),
        folders=("runs",), example="sweep",
    )  # fmt: skip
    runs = outdir.run_folder(RUN_FILES, RUN_DIRS)
    swept = tmp_path / "sweep"
    (swept / "runs").mkdir(parents=True)
    (swept / "rows.jsonl").write_text('{"sweep": "0123"}\n')
    (swept / "fig_failures.png").write_bytes(b"\x89PNG")
    outdir.check_folder(swept, sweep)
    with pytest.raises(OutputFolderError, match="but no softarm run there wrote them"):
        outdir.check_folder(swept, runs)
    (swept / "rows.jsonl").write_text('{"written by": "another program"}\n')  # no sweep's header
    with pytest.raises(OutputFolderError, match="but no softarm sweep there wrote them: softarm did not"):
        outdir.check_folder(swept, sweep)
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.csv").write_text("1\n")
    (run / "metadata.json").write_text(json.dumps(RUN_META))
    outdir.check_folder(run, runs)
    with pytest.raises(OutputFolderError, match=r"holds results\.csv but no softarm sweep there wrote them"):
        outdir.check_folder(run, sweep)


def test_an_open_transaction_is_checked_once_and_its_lock_released_at_the_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An output transaction is opened once (lock, repair, check): entered again it is not checked
    again, and the end of that block releases the lock."""
    checked: list[Path] = []
    real = outdir.check_folder
    monkeypatch.setattr(outdir, "check_folder", lambda out, kind: (checked.append(out), real(out, kind)))
    out = tmp_path / "results"
    kind = outdir.run_folder(RUN_FILES, RUN_DIRS)
    output = outdir.OutputTransaction(out, kind).open()
    with pytest.raises(OutputBusyError):  # held from here on
        outdir.OutputTransaction(out, kind).open()
    with output:
        staging = output.stage({"": {"scenario": "default"}, "constant-stiffness": {"scenario": "b"}})
        _finish(staging, "t\n0\n")
        output.commit()
    output.close()  # idempotent: the block has released it
    assert checked == [out]
    assert _meta(out)["complete"] is True and not staging.exists()
    with outdir.OutputTransaction(out, kind):  # free again, and the committed run may be replaced
        pass
    assert checked == [out, out]


@pytest.mark.parametrize("holder", ["parent", "child", "grandchild"])
def test_one_lock_per_tree_refuses_a_run_into_a_parent_or_child_of_a_held_folder(
    tmp_path: Path, holder: str
) -> None:
    """A run into OUT would replace OUT/sub; a run into OUT/sub would be replaced by one into OUT."""
    out = tmp_path / "results"
    held = {"parent": tmp_path, "child": out / "constant-stiffness", "grandchild": out / "a" / "b"}[holder]
    out.mkdir()
    with output_lock(held):
        with pytest.raises(OutputBusyError, match=rf"pid {os.getpid()}\) writes {held}"):
            with output_lock(out):
                pass
    with output_lock(out):  # free once the holder released its lock; its lock file left behind is no hold
        pass


def test_siblings_may_run_at_once_and_a_held_run_refuses_its_companion(tmp_path: Path) -> None:
    out = tmp_path / "results"
    with output_lock(out / "a"), output_lock(out / "b"):  # siblings: neither replaces the other
        with pytest.raises(OutputBusyError, match="lies inside it"):
            with output_lock(tmp_path):
                pass
    with output_lock(out):
        with pytest.raises(OutputBusyError, match="which holds it"):
            with output_lock(out / "constant-stiffness"):
                pass


def test_the_fallback_without_an_atomic_swap_never_leaves_the_folder_missing(
    tmp_path: Path, monkeypatch
) -> None:
    """A kill between the fallback's renames (modelled by the last rename failing): DIR is still there."""
    monkeypatch.setattr(outdir, "_rename_exchange", lambda a, b: False)
    out = tmp_path / "results"
    staging = create_staging(out, {"": {"scenario": "default"}})
    _finish_main(staging, "old\n")
    commit(staging, out)
    staging = create_staging(out, {"": {"scenario": "default"}})
    _finish_main(staging, "new\n")
    old_meta = _meta(out)
    real_rename = os.rename

    def killed_before_the_last_rename(src, dst) -> None:
        if Path(src) == staging / "metadata.json":
            raise SystemExit("killed")  # the process ends here: nothing after runs
        real_rename(src, dst)

    monkeypatch.setattr(outdir.os, "rename", killed_before_the_last_rename)
    with pytest.raises(SystemExit):
        commit(staging, out)
    assert out.is_dir()  # before: the old run was renamed away first, and DIR was missing
    assert _meta(out) == old_meta  # the previous run's metadata.json: replaced last, in one rename
    replaced = [p for p in tmp_path.iterdir() if ".replaced-" in p.name]
    assert [p.name for p in replaced[0].iterdir()] == ["results.csv"]  # the previous run's rows


def _finish_main(staging: Path, rows: str) -> None:
    (staging / "results.csv").write_text(rows)
    (staging / "metadata.json").write_text(json.dumps(_meta(staging) | {"status": "ok"}))


def test_a_committed_run_lists_its_files_and_a_changed_one_is_refused_by_name(tmp_path: Path) -> None:
    out = tmp_path / "results"
    staging = create_staging(out, {"": {"scenario": "default"}, "constant-stiffness": {"scenario": "b"}})
    _finish(staging, "1\n2\n")
    (staging / "figs").mkdir()
    (staging / "figs" / "a.png").write_bytes(b"png")
    commit(staging, out)
    listed = _meta(out)["written"]
    assert set(listed) == {"results.csv", "figs/a.png"}  # the companion lists its own files
    assert listed["results.csv"] == {"bytes": 4, "sha256": hashlib.sha256(b"1\n2\n").hexdigest()}
    assert set(_meta(out / "constant-stiffness")["written"]) == {"results.csv"}
    require_complete(out)
    (out / "results.csv").write_text("1\n")
    with pytest.raises(OutputFolderError, match=r"results\.csv changed after the run wrote it \(2 bytes"):
        require_complete(out)
    (out / "results.csv").write_text("1\n3\n")  # same size, other rows
    with pytest.raises(OutputFolderError, match="same size, other content"):
        require_complete(out)
    (out / "results.csv").write_text("1\n2\n")
    (out / "constant-stiffness" / "results.csv").unlink()
    with pytest.raises(OutputFolderError, match=r"constant-stiffness/results\.csv is missing"):
        require_complete(out)


def test_a_metadata_json_with_only_scenario_and_status_is_not_taken_for_a_run(tmp_path: Path) -> None:
    (tmp_path / "metadata.json").write_text(json.dumps({"scenario": "default", "status": "ok"}))
    with pytest.raises(
        OutputFolderError, match=r"was not written by a softarm run \(it lacks complete, created, pid"
    ):
        require_complete(tmp_path)
    (tmp_path / "metadata.json").write_text(json.dumps(RUN_META))
    require_complete(tmp_path)  # no list of written files (an older softarm): not checked


def test_clean_lists_then_removes_the_partial_and_replaced_folders_only(tmp_path: Path, capsys) -> None:
    from softarm.orchestrator.study.app.cli import _mention_leftovers, main

    out = tmp_path / "results"
    staging = create_staging(out, {"": {"scenario": "default"}})
    _finish_main(staging, "1\n")
    commit(staging, out)
    kept = [create_staging(out, {"": {"scenario": "default"}}) for _ in range(3)]
    finalize_partial(kept[0], "interrupted", "stopped by SIGINT")
    (tmp_path / "results.replaced-20261218T000000.000000Z").mkdir()
    (out / "constant-stiffness.partial-20261218T000000.000000Z").mkdir()  # a companion run's own
    (tmp_path / "results-other.partial-x").mkdir()  # another folder's: not results'
    said: list[str] = []
    _mention_leftovers(out, said.append)
    assert said == [f"  {out} has 5 partial or replaced folders; `softarm clean {out}` lists them"]
    assert main(["clean", str(out)]) == 0
    listed = capsys.readouterr().out
    assert listed.count("\nfound ") + listed.startswith("found ") == 5
    assert "(partial, status interrupted, " in listed and "\n  why: stopped by SIGINT" in listed
    assert "results-other" not in listed
    with output_lock(out), pytest.raises(OutputBusyError):  # a run writing there: nothing is removed
        outdir.clean(out, remove=True)
    assert main(["clean", str(out), "--yes"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results", "results-other.partial-x"]
    assert sorted(p.name for p in out.iterdir()) == ["metadata.json", "results.csv"]
    require_complete(out)  # the run itself untouched


def _tree(folder: Path) -> dict[str, bytes]:
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in files}


def test_an_exchange_killed_at_any_rename_is_completed_by_repair(tmp_path: Path, monkeypatch) -> None:
    """Without an atomic swap, a kill before any one of the exchange's renames (modelled by that rename
    ending the process) leaves the record; :func:`repair_exchange` then puts exactly the new run in
    place (it was complete before the exchange began) and removes the previous one."""
    monkeypatch.setattr(outdir, "_rename_exchange", lambda a, b: False)
    real_rename = os.rename
    k = 0
    while True:
        base = tmp_path / f"case{k}"
        out = base / "results"
        base.mkdir()
        staging = create_staging(out, {"": {"scenario": "default"}, "constant-stiffness": {"scenario": "b"}})
        _finish(staging, "old\n")
        (staging / "only-old.txt").write_text("old")
        commit(staging, out)
        staging = create_staging(out, {"": {"scenario": "default"}, "constant-stiffness": {"scenario": "b"}})
        _finish(staging, "new\n")
        (staging / "only-new.txt").write_text("new")
        calls = 0

        def killed_at_rename_k(src, dst, last: int = k) -> None:
            nonlocal calls
            calls += 1
            if calls > last:
                raise SystemExit("killed")  # the process ends here: nothing after runs
            real_rename(src, dst)

        monkeypatch.setattr(outdir.os, "rename", killed_at_rename_k)
        try:
            commit(staging, out)
        except SystemExit:
            pass
        else:
            monkeypatch.setattr(outdir.os, "rename", real_rename)
            assert k > 0 and outdir.repair_exchange(out) is None  # not killed: nothing left to repair
            break
        monkeypatch.setattr(outdir.os, "rename", real_rename)
        assert out.is_dir()
        said = outdir.repair_exchange(out)
        assert said is not None and "completed the exchange" in said, k
        files = _tree(out)
        assert files["results.csv"] == b"new\n" and files["constant-stiffness/results.csv"] == b"new\n", k
        assert "only-new.txt" in files and "only-old.txt" not in files, (k, sorted(files))
        assert _meta(out)["complete"] is True and _meta(out / "constant-stiffness")["complete"] is True
        require_complete(out)  # every listed file as the new run wrote it
        assert [p.name for p in base.iterdir()] == ["results"], k  # no record, partial or replaced folder
        k += 1
    assert k >= 5  # the previous run's 3 entries out, then the new run's: a kill before each was tried


def test_clean_says_why_a_run_failed_in_one_line_under_its_folder(tmp_path: Path) -> None:
    """A run that failed in an FMU: its error is several lines (the call, then the FMU's log); ``softarm
    clean`` lists the folder on one line and the reason, with the FMU's last message, on one line under
    it, never inside the folder's parentheses."""
    folder = tmp_path / "results.partial-20261223T000000.000000Z"
    folder.mkdir()
    message = (
        "instance 'plant' in exitInitializationMode at t = 0 s: fmi2ExitInitializationMode returned "
        "status 3 (error)\n  last FMU log messages:\n    [ERROR] plant (logStatusError): m1 is wrong"
    )
    meta = {
        "status": "error",
        "error": {"message": message, "log": ["[ERROR] plant (logStatusError): m1 is wrong"]},
    }
    (folder / "metadata.json").write_text(json.dumps(meta))
    lines = outdir.describe_leftover(folder).splitlines()
    assert lines == [
        f"{folder} (partial, status error, 0.0 MB)",
        "  why: instance 'plant' in exitInitializationMode at t = 0 s: fmi2ExitInitializationMode returned "
        "status 3 (error); last FMU message: [ERROR] plant (logStatusError): m1 is wrong",
    ]
