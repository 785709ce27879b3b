"""Run processes started ahead of their runs (``orchestrator.runner.RunProcess``).

``softarm run`` starts the runs' processes before its checks; a process that is then given no job
(a failed check, a stop before the run) must end by itself, quietly, and never outlive the command.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from softarm.orchestrator.runner import start_processes

TIMEOUT = 180.0  # s: generous, for a loaded 2-core machine


def _open_descriptors() -> set[str]:
    """This process's open pipes (the run processes' report pipes and stdins are pipes; other files a
    library may open meanwhile are not counted)."""
    pipes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:  # closed meanwhile (the listing's own descriptor)
            continue
        if target.startswith("pipe:"):
            pipes.add(f"{fd}:{target}")
    return pipes


def test_a_process_given_no_job_ends_quietly_when_its_stdin_closes() -> None:
    before = _open_descriptors()
    processes = start_processes(2)
    assert len(_open_descriptors() - before) >= 4  # a report pipe and a stdin each: the check can fail
    for process in processes:
        process.close()
        assert process.proc.returncode == 0  # a traceback would be exit status 1
        process.close()  # a second close is a no-op
    assert _open_descriptors() - before == set()  # the report pipes and stdins were closed: no leak


def test_a_process_that_died_before_its_job_is_a_failed_run_not_a_traceback(
    tmp_path: Path, plant_fmu: Path
) -> None:
    """A process started ahead that is gone when its job comes (killed here; or failed at import): the
    run is reported as ended without reporting, the command returns 1, nothing is raised or left open."""
    from softarm.orchestrator.runner import StudyRun, run_study
    from softarm.orchestrator.study.app.cli import report_study
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    system, label = load_scenario("default", plant_fmu.parent)
    system = apply_overrides(system, ["experiment.stop=0.01"])
    (dead,) = start_processes(1)
    dead.proc.kill()
    dead.proc.wait(timeout=TIMEOUT)
    said: list[str] = []
    before = _open_descriptors()
    outcome = run_study(
        [StudyRun(system, label, "")], tmp_path / "results", processes=[dead], echo=said.append, draw=False
    )
    assert outcome.status == "failed" and report_study(outcome, said.append) == 1
    assert any("ended by signal SIGKILL without reporting" in line for line in said), said
    assert not (tmp_path / "results").exists()  # no complete run: nothing put in place
    assert _open_descriptors() - before == set()


def test_a_failed_check_leaves_no_run_process_and_no_traceback(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path
) -> None:
    """The command's stderr pipe closes only when every process holding it has ended: its children too."""
    out = tmp_path / "results"
    command = [
        sys.executable, "-m", "softarm", "run", "--out", str(out), "--set", "plant.nosuch=1",
        "--plant", str(plant_fmu), "--controller", str(controller_fmu),
    ]  # fmt: skip
    proc = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT, check=False)
    assert proc.returncode == 1, proc.stderr
    assert "instance 'plant' has no variable 'nosuch'" in proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


def test_a_job_cut_short_is_an_error_not_a_hang() -> None:
    """Half a job line and then the end of stdin: the child reports it (exit 1), it does not wait."""
    child = subprocess.run(
        [sys.executable, "-m", "softarm.orchestrator.run_process"],
        input=json.dumps({"label": "x"}).encode()[:5],
        capture_output=True,
        timeout=TIMEOUT,
        check=False,
    )
    assert child.returncode == 1
    assert b"did not arrive complete" in child.stderr


def test_the_job_and_the_report_are_typed_records_with_a_closed_status() -> None:
    from softarm.orchestrator.runner import ReportError, RunJob, RunReport

    report = RunReport(
        "interrupted", rows=3, files=("rows.npz",), conversions=({"input": "a", "factor": 2.0},),
        error_text="interrupted by the user", first_time=0.0, last_time=0.002,
    )  # fmt: skip
    assert RunReport.from_json(report.to_json()) == report  # through JSON and back, field by field
    with pytest.raises(ReportError, match="status 'stopped', not one of ok, error, interrupted"):
        RunReport("stopped")
    with pytest.raises(ReportError, match="lacks conversions, error_log, error_text, files"):
        RunReport.from_json('{"status": "ok"}')
    job = RunJob(
        {"components": {}}, "default", "/tmp/x", "", True, False, ("softarm", "run"), True, None, 5, True
    )
    assert RunJob.from_json(job.to_json()) == job


# ------------------------------------------------------------------- the comparison figure
#: what drives ``softarm run`` in a process of its own, then says whether that process (the parent of
#: the runs) ever imported matplotlib
_RUN_AND_TELL = """
import json, sys
from softarm.orchestrator.study.app.cli import main
status = main(sys.argv[1:])
print(json.dumps({"status": status, "matplotlib": "matplotlib" in sys.modules}))
"""


