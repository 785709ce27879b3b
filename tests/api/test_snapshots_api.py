"""Snapshots through the Python API and ``softarm run`` (one code path): a 2 s run snapshotted at 1 s,
continued in memory and through the command line, and refused snapshots that leave nothing behind.

The continued runs are compared with the uninterrupted run by identity (``np.array_equal`` of the
tables read back): the continuation makes the same FMI calls on FMUs restored to the same state.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.snapshot import SnapshotError
from softarm.orchestrator.study.app.cli import main

import softarm

SHORT = {"experiment.stop": 2.0}


@pytest.fixture(scope="module")
def fmus(fmu_dir: Path) -> Iterator[dict[str, Path]]:
    """The FMUs built into the session's folder, found through SOFTARM_FMU_DIR."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
        yield softarm.build(fmu_dir)


@pytest.fixture(scope="module")
def in_memory(fmus) -> softarm.StudyResult:
    """The 2 s run in memory with a snapshot at 1 s."""
    return softarm.run(set=SHORT, companion=False, snapshot_at=1.0)


@pytest.fixture(scope="module")
def folder(fmus, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same run by ``softarm run --snapshot-at 1`` (its companion included)."""
    out = tmp_path_factory.mktemp("snap") / "A"
    assert (
        main(["run", "--set", "experiment.stop=2.0", "--snapshot-at", "1", "--no-figures", "--out", str(out)])
        == 0
    )
    return out


def test_the_api_lists_its_snapshots(in_memory) -> None:
    (snap,) = in_memory.snapshots
    assert snap.time == 1.0 and snap.path is None
    continued = softarm.run(from_snapshot=snap)
    # the whole table: the rows before 1 s from the snapshot, those after stepped again
    assert np.array_equal(continued.table.to_numpy(), in_memory.table.to_numpy())
    assert continued.main.metadata["rows_from_snapshot"] == snap.rows == 1000
    assert list(continued.runs) == ["main"]  # a snapshot continues one run


def test_the_command_line_writes_and_continues(folder: Path, in_memory, tmp_path: Path) -> None:
    snapshot = folder / "snapshot-t1.snapshot"
    assert snapshot.is_file() and (folder / "constant-stiffness" / "snapshot-t1.snapshot").is_file()
    study = softarm.load(folder)
    assert [s.path for s in study.snapshots] == [snapshot]
    # the file the child process wrote is the snapshot the in-memory run took, byte for byte
    assert snapshot.read_bytes() == in_memory.snapshots[0].to_bytes()
    meta_files = [f["name"] if isinstance(f, dict) else f for f in study.metadata["files"]]
    assert "snapshot-t1.snapshot" in meta_files  # inside the run's transaction and its file list
    out = tmp_path / "B"
    assert main(["run", "--from-snapshot", str(snapshot), "--no-figures", "--out", str(out)]) == 0
    continued = softarm.load(out)
    whole = study.table.to_numpy()
    assert np.array_equal(continued.table.to_numpy(), whole)
    assert np.array_equal(continued.exchange.to_numpy(), study.exchange.to_numpy())
    assert continued.metadata["rows"] == 2001 and continued.metadata["rows_from_snapshot"] == 1000
    # the API into a folder: the same rows
    again = softarm.run(from_snapshot=snapshot, out=tmp_path / "C")
    assert np.array_equal(again.table.to_numpy(), whole)


def test_a_longer_stop_and_a_reference_may_be_set(folder: Path, fmus, tmp_path: Path) -> None:
    snapshot = folder / "snapshot-t1.snapshot"
    longer = softarm.run(set={"experiment.stop": 2.5}, companion=False)
    continued = softarm.run(from_snapshot=snapshot, set={"experiment.stop": 2.5, "controller.q1_ref": 0.5})
    got, want = continued.table, longer.table
    # a held input, set once the state was restored: the rows before hold the snapshot's reference
    assert np.all(got["controller.q1_ref"].iloc[1000:] == 0.5)
    assert np.array_equal(got.iloc[:1000].to_numpy(), want.iloc[:1000].to_numpy())
    others = [c for c in got.columns if c != "controller.q1_ref"]
    # the controller's own references (reference_source is not "input"): nothing else changes
    assert np.array_equal(got[others].to_numpy(), want[others].to_numpy())


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (
            ["--set", "controller.K_s1=3.0"],
            "controller.K_s1 = 3.0 (the snapshot's: its start value) cannot change",
        ),
        (["--set", "experiment.step=0.002"], "experiment.step = 0.002 (the snapshot's: 0.001) cannot change"),
        (["--set", "plant.P1a=1e5"], "plant.P1a is an input driven by a connection"),
        (["disturbance"], "a snapshot of another system (instances controller, plant; this system has"),
    ],
)
def test_refusals_are_one_line_and_touch_nothing(folder: Path, tmp_path: Path, capsys, argv, words) -> None:
    out = tmp_path / "B"
    snapshot = folder / "snapshot-t1.snapshot"
    scenario = [a for a in argv if not a.startswith("-") and "=" not in a]
    options = [a for a in argv if a not in scenario]
    status = main(["run", *scenario, "--from-snapshot", str(snapshot), *options, "--out", str(out)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert [line for line in lines if line.startswith("softarm run:")] == [lines[-1]]
    assert words in lines[-1]
    assert not out.exists() and not list(tmp_path.glob("B.partial-*"))


def test_a_cut_snapshot_is_refused(folder: Path, tmp_path: Path, capsys) -> None:
    cut = tmp_path / "cut.snapshot"
    data = (folder / "snapshot-t1.snapshot").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert main(["run", "--from-snapshot", str(cut), "--out", str(tmp_path / "B")]) == 1
    assert "not a complete softarm snapshot (cut short" in capsys.readouterr().err
    with pytest.raises(SnapshotError, match="cut short"):
        softarm.run(from_snapshot=cut)


def test_snapshot_times_off_the_grid_are_refused(fmus, tmp_path: Path, capsys) -> None:
    out = tmp_path / "A"
    assert (
        main(["run", "--set", "experiment.stop=2.0", "--snapshot-at", "0.5,1.0005", "--out", str(out)]) == 1
    )
    assert "snapshot time 1.0005 s is not a communication point" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(softarm.ApiError, match="'soon' is not a time"):
        softarm.run(set=SHORT, snapshot_at=["soon"])
