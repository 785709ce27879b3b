"""``softarm qualify``: our FMUs and the example C plant qualify; each negative control is flagged by the
checks that should flag it and by no others (asserted by check id); the report opens in Chromium."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from softarm.orchestrator.study.qualify import QualifyError, qualify
from softarm.orchestrator.study.qualify.checks import parse_levels, parse_tolerances

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "foreign_plant"
# a hung case is killed after this; long enough for a busy CI to start an interpreter and load numpy
HANG_TIMEOUT = "fmi_timeout=30"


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


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "softarm", *args], cwd=ROOT, capture_output=True, text=True, timeout=3600
    )


def _junit(report: Path) -> tuple[list[str], list[str], int]:
    """``(failed ids, skipped ids, test cases)`` parsed from the report's junit.xml."""
    root = ET.parse(report / "junit.xml").getroot()
    cases = root.findall(".//testcase")
    failed = [c.get("name") for c in cases if c.find("failure") is not None]
    skipped = [c.get("name") for c in cases if c.find("skipped") is not None]
    return failed, skipped, len(cases)


def _failed(result) -> set[str]:
    return {c.id for c in result.checks if c.failed}


# ------------------------------------------------------------------------------------------ positives
@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "role"), [("SoftArmPlant.fmu", "plant"), ("SoftArmController.fmu", "controller")]
)
def test_our_fmus_qualify(our_fmus: Path, tmp_path: Path, name: str, role: str) -> None:
    # the closed-loop and robustness levels of ours against ours run in the C plant's test below
    proc = _cli("qualify", str(our_fmus / name), "--role", role, "--skip", "closed-loop,robustness",
                "--report", str(tmp_path))  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    failed, _, cases = _junit(tmp_path)
    assert failed == [] and cases > 30
    for file in ("report.html", "report.json", "junit.xml"):
        assert (tmp_path / file).is_file()
    assert list(tmp_path.glob("reference_*.png"))


@pytest.mark.slow
def test_the_c_plant_qualifies_through_its_scenario(tmp_path: Path) -> None:
    # every level, as a user runs it: the renames, unit conversions and factor -1 come from the scenario
    build = subprocess.run([sys.executable, str(EXAMPLE / "build.py"), str(tmp_path)], capture_output=True)
    if build.returncode != 0:
        pytest.skip(f"the example does not build here: {build.stderr.decode()[-300:]}")
    report = tmp_path / "report"
    proc = _cli("qualify", str(tmp_path / "ArmSim.fmu"), "--role", "plant",
                "--scenario", str(EXAMPLE / "scenario.toml"), "--report", str(report))  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr
    failed, skipped, _ = _junit(report)
    assert failed == []
    # what the C plant does not have is N/A with its reason, never absent
    assert {"reference.pulse.run", "closed-loop.disturbance.run", "fmi.fmu-state"} <= set(skipped)
    assert "closed-loop.default.AC9" in proc.stdout and "robustness.double.deviation" in proc.stdout


# ------------------------------------------------------------------------------- negative controls, C
@pytest.mark.parametrize(
    ("flaw", "expected", "tolerance"),
    [
        ("UNKNOWN_VR", {"fmi.unknown-vr"}, "fmi_timeout=120"),
        ("SECOND_FREE", {"fmi.instantiate-free"}, "fmi_timeout=120"),
        ("HANG", {"fmi.lifecycle", "fmi.reset", "fmi.nan-input", "fmi.determinism"}, HANG_TIMEOUT),
    ],
)
def test_a_flawed_c_fmu_is_flagged_by_its_checks_only(
    flawed, tmp_path: Path, flaw: str, expected: set[str], tolerance: str
) -> None:
    fmu = flawed(tmp_path / "fmu", flaw)
    result = qualify(fmu, "plant", tmp_path / "report", only=["contract,fmi"], tolerance=[tolerance])
    assert _failed(result) == expected
    if flaw == "SECOND_FREE":
        assert "SIGSEGV during fmi2FreeInstance" in result.check("fmi.instantiate-free").why
    if flaw == "HANG":
        assert all("time-out" in result.check(i).why for i in expected)
    failed, _, _ = _junit(tmp_path / "report")  # the report is finished, whatever happened
    assert set(failed) == expected


def test_the_unflawed_c_fmu_passes_every_fmi_case(flawed, tmp_path: Path) -> None:
    # the negative controls above differ from this FMU by their flaw alone
    result = qualify(flawed(tmp_path / "fmu", None), "plant", tmp_path / "report", only=["contract,fmi"])
    assert _failed(result) == set()
    assert result.check("fmi.fmu-state").verdict == "N/A"  # canGetAndSetFMUstate is false


