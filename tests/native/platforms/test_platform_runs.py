"""Each platform's binary runs the default study's closed loop in a C host compiled for that platform
(Wine for win64, qemu-user for aarch64-linux): the exchange tables equal linux64's and AC1-AC10 pass.

The tolerance of the comparison is docs/model.md's for two implementations: 1e-9 relative per column
(absolute 1e-12 rad in q). Every platform compiles the same C with ``-ffp-contract=off`` (no fused
multiply-add on aarch64), and IEEE 754 double arithmetic rounds the same on all three; what differs is
the C library's ``sin`` and ``cos`` (the only transcendental functions the models call): glibc's on both
Linux platforms, so aarch64-linux is bit for bit linux64 (asserted); mingw-w64's (libmingwex, linked into
the DLL) on win64, which differs in the last bits (measured 2.5e-11 relative at most).
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.interop, pytest.mark.slow]

OTHERS = ("win64", "aarch64-linux")


@pytest.mark.parametrize("platform", OTHERS)
def test_closed_loop_equals_linux64(platform: str, platform_study, same_exchange) -> None:
    reference = platform_study("linux64")
    run = platform_study(platform)
    for tag in ("A", "B"):
        diffs = same_exchange(run.exchange[tag], reference.exchange[tag])  # docs/model.md's 1e-9 / 1e-12
        identical = [
            name
            for j, name in enumerate(_columns())
            if np.array_equal(run.exchange[tag][:, j], reference.exchange[tag][:, j])
        ]
        largest = max(diffs.values())
        print(
            f"{platform} run {tag}: largest difference from linux64 {largest:.3g}; bit for bit: {identical}"
        )
    assert np.ptp(reference.exchange["A"][:, 1]) > 0.5  # the arm moved: the comparison is not of constants


def test_aarch64_is_bit_for_bit_linux64(platform_study) -> None:
    """Same C, the same glibc algorithms, no fused multiply-add (``-ffp-contract=off``): aarch64-linux
    gives linux64's bits. (win64 is compared within the tolerance only: its ``exp``, ``sin``, ``pow``...
    are msvcrt's, under Wine Wine's own, which differ from glibc's in the last bit.)"""
    reference = platform_study("linux64")
    run = platform_study("aarch64-linux")
    for tag in ("A", "B"):
        np.testing.assert_array_equal(run.exchange[tag], reference.exchange[tag], err_msg=f"run {tag}")


def _columns() -> tuple[str, ...]:
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS

    return EXCHANGE_COLUMNS


@pytest.mark.parametrize("platform", ("linux64", *OTHERS))
def test_acceptance_checks_pass_on_the_platform(platform: str, platform_study, fmu_dir) -> None:
    from softarm.orchestrator.study.acceptance import format_results, run_checks
    from softarm.orchestrator.study.runs import controller_parameters, load_scenario

    run = platform_study(platform)
    system, _ = load_scenario("default", fmu_dir)
    results = run_checks(run.exchange["A"], run.exchange["B"], controller_parameters(system))
    assert [r.id for r in results] == [f"AC{i}" for i in range(1, 11)]
    failed = [r for r in results if not r.passed]
    assert not failed, format_results(results)
