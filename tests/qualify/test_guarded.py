"""``softarm qualify`` and ``softarm check`` cannot be tricked: a file that is no FMU the levels run stops at
the contract level, with no traceback and no PASS for what was not checked; the FMU is read within the
archive limits (zip bombs small on disk, bounded); a report is replaced whole, never mixed; a Ctrl-C ends
the case processes at once; NaN outputs are compared bit for bit."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.archive import ArchiveLimits, unpack
from softarm.orchestrator.study.qualify import qualify
from softarm.orchestrator.study.qualify.children import Children
from softarm.orchestrator.study.qualify.levels import Candidate, Runner, _without_missing_parameters, place
from softarm.orchestrator.study.qualify.sim import OpenLoop
from softarm.orchestrator.study.qualify.stimuli import plant_stimuli

ROOT = Path(__file__).resolve().parents[2]
WAIT = 300.0  # s: the longest wait for an event (a case process started, a pause reached), never reached
GONE = 60.0  # s: after a Ctrl-C, by when the qualification and its processes must be gone


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Our own loop's runs are kept for this module only (never in the user's cache)."""
    old = os.environ.get("SOFTARM_QUALIFY_CACHE")
    os.environ["SOFTARM_QUALIFY_CACHE"] = str(tmp_path_factory.mktemp("qualify_cache"))
    yield
    if old is None:
        os.environ.pop("SOFTARM_QUALIFY_CACHE", None)
    else:
        os.environ["SOFTARM_QUALIFY_CACHE"] = old


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "softarm", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, **(env or {})},
    )


def _rewritten(source: Path, out: Path, change=lambda name, data: data, extra=()) -> Path:
    """A copy of ``source`` with ``change(name, data)`` applied to each member (None drops it), and the
    members ``extra`` (``(ZipInfo or name, data)``) added."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = change(info.filename, src.read(info))
            if data is not None:
                dst.writestr(info, data)
        for info, data in extra:
            dst.writestr(info, data)
    return out


def _declared_size(path: Path, member: str, size: int) -> Path:
    """Make ``member`` of ``path`` declare ``size`` bytes in its local header and central directory entry,
    whatever its data inflates to."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info, start = zf.getinfo(member), zf.start_dir
    struct.pack_into("<I", data, info.header_offset + 22, size)
    at = start
    while data[at : at + 4] == b"PK\x01\x02":  # the central directory, entry by entry
        n, m, k = struct.unpack_from("<HHH", data, at + 28)
        if data[at + 46 : at + 46 + n].decode() == member:
            struct.pack_into("<I", data, at + 24, size)
        at += 46 + n + m + k
    path.write_bytes(bytes(data))
    with zipfile.ZipFile(path) as zf:
        assert zf.getinfo(member).file_size == size
    return path


def _link(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name)
    info.create_system = 3
    info.external_attr = (0o120777) << 16  # a symbolic link
    return info


def _description(version: str) -> bytes:
    if version == "1.0":
        return (
            b'<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" modelName="M" '
            b'modelIdentifier="M" guid="{1}"><Implementation><CoSimulation_StandAlone><Capabilities/>'
            b"</CoSimulation_StandAlone></Implementation><ModelVariables/></fmiModelDescription>"
        )
    return (
        b'<?xml version="1.0"?><fmiModelDescription fmiVersion="3.0" modelName="M" '
        b'instantiationToken="{1}"><CoSimulation modelIdentifier="M"/><ModelVariables/>'
        b"<ModelStructure/></fmiModelDescription>"
    )