# ------------------------------------------------------------------------- negative controls, patched
def _plant_copy(patched, our_fmus: Path, out: Path, member: str, old: str, new: str) -> Path:
    return patched(our_fmus / "SoftArmPlant.fmu", out, {member: (old, new)})


@pytest.mark.slow
def test_a_plant_with_twice_the_stiffness_departs_in_s_only(patched, our_fmus: Path, tmp_path: Path) -> None:
    line = "self.S1, self.S2 = pair_stiffness(x[0], pa1, pb1, m1), pair_stiffness(x[1], pa2, pb2, m2)"
    doubled = line.replace("= pair", "= 2.0 * pair").replace(", pair", ", 2.0 * pair")
    fmu = _plant_copy(patched, our_fmus, tmp_path / "StiffX2.fmu", "/fmus/plant_fmu.py", line, doubled)
    result = qualify(fmu, "plant", tmp_path / "report", only=["contract,fmi,reference"])
    failed = _failed(result)
    # under every stimulus, the stiffness outputs and nothing else (they do not feed the dynamics)
    stimuli = ("step", "ramp", "sweep", "pulse", "unbalanced")
    assert failed == {f"reference.{s}.{n}" for s in stimuli for n in ("S1", "S2")}
    why = result.check("reference.sweep.S1").why
    assert "S1 departs from ours under 'sweep'" in why


@pytest.mark.slow
def test_a_plant_with_the_wrong_gravity_sign_on_joint_2_is_named(
    patched, our_fmus: Path, tmp_path: Path
) -> None:
    fmu = _plant_copy(patched, our_fmus, tmp_path / "Gravity2.fmu", "/plant/dynamics.py",
                      "r2 = tau2 + h * v1 * v1 - a5 * c12", "r2 = tau2 + h * v1 * v1 + a5 * c12")  # fmt: skip
    result = qualify(fmu, "plant", tmp_path / "report", only=["contract,fmi,reference"])
    failed = _failed(result)
    assert failed and all(c.startswith("reference.") for c in failed)
    # joint 2's angle departs under every stimulus, and the report names output and stimulus
    for stimulus in ("step", "ramp", "sweep", "pulse", "unbalanced"):
        check = result.check(f"reference.{stimulus}.q2")
        assert check.failed and f"q2 departs from ours under '{stimulus}'" in check.why


def _controller_copy(patched, our_fmus: Path, out: Path, old: str, new: str) -> Path:
    return patched(our_fmus / "SoftArmController.fmu", out, {"/fmus/controller_fmu.py": (old, new)})


@pytest.mark.slow
def test_a_controller_with_a_quarter_of_the_adaptation_gain_fails_ac9(
    patched, our_fmus: Path, tmp_path: Path
) -> None:
    read = 'Gamma=tuple(v[f"Gamma{j}"] for j in range(1, 9))'
    fmu = _controller_copy(
        patched, our_fmus, tmp_path / "Gamma025.fmu", read, read.replace("v[", "0.25 * v[")
    )
    result = qualify(fmu, "controller", tmp_path / "report", only=["contract,fmi,closed-loop"])
    failed = _failed(result)
    assert "closed-loop.default.AC9" in failed
    assert all(c.startswith("closed-loop.") for c in failed)  # contract and fmi cases pass
    assert result.check("closed-loop.default.run").verdict == "PASS"


@pytest.mark.slow
def test_a_controller_whose_outputs_turn_nan_fails_the_closed_loop(
    patched, our_fmus: Path, tmp_path: Path
) -> None:
    step = "            self._sample(advance=True, measurement=measurement)\n"
    flaw = step + '        if current_time >= 5.0:\n            self.P1a = float("nan")\n'
    fmu = _controller_copy(patched, our_fmus, tmp_path / "NaN5.fmu", step, flaw)
    result = qualify(fmu, "controller", tmp_path / "report", only=["contract,fmi,reference,closed-loop"])
    failed = _failed(result)
    runs = {"closed-loop.default.run", "closed-loop.constant-stiffness.run", "closed-loop.disturbance.run"}
    assert failed == runs  # the reference stimuli (2 s) and the fmi cases end before 5 s
    why = result.check("closed-loop.default.run").why
    assert "P1a" in why and "t = 5" in why, why
    assert result.check("closed-loop.default.AC1").verdict == "N/A"


