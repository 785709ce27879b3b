"""`softarm run` as a transaction: signals at every phase, one run per folder, A and B in parallel, disk full.

Every run here is a real ``softarm run`` process with its real child processes and the session's FMUs.
Phases are reached through the test hook of :mod:`orchestrator.outdir` (``SOFTARM_TEST_PAUSE``): the
process that reaches the phase writes a ready file and waits for a signal (or for the file to be
deleted), so no test depends on wall-clock timing or on a progress line. Waiting is always on an event
(a file, a process's end) with a generous timeout.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from softarm.orchestrator.results import read_results

REPO = Path(__file__).resolve().parents[2]
STOP = 0.3  # s simulated: 301 rows, short enough for a suite of many runs
ROWS = 301
COMPANION = "constant-stiffness"
TIMEOUT = 180.0  # s: generous, for a loaded 2-core machine


def _cmd(fmu_dir: Path, *args: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "softarm.orchestrator.study.app.cli",
        "run",
        *args,
        "--plant",
        str(fmu_dir / "SoftArmPlant.fmu"),
        "--controller",
        str(fmu_dir / "SoftArmController.fmu"),
    ]


def _start(cmd: list[str], log: Path, env: dict[str, str] | None = None, **kw) -> subprocess.Popen:
    with log.open("w") as err:
        return subprocess.Popen(
            cmd,
            stdout=subprocess.DEVNULL,
            stderr=err,
            cwd=REPO,
            env={**os.environ, **(env or {})},
            preexec_fn=_default_signals,
            **kw,
        )


def _default_signals() -> None:
    """In a started process before it runs: the stop signals at their defaults, whatever this test
    process inherited (e.g. SIGINT ignored by a background job), so each signal test holds anywhere."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def _wait_for(condition: Callable[[], bool], what: str, timeout: float = TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def _snapshot(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` by relative path (byte identity of a whole run)."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _meta(folder: Path) -> dict:
    return json.loads((folder / "metadata.json").read_text(encoding="utf-8"))


def _partials(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f"{out.name}.partial-*"))


def _verify(folder: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "softarm", "verify", str(folder)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=TIMEOUT,
    )


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory: pytest.TempPathFactory, plant_fmu: Path, controller_fmu: Path) -> Path:
    """A complete earlier run (A and B, 0.2 s) that every test copies as the folder's previous results."""
    out = tmp_path_factory.mktemp("previous") / "run"
    log = out.parent / "log"
    proc = _start(
        _cmd(plant_fmu.parent, "--no-figures", "--out", str(out), "--set", "experiment.stop=0.2"), log
    )
    assert proc.wait(timeout=TIMEOUT) == 0, log.read_text()
    assert _meta(out)["complete"] is True and _meta(out / COMPANION)["complete"] is True
    return out


@pytest.fixture
def out_with_previous(tmp_path: Path, previous_run: Path) -> tuple[Path, dict[str, str]]:
    """An output folder holding a copy of :func:`previous_run`, and that copy's snapshot."""
    import shutil

    out = tmp_path / "results"
    shutil.copytree(previous_run, out)
    return out, _snapshot(out)


# --------------------------------------------------------------------------------- signals
#: where a run can be stopped; "@constant-stiffness": in run B's process
PHASES = (
    "prepare",
    "load",
    "step",
    "step@constant-stiffness",
    "write:results.npz",
    "write:exchange.npz",
    "write:figures",
    "write:metadata.json",
    "write:fig_decoupling.png",
    "commit",
)
SIGNALS = ("SIGINT", "SIGINT twice", "SIGTERM", "SIGHUP", "SIGKILL")


def _signal_cases(seed: int = 20261215, per_phase: int = 2) -> list[tuple[str, str]]:
    """Every phase with ``per_phase`` different signals, drawn at a fixed seed (and every signal used)."""
    rng = random.Random(seed)
    cases = [(phase, kind) for phase in PHASES for kind in rng.sample(SIGNALS, per_phase)]
    assert {kind for _, kind in cases} == set(SIGNALS)  # the seed covers every signal
    return cases


def _send(proc: subprocess.Popen, kind: str) -> None:
    if kind == "SIGINT twice":
        proc.send_signal(signal.SIGINT)
        proc.send_signal(signal.SIGINT)
    else:
        proc.send_signal(getattr(signal, kind))


