"""No Markdown file of the repository names a path outside it, an issue number or how the work was
organised: a user who clones the repository has nothing else, and reads about the software only."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


def _helper():
    """tests/docs/markdown_blocks.py (the test folders are not packages: loaded by path)."""
    name = "softarm_docs_markdown_blocks"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("markdown_blocks.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


ROOT = _helper().ROOT
markdown_files = _helper().markdown_files

#: what points outside the repository or at the work's organisation (short on purpose: each pattern is
#: a real leak seen in earlier text, and none matches ordinary documentation)
FORBIDDEN = {
    "a developers' folder outside the repository": re.compile(r"(?<![\w.-])shared/"),
    "a specification file that is not in the repository": re.compile(r"\bSPEC(\.md)?\b"),
    "a section of that specification": re.compile(r"\bSPEC\s*S\d"),
    "an interoperability note that is not in the repository": re.compile(r"\bINTEROP(\.md)?\b"),
    "an issue number": re.compile(r"\bissues?\s*#?\d+", re.IGNORECASE),
    "the session that wrote it": re.compile(r"\bthis session\b", re.IGNORECASE),
    "a person of the team": re.compile(r"\bthe lead\b", re.IGNORECASE),
    "a round of the work": re.compile(r"\b(first|second|this|last) round\b", re.IGNORECASE),
}


def leaks(text: str) -> list[tuple[int, str, str]]:
    """``(line, what, matched text)`` for every forbidden pattern in ``text``."""
    found = []
    for number, line in enumerate(text.splitlines(), start=1):
        for what, pattern in FORBIDDEN.items():
            for match in pattern.finditer(line):
                found.append((number, what, match.group(0)))
    return found


@pytest.mark.parametrize("page", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_markdown_names_nothing_outside_the_repository(page: Path) -> None:
    found = leaks(page.read_text(encoding="utf-8"))
    assert not found, "\n".join(f"{page.relative_to(ROOT)}:{n}: {what}: {text!r}" for n, what, text in found)


@pytest.mark.parametrize(
    "text",
    [
        "see shared/SPEC.md",
        "SPEC S7.6",
        "as INTEROP.md says",
        "fixed by issue 12",
        "issue #9",
        "after this session's work",
        "the lead's run",
        "after its first round",
    ],
)
def test_each_pattern_catches_what_it_is_for(text: str) -> None:
    assert leaks(text)


@pytest.mark.parametrize(
    "text",
    [
        "the FMUs' shared plumbing",
        "a shared libpython",
        "the specification of SSP 1.0",
        "issues with a host",
        "lead time",
        "round trip",
    ],
)
def test_ordinary_text_passes(text: str) -> None:
    assert not leaks(text)


#: what building the FMUs and the site, and running, write into a checkout: none of it is to be committed
WRITTEN = ("site/index.html", "build/fmus/SoftArmPlant.fmu", "results/metadata.json",
           "results.partial-20261224T000000.000000Z/metadata.json", "dist/softarm.whl")  # fmt: skip


@pytest.mark.parametrize("path", WRITTEN)
def test_what_builds_and_runs_write_is_ignored_by_git(path: str) -> None:
    git = shutil.which("git")
    if git is None or subprocess.run([git, "-C", str(ROOT), "rev-parse"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    ignored = subprocess.run([git, "-C", str(ROOT), "check-ignore", "--no-index", "-q", path], check=False)
    assert ignored.returncode == 0, f"{path} is not in .gitignore"