def _not_an_fmu(kind: str, good: Path, tmp: Path) -> tuple[Path, str]:
    """A file the levels cannot run, and what ``contract.file`` must name."""
    out = tmp / f"{kind}.fmu"
    if kind == "not-a-zip":
        out.write_bytes(b"this is a text file, not a zip archive\n")
        return out, "not a zip archive"
    if kind in ("fmi1", "fmi3"):
        version = "1.0" if kind == "fmi1" else "3.0"
        with zipfile.ZipFile(out, "w") as zf:
            zf.writestr("modelDescription.xml", _description(version))
        return out, f"FMI {version}"
    if kind == "model-exchange-only":
        me = lambda n, d: d.replace(b"<CoSimulation", b"<ModelExchange") if n == "modelDescription.xml" else d  # noqa: E731
        return _rewritten(good, out, me), "model exchange"
    member = {"absolute": "/tmp/abs.txt", "dotdot": "../outside.txt", "symlink": _link("resources/link")}[
        kind
    ]
    why = {"absolute": "absolute path", "dotdot": "leads out of", "symlink": "symbolic link"}[kind]
    return _rewritten(good, out, extra=[(member, b"/etc/passwd")]), why


def _assert_stopped_at_contract(result, report: Path, why: str) -> None:
    file = result.check("contract.file")
    assert file.verdict == "FAIL" and why in file.why, file
    # what was not checked is never a PASS
    for cid in ("contract.validate", "contract.binary", "contract.runs"):
        assert result.check(cid).verdict == "N/A" and result.check(cid).why, result.check(cid)
    later = [c for c in result.checks if c.level != "contract"]
    assert {c.level for c in later} == {"fmi", "reference", "closed-loop", "robustness"}
    assert all(c.verdict == "N/A" and c.why for c in later), later
    for name in ("report.json", "report.html", "junit.xml"):
        assert "Traceback" not in (report / name).read_text(encoding="utf-8")


@pytest.mark.parametrize(
    "kind",
    [
        "not-a-zip",
        "fmi1",  # an FMI 3.0 file is admitted: tests/native/test_fmi3_qualify.py
        "model-exchange-only",
        "absolute",
        "dotdot",
        "symlink",
    ],
)
def test_a_file_the_levels_cannot_run_stops_at_the_contract_level(
    flawed, our_fmus: Path, tmp_path: Path, kind: str
) -> None:
    fmu, why = _not_an_fmu(kind, flawed(tmp_path / "good", None), tmp_path)
    result = qualify(fmu, "plant", tmp_path / "report", fmu_dir=our_fmus)
    _assert_stopped_at_contract(result, tmp_path / "report", why)
    assert not result.passed


def test_a_member_declaring_3_gib_is_refused_and_never_unpacked(
    flawed, our_fmus: Path, tmp_path: Path
) -> None:
    # a zip bomb of 1 kB on disk whose directory declares 3 GiB: refused from the directory, every level
    # N/A (the fmi level used to unpack it four times at once, and pass)
    good = flawed(tmp_path / "good", None)
    bomb = _rewritten(good, tmp_path / "bomb.fmu", extra=[("resources/bomb.bin", bytes(1000))])
    _declared_size(bomb, "resources/bomb.bin", 3 << 30)
    # even with the contract level skipped: the file check runs, it stops every level
    result = qualify(bomb, "plant", tmp_path / "report", skip=["contract"], fmu_dir=our_fmus)
    _assert_stopped_at_contract(
        result, tmp_path / "report", f"unpacks to {3 << 30} bytes, more than the limit"
    )
    assert "modelName" not in _report_identity(tmp_path / "report")  # its description was not read


def _report_identity(report: Path) -> dict:
    import json

    return json.loads((report / "report.json").read_text(encoding="utf-8"))["identity"]


def test_the_archive_limits_hold_for_every_level(flawed, our_fmus: Path, tmp_path: Path) -> None:
    # a real 50 MiB member of zeros (about 50 kB on disk) against a member limit lowered to 10 MiB
    good = flawed(tmp_path / "good", None)
    bomb = tmp_path / "zeros.fmu"
    shutil.copy(good, bomb)
    with zipfile.ZipFile(bomb, "a", zipfile.ZIP_DEFLATED) as zf, zf.open("resources/zeros.bin", "w") as f:
        for _ in range(50):
            f.write(bytes(1 << 20))
    assert bomb.stat().st_size < 200_000
    limits = ArchiveLimits(member_bytes=10 << 20)
    result = qualify(bomb, "plant", tmp_path / "report", limits=limits, fmu_dir=our_fmus)
    _assert_stopped_at_contract(result, tmp_path / "report", f"more than the limit of {10 << 20}")
    # the same file within the limits passes the contract level and the fmi cases run on it
    within = qualify(
        bomb, "plant", tmp_path / "r2", only=["contract,fmi"], limits=ArchiveLimits(), fmu_dir=our_fmus
    )
    assert within.passed and within.check("fmi.lifecycle").verdict == "PASS"