def _check_folder_after(
    out: Path, previous: dict[str, str], stopped: bool, touched: bool = True
) -> Path | None:
    """The target holds the previous complete run (then a recognisable partial folder beside it, returned,
    unless the run was stopped before it touched anything) or a new complete one; nothing else is left."""
    assert not list(out.parent.glob(f"{out.name}.replaced-*"))
    partials = _partials(out)
    if _snapshot(out) == previous:
        assert stopped, "a run that was not stopped must replace the previous results"
        if not touched:
            assert not partials, partials
            return None
        assert len(partials) == 1, partials
        partial = partials[0]
        for folder in (partial, partial / COMPANION):
            meta = _meta(folder)
            assert meta["complete"] is False, meta
            assert meta["status"] in ("running", "ok", "interrupted", "error"), meta
        return partial
    assert not partials, partials
    for folder in (out, out / COMPANION):
        meta = _meta(folder)
        assert meta["status"] == "ok" and meta["complete"] is True and meta["rows"] == ROWS, meta
        assert len(read_results(folder)) == ROWS
    return None


@pytest.mark.parametrize(("phase", "kind"), _signal_cases(), ids=lambda v: str(v).replace(" ", "-"))
def test_a_signal_at_any_phase_leaves_the_previous_or_the_new_complete_run(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path, phase: str, kind: str
) -> None:
    out, previous = out_with_previous
    ready = tmp_path / "ready"
    draw = phase in ("write:figures", "write:fig_decoupling.png")
    args = ["--jobs", "2", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    env = {"SOFTARM_TEST_PAUSE": phase, "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    proc = _start(_cmd(plant_fmu.parent, *args, *([] if draw else ["--no-figures"])), tmp_path / "err", env)
    try:
        _wait_for(lambda: ready.exists() or proc.poll() is not None, f"phase {phase}")
        assert proc.poll() is None, (tmp_path / "err").read_text()
        _send(proc, kind)
        code = proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = (tmp_path / "err").read_text()
    assert "Traceback" not in err and "Fatal Python error" not in err, err
    # after every run stepped to its end (the comparison figure, the commit) one signal stops nothing;
    # while the main run writes (its phases "write:..."), run B steps beside it (--jobs 2): the study then
    # completes if B had finished, else B was interrupted. Two SIGINTs sent back to back may reach the
    # process as one (a pending signal is not queued twice): then they act as one
    all_done = phase in ("commit", "write:fig_decoupling.png")
    completes = kind != "SIGKILL" and (all_done or (phase.startswith("write:") and code == 0))
    if completes and kind != "SIGKILL" and phase != "commit":
        assert code == 0, err
    if phase == "prepare":  # before the lock: nothing was touched; the stop is honoured (not lost), 130
        assert code == (-9 if kind == "SIGKILL" else 130), err
        assert _check_folder_after(out, previous, stopped=True, touched=False) is None
        return
    if kind == "SIGKILL":
        assert code == -signal.SIGKILL
        # the children see their parent's end, stop at the next communication point and say so
        partial = _partials(out)[0]
        for folder in (partial, partial / COMPANION):
            _wait_for(lambda f=folder: _meta(f)["status"] != "running", "the children")
    else:
        assert code == (0 if completes else 130), err
    partial = _check_folder_after(out, previous, stopped=not completes)
    if completes:
        # every run had finished stepping: its files are written whole and the study committed, not
        # left stranded as a partial folder (one signal; a second one cuts the writing short)
        assert partial is None
        if phase != "commit":
            assert "came after every run had finished: the results are complete in" in err, err
        return
    assert partial is not None
    if phase.startswith("write:") and kind == "SIGINT":  # the main run had finished stepping: kept whole
        meta = _meta(partial)
        assert meta["status"] == "ok" and meta["rows"] == ROWS, meta
        assert len(read_results(partial)) == ROWS
    refused = _verify(partial)
    assert refused.returncode == 1 and "not a complete run" in refused.stderr, refused.stderr
    assert "Traceback" not in refused.stderr
    if kind == "SIGKILL":  # a rerun into the same folder works: the lock died with the process
        proc = _start(_cmd(plant_fmu.parent, "--no-figures", *args[2:]), tmp_path / "rerun")
        assert proc.wait(timeout=TIMEOUT) == 0, (tmp_path / "rerun").read_text()
        for folder in (out, out / COMPANION):
            assert _meta(folder)["complete"] is True and _meta(folder)["rows"] == ROWS
        assert _partials(out) == [partial]  # the killed run's partial rows stay until the user removes them


@pytest.mark.parametrize("kind", ["SIGINT", "SIGTERM"])
def test_a_stop_at_the_first_instruction_of_softarm_run_is_honoured(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path, kind: str
) -> None:
    """A signal at the start of `softarm run` (before its checks, builds and processes) is a stop
    request from then on, never lost: nothing runs, the previous results stay, exit 130."""
    out, previous = out_with_previous
    ready = tmp_path / "ready"
    args = ["--no-figures", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    env = {"SOFTARM_TEST_PAUSE": "start", "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    proc = _start(_cmd(plant_fmu.parent, *args), tmp_path / "err", env)
    try:
        _wait_for(lambda: ready.exists() or proc.poll() is not None, "the start")
        assert proc.poll() is None, (tmp_path / "err").read_text()
        proc.send_signal(getattr(signal, kind))
        code = proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = (tmp_path / "err").read_text()
    assert code == 130 and f"stopped by {kind} before the run started" in err, err
    assert _check_folder_after(out, previous, stopped=True, touched=False) is None


@pytest.mark.parametrize("phase", ["write:results.npz", "write:exchange.npz", "write:metadata.json"])
def test_a_stop_after_the_last_run_stepped_completes_the_study(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path, phase: str
) -> None:
    """One after the other (--jobs 1: run B, then the main run), a Ctrl-C while the main run writes its
    files comes after every run stepped to its end: the files are written whole and the study committed
    (exit 0, said on stderr), not stranded as a partial folder that verify refuses. The pause names the
    main run's phase (run B's is "<phase>@constant-stiffness"), so run B is complete when it comes."""
    out, previous = out_with_previous
    ready = tmp_path / "ready"
    args = ["--no-figures", "--jobs", "1", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    env = {"SOFTARM_TEST_PAUSE": phase, "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    proc = _start(_cmd(plant_fmu.parent, *args), tmp_path / "err", env)
    try:
        _wait_for(lambda: ready.exists() or proc.poll() is not None, f"phase {phase}")
        assert proc.poll() is None, (tmp_path / "err").read_text()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = (tmp_path / "err").read_text()
    assert code == 0 and "SIGINT came after every run had finished: the results are complete in" in err, err
    assert _check_folder_after(out, previous, stopped=False) is None
    assert _verify(out).returncode == 0


def test_ctrl_c_while_stepping_stops_at_the_next_communication_point(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path
) -> None:
    """SIGINT lands while run B's FMUs step: B stops between two steps, never inside an FMU."""
    out, previous = out_with_previous
    ready = tmp_path / "ready"
    env = {"SOFTARM_TEST_PAUSE": f"step@{COMPANION}", "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    args = ["--no-figures", "--jobs", "2", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    proc = _start(_cmd(plant_fmu.parent, *args), tmp_path / "err", env)
    _wait_for(lambda: ready.exists() or proc.poll() is not None, "run B stepping")
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=TIMEOUT) == 130
    err = (tmp_path / "err").read_text()
    assert "constant-stiffness interrupted" in err and ": interrupted by the user" in err, err
    partial = _check_folder_after(out, previous, stopped=True)
    meta = _meta(partial / COMPANION)
    assert meta["status"] == "interrupted" and 0 < meta["rows"] < ROWS
    # the interruption's time is the communication point after the last row (one step of h = 1 ms)
    assert abs(meta["error"]["time"] - meta["last_row_time"] - 1e-3) < 1e-9
    from softarm.orchestrator.results import read_recorded

    kept = read_recorded(partial / COMPANION)  # the rows as recorded, instead of the CSVs (a quick stop)
    assert len(kept) == meta["rows"] and kept.data[-1, 0] == meta["last_row_time"]  # all, nothing more
    assert not (partial / COMPANION / "results.npz").exists()
    assert f"t = 0 ... {meta['last_row_time']:.9g} s, are kept in {partial / COMPANION / 'rows.npz'}" in err
    # written on request, the CSVs are the ones an uninterrupted run over the same span writes
    export = subprocess.run(
        [sys.executable, "-m", "softarm", "export-rows", str(partial), "--no-figures"],
        capture_output=True, text=True, cwd=REPO, timeout=TIMEOUT,
    )  # fmt: skip
    assert export.returncode == 0, export.stderr
    same_span = tmp_path / "same-span"
    done = subprocess.run(
        [*_cmd(plant_fmu.parent, "constant-stiffness", "--no-figures", "--out", str(same_span)),
         "--set", f"experiment.stop={meta['last_row_time']!r}"],
        capture_output=True, text=True, cwd=REPO, timeout=TIMEOUT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    for name in ("results.npz", "exchange.npz"):  # byte identity: the same rows through the same writers
        assert (partial / COMPANION / name).read_bytes() == (same_span / name).read_bytes(), name
    assert (
        _meta(partial / COMPANION)["written"]["results.npz"]["bytes"]
        == (same_span / "results.npz").stat().st_size
    )


def test_a_run_process_killed_is_reported_and_its_folder_recognisable(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path
) -> None:
    """SIGKILL of run A's own process (as a crash would end it): the study says so, the rest is kept."""
    out, previous = out_with_previous
    ready = tmp_path / "ready"
    env = {"SOFTARM_TEST_PAUSE": "write:exchange.npz", "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    args = ["--no-figures", "--jobs", "2", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    proc = _start(_cmd(plant_fmu.parent, *args), tmp_path / "err", env)
    _wait_for(lambda: ready.exists() or proc.poll() is not None, "run A writing")
    os.kill(int(ready.read_text().split()[0]), signal.SIGKILL)
    assert proc.wait(timeout=TIMEOUT) == 1
    err = (tmp_path / "err").read_text()
    assert "softarm run: default failed: the run's process ended by signal SIGKILL without reporting" in err
    partial = _check_folder_after(out, previous, stopped=True)
    meta = _meta(partial)
    assert meta["status"] == "error" and "ended by signal SIGKILL" in meta["study_error"], meta
    assert _meta(partial / COMPANION)["status"] == "ok"  # run B finished; kept, but not committed


# --------------------------------------------------------------------------------- one run per folder
def test_a_second_run_into_a_folder_in_use_is_refused_with_the_pid(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path
) -> None:
    out, _ = out_with_previous
    ready = tmp_path / "ready"
    env = {"SOFTARM_TEST_PAUSE": "step", "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    args = ["--no-figures", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    first = _start(_cmd(plant_fmu.parent, *args), tmp_path / "first", env)
    _wait_for(lambda: ready.exists() or first.poll() is not None, "the first run stepping")
    second = subprocess.run(
        _cmd(plant_fmu.parent, *args), capture_output=True, text=True, cwd=REPO, timeout=TIMEOUT
    )
    assert second.returncode == 1
    assert f"is in use by another softarm run (pid {first.pid})" in second.stderr, second.stderr
    assert "running" not in second.stderr  # refused before it started anything
    ready.unlink()  # the first run goes on
    assert first.wait(timeout=TIMEOUT) == 0, (tmp_path / "first").read_text()
    assert _check_folder_after(out, {}, stopped=False) is None


# --------------------------------------------------------------------------------- A and B in parallel
def test_runs_a_and_b_in_parallel_equal_the_sequential_runs(tmp_path: Path, plant_fmu: Path) -> None:
    args = ["--no-figures", "--set", f"experiment.stop={STOP}"]
    ready = tmp_path / "ready"
    # run A waits in its stepping while run B finishes: they run at the same time, in separate processes
    env = {"SOFTARM_TEST_PAUSE": "step", "SOFTARM_TEST_PAUSE_FILE": str(ready)}
    parallel = _start(
        _cmd(plant_fmu.parent, *args, "--jobs", "2", "--out", str(tmp_path / "par")),
        tmp_path / "par.err",
        env,
    )
    _wait_for(lambda: ready.exists() or parallel.poll() is not None, "run A stepping")
    staging = _partials(tmp_path / "par")[0]
    _wait_for(lambda: _meta(staging / COMPANION)["status"] == "ok", "run B done while A waits")
    pid_a = int(ready.read_text().split()[0])
    assert _meta(staging / COMPANION)["pid"] not in (pid_a, parallel.pid)
    ready.unlink()
    assert parallel.wait(timeout=TIMEOUT) == 0, (tmp_path / "par.err").read_text()
    sequential = _start(
        _cmd(plant_fmu.parent, *args, "--jobs", "1", "--out", str(tmp_path / "seq")), tmp_path / "seq.err"
    )
    assert sequential.wait(timeout=TIMEOUT) == 0, (tmp_path / "seq.err").read_text()
    for rel in ("", COMPANION):
        for name in ("results.npz", "exchange.npz", "units.json"):
            a, b = tmp_path / "par" / rel / name, tmp_path / "seq" / rel / name
            assert a.read_bytes() == b.read_bytes(), f"{rel}/{name}"  # byte-identical, no tolerance


def test_a_failure_in_one_run_is_reported_with_instance_time_and_cause(
    tmp_path: Path, fmu_dir: Path, plant_fmu: Path, controller_fmu: Path
) -> None:
    out = tmp_path / "results"
    # a 40 N.m blow from t = 0.2 s pushes joint 1 out of its range in run A; the pulse-free run B finishes
    sets = ["pulse.amplitude1=-40.0", "pulse.duration=0.3", "pulse.start=0.2", "experiment.stop=1.0"]
    cmd = _cmd(fmu_dir, "disturbance", "--no-figures", "--jobs", "2", "--out", str(out))
    for item in sets:
        cmd += ["--set", item]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=TIMEOUT)
    assert proc.returncode == 1, proc.stderr
    line = next(x for x in proc.stderr.splitlines() if x.startswith("softarm run: disturbance failed"))
    assert "instance 'plant' in doStep at t = " in line and "left its admissible range" in proc.stderr
    assert not out.exists()  # nothing was there before, and nothing incomplete is put there
    partial = _partials(out)[0]
    assert _meta(partial)["status"] == "error" and _meta(partial)["error"]["instance"] == "plant"
    assert _meta(partial / "no-pulse")["status"] == "ok" and _meta(partial / "no-pulse")["complete"] is False


# --------------------------------------------------------------------------------- failures, disk full
def test_a_failed_run_keeps_the_previous_results_unless_asked(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path
) -> None:
    out, previous = out_with_previous
    # q1_0 = 0: the end of the plant's range, refused by the controller in initialisation
    args = ["--no-figures", "--out", str(out), "--set", "plant.q1_0=0"]
    proc = subprocess.run(_cmd(plant_fmu.parent, *args), capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1 and f"the previous results in {out} are untouched" in proc.stderr
    assert _snapshot(out) == previous
    partial = _partials(out)[0]
    refused = _verify(partial / COMPANION)
    assert refused.returncode == 1 and "did not finish" in refused.stderr and "q1 = 0.0" in refused.stderr
    plot = [sys.executable, "-m", "softarm", "plot", str(partial)]
    refused = subprocess.run(plot, capture_output=True, text=True, cwd=REPO, timeout=TIMEOUT)
    assert refused.returncode == 1 and "not a complete run" in refused.stderr, refused.stderr
    assert not list(partial.glob("*.png"))  # nothing drawn from it
    # --discard-previous: the user asks that a run that did not finish leaves no older results behind
    proc = subprocess.run(
        _cmd(plant_fmu.parent, *args, "--discard-previous"), capture_output=True, text=True, cwd=REPO
    )
    assert proc.returncode == 1 and "were removed (--discard-previous)" in proc.stderr
    assert not out.exists() and len(_partials(out)) == 2


def test_a_full_disk_names_the_file_and_keeps_the_previous_results(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path
) -> None:
    import resource

    out, previous = out_with_previous
    # 1 MiB per file: the FMUs' members fit (~0.35 MB), results.npz of 6 s (about 1.3 MB) does not
    limit = 1 << 20

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    args = ["--no-figures", "--out", str(out), "--set", "experiment.stop=6.0"]
    proc = subprocess.run(
        _cmd(plant_fmu.parent, *args), capture_output=True, text=True, cwd=REPO, preexec_fn=small_files
    )
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    line = next(x for x in proc.stderr.splitlines() if "cannot write" in x)
    assert "results.npz: File too large (the disk is full or a file size limit is set)" in line, line
    assert _snapshot(out) == previous
    # no file holds the rows: the console says so instead of calling them kept
    assert "rows recorded, t = 0 ... 6 s, were not written to disk" in proc.stderr, proc.stderr
    assert "are kept" not in proc.stderr


def test_a_folder_with_other_files_is_refused_untouched(tmp_path: Path, plant_fmu: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes\n")
    args = ["--no-figures", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    proc = subprocess.run(_cmd(plant_fmu.parent, *args), capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 1 and "holds notes.txt but no softarm run there wrote them" in proc.stderr
    assert [p.name for p in out.iterdir()] == ["notes.txt"] and not _partials(out)


# --------------------------------------------------------------------------------- integrity
def test_verify_and_plot_refuse_a_run_whose_files_changed_naming_the_file(
    out_with_previous: tuple[Path, dict[str, str]],
) -> None:
    """metadata.json lists each file the run wrote (size, sha256): a table cut afterwards is refused."""
    out, _ = out_with_previous
    listed = _meta(out)["written"]
    assert {"exchange.npz", "results.npz"} <= set(listed)
    for name, entry in listed.items():  # an independent digest of each listed file
        assert entry["sha256"] == hashlib.sha256((out / name).read_bytes()).hexdigest()
    exchange = out / "exchange.npz"
    written = exchange.read_bytes()
    exchange.write_bytes(written[: len(written) // 2])  # cut to half its bytes afterwards
    for command in ("verify", "plot"):
        done = subprocess.run(
            [sys.executable, "-m", "softarm", command, str(out)],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=TIMEOUT,
        )
        assert done.returncode == 1, done.stderr
        assert f"{exchange} changed after the run wrote it" in done.stderr
        assert "PASS" not in done.stdout  # nothing evaluated on the cut table
    (out / COMPANION / "results.npz").unlink()
    exchange.write_bytes(written)  # the top folder as written again
    done = _verify(out)
    assert done.returncode == 1 and f"{out / COMPANION / 'results.npz'} is missing" in done.stderr


# --------------------------------------------------------------------------------- no atomic swap
@pytest.mark.parametrize("then", ["verify", "plot", "clean", "run"])
def test_a_kill_inside_the_exchange_without_atomic_swap_is_completed_by_the_next_command(
    tmp_path: Path, out_with_previous: tuple[Path, dict[str, str]], plant_fmu: Path, then: str
) -> None:
    """Where the file system has no atomic swap, a run killed (SIGKILL) in the middle of exchanging the
    entries of DIR leaves a mix of both runs in DIR; the next command into or of DIR completes the
    exchange (the new run was complete and marked so before it began) and says so."""
    out, previous = out_with_previous
    ready = tmp_path / "ready"
    env = {
        "SOFTARM_TEST_NO_SWAP": "1",
        "SOFTARM_TEST_PAUSE": "exchange",
        "SOFTARM_TEST_PAUSE_FILE": str(ready),
    }
    args = ["--no-figures", "--out", str(out), "--set", f"experiment.stop={STOP}"]
    proc = _start(_cmd(plant_fmu.parent, *args), tmp_path / "err", env)
    try:
        _wait_for(lambda: ready.exists() or proc.poll() is not None, "the exchange")
        assert proc.poll() is None, (tmp_path / "err").read_text()
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=TIMEOUT) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
    assert out.is_dir() and _snapshot(out) != previous  # half exchanged: part of each run in DIR
    assert (out.parent / f".{out.name}.exchange").is_file()
    if then == "run":
        done = subprocess.run(
            _cmd(plant_fmu.parent, *args), capture_output=True, text=True, cwd=REPO, timeout=TIMEOUT
        )
    else:
        done = subprocess.run(
            [sys.executable, "-m", "softarm", then, str(out)],
            capture_output=True,
            text=True,
            cwd=REPO,
            timeout=TIMEOUT,
        )
    assert done.returncode == 0, done.stderr
    assert "completed the exchange of results that a killed process left half done" in done.stderr
    assert "Traceback" not in done.stderr
    assert not (out.parent / f".{out.name}.exchange").exists()
    assert not list(out.parent.glob(f"{out.name}.partial-*"))
    assert not list(out.parent.glob(f"{out.name}.replaced-*"))
    for folder in (out, out / COMPANION):  # the new run, complete and as it wrote its files
        assert _meta(folder)["complete"] is True and _meta(folder)["status"] == "ok"
        assert len(read_results(folder)) == ROWS
    assert _verify(out).returncode == 0  # the files are as the run wrote them, every applicable check passes
