"""The ``fmi`` level's cases judge the same way under FMI 2.0 and FMI 3.0, on the native FMUs of both
versions (the same C models behind two FMI layers): a run compared with another is compared bit for bit,
and a case stopped by an unexpected error is one FAIL naming it, never a traceback.

The comparisons are played in this process on the real FMUs: every FMI call is made, only the outputs a
run returns are replaced by the values under test (the native FMUs refuse a NaN input, and never give
-0.0 for 0.0 on demand), so that what is judged is the comparison itself.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from types import ModuleType
from typing import Any
from xml.etree import ElementTree as ET

import pytest
from softarm.orchestrator.archive import unpack
from softarm.orchestrator.study.qualify import fmi3_cases, fmi_cases

VERSIONS = ("2.0", "3.0")
STEPS = 3  # per run: the FMU really steps, the outputs are the fed ones


def _module(version: str) -> ModuleType:
    return fmi3_cases if version == "3.0" else fmi_cases


@pytest.fixture(scope="module")
def unpacked(
    native_fmus: dict[str, Path], native3_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[tuple[str, str], tuple[Path, Path]]:
    """``(version, model) -> (FMU, its unpacked copy)`` of the native plant and controller."""
    folder = tmp_path_factory.mktemp("unpacked")
    found = {}
    for version, fmus in (("2.0", native_fmus), ("3.0", native3_fmus)):
        for model in ("SoftArmPlant", "SoftArmController"):
            found[version, model] = (fmus[model], unpack(fmus[model], folder / f"{model}{version}"))
    return found


def _fed_host(version: str, fmu: Path, copy: Path, traces: list[list[float]]) -> Any:
    """The version's own host of ``fmu``, each of whose runs steps the FMU and returns the next of
    ``traces`` (the last one again once they run out)."""

    class Fed(_module(version)._Host):
        def run(self, slave: Any, steps: int, first: int = 0, **kwargs: Any) -> list[float]:
            super().run(slave, steps, first, **kwargs)
            return list(traces.pop(0) if len(traces) > 1 else traces[0])

    return Fed(str(fmu), {"step": 1e-3, "unpacked": str(copy)})


def _verdict(version: str, model: str, case: str, traces: list[list[float]], unpacked) -> dict[str, str]:
    fmu, copy = unpacked[version, model]
    host = _fed_host(version, fmu, copy, [list(t) for t in traces])
    return _module(version).CASES[case](host, {"steps": STEPS})


# the runs a case compares come second and later: the first run of fmu-state only reaches the state
SIGN_OF_ZERO = [[1.0, 0.0], [1.0, -0.0]]  # == holds, the bits differ
SAME_NAN = [[1.0, math.nan], [1.0, math.nan]]  # == fails, the bits are equal
FED = {"reset": lambda t: t, "fmu-state": lambda t: [t[0], t[0], *t[1:]]}


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", list(FED))
def test_a_run_differing_only_in_the_sign_of_zero_differs(unpacked, version: str, case: str) -> None:
    result = _verdict(version, "SoftArmPlant", case, FED[case](SIGN_OF_ZERO), unpacked)
    assert (result["verdict"], result["value"]) == ("FAIL", "outputs differ"), result


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("case", list(FED))
def test_a_run_repeating_the_same_nan_is_the_same(unpacked, version: str, case: str) -> None:
    result = _verdict(version, "SoftArmPlant", case, FED[case](SAME_NAN), unpacked)
    assert (result["verdict"], result["value"]) == ("PASS", "identical"), result


def test_fmi3s_event_mode_run_is_compared_bit_for_bit_too(unpacked) -> None:
    # the controller's clocked run in Event Mode is the first run, its plain run the second (a NaN would
    # fail the case before the comparison: its outputs must be finite)
    result = _verdict("3.0", "SoftArmController", "event-mode", SIGN_OF_ZERO, unpacked)
    assert (result["verdict"], result["value"]) == ("FAIL", "outputs differ"), result


@pytest.mark.parametrize("version", VERSIONS)
def test_both_hosts_compare_through_the_one_bit_for_bit_comparison(version: str) -> None:
    assert _module(version)._Host.same is fmi_cases.Host.same
    # the comparison itself: the bits of the doubles
    assert fmi_cases._same([math.nan, 0.0], [math.nan, 0.0])
    assert not fmi_cases._same([0.0], [-0.0])
    assert not fmi_cases._same([0.0], [0.0, 0.0])


# ------------------------------------------------------------------------------ unexpected errors
def _foreign(fmu: Path, out: Path) -> Path:
    """A copy of ``fmu`` whose description names another GUID (instantiation token): the binary
    refuses to instantiate (NULL), on which fmpy raises a plain ``Exception``, not a status error."""
    key = "instantiationToken" if "Native3" in fmu.stem else "guid"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                assert root.get(key), f"{fmu.name} has no {key}"
                root.set(key, "{not-this-fmu}")
                data = ET.tostring(root, encoding="utf-8", xml_declaration=True)
            dst.writestr(info, data)
    return out


@pytest.fixture(scope="module")
def foreign(unpacked, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``version -> the native plant whose description names another GUID``."""
    folder = tmp_path_factory.mktemp("foreign")
    return {v: _foreign(unpacked[v, "SoftArmPlant"][0], folder / f"Plant{v[0]}.fmu") for v in VERSIONS}


#: what each version's fmpy says when the binary gives no instance
NO_INSTANCE = {"2.0": "Failed to instantiate model", "3.0": "Failed to instantiate FMU"}


@pytest.mark.parametrize("version", VERSIONS)
def test_a_case_stopped_by_an_unexpected_error_prints_one_fail_verdict(
    foreign: dict[str, Path], tmp_path: Path, version: str
) -> None:
    fmu = foreign[version]
    config = {"steps": STEPS, "step": 1e-3, "unpacked": str(unpack(fmu, tmp_path / "unpacked"))}
    module = _module(version).__name__
    done = subprocess.run(
        [sys.executable, "-m", module, "reset", str(fmu), json.dumps(config)],
        capture_output=True,
        text=True,
        timeout=120,  # s: against a hang only; the case ends at its first call
    )
    assert done.returncode == 0 and "Traceback" not in done.stdout + done.stderr, done
    lines = [line for line in done.stdout.splitlines() if not line.startswith("call ")]
    assert len(lines) == 1, done.stdout  # the verdict, and nothing else
    result = json.loads(lines[0])
    assert (result["verdict"], result["value"]) == ("FAIL", "Exception"), result
    assert result["why"] == f"the case stopped: Exception: {NO_INSTANCE[version]}", result
    assert any("does not match" in line for line in result["log"]), result  # the FMU's own reason


@pytest.mark.parametrize("version", VERSIONS)
def test_softarm_qualify_reports_the_unexpected_error_in_each_case(
    foreign: dict[str, Path], fmu_dir: Path, tmp_path: Path, version: str
) -> None:
    from softarm.orchestrator.study.qualify import qualify

    report = tmp_path / "report"
    result = qualify(foreign[version], "plant", report, only=["fmi"], fmu_dir=fmu_dir)
    cases = [c for c in result.checks if c.level == "fmi" and c.verdict != "N/A"]
    assert len(cases) >= 10, result.checks
    why = f"the case stopped: Exception: {NO_INSTANCE[version]}"
    for c in cases:
        assert c.verdict == "FAIL" and c.value == "Exception" and c.why.endswith(why), c
    for name in ("report.json", "report.html", "junit.xml"):
        assert "Traceback" not in (report / name).read_text(encoding="utf-8"), name
