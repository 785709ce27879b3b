"""Snapshots in the master (orchestrator.snapshot): a run cut at t_K and continued from its snapshot gives
the uninterrupted run's whole table (the rows before t_K taken from the snapshot, those from t_K on
stepped), and a bad snapshot is refused before anything runs.

Every comparison of numbers is ``np.array_equal`` (identity, bit for bit): the continued run makes the
same FMI calls with the same arguments on FMUs put back in the same state, so nothing may differ, not
even by rounding. The runs are 2 s of the default study (or shorter), cut at 1 s.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.snapshot import (
    CHECKSUM,
    MANIFEST,
    Snapshot,
    SnapshotError,
    check_snapshot,
    held_input_overrides,
    read_snapshot,
    snapshot_steps,
)
from softarm.orchestrator.study.runs import load_scenario
from softarm.orchestrator.system import apply_overrides, replace_fmu, system_to_dict


@pytest.fixture(scope="module")
def system(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path):
    """The default study cut to 2 s (the session's pythonfmu FMUs)."""
    loaded, _ = load_scenario("default", fmu_dir)
    return apply_overrides(loaded, ["experiment.stop=2.0"])


@pytest.fixture(scope="module")
def whole(system):
    """The uninterrupted run."""
    return simulate(system, validate=False)


@pytest.fixture(scope="module")
def cut(system):
    """The same run with a snapshot at 1 s (and one at 0.5 s)."""
    return simulate(system, validate=False, snapshot_at=[1.0, 0.5])


def test_a_snapshot_leaves_the_run_unchanged(whole, cut) -> None:
    assert np.array_equal(whole.data, cut.data)
    assert [s.time for s in cut.snapshots] == [0.5, 1.0]
    assert [s.step for s in cut.snapshots] == [500, 1000]
    assert [s.rows for s in cut.snapshots] == [500, 1000]  # every step recorded: row k is step k


def test_continued_run_equals_the_uninterrupted_run(system, whole, cut, tmp_path: Path) -> None:
    snap = cut.snapshots[1]
    path = snap.write(tmp_path / "at1.snapshot")
    again = read_snapshot(path)
    assert again.to_bytes() == snap.to_bytes()  # the file holds the whole snapshot
    assert again.columns == whole.columns and np.array_equal(again.table, whole.data[: snap.rows])
    continued = simulate(system, validate=False, resume=again)
    assert continued.error is None
    assert continued.columns == whole.columns
    # the whole table: the rows before 1 s from the snapshot, the rows from 1 s on stepped again
    assert np.array_equal(continued.data, whole.data)
    assert continued.rows_copied == snap.rows == 1000 and whole.rows_copied == 0
    assert continued.data[continued.rows_copied, 0] == 1.0  # the first row stepped


def test_a_continued_run_can_snapshot_again(system, whole, cut) -> None:
    first = cut.snapshots[0]  # 0.5 s
    middle = simulate(system, validate=False, resume=first, snapshot_at=[1.0])
    assert np.array_equal(middle.data, whole.data)
    (second,) = middle.snapshots
    assert second.rows == cut.snapshots[1].rows
    # the same state and the same rows before it (those before 0.5 s came from the first snapshot)
    assert second.to_bytes() == cut.snapshots[1].to_bytes()
    last = simulate(system, validate=False, resume=second)
    assert np.array_equal(last.data, whole.data)


@pytest.mark.parametrize(
    "overrides",
    [
        ["experiment.algorithm=jacobi", "experiment.order=plant,controller"],
        ["experiment.record_every=7"],
        ["experiment.final_row=hold"],
    ],
)
def test_other_algorithms_and_recordings(system, overrides) -> None:
    varied = apply_overrides(system, ["experiment.stop=0.2", *overrides])
    whole = simulate(varied, validate=False)
    cut = simulate(varied, validate=False, snapshot_at=[0.1])
    assert np.array_equal(whole.data, cut.data)
    (snap,) = cut.snapshots
    continued = simulate(varied, validate=False, resume=snap)
    assert np.array_equal(continued.data, whole.data)
    # record_every = 7: step 100 is not recorded, the continued run steps from it and records from the
    # next recorded step on
    assert continued.data[continued.rows_copied, 0] == whole.data[snap.rows, 0] >= 0.1


def test_a_longer_stop_goes_on_as_the_longer_run(system, cut) -> None:
    longer = apply_overrides(system, ["experiment.stop=2.5"])
    reference = simulate(longer, validate=False)
    continued = simulate(longer, validate=False, resume=cut.snapshots[1])
    # rows after t = 2 s too: the FMUs were set up with the shorter stop and go on past it
    assert np.array_equal(continued.data, reference.data)
    assert continued.data[-1, 0] == 2.5


def test_an_unconnected_input_may_change(system, cut) -> None:
    rest, inputs = held_input_overrides(system, ["controller.q1_ref=0.25", "experiment.stop=2.0"])
    assert rest == ["experiment.stop=2.0"] and inputs == {"controller": {"q1_ref": 0.25}}
    continued = simulate(system, validate=False, resume=cut.snapshots[1], resume_inputs=inputs)
    assert continued.error is None
    # set after the state was restored: the rows before hold the reference the snapshot's run had
    assert np.all(continued["controller.q1_ref"][1000:] == 0.25)
    assert np.array_equal(continued.data[:1000], cut.data[:1000])
    with pytest.raises(SnapshotError, match=r"plant.P1a is an input driven by a connection"):
        held_input_overrides(system, ["plant.P1a=1e5"])


@pytest.mark.parametrize(
    ("override", "words"),
    [
        ("controller.K_s1=3.0", "controller.K_s1 = 3.0 (the snapshot's: its start value) cannot change: "
         "it is a fixed parameter"),
        ("experiment.step=0.002", "experiment.step = 0.002 (the snapshot's: 0.001) cannot change"),
        ("plant.q1dot_0=1.0", "plant.q1dot_0 = 1.0 (the snapshot's: 1.2566370614359172) cannot change"),
        ("experiment.stop=1.0", "experiment.stop = 1.0 s is not after the snapshot's time 1.0 s"),
    ],
)  # fmt: skip
def test_changes_that_fmi_forbids_after_initialisation_are_refused(system, cut, override, words) -> None:
    with pytest.raises(SnapshotError) as refused:
        simulate(apply_overrides(system, [override]), validate=False, resume=cut.snapshots[1])
    assert words in str(refused.value)
    assert "\n" not in str(refused.value)


def test_a_run_may_record_less_not_more(system, whole, cut) -> None:
    fewer = dataclasses.replace(system, record=("plant.q1", "controller.P1a"))
    continued = simulate(fewer, validate=False, resume=cut.snapshots[1])
    assert continued.columns == ("time", "plant.q1", "controller.P1a")
    for name in ("time", "plant.q1", "controller.P1a"):  # its values are taken by name, rows before too
        assert np.array_equal(continued[name], whole[name])
    (narrow,) = simulate(fewer, validate=False, snapshot_at=[1.0]).snapshots
    with pytest.raises(SnapshotError, match=r"this run reads .*, which the snapshot's run did not read"):
        simulate(system, validate=False, resume=narrow)
    # an input column it did not record (every input is set, so only the table lacks it)
    inputs = dataclasses.replace(system, record=("plant.q1", "plant.P1a"))
    with pytest.raises(SnapshotError, match=r"this run records plant.P1a, which the snapshot's run did not "):
        simulate(inputs, validate=False, resume=narrow)


def test_another_system_is_refused(system, cut) -> None:
    rewired = dataclasses.replace(system, connections=system.connections[1:])
    with pytest.raises(SnapshotError, match=r"a snapshot of another system \(its connections differ"):
        check_snapshot(cut.snapshots[1], rewired)
    alone = dataclasses.replace(system, components=system.components[:1], connections=())
    with pytest.raises(SnapshotError, match=r"a snapshot of another system \(instances controller, plant"):
        check_snapshot(cut.snapshots[1], alone)


def test_another_fmu_is_refused(system, cut, fmu_dir: Path, tmp_path: Path) -> None:
    from softarm.fmus.build import build_fmu, fmu_spec

    pulse = build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    other = replace_fmu(system, "plant", pulse)
    with pytest.raises(SnapshotError, match=r"plant is another FMU .* has GUID"):
        check_snapshot(cut.snapshots[1], other)
    # the same GUID in another file: a copy with one more entry
    copy = tmp_path / "SoftArmPlant.fmu"
    shutil.copy(system.component("plant").fmu, copy)
    with zipfile.ZipFile(copy, "a") as archive:
        archive.writestr("documentation/note.txt", "changed")
    with pytest.raises(SnapshotError, match=r"plant's FMU file is not the one the snapshot was taken with"):
        check_snapshot(cut.snapshots[1], replace_fmu(system, "plant", copy))
    # the very file elsewhere (another clone) is the same FMU
    same = tmp_path / "elsewhere.fmu"
    shutil.copy(system.component("plant").fmu, same)
    assert check_snapshot(cut.snapshots[1], replace_fmu(system, "plant", same)) == {}


def test_another_version_is_refused(system, cut) -> None:
    older = dataclasses.replace(cut.snapshots[1], version="0.0.1")
    again = read_snapshot(older.to_bytes(), "old.snapshot")
    with pytest.raises(SnapshotError, match=r"t = 1.0 s: taken by softarm 0.0.1, this is softarm .*: a "
                       r"snapshot continues only in the version that took it"):  # fmt: skip
        simulate(system, validate=False, resume=again)


def _members(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def _zipped(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def test_a_cut_or_altered_file_is_refused(cut) -> None:
    data = cut.snapshots[1].to_bytes()
    with pytest.raises(SnapshotError, match=r"x: not a complete softarm snapshot \(cut short"):
        read_snapshot(data[: len(data) - 100], "x")
    # an edited snapshot.json (the archive itself intact): its sha256 no longer matches
    members = _members(data)
    manifest = json.loads(members[MANIFEST])
    manifest["step"] = 999
    edited = {**members, MANIFEST: json.dumps(manifest).encode()}
    with pytest.raises(SnapshotError, match=r"x: altered since it was written \(the sha256 of snapshot.json"):
        read_snapshot(_zipped(edited), "x")
    # an FMU state replaced by another (both hashes of snapshot.json intact)
    state = next(n for n in members if n.endswith("plant.fmustate"))
    other = {**members, state: members[state].replace(b"1", b"2", 1)}
    with pytest.raises(SnapshotError, match=r"x: altered since it was written \(the FMU state of plant"):
        read_snapshot(_zipped(other), "x")
    # the recorded rows replaced by others of the same shape (both hashes of snapshot.json intact)
    rows = io.BytesIO()
    np.save(rows, cut.snapshots[1].table + 1.0)
    altered = {**members, "rows.npy": rows.getvalue()}
    with pytest.raises(SnapshotError, match=r"x: altered since it was written \(rows.npy does not match"):
        read_snapshot(_zipped(altered), "x")
    without = {name: data for name, data in members.items() if name != "rows.npy"}
    with pytest.raises(SnapshotError, match=r"x: the recorded rows \(rows.npy\) are missing"):
        read_snapshot(_zipped(without), "x")
    # a byte flipped in the compressed data: the archive's own CRC finds it
    flipped = bytearray(data)
    offset = data.index(b"fmu-states/plant.fmustate") + 60
    flipped[offset] ^= 0xFF
    with pytest.raises(SnapshotError, match=r"x: (altered|not a complete)"):
        read_snapshot(bytes(flipped), "x")
    # another file altogether
    with pytest.raises(SnapshotError, match=r"no ZIP directory"):
        read_snapshot(b"not a snapshot", "x")
    assert CHECKSUM in members


def test_a_version_1_file_is_refused(cut) -> None:
    members = _members(cut.snapshots[1].to_bytes())
    manifest = json.loads(members[MANIFEST])
    manifest["format_version"] = 1
    del manifest["table"]
    old = json.dumps(manifest).encode()
    digest = hashlib.sha256(old).hexdigest() + "\n"
    v1 = {n: d for n, d in members.items() if n != "rows.npy"} | {MANIFEST: old, CHECKSUM: digest.encode()}
    with pytest.raises(SnapshotError, match=r"x: snapshot format version 1, which lacks the rows recorded "):
        read_snapshot(_zipped(v1), "x")


def test_snapshot_times_are_on_the_grid(system) -> None:
    exp = system.experiment
    assert snapshot_steps(exp, [1.0, 0.001, 1.0]) == (1, 1000)
    with pytest.raises(SnapshotError, match=r"1.0005 s is not a communication point"):
        snapshot_steps(exp, [1.0005])
    for outside in (0.0, 2.0, 3.0):
        with pytest.raises(SnapshotError, match=r"outside the run"):
            snapshot_steps(exp, [outside])


def test_the_format_holds_what_it_says(cut, system) -> None:
    snap = cut.snapshots[1]
    members = _members(snap.to_bytes())
    manifest = json.loads(members[MANIFEST])
    assert manifest["format"] == "softarm-snapshot" and manifest["format_version"] == 2
    assert manifest["table"]["columns"] == list(cut.columns) and manifest["table"]["shape"] == [1000, 51]
    assert np.array_equal(np.load(io.BytesIO(members["rows.npy"])), cut.data[:1000])
    assert manifest["system"] == json.loads(json.dumps(system_to_dict(system)))
    assert {c["instance"] for c in manifest["components"]} == {"plant", "controller"}
    for c in manifest["components"]:
        assert members[c["state"]] == snap.component(c["instance"]).state
    assert isinstance(snap, Snapshot) and len(manifest["master"]["outputs"]) == len(snap.outputs)


def _fmpy_plant(path: Path):
    """The plant FMU in fmpy alone, called as fmusim calls it (another host than the master)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="plant",
    )
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


PRESSURES = ("P1a", "P1b", "P2a", "P2b")
STATES = ("q1", "q2", "q1dot", "q2dot")


def test_a_state_file_of_another_host_seeds_a_component(system) -> None:
    plant = system.component("plant").fmu
    fmu, vr = _fmpy_plant(plant)
    try:  # fmusim's sequence: set up, initialise, step, then --final-fmu-state-file
        fmu.setupExperiment(startTime=0.0)
        fmu.setReal([vr["q1dot_0"], vr["q2dot_0"]], [1.2566370614359172, 0.9896016858807851])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setReal([vr[p] for p in PRESSURES], [3.0e5, 2.0e5, 2.5e5, 2.5e5])
        for k in range(500):
            fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
        reached = fmu.getReal([vr[s] for s in STATES])
        state = fmu.getFMUstate()
        data = fmu.serializeFMUstate(state)
        fmu.freeFMUstate(state)
    finally:
        fmu.terminate()
        fmu.freeInstance()
    later = apply_overrides(system, ["experiment.start=0.5", "experiment.stop=0.6"])
    seeded = simulate(later, validate=False, initial_states={"plant": data})
    assert seeded.error is None
    # the first row holds the state the other host reached (identity: the same doubles, put back)
    assert [seeded[f"plant.{s}"][0] for s in STATES] == reached
    assert seeded["controller.q1"][0] == reached[0]  # and the controller read it


def test_a_snapshot_state_restores_in_another_host(system, whole, cut) -> None:
    snap = cut.snapshots[1]
    fmu, vr = _fmpy_plant(system.component("plant").fmu)
    try:  # fmusim's sequence for --initial-fmu-state-file: the state right after fmi2Instantiate
        state = fmu.deSerializeFMUstate(snap.component("plant").state)
        fmu.setFMUstate(state)
        fmu.freeFMUstate(state)
        k = snap.step  # the step the snapshot's run would make next, with the inputs it applied there
        fmu.setReal([vr[p] for p in PRESSURES], [float(whole[f"plant.{p}"][k]) for p in PRESSURES])
        fmu.doStep(currentCommunicationPoint=snap.time, communicationStepSize=1e-3)
        after = fmu.getReal([vr[s] for s in STATES])
    finally:
        fmu.terminate()
        fmu.freeInstance()
    assert after == [float(whole[f"plant.{s}"][k + 1]) for s in STATES]