def test_every_simulation_of_the_candidate_reads_the_one_unpacked_copy(
    flawed, our_fmus: Path, tmp_path: Path
) -> None:
    # the candidate file without its binary: a simulation that unpacked the file itself could not load it
    good = flawed(tmp_path / "good", None)
    nobin = _rewritten(good, tmp_path / "nobin.fmu", lambda n, d: None if n.startswith("binaries/") else d)
    copy = unpack(good, tmp_path / "unpacked")
    runner = Runner(900.0, Children(), None, {nobin: copy})
    stimulus = plant_stimuli()[0]
    opened = runner.open(OpenLoop("plant", nobin, stimulus, ("q1", "q2")))
    assert opened.error == ""
    # the same binary read from the file itself: identical rows, bit for bit
    reference = Runner(900.0, Children()).open(OpenLoop("plant", good, stimulus, ("q1", "q2")))
    assert reference.error == "" and np.array_equal(opened.data, reference.data)
    cand = Candidate(nobin, "plant", our_fmus)
    system, _ = _without_missing_parameters(cand, place(cand, "default", ("experiment.stop=0.05",)))
    closed = runner.run(system)
    assert closed.error == "" and len(closed.exchange) == 51  # t = 0, 1 ms, ..., 50 ms
    assert runner.run(system, 2.0).error == ""  # the robustness level's plant at another rate too


def test_nan_outputs_repeat_bit_for_bit_after_a_reset_and_a_restored_state(
    flawed, our_fmus: Path, tmp_path: Path
) -> None:
    # S2 is NaN after each step, the same NaN: NaN == NaN is False, so the runs compared with == "differed"
    fmu = flawed(tmp_path / "fmu", "NAN_OUTPUT")
    result = qualify(fmu, "plant", tmp_path / "report", only=["contract,fmi"], fmu_dir=our_fmus)
    assert {c.id for c in result.checks if c.failed} == {"fmi.lifecycle"}  # the NaN itself is flagged
    assert result.check("fmi.reset").verdict == "PASS"
    assert result.check("fmi.fmu-state").verdict == "PASS"


def test_check_says_the_fmu_cannot_run_before_its_verdict(flawed, tmp_path: Path) -> None:
    good = flawed(tmp_path / "good", None)
    nobin = _rewritten(good, tmp_path / "nobin.fmu", lambda n, d: None if n.startswith("binaries/") else d)
    proc = _cli("check", str(nobin), "--role", "plant")
    out, _ = proc.communicate(timeout=600)
    lines = out.strip().splitlines()
    assert proc.returncode == 1, out
    assert "passes" not in out, out  # never "passes" above a "cannot run"
    assert lines[-1].startswith("nobin.fmu FAILS the plant contract: 1 error(s)"), out
    assert any(
        line.startswith("error: cannot run: has no binary for this platform") for line in lines[:-1]
    ), out


# ------------------------------------------------------------------------------ report folder, Ctrl-C
def _folder(report: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(report.iterdir())}


