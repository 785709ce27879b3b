"""The ``fmi`` level's cases judge the same way under FMI 2.0 and FMI 3.0: on the native FMUs of both
versions (the same C models behind two FMI layers), a run compared with another is compared bit for bit.

The cases run in this process on the real FMUs: every FMI call is made, only the outputs a run returns
are replaced by the values under test (the native FMUs refuse a NaN input, and never give -0.0 for 0.0
on demand), so that what is judged is the comparison itself.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType
from typing import Any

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