# -------------------------------------------------------------------------------------------- report
def test_the_report_opens_in_headless_chromium_and_shows_every_check(flawed, tmp_path: Path) -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        if os.environ.get("SOFTARM_REQUIRE_INTEROP"):
            pytest.fail("chromium is missing (.ci/run installs Debian's chromium)")
        pytest.skip("no chromium")
    fmu = flawed(tmp_path / "fmu", "UNKNOWN_VR")
    result = qualify(fmu, "plant", tmp_path / "report", only=["contract,fmi"])
    page = tmp_path / "report" / "report.html"
    flags = [
        *("--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"),
        *("--disable-component-update", "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}"),
    ]
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        [chromium, *flags, f"--screenshot={shot}", "--window-size=1200,2400", page.as_uri()],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0 and shot.is_file() and shot.stat().st_size > 10_000, proc.stderr[-2000:]
    dom = subprocess.run([chromium, *flags, "--dump-dom", page.as_uri()], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert dom.returncode == 0, dom.stderr[-2000:]
    for check in result.checks:  # every check is a row of the rendered page, with its verdict
        assert f'<tr id="{check.id}">' in dom.stdout
    assert 'id="verdict"' in dom.stdout and ">FAIL<" in dom.stdout


def test_bad_requests_name_the_allowed_values(tmp_path: Path) -> None:
    with pytest.raises(QualifyError, match="the levels are contract, fmi"):
        parse_levels(["contract,fmy"], None)
    with pytest.raises(QualifyError, match="leave no level"):
        parse_levels(["fmi"], ["fmi"])
    with pytest.raises(QualifyError, match="the tolerances are q_abs"):
        parse_tolerances(["q_ab=1"])
    with pytest.raises(QualifyError, match="positive finite"):
        parse_tolerances(["q_abs=-1"])
    assert parse_tolerances(["q_abs=1e-5"])["q_abs"] == 1e-5  # exact: parsed from the same text
    with pytest.raises(QualifyError, match="unknown role"):
        qualify(tmp_path / "x.fmu", "arm", tmp_path / "r")


# ------------------------------------------------------------------------------------- softarm check
def test_check_reads_the_renames_from_the_scenario(tmp_path: Path) -> None:
    build = subprocess.run([sys.executable, str(EXAMPLE / "build.py"), str(tmp_path)], capture_output=True)
    if build.returncode != 0:
        pytest.skip("the example does not build here")
    proc = _cli(
        "check", str(tmp_path / "ArmSim.fmu"), "--role", "plant", "--scenario", str(EXAMPLE / "scenario.toml")
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "passes" in proc.stdout
    bare = _cli("check", str(tmp_path / "ArmSim.fmu"), "--role", "plant")
    assert bare.returncode == 1 and "q1" in bare.stdout  # without the renames the names do not match


def _rewritten(source: Path, out: Path, change) -> Path:
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = change(info.filename, src.read(info))
            if data is not None:
                dst.writestr(info, data)
    return out


def test_check_refuses_fmus_that_cannot_run(our_fmus: Path, tmp_path: Path) -> None:
    plant = our_fmus / "SoftArmPlant.fmu"
    no_binary = _rewritten(
        plant, tmp_path / "nobin.fmu", lambda n, d: None if n.startswith("binaries/") else d
    )
    truncated = _rewritten(plant, tmp_path / "cut.fmu",
                           lambda n, d: d[: len(d) // 3] if n.startswith("binaries/") else d)  # fmt: skip
    raising = _rewritten(plant, tmp_path / "raise.fmu",
                         lambda n, d: b"raise ImportError('broken on purpose')\n" + d
                         if n.endswith("/fmus/plant_fmu.py") else d)  # fmt: skip
    big = tmp_path / "big.fmu"
    shutil.copy(plant, big)
    with (
        zipfile.ZipFile(big, "a", zipfile.ZIP_DEFLATED) as zf,
        zf.open("resources/huge.bin", "w", force_zip64=True) as f,
    ):
        block = bytes(1 << 20)
        for _ in range(2048):  # 2 GiB of zeros, a few MB compressed
            f.write(block)
    for fmu, words in ((no_binary, "no binary"), (truncated, "cannot be loaded"), (raising, "cannot run"),
                       (big, "bytes, more than the limit")):  # fmt: skip
        proc = _cli("check", str(fmu), "--role", "plant")
        assert proc.returncode == 1, f"{fmu.name}: {proc.stdout}"
        assert words in proc.stdout + proc.stderr, f"{fmu.name}: {proc.stdout} {proc.stderr}"