def test_the_comparison_figure_is_drawn_by_the_main_runs_process_not_the_parent(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path
) -> None:
    """The main run's process, which has matplotlib imported and warm for its own figures, draws the
    study's comparison figure once both runs have finished: the command's own process never imports
    matplotlib, and the figure is in place and listed in the main run's metadata.json."""
    out = tmp_path / "results"
    command = [
        sys.executable, "-c", _RUN_AND_TELL, "run", "--out", str(out), "--set", "experiment.stop=0.05",
        "--plant", str(plant_fmu), "--controller", str(controller_fmu),
    ]  # fmt: skip
    proc = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT, check=False)
    told = json.loads(proc.stdout.splitlines()[-1])
    assert told == {"status": 0, "matplotlib": False}, proc.stderr
    assert (out / "fig_decoupling.png").is_file()
    meta = json.loads((out / "metadata.json").read_text(encoding="utf-8"))
    assert "fig_decoupling.png" in meta["files"] and meta["complete"] is True


#: a study's products whose comparison figure cannot be drawn (imported by the parent and the children)
_BROKEN_PRODUCTS = """
import dataclasses
from softarm.orchestrator.study.products import RUN_PRODUCTS

def _compare(run_dir, companion_dir, path, title):
    raise ValueError("no companion table to compare with")

PRODUCTS = dataclasses.replace(RUN_PRODUCTS, compare=_compare)
"""


