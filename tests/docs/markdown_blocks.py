"""The code blocks of the repository's Markdown files, as the documentation tests run them.

A block is a fenced ```` ```bash ````, ```` ```sh ````, ```` ```console ```` or ```` ```python ```` block.
It is run unless the line right before its opening fence is ``<!-- not run: REASON -->`` (REASON says why
it is not run). In a ``console`` block only the lines starting with ``$ `` are commands.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: languages run as shell commands, and as Python
SHELL, PYTHON = ("bash", "sh", "console"), ("python",)
NOT_RUN = re.compile(r"^<!--\s*not run:\s*(?P<reason>.*?)\s*-->$")
_FENCE = re.compile(r"^(?P<indent> *)(?P<fence>`{3,}|~{3,})\s*(?P<lang>[\w+-]*)")
#: folders whose Markdown is not the project's (installed packages, tool caches, results)
_SKIPPED_DIRS = {
    ".git",
    ".venv",
    "node_modules",
    "mutants",
    "site",
    "build",
    "dist",
    ".pytest_cache",
    ".ruff_cache",
    "results",
}


@dataclass(frozen=True)
class Block:
    """One fenced code block of a Markdown file."""

    path: Path
    line: int  # 1-based line of the opening fence
    language: str
    code: str
    not_run: str | None  # the reason given by the marker, or None: the block is run

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def markdown_files(root: Path = ROOT) -> list[Path]:
    """README.md and every Markdown file of the repository (sorted), outside tool and result folders."""
    found = []
    for path in sorted(root.rglob("*.md")):
        parts = path.relative_to(root).parts
        if any(p in _SKIPPED_DIRS or p.endswith(".egg-info") or ".partial-" in p for p in parts[:-1]):
            continue
        found.append(path)
    return found


def docs_files(root: Path = ROOT) -> list[Path]:
    """The files whose examples must run: README.md and docs/**/*.md."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def blocks(path: Path) -> list[Block]:
    """Every fenced block of ``path`` in a language this runner knows (see :data:`SHELL`, :data:`PYTHON`)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    found: list[Block] = []
    i = 0
    while i < len(lines):
        match = _FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        fence, indent, lang = match["fence"], len(match["indent"]), match["lang"].lower()
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i])
            i += 1
        i += 1  # the closing fence
        if lang not in SHELL + PYTHON:
            continue
        previous = lines[start - 1].strip() if start > 0 else ""
        marker = NOT_RUN.match(previous)
        code = "\n".join(body) + "\n"
        if lang == "console":
            code = "\n".join(line[2:] for line in body if line.startswith("$ ")) + "\n"
        found.append(Block(path, start + 1, lang, code, marker["reason"] if marker else None))
    return found