def test_a_report_is_replaced_whole(flawed, our_fmus: Path, tmp_path: Path) -> None:
    report = tmp_path / "report"
    qualify(flawed(tmp_path / "a", "UNKNOWN_VR"), "plant", report, only=["contract"], fmu_dir=our_fmus)
    # a figure of the earlier qualification (its levels drew one) must not survive into the next report
    (report / "reference_step.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    second = qualify(flawed(tmp_path / "b", None), "plant", report, only=["contract"], fmu_dir=our_fmus)
    assert sorted(_folder(report)) == ["junit.xml", "metadata.json", "report.html", "report.json"]
    assert _report_identity(report)["fmu"] == str(tmp_path / "b" / "FlawedNone.fmu")
    assert second.paths["json"] == report / "report.json"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("report.")] == []  # no staging left
    # a folder with files no qualification wrote is refused, never replaced
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(Exception, match="no softarm qualification there wrote them"):
        qualify(flawed(tmp_path / "b", None), "plant", foreign, only=["contract"], fmu_dir=our_fmus)
    assert _folder(foreign) == {"notes.txt": b"mine"}


def _wait_for(path: Path, proc: subprocess.Popen[str]) -> None:
    """Until ``path`` exists and is not empty (the event), or the process ends (then the test fails)."""
    deadline = time.monotonic() + WAIT
    while not (path.is_file() and path.stat().st_size):
        if proc.poll() is not None:
            pytest.fail(
                f"the qualification ended (status {proc.returncode}) first: {proc.stdout.read()[-3000:]}"
            )
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"{path} did not appear within {WAIT:g} s")
        time.sleep(0.05)


def _processes_with(text: str) -> list[int]:
    """Process ids whose command line holds ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if text in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:  # ended meanwhile
                continue
    return found


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to see the case processes")
def test_ctrl_c_in_the_fmi_level_kills_the_case_processes_at_once(flawed, tmp_path: Path) -> None:
    fmu = flawed(tmp_path / "fmu", "HANG")
    report, mark = tmp_path / "report", tmp_path / "hanging.txt"
    # the earlier report (contract.runs makes no step: it passes), which must stay as it was
    first = _cli("qualify", str(fmu), "--role", "plant", "--only", "contract", "--report", str(report))
    assert first.communicate(timeout=600)[0] and first.returncode == 0
    before = _folder(report)
    # a time-out far beyond GONE: the processes must end because of the Ctrl-C, not of their time-out
    args = ["--only", "contract,fmi", "--tolerance", "fmi_timeout=3000", "--report", str(report)]
    proc = _cli("qualify", str(fmu), "--role", "plant", *args, env={"FLAWED_FMU_HANG_MARK": str(mark)})
    try:
        _wait_for(mark, proc)  # a case process hangs in fmi2DoStep
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=GONE)
        assert proc.returncode == 130 and "interrupted" in out, out
        deadline = time.monotonic() + GONE
        while _processes_with(str(fmu)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _processes_with(str(fmu)) == []  # every case process, the hung ones among them
    finally:  # whatever failed, nothing of this test keeps running
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for pid in _processes_with(str(fmu)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    assert _folder(report) == before  # the earlier report, whole
    assert [p.name for p in tmp_path.iterdir() if ".partial-" in p.name] == []


def test_a_qualification_stopped_in_a_figure_level_leaves_the_earlier_report_whole(
    flawed, tmp_path: Path
) -> None:
    # the figure of the interrupted qualification used to replace the earlier report's own
    fmu = flawed(tmp_path / "fmu", None)
    report, pause = tmp_path / "report", tmp_path / "paused.txt"
    first = _cli(
        "qualify", str(fmu), "--role", "plant", "--only", "contract,reference", "--report", str(report)
    )
    out, _ = first.communicate(timeout=3600)
    assert first.returncode == 1, out  # a damped spring, not our plant: its reference checks fail
    before = _folder(report)
    assert "reference_step.png" in before
    env = {"SOFTARM_TEST_PAUSE": "write:reference_step.png", "SOFTARM_TEST_PAUSE_FILE": str(pause)}
    args = ["--only", "contract,reference", "--report", str(report)]
    proc = _cli("qualify", str(fmu), "--role", "plant", *args, env=env)
    try:
        _wait_for(pause, proc)  # the new reference_step.png is written (into the staging folder)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=GONE)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, out
    assert _folder(report) == before
    assert [p.name for p in tmp_path.iterdir() if ".partial-" in p.name] == []
