"""The engine (``orchestrator/*.py``) knows nothing of the paper's study (``orchestrator/study/``).

The study imports the engine, never the reverse: every import statement of every engine module, also
those inside functions (the engine imports lazily for a fast ``softarm --help``), is read with ``ast``.
The engine's code (docstrings and comments aside: they may name the study as an example) holds none of
the study's names either, so that a study concept cannot come back into the engine as a string.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ENGINE_DIR = Path(__file__).resolve().parents[2] / "orchestrator"
ENGINE_MODULES = sorted(p for p in ENGINE_DIR.glob("*.py"))
STUDY = "softarm.orchestrator.study"
#: names of SPEC's arm and controller, of its acceptance checks and of its runs; none is an engine concept
STUDY_WORDS = (
    "plant",
    "controller",
    "exchange.csv",
    "constant-stiffness",
    "no-pulse",
    "pihat",
    "delay_compensation",
    "SPEC S",
    "AC1",
)


def _imported(tree: ast.AST, module: str) -> list[tuple[int, str]]:
    """``(line, imported module)`` of every import in ``tree``; relative imports resolved."""
    package = module.rpartition(".")[0]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            # `from orchestrator import study` imports the study as much as `import orchestrator.study`
            found += [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
            found.append((node.lineno, base))
    return found


def _is_study(name: str) -> bool:
    return name == STUDY or name.startswith(f"{STUDY}.")


def _code_strings(tree: ast.AST) -> list[tuple[int, str]]:
    """String constants of ``tree`` that are not docstrings."""
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
        and isinstance(node.body[0].value.value, str)
    }
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
    ]


def test_the_engine_modules_are_found() -> None:
    names = {p.stem for p in ENGINE_MODULES}
    # a check that scans nothing passes whatever the engine imports
    assert {"system", "wiring", "slaves", "master", "results", "ssp", "units", "outdir", "runner"} <= names
    assert not {"study", "acceptance", "figures", "direct", "metrics", "contract", "cli"} & names


@pytest.mark.parametrize("path", ENGINE_MODULES, ids=lambda p: p.name)
def test_no_engine_module_imports_the_study(path: Path) -> None:
    module = f"softarm.orchestrator.{path.stem}"
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    bad = [f"{path.name}:{line} imports {name}" for line, name in _imported(tree, module) if _is_study(name)]
    assert not bad, "the engine must not import the study:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", ENGINE_MODULES, ids=lambda p: p.name)
def test_no_engine_code_names_the_study(path: Path) -> None:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    bad = [
        f"{path.name}:{line} {text!r}"
        for line, text in _code_strings(tree)
        for word in STUDY_WORDS
        if word in text
    ]
    assert not bad, "study names in the engine's code:\n" + "\n".join(bad)


def test_importing_the_engine_loads_no_study_module() -> None:
    """At run time too: importing every engine module pulls in no module of the study."""
    import subprocess
    import sys

    names = [f"softarm.orchestrator.{p.stem}" for p in ENGINE_MODULES if p.stem != "__init__"]
    code = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(sorted(m for m in sys.modules if m == {STUDY!r} or m.startswith({STUDY + '.'!r})))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    assert out.stdout.strip() == "[]", out.stdout


def test_the_scan_sees_an_import_of_the_study() -> None:
    """The scanner itself: each form of importing the study is caught (lazy, relative, from-package)."""
    source = (
        "def f():\n"
        "    from softarm.orchestrator.study.runs import verify\n"
        "    import softarm.orchestrator.study.metrics\n"
        "    from softarm.orchestrator import study\n"
        "    from .study import acceptance\n"
        "    from softarm.orchestrator import results\n"
    )
    found = _imported(ast.parse(source), "softarm.orchestrator.runner")
    assert {line for line, name in found if _is_study(name)} == {2, 3, 4, 5}
    assert (6, "softarm.orchestrator.results") in found  # an engine import, not the study


def test_the_engine_runs_a_system_without_a_study(plant_fmu: Path, tmp_path: Path) -> None:
    """The engine's runner on its own: an FMU under a name no study knows, no products. It writes the
    rows, their units and the metadata, and nothing a study derives (no exchange entry, no figures)."""
    from softarm.orchestrator.runner import execute_run
    from softarm.orchestrator.study.products import RUN_PRODUCTS
    from softarm.orchestrator.system import system_from_dict

    system = system_from_dict(
        {"components": {"arm": {"fmu": str(plant_fmu)}}, "experiment": {"stop": 0.01, "step": 0.001}}
    )
    for name in ("bare", "study"):
        (tmp_path / name).mkdir()
    results, files, meta = execute_run(system, tmp_path / "bare", "one arm", draw=True)
    assert results.status == "ok"
    assert len(results) == 11  # t = 0, 1, ..., 10 ms: the grid t0 + k h, both ends recorded
    assert [p.name for p in files] == ["results.npz", "units.json", "metadata.json"]
    assert sorted(p.name for p in (tmp_path / "bare").iterdir()) == sorted(p.name for p in files)
    assert "exchange" not in meta and meta["status"] == "ok" and meta["complete"] is True
    # with the study's products the same system is not the arm loop: the study says so, and writes nothing
    _, files, meta = execute_run(system, tmp_path / "study", "one arm", products=RUN_PRODUCTS)
    assert meta["exchange"] == "not written: the system has no plant and controller"
    assert [p.name for p in files] == ["results.npz", "units.json", "metadata.json"]
