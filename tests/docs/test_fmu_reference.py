"""docs/reference/fmus.md is what docs/gen_fmu_reference.py writes from freshly built FMUs."""

from __future__ import annotations

import importlib.util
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

GENERATOR = ROOT / "docs" / "gen_fmu_reference.py"
PAGE = ROOT / "docs" / "reference" / "fmus.md"


def _generator():
    spec = importlib.util.spec_from_file_location("gen_fmu_reference", GENERATOR)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fresh_fmus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference-fmus")
    subprocess.run(
        [sys.executable, "-m", "softarm", "build", "--out", str(out)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    return out


def test_committed_reference_equals_the_freshly_built_fmus(fresh_fmus: Path) -> None:
    page = _generator().reference_page(fresh_fmus)
    assert page == PAGE.read_text(encoding="utf-8"), (
        "docs/reference/fmus.md is out of date: run `python docs/gen_fmu_reference.py`"
    )


def test_every_variable_of_every_fmu_is_a_row(fresh_fmus: Path) -> None:
    import fmpy

    page = PAGE.read_text(encoding="utf-8")
    for name in _generator().FMU_NAMES:
        md = fmpy.read_model_description(str(fresh_fmus / f"{name}.fmu"))
        section = page.split(f"## {name}\n", 1)[1].split("\n## ", 1)[0]
        rows = [line for line in section.splitlines() if line.startswith("| `")]
        assert [row.split("`")[1] for row in rows] == [v.name for v in md.modelVariables]
        for row, var in zip(rows, md.modelVariables, strict=True):
            cells = [c.strip() for c in row.strip("|").split(" | ")]
            assert cells[1:4] == [var.causality, var.variability, var.type]
            assert cells[4] == (var.unit or "")


def test_check_mode_reports_a_stale_page(fresh_fmus: Path, tmp_path: Path) -> None:
    stale = tmp_path / "fmus.md"
    stale.write_text("# FMU reference\n", encoding="utf-8")
    gen = _generator()
    assert gen.main(["--fmu-dir", str(fresh_fmus), "--out", str(stale), "--check"]) == 1
    assert gen.main(["--fmu-dir", str(fresh_fmus), "--out", str(stale)]) == 0
    assert gen.main(["--fmu-dir", str(fresh_fmus), "--out", str(stale), "--check"]) == 0
