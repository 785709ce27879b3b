"""The Python API (``softarm.run``, ``softarm.sweep``, ...) against the command line it shares its code with.

Each comparison is between two independent paths: the API's in-memory run (this process, nothing written)
and ``softarm run`` (child processes, a staging folder, CSV files); the API's checks and ``softarm
verify``'s printed verdicts; a sweep given as a dict and the same sweep read from a file.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from softarm.orchestrator.preflight import PreflightError
from softarm.orchestrator.study.acceptance import load_exchange
from softarm.orchestrator.study.app.cli import main
from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS, write_exchange_csv
from softarm.orchestrator.study.runs import StudyError

import softarm

SHORT = {"experiment.stop": 2.0}


@pytest.fixture(scope="module")
def fmus(fmu_dir: Path) -> Iterator[dict[str, Path]]:
    """Every FMU built by ``softarm.build`` into the session's folder, found through SOFTARM_FMU_DIR
    (by this process and the run processes it starts)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
        yield softarm.build(fmu_dir)


@pytest.fixture
def private_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A temporary folder of this test alone (the shared /tmp sees other programs' files come and go)."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    monkeypatch.setenv("TMPDIR", str(folder))
    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads TMPDIR again
    return folder


def tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def short_study(fmus: dict[str, Path]) -> softarm.StudyResult:
    return softarm.run("default", set=SHORT)


@pytest.fixture(scope="module")
def short_folder(fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same 2 s study written by ``softarm run --csv`` (the binary files and their CSV text)."""
    out = tmp_path_factory.mktemp("cli") / "short"
    assert main(["run", "--out", str(out), "--set", "experiment.stop=2.0", "--no-figures", "--csv"]) == 0
    return out


def test_import_softarm_is_fast_and_lists_the_api() -> None:
    probe = (
        "import sys, softarm\n"
        "heavy = [m for m in ('numpy', 'pandas', 'fmpy', 'matplotlib') if m in sys.modules]\n"
        "missing = sorted(set(softarm.__all__) - set(dir(softarm)))\n"
        "print(heavy, callable(softarm.run), 'pandas' in sys.modules, missing)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    # nothing heavy at import; softarm.run resolves (importing the API module, which imports no pandas)
    assert proc.stdout.strip() == "[] True False []", proc.stdout + proc.stderr
    with pytest.raises(AttributeError, match="no attribute 'runn'"):
        softarm.runn  # noqa: B018


def test_build_returns_every_fmu_by_role_where_fmu_path_finds_it(
    fmus: dict[str, Path], fmu_dir: Path
) -> None:
    assert set(fmus) == {"plant", "controller", "pulse"}
    for role, path in fmus.items():
        assert path.is_file() and path.parent == fmu_dir
        assert softarm.fmu_path(role) == path
    with pytest.raises(softarm.ApiError, match="role 'arm': give one of 'plant', 'controller', 'pulse'"):
        softarm.fmu_path("arm")


def test_fmu_builds_names_guid_and_bundle(fmus: dict[str, Path]) -> None:
    import fmpy

    builds = softarm.fmu_builds()
    assert set(builds) == set(fmus)
    for role, found in builds.items():
        # the GUID read from the archive alone equals fmpy's reading of the model description
        assert found["guid"] == fmpy.read_model_description(str(fmus[role]), validate=False).guid
        assert found["bundle"].startswith("softarm_fmu_") and len(found["bundle"]) == len("softarm_fmu_") + 12


def test_check_returns_the_contract_problems_as_data(fmus: dict[str, Path]) -> None:
    report = softarm.check(fmus["plant"], "plant")
    assert report.ok and report.errors == ()
    wrong = softarm.check(str(fmus["plant"]), "controller")
    assert not wrong.ok and wrong.errors  # the plant lacks the controller's outputs
    renamed = softarm.check(fmus["plant"], "plant", rename={"q1": "no_such_variable"})
    assert any("q1" in e for e in renamed.errors), renamed.errors
    with pytest.raises(softarm.ApiError, match="role 'pulse'"):
        softarm.check(fmus["pulse"], "pulse")


def test_scenarios_have_descriptions_and_parameters_come_from_the_fmus(fmus: dict[str, Path]) -> None:
    shipped = softarm.scenarios()
    assert set(shipped) == {"default", "constant-stiffness", "disturbance"}
    assert all(len(text) > 20 for text in shipped.values()), shipped
    table = softarm.parameters("default")
    assert {"plant.m1", "controller.T", "controller.Lambda1", "experiment.stop"} <= set(table.index)
    assert table.loc["plant.m1", "unit"] == "kg" and table.loc["controller.T", "unit"] == "s"
    # the scenario's value where it sets one, the FMU's start value otherwise
    assert table.loc["experiment.stop", "value"] == 40.0
    assert table.loc["plant.m1", "value"] == table.loc["plant.m1", "default"]
    disturbance = softarm.parameters("disturbance")
    assert "pulse.amplitude1" in disturbance.index and "pulse.amplitude1" not in table.index


def test_set_takes_a_dict_or_the_command_line_form() -> None:
    from softarm.orchestrator.study.app.api import overrides_of

    given = {"experiment.stop": 0.1, "controller.N": 3, "controller.x": True, "c.s": "estimate"}
    assert overrides_of(given) == [
        "experiment.stop=0.1",
        "controller.N=3",
        "controller.x=true",
        'c.s="estimate"',
    ]
    assert overrides_of({"experiment.order": ["plant", "controller"]}) == [
        "experiment.order=plant,controller"
    ]
    assert overrides_of(["a.b=1"]) == ["a.b=1"] and overrides_of(None) == []
    with pytest.raises(softarm.ApiError, match="give a dict"):
        overrides_of("experiment.stop=1")
    with pytest.raises(softarm.ApiError, match=r"set\['a.b'\] = \{1\}"):
        overrides_of({"a.b": {1}})


def test_a_bad_parameter_is_refused_before_anything_runs(fmus: dict[str, Path], private_tmp: Path) -> None:
    with pytest.raises(PreflightError, match="Lambda1"):
        softarm.run("default", set={"controller.Lambda": 5.0, "experiment.stop": 0.1})
    with pytest.raises(PreflightError, match="did you mean 'default'"):
        softarm.run("defualt")
    assert tree(private_tmp) == []


def test_run_in_memory_writes_nothing(
    fmus: dict[str, Path], tmp_path: Path, private_tmp: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    fmu_files = tree(Path(os.environ["SOFTARM_FMU_DIR"]))
    study = softarm.run("default", set={"experiment.stop": 0.2})
    assert tree(cwd) == [] and tree(private_tmp) == []  # fmpy's unpacked copies are removed too
    assert tree(Path(os.environ["SOFTARM_FMU_DIR"])) == fmu_files
    assert study.directory is None and study.metadata["files"] == []


def test_the_in_memory_exchange_table_is_the_cli_s_bit_for_bit(
    short_study: softarm.StudyResult, short_folder: Path, tmp_path: Path
) -> None:
    for name, sub in (("main", ""), ("constant-stiffness", "constant-stiffness")):
        api = short_study.runs[name].exchange
        binary = load_exchange(short_folder / sub / "exchange.npz")  # what verify, plot and load read
        assert np.array_equal(binary.view(np.int64), api.to_numpy().view(np.int64)), name
        cli_file = short_folder / sub / "exchange.csv"
        # the values parsed from the CSV text (not its binary copy) equal the API's exactly
        header = cli_file.read_text().splitlines()[0].split(",")
        parsed = np.loadtxt(cli_file, delimiter=",", skiprows=1)  # Python's float(): exact
        assert header == list(EXCHANGE_COLUMNS) == list(api.columns)
        assert np.array_equal(parsed, api.to_numpy()), name
        # and the file the CLI wrote is byte for byte what the same writer makes of the API's table
        mine = write_exchange_csv(tmp_path / f"{name}.csv", api.to_numpy())
        assert mine.read_bytes() == cli_file.read_bytes(), name


def test_the_run_table_has_time_then_every_variable_with_units(
    short_study: softarm.StudyResult, short_folder: Path
) -> None:
    table = short_study.table
    assert table.columns[0] == "time" and len(table) == 2001  # 2 s at 1 ms, both ends
    assert all(c.count(".") >= 1 for c in table.columns[1:])
    assert short_study.units["plant.q1"] == "rad" and short_study.units["time"] == "s"
    assert table.attrs["units"] == dict(short_study.units)
    loaded = softarm.load(short_folder)
    # results.npz read back: the same columns and values, bit for bit
    assert list(loaded.table.columns) == list(table.columns)
    assert np.array_equal(loaded.table.to_numpy(), table.to_numpy())
    assert dict(loaded.units) == dict(short_study.units)
    assert loaded.metadata["scenario"] == short_study.metadata["scenario"] == "default"
    assert loaded.metadata["fmus"] == short_study.metadata["fmus"]  # the same FMU files, by sha256


def test_verify_summary_and_plot(
    short_study: softarm.StudyResult, short_folder: Path, private_tmp: Path
) -> None:
    checks = short_study.verify()
    assert [c.id for c in checks] == [f"AC{i}" for i in range(1, 11)]
    verdicts = {c.id: c.verdict for c in checks}
    # 2 s: no 40 s windows for AC1-AC3, the first stiffness step comes later (AC5), and AC9's end
    # ratios are specified at t = 40 s (its [0.8, 1.2] range holds, so N/A rather than FAIL)
    assert {k for k, v in verdicts.items() if v == "N/A"} == {"AC1", "AC2", "AC3", "AC5", "AC9"}
    assert all(c.not_applicable == "" for c in checks if c.verdict != "N/A")
    assert [repr(c) for c in softarm.load(short_folder).verify()] == [repr(c) for c in checks]
    text = str(short_study)
    assert "main: default, ok, 2001 rows" in text and "constant-stiffness" in text and "AC7 PASS" in text
    assert "StudyResult 'default'" in repr(short_study)
    figures = short_study.plot()
    assert list(figures) == [
        "fig4_positions.png",
        "fig5_stiffness.png",
        "fig6_pressures.png",
        "fig7_estimates.png",
        "fig_decoupling.png",
    ]
    assert all(len(f.axes) >= 1 for f in figures.values()) and tree(private_tmp) == []


def test_run_into_a_folder_is_the_cli_s_write(short_study: softarm.StudyResult, tmp_path: Path) -> None:
    study = softarm.run("default", set=SHORT, out=tmp_path / "r", companion=False)
    assert study.directory == tmp_path / "r" and list(study.runs) == ["main"]
    assert (tmp_path / "r" / "fig4_positions.png").is_file()
    assert not (tmp_path / "r" / "constant-stiffness").exists()
    assert np.array_equal(study.exchange.to_numpy(), short_study.exchange.to_numpy())
    assert study.verify()[6].verdict == "N/A"  # AC7: no run B


def test_a_failed_run_raises_with_what_it_recorded(fmus: dict[str, Path]) -> None:
    with pytest.raises(softarm.RunFailedError) as info:
        # q1_0 = 0 is the plant's range's end, which the controller refuses as an input (0 rows)
        softarm.run("default", set={"experiment.stop": 0.1, "plant.q1_0": 0.0}, companion=False)
    assert "q1 = 0.0" in str(info.value)
    assert info.value.result is not None and info.value.result.main.status == "error"


def test_sweep_from_a_dict_equals_the_same_sweep_from_a_file(fmus: dict[str, Path], tmp_path: Path) -> None:
    description = {
        "base": "default",
        "set": {"experiment.stop": 0.5},
        "grid": {"controller.Lambda1": [8.0, 12.0]},
    }
    frame = softarm.sweep(description, workers=1)
    assert list(frame["status"]) == ["ok", "ok"] and list(frame["controller.Lambda1"]) == [8.0, 12.0]
    assert frame["AC1"].isna().all()  # 0.5 s: AC1 does not apply, as verify says N/A
    path = tmp_path / "sweep.toml"
    path.write_text(
        'base = "default"\nset = { "experiment.stop" = 0.5 }\n[grid]\n"controller.Lambda1" = [8.0, 12.0]\n'
    )
    kept = softarm.sweep(path, workers=1, out=tmp_path / "kept")
    assert (tmp_path / "kept" / "samples.csv").is_file()
    metrics = [c for c in frame.columns if c.startswith(("q1_err", "P_", "AC"))]
    # the same samples give the same metrics to the last bit (deterministic runs)
    pd.testing.assert_frame_equal(frame[metrics], kept[metrics], check_exact=True)


def test_a_plain_script_sweeps_on_dask_without_a_main_guard(fmus: dict[str, Path], tmp_path: Path) -> None:
    """A script file that calls ``softarm.sweep`` at its top level, run as ``python script.py``: the
    worker processes must not run the script again (multiprocessing's spawn would: "Nanny failed to
    start"), so it sweeps once and prints its table once."""
    script = tmp_path / "sweep_script.py"
    script.write_text(
        "import softarm\n"
        'description = {"base": "default", "set": {"experiment.stop": 0.2},'
        ' "grid": {"controller.Lambda1": [8.0, 12.0]}}\n'
        "table = softarm.sweep(description, workers=2)\n"
        'print("statuses:", ",".join(table["status"]))\n',
        encoding="utf-8",
    )
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.splitlines() == ["statuses: ok,ok"]  # once: the workers did not run the script
    assert proc.stderr.count("sweep the sweep description given") == 1, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_verify_of_a_full_run_equals_softarm_verify(fmus: dict[str, Path], tmp_path: Path) -> None:
    """The paper's 40 s study twice: in memory (this process) and by ``softarm run`` (child processes)."""
    study = softarm.run("default")
    out = tmp_path / "full"
    assert main(["run", "--out", str(out), "--no-figures"]) == 0
    proc = subprocess.run(
        [sys.executable, "-m", "softarm", "verify", "--strict", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    printed = {ln.split()[0]: ln.split()[1] for ln in proc.stdout.splitlines() if ln.startswith("AC")}
    checks = study.verify()
    assert {c.id: c.verdict for c in checks} == printed, proc.stdout
    assert proc.returncode == 0 and all(c.passed for c in checks), proc.stdout  # the full set passes
    # the same numbers: the exchange tables are equal, so every value is (NaN-free in a full run)
    assert [c.values for c in checks] == [c.values for c in softarm.load(out).verify()]


def test_the_lazy_names_of_softarm_are_the_apis_public_names() -> None:
    """``softarm`` lists the API's names without importing it; the two lists cannot drift apart."""
    import softarm.orchestrator.study.app.api as api

    import softarm

    constants = {name for name in api.__all__ if name.isupper()}  # module constants stay in the API module
    assert set(softarm.__all__) - {"__version__"} == set(api.__all__) - constants
    for name in set(api.__all__) - constants:
        assert getattr(softarm, name) is getattr(api, name)


def test_numpy_numbers_are_numbers_in_set() -> None:
    """NumPy scalars (a sweep's grid, a notebook's arrays) are written as the numbers they hold, exactly."""
    from softarm.orchestrator.study.app.api import overrides_of

    values = {"experiment.stop": np.float64(1.5), "controller.K_s1": np.int64(3), "x.flag": np.bool_(True)}
    assert overrides_of(values) == [
        "experiment.stop=1.5",
        "controller.K_s1=3",
        "x.flag=true",
    ]
    assert overrides_of({"a.b": np.float64(0.1)}) == ["a.b=0.1"]


@pytest.mark.parametrize("workers", ["2", 1.5, True, 0])
def test_workers_must_be_a_whole_number_from_one(workers: object, tmp_path: Path) -> None:
    with pytest.raises(softarm.ApiError, match=r"workers must be a whole number >= 1, got"):
        softarm.sweep({"base": "default", "grid": {"controller.Lambda1": [8.0]}}, workers=workers)


def test_a_run_into_a_folder_works_from_another_thread(fmus: dict[str, Path], tmp_path: Path) -> None:
    """Signals are handled where they can be (the main thread); a run started from a worker thread
    writes its folder as from the main one."""
    import threading

    outcome: dict[str, object] = {}

    def work() -> None:
        try:
            outcome["study"] = softarm.run(
                "default", set={"experiment.stop": 0.2}, out=tmp_path / "r", companion=False
            )
        except BaseException as exc:  # the test reports it below
            outcome["error"] = exc

    thread = threading.Thread(target=work)
    thread.start()
    thread.join(timeout=600)
    assert not thread.is_alive() and "error" not in outcome, outcome
    assert outcome["study"].directory == tmp_path / "r" and (tmp_path / "r" / "metadata.json").is_file()


@pytest.mark.parametrize("into_folder", [False, True], ids=["in-memory", "into-a-folder"])
def test_a_run_that_failed_half_way_is_judged_as_unfinished(
    into_folder: bool, fmus: dict[str, Path], tmp_path: Path
) -> None:
    """The disturbance demo with a 200 N.m pulse drives joint 1 out of its range at t = 0.521 s: the
    result holds the rows up to there, and every check says N/A because the run did not finish."""
    kwargs = {"out": tmp_path / "r"} if into_folder else {}
    changes = {"experiment.stop": 3.0, "pulse.amplitude1": 200.0, "pulse.start": 0.5}
    with pytest.raises(softarm.RunFailedError) as info:
        softarm.run("disturbance", set=changes, companion=False, **kwargs)
    study = info.value.result
    assert study is not None and study.main.status == "error" and 2 <= len(study.main.table) < 3001
    checks = study.verify()
    assert [c.verdict for c in checks] == ["N/A"] * len(checks)
    assert all(c.not_applicable.startswith("the run did not finish (error at t = 0.5") for c in checks)


def test_a_run_that_failed_at_its_start_into_a_folder_keeps_its_metadata(
    fmus: dict[str, Path], tmp_path: Path
) -> None:
    with pytest.raises(softarm.RunFailedError) as info:
        softarm.run(
            "default", set={"experiment.stop": 0.1, "plant.q1_0": 0.0}, companion=False, out=tmp_path / "r"
        )
    study = info.value.result
    assert study is not None and study.main.status == "error" and study.main.table.empty
    with pytest.raises(StudyError, match=r"did not finish .* recorded no exchange rows"):
        study.verify()
