"""The preflight's validation reports exactly what ``fmpy.validation.validate_fmu`` reports.

It leaves out fmpy's Earley parse of each variable name when every name is a plain dotted identifier
(``orchestrator.preflight._PLAIN_NAME``), a form that the FMI 2.0 structured-name grammar accepts. The
tests compare the two validations on the shipped FMUs, on copies with names outside that form (the
fallback to fmpy) and with other problems, and the subset claim on many generated names against
fmpy's own grammar check.
"""

from __future__ import annotations

import re
import string
import zipfile
from pathlib import Path
from types import SimpleNamespace

import fmpy
import numpy as np
import pytest
from fmpy.validation import _validate_variable_names
from fmpy.validation import validate_fmu as fmpy_validate_fmu
from softarm.orchestrator.preflight import _PLAIN_NAME, validate_fmu


def _rewrite(src: Path, dst: Path, xml_change=None, extra: dict[str, bytes] | None = None) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml" and xml_change is not None:
                data = xml_change(data)
            zout.writestr(info, data)
        for name, data in (extra or {}).items():
            zout.writestr(name, data)
    return dst


def _rename_q1(new: bytes):
    def change(xml: bytes) -> bytes:
        out, n = re.subn(rb'<ScalarVariable name="q1"', b'<ScalarVariable name="' + new + b'"', xml)
        assert n == 1, "the plant's modelDescription changed: adapt this test"
        return out

    return change


def _both(path: Path) -> tuple[list[str], list[str]]:
    md = fmpy.read_model_description(str(path), validate=False)
    return validate_fmu(path, md), list(fmpy_validate_fmu(str(path)))


def test_the_shipped_fmus_validate_as_with_fmpy(fmu_dir: Path, plant_fmu: Path, controller_fmu: Path) -> None:
    for path in sorted(fmu_dir.glob("*.fmu")):
        ours, theirs = _both(path)
        assert ours == theirs == [], path.name


@pytest.mark.parametrize(
    "name",
    [b"1q", b"q 1", b"q1[1]", b"der(q)", b"'quoted name'", b"q..1", b"q.", b"\xc3\xa4q", b"q-1"],
)
def test_names_outside_the_plain_form_go_through_fmpy(tmp_path: Path, plant_fmu: Path, name: bytes) -> None:
    """Legal and illegal structured names alike: the result is fmpy's, problems and their order."""
    path = _rewrite(plant_fmu, tmp_path / "renamed.fmu", _rename_q1(name))
    ours, theirs = _both(path)
    assert ours == theirs


def test_other_problems_are_reported_as_fmpy_reports_them(tmp_path: Path, plant_fmu: Path) -> None:
    dup = _rewrite(plant_fmu, tmp_path / "dup.fmu", _rename_q1(b"q2"))  # a name used twice
    ours, theirs = _both(dup)
    assert ours == theirs and theirs, "fmpy reports the duplicate name"
    slash = _rewrite(plant_fmu, tmp_path / "slash.fmu", extra={"documentation\\x.txt": b"x"})
    ours, theirs = _both(slash)
    assert ours == theirs and theirs, "fmpy reports the backslash"


def test_every_plain_name_passes_fmpy_s_grammar() -> None:
    """The subset claim: generated plain names (and near misses, which must not match) against lark."""
    rng = np.random.default_rng(12)
    first = string.ascii_letters + "_"
    rest = first + string.digits
    names = []
    for _ in range(300):
        parts = [
            rng.choice(list(first)) + "".join(rng.choice(list(rest), size=rng.integers(0, 6)))
            for _ in range(rng.integers(1, 4))
        ]
        names.append(".".join(parts))
    assert all(_PLAIN_NAME.fullmatch(n) for n in names)
    md = SimpleNamespace(
        variableNamingConvention="structured",
        modelVariables=[SimpleNamespace(name=n, sourceline=i) for i, n in enumerate(names)],
    )
    assert _validate_variable_names(md) == []
    for near in ("1a", "a.", ".a", "a b", "a-b", "a[1]", "ä", "a\n", ""):
        assert _PLAIN_NAME.fullmatch(near) is None, near
