"""Every example in README.md and docs/ runs as written.

Each Markdown file's ``bash``/``sh``/``console`` and ``python`` blocks run in order (a page is read top to
bottom: a later block may use the files an earlier one wrote), in a fresh shell (``bash -e``) or a fresh
interpreter, with the project's virtual environment first on ``PATH``, from the root of a temporary copy
of the repository, so that the output folders they write land in the temporary folder. A ``python``
block is saved as a script file and run as ``python FILE``, as a user runs it (``python -c`` would hide
what a script's ``__main__`` module does to the processes it starts). A block whose
preceding line is ``<!-- not run: REASON -->`` is not run; its reason must be given.
"""

from __future__ import annotations

import importlib.util
import os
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
SHELL = _helper().SHELL
Block = _helper().Block
blocks = _helper().blocks
docs_files = _helper().docs_files
markdown_files = _helper().markdown_files

#: generous bound against a hung example (the full 40 s study takes seconds; a busy 2-core CI is slower)
TIMEOUT = 900
_COPY_IGNORED = shutil.ignore_patterns(
    ".git",
    ".venv",
    "mutants",
    "site",
    "build",
    "results*",
    "*.partial-*",
    "__pycache__",
    ".pytest_cache",
    ".ruff_cache",
    "*.egg-info",
)


def _environment(fmu_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    # the copy's own build/fmus/: `softarm build` then writes where the copy's blocks and scripts read
    env["SOFTARM_FMU_DIR"] = str(fmu_dir)
    bin_dir = str(Path(sys.executable).parent)
    env["PATH"] = bin_dir + os.pathsep + env.get("PATH", "")
    env["VIRTUAL_ENV"] = str(Path(sys.executable).parent.parent)
    env.pop("PYTHONPATH", None)
    return env


def _run(block: Block, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = _environment(cwd / "build" / "fmus")
    if block.language in SHELL:
        command = ["bash", "-e", "-o", "pipefail", "-c", block.code]
    else:  # a script file, as a user saves it (`python -c` would hide what a script's __main__ does)
        script = cwd.parent / "scripts" / f"{block.path.stem}_{block.line}.py"  # outside the copy
        script.parent.mkdir(exist_ok=True)
        script.write_text(block.code, encoding="utf-8")
        command = [sys.executable, str(script)]
    return subprocess.run(
        command, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT, check=False
    )


#: the pages with at least one example that runs (a page of prose or of not-run blocks only has nothing here)
PAGES = [page for page in docs_files() if any(b.not_run is None for b in blocks(page))]


def test_the_pages_with_examples_are_found() -> None:
    names = {str(p.relative_to(ROOT)) for p in PAGES}
    assert {"docs/index.md", "docs/guide/run.md", "docs/guide/scenarios.md", "docs/guide/sweeps.md"} <= names


@pytest.fixture(scope="module")
def session_fmus(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path) -> list[Path]:
    """The three FMUs, built once for all pages: each page's copy starts with them, as a checkout does."""
    from softarm.fmus.build import build_fmu, fmu_spec

    pulse = fmu_dir / "TorquePulse.fmu"
    if not pulse.is_file():
        build_fmu(fmu_spec("TorquePulse"), fmu_dir)
    return [plant_fmu, controller_fmu, pulse]


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_example_of_the_page_runs(page: Path, tmp_path: Path, session_fmus: list[Path]) -> None:
    runnable = [b for b in blocks(page) if b.not_run is None]
    checkout = tmp_path / "checkout"
    shutil.copytree(ROOT, checkout, ignore=_COPY_IGNORED, symlinks=True)
    (checkout / "build" / "fmus").mkdir(parents=True)
    for fmu in session_fmus:
        shutil.copy2(fmu, checkout / "build" / "fmus" / fmu.name)
    for block in runnable:
        proc = _run(block, checkout)
        assert proc.returncode == 0, (
            f"{block.where}: exit status {proc.returncode}\n--- code\n{block.code}--- stdout\n"
            f"{proc.stdout[-4000:]}--- stderr\n{proc.stderr[-4000:]}"
        )


@pytest.mark.parametrize("page", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_block_not_run_says_why(page: Path) -> None:
    for block in blocks(page):
        if block.not_run is not None:
            assert block.not_run.strip(), f"{block.where}: `<!-- not run: REASON -->` needs a reason"


def test_the_runner_reads_the_marker_and_console_prompts(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(
        "text\n\n<!-- not run: starts a cluster -->\n```bash\nexit 1\n```\n\n```console\n$ echo hi\nhi\n```\n"
        "\n```python\nprint(1)\n```\n\n```toml\na = 1\n```\n",
        encoding="utf-8",
    )
    found = blocks(page)
    assert [(b.language, b.not_run) for b in found] == [
        ("bash", "starts a cluster"),
        ("console", None),
        ("python", None),
    ]
    assert found[1].code == "echo hi\n" and found[2].code == "print(1)\n"
    assert [b.line for b in found] == [4, 8, 13]
