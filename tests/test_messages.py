"""What the user reads says what a control engineer would say: no section numbers of the specification
the code was written from (``S3.2``, ``S12``), and no Python class name in front of softarm's own errors.

Messages are the string constants of the code (not its docstrings and comments, which are for the
developer) and the C string literals of the native FMUs, read from the source.
"""

from __future__ import annotations

import ast
import pickle
import re
from pathlib import Path

import pytest
from softarm.orchestrator.errors import SlaveCallError

REPO = Path(__file__).resolve().parents[1]
FOLDERS = ("softarm", "plant", "controller", "stimuli", "fmus", "orchestrator")
#: a section of the specification: "(S3.2)", "S7.6", "S12"; the stiffness signals S1 and S2 are no section
SECTION = re.compile(r"\(S\d+(\.\d+[a-z]?)?\)|\bS\d+\.\d+[a-z]?\b|\bS1[0-9]\b|\bSPEC S")


def _messages(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
    ]


def _c_literals(path: Path) -> list[tuple[int, str]]:
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group().count("\n"), path.read_text(), flags=re.S)
    return [
        (text.count("\n", 0, m.start()) + 1, m.group(1)) for m in re.finditer(r'"((?:[^"\\\n]|\\.)*)"', text)
    ]


def test_no_message_names_a_section_of_the_specification() -> None:
    found = []
    for folder in FOLDERS:
        for path in sorted((REPO / folder).rglob("*.py")):
            found += [f"{path.relative_to(REPO)}:{n}: {s!r}" for n, s in _messages(path) if SECTION.search(s)]
    for path in sorted((REPO / "fmus" / "c").rglob("*.c")):
        found += [f"{path.relative_to(REPO)}:{n}: {s!r}" for n, s in _c_literals(path) if SECTION.search(s)]
    assert not found, "\n".join(found)


def test_the_scan_finds_a_section_number_in_a_message(tmp_path: Path) -> None:
    """The scan itself: a section number in a message is found, one in a docstring or a signal's name is
    not."""
    path = tmp_path / "m.py"
    path.write_text(
        '"""See S3.2."""\nx = "inside the range (S3.2)"\ny = "passes the S12 contract"\nz = "S1 and S2"\n'
    )
    assert [s for _, s in _messages(path) if SECTION.search(s)] == [
        "inside the range (S3.2)",
        "passes the S12 contract",
    ]
    c = tmp_path / "m.c"
    c.write_text('/* (S3.2) */\nfail(e, "range (%.6g) rad (S3.2)");\nx = "S1";\n')
    assert [s for _, s in _c_literals(c) if SECTION.search(s)] == ["range (%.6g) rad (S3.2)"]


def test_a_sweep_sample_that_fails_says_why_without_a_class_name(monkeypatch: pytest.MonkeyPatch) -> None:
    from softarm.orchestrator.study.sweep import task

    def refuse(*args: object) -> None:
        raise SlaveCallError("fmi2ExitInitializationMode", 3)

    monkeypatch.setattr(task, "_simulate", refuse)
    row = task.run_sample({"metrics": ["P_max"], "fmus": {}}, "digest", 3, {})
    assert row.status == "error" and row.error == "fmi2ExitInitializationMode returned status 3 (error)"


def test_a_qualification_run_that_fails_says_why_without_a_class_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from softarm.orchestrator.study.qualify import sim

    def refuse(job: object) -> None:
        raise SlaveCallError("fmi2ExitInitializationMode", 3)

    monkeypatch.setattr(sim, "_closed_loop", refuse)
    (tmp_path / "job").write_bytes(pickle.dumps(None))
    assert sim.main([str(tmp_path / "job"), str(tmp_path / "out")]) == 0
    outcome = pickle.loads((tmp_path / "out").read_bytes())
    assert outcome.error == "fmi2ExitInitializationMode returned status 3 (error)"
