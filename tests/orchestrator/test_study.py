"""The paper's study through the FMUs: equality with the no-FMI loop, AC1-AC10, CLI files, failures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from softarm.fmus.controller_fmu import REFERENCE_INPUTS
from softarm.orchestrator.study.acceptance import load_exchange, load_exchange_csv
from softarm.orchestrator.study.app.cli import main
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, constant_stiffness, run_direct
from softarm.orchestrator.study.runs import COMPANION_DIR, load_scenario, verify
from softarm.orchestrator.system import apply_overrides


@pytest.fixture(scope="module")
def study_dir(
    tmp_path_factory: pytest.TempPathFactory, plant_fmu: Path, controller_fmu: Path, write_study
) -> Path:
    """Runs A and B of the default study co-simulated through the FMUs (40 s each), written as
    ``softarm run --csv`` writes them (the binary files and their CSV text)."""
    out = tmp_path_factory.mktemp("study") / "run"
    fmu_dir = plant_fmu.parent
    runs = [
        (*load_scenario(name, fmu_dir), rel)
        for name, rel in (("default", ""), ("constant-stiffness", COMPANION_DIR))
    ]
    status, lines = write_study(out, runs, csv=True)
    assert status == 0, lines
    return out


@pytest.mark.slow
def test_cosimulation_equals_the_direct_loop(study_dir: Path, tmp_path: Path) -> None:
    """README "bit for bit (tested)": same functions, same float operations, same S13 order, so the
    co-simulated exchange table is bit for bit the one of the no-FMI loop (no tolerance), and its
    exchange.csv byte for byte the one the no-FMI loop writes."""
    from softarm.orchestrator.study.direct import write_exchange_csv

    for directory, controller in ((study_dir, None), (study_dir / COMPANION_DIR, "B")):
        params = None
        if controller == "B":
            from softarm.controller.parameters import ControllerParameters

            params = constant_stiffness(ControllerParameters())
        direct = run_direct(params).exchange
        cosim = load_exchange(directory / "exchange.npz")  # the file softarm run writes by default
        assert cosim.shape == direct.shape == (40001, len(EXCHANGE_COLUMNS))
        assert np.array_equal(cosim.view(np.int64), direct.view(np.int64)), (
            f"max |difference| {np.max(np.abs(cosim - direct)):.3g}"
        )
        assert np.array_equal(load_exchange_csv(directory / "exchange.csv"), direct)  # the text
        mine = write_exchange_csv(tmp_path / f"direct-{controller or 'A'}.csv", direct)
        assert mine.read_bytes() == (directory / "exchange.csv").read_bytes()


@pytest.mark.slow
def test_cosimulated_study_passes_ac1_to_ac10(study_dir: Path) -> None:
    results = verify(study_dir)
    assert [r.id for r in results] == [f"AC{i}" for i in range(1, 11)]
    failed = [f"{r.id}: {r.values}" for r in results if not r.passed]
    assert not failed, failed


def test_time_grid_is_exact(study_dir: Path) -> None:
    t = load_exchange(study_dir / "exchange.npz")[:, 0]
    assert np.all(t == np.arange(40001) * 1e-3)  # t_k = t0 + k h from an integer k, bit for bit


def test_cli_run_writes_every_file(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    out = tmp_path / "run"
    status = main(["run", "--out", str(out), "--set", "experiment.stop=0.5", "--set", "controller.K_s1=4.0"])
    assert status == 0
    for name in (
        "results.npz",
        "units.json",
        "exchange.npz",
        "metadata.json",
        "fig4_positions.png",
        "fig5_stiffness.png",
        "fig6_pressures.png",
        "fig7_estimates.png",
        "fig_decoupling.png",
    ):
        assert (out / name).is_file(), name
    assert (out / COMPANION_DIR / "exchange.npz").is_file()
    assert not (out / "results.csv").exists() and not (out / "exchange.csv").exists()  # text on request
    with np.load(out / "exchange.npz") as archive:
        header = json.loads(str(archive["header"]))["columns"]
    assert header == list(EXCHANGE_COLUMNS)  # the exchange format (docs/model.md) column order
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["status"] == "ok" and meta["rows"] == 501 and meta["algorithm"] == "gauss-seidel"
    assert meta["system"]["components"]["controller"]["parameters"]["K_s1"] == 4.0
    assert len(meta["fmus"]["plant"]["sha256"]) == 64 and meta["fmus"]["controller"]["guid"]
    units = json.loads((out / "units.json").read_text())
    assert units["plant.q1"] == "rad" and units["controller.P1a"] == "Pa"
    # metadata.json lists every file of the folder, the study's comparison figure among them
    on_disk = {p.name for p in out.iterdir() if p.is_file() and p.name != "metadata.json"}
    assert sorted(meta["files"]) == sorted(on_disk) and "fig_decoupling.png" in meta["files"]
    assert sorted(meta["written"]) == sorted(on_disk)
    for png in out.glob("*.png"):
        png.unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "fig_decoupling.png").is_file()


def test_failed_run_keeps_its_rows_and_says_why(
    tmp_path: Path, fmu_dir: Path, plant_fmu: Path, controller_fmu: Path, write_study
) -> None:
    from softarm.fmus.build import build_fmu, fmu_spec
    from softarm.orchestrator.outdir import leftovers

    build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    system, label = load_scenario("disturbance", fmu_dir)
    # a 40 N.m blow for 0.3 s from t = 0.2 s pushes joint 1 below q_lo = 0: the plant refuses the step
    system = apply_overrides(
        system, ["pulse.amplitude1=-40.0", "pulse.duration=0.3", "pulse.start=0.2", "experiment.stop=2.0"]
    )
    status, lines = write_study(tmp_path / "run", [(system, label, "")])
    assert status == 1 and not (tmp_path / "run").exists()  # nothing committed: the partial folder only
    (partial,) = leftovers(tmp_path / "run")
    meta = json.loads((partial / "metadata.json").read_text())
    error = meta["error"]
    assert error["instance"] == "plant", error
    assert "joint 1 angle q1 = -" in error["message"] and "left its admissible range" in error["message"]
    assert any("left its admissible range" in line for line in lines)  # and the command said why
    assert meta["status"] == "error" and 0.2 < meta["time_reached"] < 2.0
    rows = load_results_rows(partial)
    assert rows == meta["rows"] > 200  # everything up to the failure is on disk


def load_results_rows(folder: Path) -> int:
    """The rows of a folder's results.npz."""
    from softarm.orchestrator.results import read_results

    return len(read_results(folder))


