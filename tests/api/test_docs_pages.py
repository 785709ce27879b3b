"""The code blocks of the API's documentation pages run as written (from the repository root).

A block preceded by ``<!-- not run: REASON -->`` is skipped; every other ``python`` or ``bash`` block
runs in a fresh interpreter or shell and must exit 0.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PAGES = ("docs/guide/python-api.md", "docs/guide/installing.md")
FENCE = re.compile(r"(?P<before>[^\n]*)\n```(?P<lang>python|bash)\n(?P<code>.*?)\n```", re.DOTALL)


def blocks(page: str) -> list[tuple[str, str, str]]:
    """``(id, language, code)`` of every block of ``page`` that is not marked ``not run``."""
    text = (REPO / page).read_text(encoding="utf-8")
    found = []
    for n, m in enumerate(FENCE.finditer(text)):
        if not m["before"].startswith("<!-- not run:"):
            found.append((f"{Path(page).stem}-{n}", m["lang"], m["code"]))
    return found


ALL = [b for page in PAGES for b in blocks(page)]


def test_the_pages_have_blocks_that_run_and_blocks_marked_not_run() -> None:
    # a parser that finds nothing would pass every page
    assert len(ALL) >= 5 and any(lang == "bash" for _, lang, _ in ALL)
    total = sum(len(FENCE.findall((REPO / p).read_text(encoding="utf-8"))) for p in PAGES)
    assert total > len(ALL)


@pytest.mark.slow
@pytest.mark.parametrize(("lang", "code"), [b[1:] for b in ALL], ids=[b[0] for b in ALL])
def test_a_documented_block_runs(lang: str, code: str) -> None:
    argv = [sys.executable, "-c", code] if lang == "python" else ["bash", "-euo", "pipefail", "-c", code]
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    proc = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
