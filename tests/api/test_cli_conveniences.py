"""`softarm --version`, `python -m softarm`, `softarm scenarios`, `softarm params`, the help texts."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
from softarm.orchestrator.study.app.cli import _parser, main

import softarm


def softarm_command(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None):
    return subprocess.run(
        [sys.executable, "-m", "softarm", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={**os.environ, **(env or {})},
        cwd=cwd,
    )


def test_python_m_softarm_is_the_command(tmp_path: Path) -> None:
    proc = softarm_command(cwd=tmp_path)
    assert proc.returncode == 2 and "usage: softarm" in proc.stdout, proc.stdout + proc.stderr
    helped = softarm_command("--help", cwd=tmp_path)
    assert helped.returncode == 0 and "scenarios" in helped.stdout and "params" in helped.stdout


def test_version_names_the_package_and_the_built_fmus(fmu_dir: Path, tmp_path: Path) -> None:
    softarm.build(fmu_dir)
    proc = softarm_command("--version", env={"SOFTARM_FMU_DIR": str(fmu_dir)}, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == f"softarm {version('softarm')}"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
        builds = softarm.fmu_builds()
    for role, found in builds.items():
        assert f"  {role}: {found['path']} (GUID {found['guid']}, code {found['bundle']})" in lines
    empty = tmp_path / "none"
    proc = softarm_command("--version", env={"SOFTARM_FMU_DIR": str(empty)}, cwd=tmp_path)
    assert proc.returncode == 0 and f"no FMUs built yet in {empty}" in proc.stdout, proc.stdout


def test_scenarios_lists_each_shipped_scenario_with_its_description(capsys) -> None:
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out.splitlines()
    shipped = softarm.scenarios()
    assert len(out) == len(shipped)
    for line, (name, description) in zip(out, shipped.items(), strict=True):
        assert line.split()[0] == name and line.endswith(description) and description


def test_params_lists_value_unit_and_description(fmu_dir: Path, capsys, monkeypatch) -> None:
    softarm.build(fmu_dir)
    monkeypatch.setenv("SOFTARM_FMU_DIR", str(fmu_dir))
    assert main(["params", "disturbance"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["NAME", "VALUE", "UNIT", "RANGE", "DESCRIPTION"]
    rows = {line.split()[0]: line for line in lines[1:]}
    table = softarm.parameters("disturbance")
    assert set(rows) == set(table.index)  # one line per parameter, nothing else
    assert rows["plant.m1"].split()[1:3] == ["1.2", "kg"] and "mass of link 1" in rows["plant.m1"]
    assert rows["experiment.stop"].split()[1:3] == [f"{table.loc['experiment.stop', 'value']:g}", "s"]


def test_a_misspelt_scenario_gets_a_suggestion(capsys) -> None:
    assert main(["run", "disturbence", "--out", "never-written"]) == 1
    err = capsys.readouterr().err
    assert "no scenario 'disturbence' (did you mean 'disturbance'?)" in err, err
    assert not Path("never-written").exists()


def _walk(parser: argparse.ArgumentParser, path: str) -> list[tuple[str, argparse.Action]]:
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found += _walk(sub, f"{path} {name}")
        elif not isinstance(action, argparse._HelpAction):
            found.append((path, action))
    return found


def test_every_argument_of_every_subcommand_has_a_help_text() -> None:
    actions = _walk(_parser(), "softarm")
    commands = {path for path, _ in actions}
    # the walk reaches every subcommand (a walk that finds nothing passes whatever the parser holds)
    assert {"softarm run", "softarm verify", "softarm sweep", "softarm params", "softarm check"} <= commands
    missing = [f"{path} {a.option_strings or a.dest}" for path, a in actions if not (a.help or "").strip()]
    assert missing == []