def test_unknown_scenario_names_the_choices(capsys) -> None:
    assert main(["run", "no-such-scenario"]) == 1
    err = capsys.readouterr().err
    assert "no scenario 'no-such-scenario'" in err and "constant-stiffness" in err and "default" in err


# Ctrl-C while stepping, and every other signal at every phase: tests/orchestrator/test_output_transaction.py


def test_fmu_warnings_are_printed_and_kept(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, capsys, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    out = tmp_path / "run"
    # a relief valve at 1 bar: the controller's pressures are clipped by the plant (one warning per episode)
    status = main(
        ["run", "--no-figures", "--out", str(out), "--set", "experiment.stop=0.2", "--set", "plant.P_max=1e5"]
    )
    err = capsys.readouterr().err
    assert status == 0
    assert "the FMUs logged" in err and "applied clipped" in err
    meta = json.loads((out / "metadata.json").read_text())
    assert any("[WARNING] plant" in m and "applied clipped" in m for m in meta["messages"])


def test_an_unwritable_output_folder_fails_before_the_run(
    tmp_path: Path, plant_fmu: Path, capsys, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    assert main(["run", "--no-figures", "--out", str(blocker / "sub")]) == 1
    err = capsys.readouterr().err
    assert f"output folder {blocker / 'sub'}" in err and "cannot be created" in err
    assert "running default" not in err  # refused before any simulation


def test_softarm_run_checks_its_output_folder_once(tmp_path: Path, plant_fmu: Path, monkeypatch) -> None:
    """One ``softarm run``: its output folder is locked once (one transaction) and checked twice: a look
    without the lock before anything is built (a folder that cannot be ours is refused at once, nothing
    created), then for certain under the lock when the runs begin; no third check under a second lock.
    Both modules' names are patched, whichever was imported first."""
    from softarm.orchestrator import outdir, runner

    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    checked: list[tuple[Path, bool]] = []
    real = outdir.check_folder

    def spy(out: Path, kind) -> None:
        checked.append((out, outdir.lock_path(out).exists()))
        real(out, kind)

    monkeypatch.setattr(outdir, "check_folder", spy)
    monkeypatch.setattr(runner, "check_folder", spy)
    out = tmp_path / "run"
    assert main(["run", "--no-figures", "--out", str(out), "--set", "experiment.stop=0.1"]) == 0
    assert checked == [(out, False), (out, True)]  # first without the lock, then under it
    assert json.loads((out / "metadata.json").read_text())["complete"] is True


def test_a_failed_run_keeps_the_older_results_and_verify_says_it_failed(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, capsys, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    out = tmp_path / "run"
    assert main(["run", "--no-figures", "--out", str(out), "--set", "experiment.stop=0.1"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    # the same folder, a run that fails in initialisation (q1_0 = 0: the end of the plant's range, which
    # the controller refuses as its input): the older run stays as it was, complete
    assert main(["run", "--no-figures", "--out", str(out), "--set", "plant.q1_0=0"]) == 1
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    (partial,) = tmp_path.glob("run.partial-*")
    meta = json.loads((partial / COMPANION_DIR / "metadata.json").read_text())
    assert meta["status"] == "error" and meta["rows"] == 0 and meta["complete"] is False
    assert not (partial / COMPANION_DIR / "exchange.npz").exists()
    capsys.readouterr()
    assert main(["verify", str(partial / COMPANION_DIR)]) == 1
    err = capsys.readouterr().err
    assert "did not finish" in err and "q1 = 0.0 rad is not inside" in err


def test_held_inputs_are_listed_with_their_start_values_and_why(
    plant_fmu: Path, controller_fmu: Path
) -> None:
    import dataclasses

    from softarm.orchestrator.provenance import NO_REASON, unconnected_inputs
    from softarm.orchestrator.study.held import held_reasons, unintended_inputs

    system, _ = load_scenario("default", plant_fmu.parent)
    held = unconnected_inputs(system, held_reasons(system))
    assert {n: v["start"] for n, v in held["plant"].items()} == {"tau_ext1": "0", "tau_ext2": "0"}
    assert held["plant"]["tau_ext1"]["why"].startswith("optional: the external torques stay at 0")
    assert "q1" not in held["controller"] and held["controller"]["S1_ref"]["start"] == "8"
    assert held["controller"]["S1_ref"]["why"] == (
        "not read: reference_source = 'internal' (the controller's own references)"
    )
    assert unintended_inputs(system) == []  # nothing to warn about in run A
    # a forgotten measurement wire shows up, and is the one input worth a warning
    forgotten = dataclasses.replace(
        system, connections=tuple(c for c in system.connections if str(c) != "plant.q1 -> controller.q1")
    )
    assert unconnected_inputs(forgotten, held_reasons(forgotten))["controller"]["q1"]["why"] == NO_REASON
    assert unintended_inputs(forgotten) == ["controller.q1"]
    # references the controller reads (reference_source = input) but no connection drives: warned too
    given = dataclasses.replace(
        system,
        components=tuple(
            dataclasses.replace(c, parameters={**c.parameters, "reference_source": "input"})
            if c.name == "controller"
            else c
            for c in system.components
        ),
    )
    assert unintended_inputs(given) == [f"controller.{n}" for n in REFERENCE_INPUTS]


def test_a_run_warns_about_no_input_that_it_leaves_unconnected_on_purpose(
    plant_fmu: Path, controller_fmu: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    """Run A leaves the external torques and the reference inputs unconnected on purpose: no warning,
    and its metadata.json says why each is held."""
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    out = tmp_path / "run"
    capsys.readouterr()
    assert (
        main(["run", "--no-figures", "--no-companion", "--out", str(out), "--set", "experiment.stop=0.01"])
        == 0
    )
    err = capsys.readouterr().err
    assert "not connected" not in err, err
    held = json.loads((out / "metadata.json").read_text())["held_inputs"]
    assert set(held) == {"plant", "controller"} and all(v["why"] for i in held.values() for v in i.values())


def test_a_run_clears_companion_folders_it_does_not_write(
    tmp_path: Path, plant_fmu: Path, capsys, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    out = tmp_path / "run"
    assert main(["run", "--out", str(out), "--set", "experiment.stop=0.1"]) == 0
    assert (out / COMPANION_DIR / "exchange.npz").is_file() and (out / "fig_decoupling.png").is_file()
    # without run B this time: the old run B must neither be compared against nor stay beside it
    assert main(["run", "--no-companion", "--out", str(out), "--set", "experiment.stop=0.2"]) == 0
    assert not (out / COMPANION_DIR / "exchange.npz").exists()
    assert not (out / "fig_decoupling.png").exists()
    capsys.readouterr()
    main(["verify", str(out)])  # the exit status depends on AC4/AC6 of a 0.2 s run: not under test here
    lines = capsys.readouterr().out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("AC7"))
    ac7 = " ".join([lines[start], *(line for line in lines[start + 1 : start + 3] if line.startswith(" "))])
    assert ac7.startswith("AC7   N/A") and "no run B" in ac7, ac7  # not computed against the older run B


def test_files_softarm_did_not_write_are_never_overwritten(
    tmp_path: Path, plant_fmu: Path, capsys, monkeypatch
) -> None:
    monkeypatch.setattr("softarm.orchestrator.study.runs.default_fmu_dir", lambda: plant_fmu.parent)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "results.csv").write_text("my own data\n")
    assert main(["run", "--no-companion", "--out", str(out), "--set", "experiment.stop=0.1"]) == 1
    assert "softarm did not write them" in capsys.readouterr().err
    assert (out / "results.csv").read_text() == "my own data\n"
