"""``softarm run --native`` and ``softarm sweep --native`` take the native FMUs (and only softarm's)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def test_use_native_replaces_the_shipped_fmus_only(fmu_dir: Path, native_fmus: dict[str, Path]) -> None:
    from softarm.orchestrator.study.native import use_native
    from softarm.orchestrator.study.runs import load_scenario
    from softarm.orchestrator.system import replace_fmu

    system, _ = load_scenario("disturbance", fmu_dir)
    foreign = fmu_dir / "elsewhere" / "SoftArmController.fmu"  # not softarm's folder: kept as it is
    swapped = use_native(replace_fmu(system, "controller", foreign), fmu_dir)
    fmus = {c.name: Path(c.fmu) for c in swapped.components}
    assert fmus == {
        "plant": native_fmus["SoftArmPlant"],
        "controller": foreign,
        "pulse": native_fmus["TorquePulse"],
    }


def test_softarm_run_native_records_the_native_fmus(
    fmu_dir: Path, native_fmus: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from softarm.orchestrator.study.app.cli import main

    monkeypatch.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
    out = tmp_path / "run"
    argv = ["run", "default", "--native", "--out", str(out), "--no-companion", "--no-figures"]
    assert main([*argv, "--set", "experiment.stop=0.5", "--jobs", "1"]) == 0
    meta = json.loads((out / "metadata.json").read_text(encoding="utf-8"))
    assert meta["status"] == "ok"
    assert Path(meta["fmus"]["plant"]["path"]) == native_fmus["SoftArmPlant"]
    assert Path(meta["fmus"]["controller"]["path"]) == native_fmus["SoftArmController"]
    assert meta["fmus"]["plant"]["generation_tool"] == "softarm build --native"


def test_build_native_without_a_compiler_says_so_and_builds_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from softarm.fmus import native_build
    from softarm.orchestrator.study.app.cli import main

    monkeypatch.setattr(native_build, "platform_compiler", lambda target: None)  # no compiler for any
    out = tmp_path / "fmus"
    assert main(["build", "--native", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "no C compiler" in err and "nothing was built" in err, err
    # each platform named once, as skipped, before the refusal
    assert [line.split(":")[1].strip() for line in err.splitlines() if "skipping" in line] == [
        "skipping linux64",
        "skipping win64",
        "skipping aarch64-linux",
    ], err
    assert not out.exists() or not list(out.iterdir())


def test_build_native_platform_picks_the_binaries(tmp_path: Path, prerequisite, capsys) -> None:
    import zipfile

    from softarm.fmus.platforms import PLATFORMS, platform_compiler
    from softarm.orchestrator.study.app.cli import main

    (win64,) = [p for p in PLATFORMS if p.name == "win64"]
    if platform_compiler(win64) is None:
        prerequisite("x86_64-w64-mingw32-gcc", "apt-get install gcc-mingw-w64-x86-64")
    out = tmp_path / "fmus"
    assert main(["build", "--native", "--platform", "win64", "--out", str(out)]) == 0
    with zipfile.ZipFile(out / "TorquePulseNative.fmu") as archive:
        binaries = [n for n in archive.namelist() if n.startswith("binaries/")]
    assert binaries == ["binaries/win64/TorquePulseNative.dll"]
    with zipfile.ZipFile(out / "TorquePulseNative3.fmu") as archive:  # FMI 3.0: the platform tuple
        binaries = [n for n in archive.namelist() if n.startswith("binaries/")]
    assert binaries == ["binaries/x86_64-windows/TorquePulseNative3.dll"]
    # every file written is named, the FMI 3.0 ones too
    built = [line.removeprefix("built ") for line in capsys.readouterr().out.splitlines()]
    names = [
        f"{m}Native{v}.fmu" for v in ("", "3") for m in ("SoftArmPlant", "SoftArmController", "TorquePulse")
    ]
    assert [Path(b).name for b in built] == names


def test_platform_without_native_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from softarm.orchestrator.study.app.cli import main

    out = tmp_path / "fmus"
    assert main(["build", "--platform", "win64", "--out", str(out)]) == 2
    assert "--platform needs --native" in capsys.readouterr().err
    assert not out.exists()
