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
    # the ranges the FMUs declare, as a user reads them
    assert rows["plant.m1"].split()[3:5] == [">", "0"] and rows["plant.g"].split()[3:5] == [">=", "0"]
    assert "in [1e-07, 1]" in rows["plant.h_max"] and "in [0, 4]" in rows["controller.Sd1_switches"]
    assert table.loc["plant.h_max", "min"] == 1e-7 and table.loc["plant.h_max", "max"] == 1.0
    assert rows["experiment.step"].split()[3:5] == [">", "0"]  # the system's own rule for the step


def test_params_into_a_pipe_closed_early_ends_quietly(fmu_dir: Path, tmp_path: Path) -> None:
    """``softarm params | head``: the reader is gone before the table is written; no "Broken pipe"
    error, the status of a program ended by SIGPIPE (as the shell's own tools)."""
    softarm.build(fmu_dir)
    read, write = os.pipe()
    os.close(read)  # the reader has gone before the first line: every write fails, deterministically
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "softarm", "params"],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=300,
            check=False,
            env={**os.environ, "SOFTARM_FMU_DIR": str(fmu_dir)},
            cwd=tmp_path,
        )
    finally:
        os.close(write)
    assert proc.stderr == "" and proc.returncode == 141, proc.stderr


def test_a_misspelt_command_or_choice_gets_a_suggestion(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["bulid"])
    assert info.value.code == 2
    assert "invalid choice: 'bulid' (did you mean 'build'?)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["check", "x.fmu", "--role", "plnt"])
    assert "invalid choice: 'plnt' (did you mean 'plant'?)" in capsys.readouterr().err


def test_a_file_given_for_a_result_folder_says_so(tmp_path: Path, capsys) -> None:
    """``softarm verify FILE``: said to be a file (no advice to run ``softarm run --out FILE``, which
    cannot work); a file of a result folder points to that folder."""
    stray = tmp_path / "notes.txt"
    stray.write_text("x")
    for command in ("verify", "plot", "export-rows"):
        assert main([command, str(stray)]) == 1
        err = capsys.readouterr().err
        assert err == f"softarm {command}: {stray} is a file, not a result folder\n", err
    run = tmp_path / "run"
    run.mkdir()
    (run / "metadata.json").write_text("{}")
    (run / "exchange.csv").write_text("t\n")
    assert main(["verify", str(run / "exchange.csv")]) == 1
    err = capsys.readouterr().err
    assert err.endswith(f"is a file, not a result folder: give the folder it is in, {run}\n"), err


def test_a_report_folder_that_is_a_file_is_refused_in_words(tmp_path: Path, capsys) -> None:
    taken = tmp_path / "report"
    taken.write_text("x")
    assert main(["qualify", str(taken), "--role", "plant", "--report", str(taken)]) == 1
    err = capsys.readouterr().err
    assert err == f"softarm qualify: report folder {taken} is a file: give a folder (it is made if missing)\n"
    assert "Errno" not in err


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


def test_linearize_refuses_a_parameter_given_twice(capsys) -> None:
    """``m2`` and ``plant.m2`` are the same plant parameter: which value would win is not guessed."""
    assert main(["linearize", "--set", "m2=1.0", "--set", "plant.m2=2.0"]) == 2
    assert capsys.readouterr().err == "softarm linearize: --set m2 is given twice: give it once\n"


def test_the_program_ends_after_a_sweep_without_the_interpreter_s_teardown(monkeypatch, capsys) -> None:
    """After ``softarm sweep`` the program flushes its output and ends with the command's status at
    once (``os._exit``: Dask's, pandas' and pyarrow's teardown does nothing a sweep needs); after any
    other command it exits as Python does, and ``main`` (called by code) always returns."""
    from softarm.orchestrator.study.app import cli

    class EndedError(Exception):
        pass

    ended: list[int] = []

    def end(status: int) -> None:
        ended.append(status)
        raise EndedError

    monkeypatch.setattr(cli.os, "_exit", end)
    monkeypatch.setattr(cli, "_command", lambda argv: (print("table written"), ("sweep", 3))[1])
    with pytest.raises(EndedError):
        cli.program()
    assert ended == [3] and capsys.readouterr().out == "table written\n"
    assert cli.main([]) == 3  # the same command through main: its status, the process goes on
    monkeypatch.setattr(cli, "_command", lambda argv: ("verify", 1))
    with pytest.raises(SystemExit) as exc:
        cli.program()
    assert exc.value.code == 1 and ended == [3]
