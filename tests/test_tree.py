"""The tree resolves by path: every import between softarm's own modules names a file, and none is a cycle.

softarm installs one import package, ``softarm``, whose sub-packages are the repository's top-level folders
(``pyproject.toml``'s ``package-dir``). Inside those folders every import of another of softarm's modules
is relative, so that it names a file both in the checkout and in site-packages; only the root package
(``softarm/``, the face) imports its sub-packages by their installed names. The graph below is built from
the source text alone, with ``ast``, as an import linter or an editor without the installed package
would build it: imports inside functions and under ``TYPE_CHECKING`` count as much as the others.
"""

from __future__ import annotations

import ast
import re
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
#: installed package name -> folder of the checkout, as pyproject.toml maps them
PACKAGE_DIRS: dict[str, str] = PYPROJECT["tool"]["setuptools"]["package-dir"]
FOLDERS = tuple(folder for name, folder in PACKAGE_DIRS.items() if name != "softarm")


def _module_file(base: Path, parts: list[str]) -> Path | None:
    """The file that module ``parts`` below folder ``base`` is: ``x/__init__.py`` or ``x.py``."""
    path = base.joinpath(*parts)
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def _installed_name_to_file(name: str) -> Path | None:
    """The checkout file of ``softarm.x.y``, through pyproject's ``package-dir``."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        folder = PACKAGE_DIRS.get(".".join(parts[:cut]))
        if folder is not None:
            return _module_file(REPO / folder, parts[cut:])
    return None


def _imports(path: Path) -> list[tuple[int, str, Path | None]]:
    """``(line, what the source says, the file it names)`` of each import of softarm's own modules."""
    found: list[tuple[int, str, Path | None]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = path.parent
            for _ in range(node.level - 1):
                base = base.parent
            parts = node.module.split(".") if node.module else []
            text = "." * node.level + (node.module or "")
            submodules = [_module_file(base, [*parts, alias.name]) for alias in node.names]
            if parts and _module_file(base, parts) is not None:
                # `from .a import b`: the file a, and b's file too when b is a module of its own
                found.append((node.lineno, text, _module_file(base, parts)))
                named = zip(node.names, submodules, strict=True)
                found += [(node.lineno, f"{text}.{alias.name}", f) for alias, f in named if f]
            elif parts:
                found.append((node.lineno, text, None))
            else:
                # `from . import b`: b must be a module of the package (a name of its __init__ would be a
                # cycle through the package itself)
                named = zip(node.names, submodules, strict=True)
                found += [(node.lineno, f"{text}{alias.name}", f) for alias, f in named]
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            for name in names:
                if name == "softarm" or name.startswith("softarm."):
                    found.append((node.lineno, name, _installed_name_to_file(name)))
    return found


def _package_files() -> list[Path]:
    return sorted(p for folder in ("softarm", *FOLDERS) for p in (REPO / folder).rglob("*.py"))


def _graph() -> dict[Path, set[Path]]:
    graph: dict[Path, set[Path]] = defaultdict(set)
    for path in _package_files():
        graph[path] |= {target for _, _, target in _imports(path) if target is not None and target != path}
    return graph


def test_the_package_list_is_the_tree() -> None:
    """Every folder with an ``__init__.py`` below a mapped folder is a sub-package the wheel installs."""
    declared = set(PYPROJECT["tool"]["setuptools"]["packages"])
    on_disk = set()
    for name, folder in PACKAGE_DIRS.items():
        for init in (REPO / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(REPO / folder).parts
            on_disk.add(".".join([name, *relative]))
    only_declared, only_on_disk = sorted(declared - on_disk), sorted(on_disk - declared)
    assert declared == on_disk, f"only in pyproject: {only_declared}; only in the tree: {only_on_disk}"


@pytest.mark.parametrize("path", _package_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_import_of_our_own_modules_names_a_file(path: Path) -> None:
    problems = [f"line {line}: {text}" for line, text, target in _imports(path) if target is None]
    assert not problems, f"{path.relative_to(REPO)}: imports that name no file: {problems}"


@pytest.mark.parametrize(
    "path",
    [p for p in _package_files() if p.parts[len(REPO.parts)] != "softarm"],
    ids=lambda p: str(p.relative_to(REPO)),
)
def test_the_folders_import_each_other_relatively(path: Path) -> None:
    """Only the face may name ``softarm.``: inside the folders an absolute name would resolve only
    through the installed package, never by path."""
    absolute = [f"line {line}: {text}" for line, text, _ in _imports(path) if text.startswith("softarm")]
    assert not absolute, f"{path.relative_to(REPO)}: {absolute}"


def test_no_module_imports_itself_back() -> None:
    """The module graph has no cycle (Tarjan's strongly connected components)."""
    graph = _graph()
    index: dict[Path, int] = {}
    low: dict[Path, int] = {}
    stack: list[Path] = []
    on_stack: set[Path] = set()
    cycles: list[list[str]] = []

    def visit(node: Path) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in sorted(graph.get(node, ())):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(str(member.relative_to(REPO)))
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    assert not cycles, f"import cycles: {cycles}"


def _package_of(path: Path) -> str:
    return str(path.parent.relative_to(REPO))


def test_no_package_imports_a_package_that_imports_it() -> None:
    """Between folders (packages) the imports form layers: no two import each other, directly or round
    a longer loop."""
    edges: dict[str, set[str]] = defaultdict(set)
    for source, targets in _graph().items():
        for target in targets:
            if _package_of(source) != _package_of(target):
                edges[_package_of(source)].add(_package_of(target))

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            node = todo.pop()
            if node == goal:
                return True
            if node not in seen:
                seen.add(node)
                todo += edges.get(node, ())
        return False

    loops = sorted((a, b) for a, targets in edges.items() for b in targets if reaches(b, a))
    assert not loops, f"packages importing each other (a -> b, b reaches a): {loops}"


def _module_names_in_strings(path: Path) -> list[tuple[int, str]]:
    """``(line, name)`` of each ``softarm.x.y`` that the code (not a docstring) holds in a string: a
    module started with ``-m``, a Dask preload, a reference the runner imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            found += [(node.lineno, name) for name in re.findall(r"\bsoftarm(?:\.\w+)+", node.value)]
    return found


@pytest.mark.parametrize("path", _package_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_module_named_in_a_string_exists(path: Path) -> None:
    """A module name in a string (``python -m softarm.x``) names a module, or an attribute of one: a
    rename breaks it here, not when a user's run starts that process."""
    wrong = [
        f"line {line}: {name}"
        for line, name in _module_names_in_strings(path)
        if _installed_name_to_file(name) is None and _installed_name_to_file(name.rpartition(".")[0]) is None
    ]
    assert not wrong, f"{path.relative_to(REPO)}: {wrong}"