def test_a_comparison_figure_that_cannot_be_drawn_fails_the_study_and_says_why(
    tmp_path: Path, plant_fmu: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Both runs finish, the figure's drawing raises in the main run's process: the study is not put in
    place but left as a partial folder with both runs' files, the error is named, and no process or
    pipe is left behind."""
    from softarm.orchestrator.study.app.cli import report_study

    said: list[str] = []
    before = _open_descriptors()
    outcome = _two_run_study(
        tmp_path, plant_fmu, monkeypatch, "broken_products", _BROKEN_PRODUCTS, echo=said.append
    )
    assert outcome.status == "failed" and all(r.report is not None and r.report.ok for r in outcome.runs)
    assert outcome.error == (
        "the comparison figure was not drawn: ValueError: no companion table to compare with"
    )
    assert report_study(outcome, said.append) == 1
    assert f"softarm run: {outcome.error}" in said, said
    assert not (tmp_path / "results").exists()  # not a complete study: nothing put in place
    assert outcome.folder is not None and (outcome.folder / "companion" / "exchange.npz").is_file()
    assert not (outcome.folder / "fig_compare.png").exists()
    assert _open_descriptors() - before == set()


#: a study's products whose companion, in its figures phase, waits for the main run's comparison
#: figure (written by a stand-in that draws nothing) and notes whether it came while it waited, and
#: how the cyclic garbage collector stands in its process; ``fail_companion``: its figures then fail
#: as on a full disk
_WATCHING_PRODUCTS = """
import dataclasses, errno, gc, json, os, time
from pathlib import Path
from softarm.orchestrator.study.products import RUN_PRODUCTS

FAIL = {fail}

def _compare(run_dir, companion_dir, path, title):
    path.write_bytes(b"compared")
    return path

def _figures(directory, exchange):
    seen = {{"gc_enabled": gc.isenabled(), "frozen": gc.get_freeze_count()}}
    if directory.name == "companion":
        deadline = time.monotonic() + 120.0  # s: ends the wait on the code that draws it only later
        while not (directory.parent / "fig_compare.png").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        seen["comparison_while_drawing"] = (directory.parent / "fig_compare.png").exists()
    (directory / "seen.json").write_text(json.dumps(seen), encoding="utf-8")
    if FAIL and directory.name == "companion":
        raise OSError(errno.ENOSPC, "No space left on device", str(directory / "fig.png"))
    return [directory / "seen.json"]

PRODUCTS = dataclasses.replace(RUN_PRODUCTS, compare=_compare, figures=_figures)
"""


def _two_run_study(
    tmp_path: Path,
    plant_fmu: Path,
    monkeypatch: pytest.MonkeyPatch,
    module: str,
    source: str,
    echo=lambda line: None,
):
    """A two-run study (0.02 s each) of the default scenario with the FMUs in ``plant_fmu``'s folder (the
    controller's built there too) and the products ``PRODUCTS`` of ``source``, written as ``module``
    (imported by this process and the runs' processes); its outcome. Its comparison figure, of the main
    run against run ``companion``, is ``fig_compare.png``."""
    from softarm.orchestrator.runner import StudyRun, run_study
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import apply_overrides

    (tmp_path / f"{module}.py").write_text(source, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))  # this process imports the products; the children by
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(filter(None, (str(tmp_path), os.environ.get("PYTHONPATH"))))
    )
    system, label = load_scenario("default", plant_fmu.parent)
    system = apply_overrides(system, ["experiment.stop=0.02"])
    runs = [StudyRun(system, label, ""), StudyRun(system, "companion", "companion")]
    return run_study(
        runs, tmp_path / "results", jobs=2, echo=echo, products=f"{module}:PRODUCTS",
        comparison=("companion", "fig_compare.png", "A against B"),
    )  # fmt: skip


def _watched_study(tmp_path: Path, plant_fmu: Path, monkeypatch: pytest.MonkeyPatch, fail: bool):
    """:func:`_two_run_study` with :data:`_WATCHING_PRODUCTS`."""
    module = f"watching_products_{'fail' if fail else 'ok'}"
    return _two_run_study(tmp_path, plant_fmu, monkeypatch, module, _WATCHING_PRODUCTS.format(fail=fail))


def test_the_comparison_is_drawn_while_the_companion_still_draws_its_figures(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The companion says when its table is written; the main run's process, done with its own files,
    draws the comparison from then on, not after the companion's figures: the companion's figures wait
    for it (on code that draws it only after every run, they wait in vain and note that)."""
    before = _open_descriptors()
    outcome = _watched_study(tmp_path, plant_fmu, monkeypatch, fail=False)
    assert outcome.status == "ok", outcome
    seen = json.loads((tmp_path / "results" / "companion" / "seen.json").read_text(encoding="utf-8"))
    assert seen["comparison_while_drawing"] is True
    assert (tmp_path / "results" / "fig_compare.png").read_bytes() == b"compared"
    meta = json.loads((tmp_path / "results" / "metadata.json").read_text(encoding="utf-8"))
    assert "fig_compare.png" in meta["files"]
    assert _open_descriptors() - before == set()


def test_a_comparison_drawn_before_the_companion_failed_is_kept_with_the_partial_study(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The companion fails after the comparison was drawn from its written table: the study fails and
    names the companion's error; its partial folder keeps the figure, listed in the main run's
    metadata.json; no process or pipe is left behind."""
    before = _open_descriptors()
    outcome = _watched_study(tmp_path, plant_fmu, monkeypatch, fail=True)
    assert outcome.status == "failed" and outcome.error is None  # the study's own step did not fail
    companion = next(r for r in outcome.runs if r.rel == "companion")
    assert companion.report is not None and "No space left on device" in (companion.report.error_text or "")
    assert outcome.folder is not None and not (tmp_path / "results").exists()
    assert (outcome.folder / "fig_compare.png").read_bytes() == b"compared"
    meta = json.loads((outcome.folder / "metadata.json").read_text(encoding="utf-8"))
    assert "fig_compare.png" in meta["files"]
    assert _open_descriptors() - before == set()


def test_a_runs_process_collects_garbage_with_its_imports_frozen(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run's process imports with the cyclic collector off (orchestrator.run_process) and has it on
    again once its job came, with what it imported frozen out of the collector's walks: in its figures
    phase the collector is on and objects are frozen."""
    outcome = _watched_study(tmp_path, plant_fmu, monkeypatch, fail=False)
    assert outcome.status == "ok", outcome
    for rel in ("", "companion"):
        seen = json.loads((tmp_path / "results" / rel / "seen.json").read_text(encoding="utf-8"))
        assert seen["gc_enabled"] is True
        assert seen["frozen"] > 10_000  # numpy's and fmpy's objects at least: tens of thousands


def test_a_study_reads_report_pipes_above_descriptor_1024(
    tmp_path: Path, plant_fmu: Path, controller_fmu: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Python API caller with over a thousand files open: the runs' report pipes get descriptors
    above 1024, which ``select`` cannot wait on; the study still reads both runs and their notes."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(
        resource.RLIMIT_NOFILE, (max(soft, 4096) if hard == resource.RLIM_INFINITY else hard, hard)
    )
    held: list[int] = []
    try:
        with open(os.devnull, "rb") as null:
            while not held or held[-1] < 1100:  # the lowest free descriptors are taken first
                held.append(os.dup(null.fileno()))
        outcome = _watched_study(tmp_path, plant_fmu, monkeypatch, fail=False)
    finally:
        for fd in held:
            os.close(fd)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
    assert outcome.status == "ok", outcome
    assert (tmp_path / "results" / "fig_compare.png").read_bytes() == b"compared"
