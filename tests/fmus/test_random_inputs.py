"""Finite outputs or an error: random finite and non-finite inputs into each built FMU's doStep.

A fixed seed, a few hundred draws per FMU, each from a saved good FMU state. Every doStep either
returns fmi2OK with every output finite and inside its documented range (README signal tables), or a
failure status (fmi2Discard for a failed step, fmi2Error for a refused call) with an error message
logged; never fmi2Fatal, never a NaN with status OK, never a crash (the test process would die).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from softarm.plant.parameters import ArmParameters

DRAWS = 300
H = 1e-3
FMI_ERROR = 3
P_MAX = ArmParameters().P_max


def draw(rng: np.random.Generator, nominal: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Inputs near ``nominal`` (half of the draws), anywhere in the doubles, or NaN/inf/huge entries."""
    x = nominal + scale * rng.normal(size=nominal.size) * 0.1
    kind = rng.integers(4)
    if kind == 1:  # any magnitude, any sign, in some entries
        mask = rng.random(nominal.size) < 0.5
        x[mask] = rng.choice([-1.0, 1.0], mask.sum()) * 10.0 ** rng.uniform(-310, 308, mask.sum())
    elif kind == 2:  # non-finite and extreme entries
        mask = rng.random(nominal.size) < 0.4
        x[mask] = rng.choice([math.nan, math.inf, -math.inf, 1e300, -1e300, 5e-324], mask.sum())
    return x


def step_once(fmu, t: float) -> tuple[int, list[str]]:
    before = len(fmu.log)
    try:
        fmu.slave.doStep(t, H)
        status = 0
    except FMICallException as exc:
        status = exc.status
    return status, [m for s, _, m in fmu.log[before:] if s == FMI_ERROR]


def run_draws(fmu, inputs: tuple[str, ...], nominal, scale, check_ok, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    fmu.initialize()
    fmu.slave.doStep(0.0, H)  # one good step: a state in step complete (fmpy raises otherwise)
    good = fmu.slave.getFMUstate()
    vrs = [fmu.vr[n] for n in inputs]
    counts = {"ok": 0, "failed": 0}
    for _ in range(DRAWS):
        fmu.slave.setFMUstate(good)
        values = draw(rng, np.asarray(nominal, float), np.asarray(scale, float))
        fmu.slave.setReal(vrs, [float(v) for v in values])
        status, errors = step_once(fmu, H)
        assert status in (0, 2, 3), (status, values, errors)  # never fatal
        if status == 0:
            counts["ok"] += 1
            check_ok(values)
        else:
            counts["failed"] += 1
            assert errors and all(m.strip() for m in errors), (values, errors)  # one message at least
    fmu.slave.setFMUstate(good)
    fmu.slave.freeFMUstate(good)
    return counts


def test_plant_outputs_are_finite_and_in_range_or_the_step_fails(plant_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(plant_fmu)
    arm = ArmParameters()
    ranges = [(m.q_off, m.q_off + (m.lmax - m.lmin) / m.R) for m in arm.muscles]
    outputs = ("q1", "q2", "q1dot", "q2dot", "S1", "S2", "tau1", "tau2")

    def check_ok(values) -> None:
        out = dict(zip(outputs, fmu.get(*outputs), strict=True))
        assert all(math.isfinite(v) for v in out.values()), (values, out)
        for (lo, hi), q in zip(ranges, (out["q1"], out["q2"]), strict=True):
            assert lo <= q <= hi, (values, out)  # the joint range (muscle lengths in [lmin, lmax])
        assert out["S1"] >= 0.0 and out["S2"] >= 0.0, (values, out)  # pressures clipped into [0, P_max]

    counts = run_draws(
        fmu,
        ("P1a", "P1b", "P2a", "P2b", "tau_ext1", "tau_ext2"),
        [2e5, 2e5, 2e5, 2e5, 0.0, 0.0],
        [P_MAX, P_MAX, P_MAX, P_MAX, 1.0, 1.0],
        check_ok,
        seed=9,
    )
    # the draws exercise both outcomes (the test could not pass with every step refused or every accepted)
    assert counts["ok"] > 50 and counts["failed"] > 50, counts


def test_controller_pressures_stay_in_range_or_the_step_fails(controller_fmu: Path, open_fmu) -> None:
    fmu = open_fmu(controller_fmu)
    outputs = ("P1a", "P1b", "P2a", "P2b", "nu1", "nu2", "S1hat", "S2hat", "q1d", "q2d", "Sd1", "Sd2")
    outputs += tuple(f"pihat{j}" for j in range(1, 9))

    def check_ok(values) -> None:
        out = dict(zip(outputs, fmu.get(*outputs), strict=True))
        assert all(math.isfinite(v) for v in out.values()), (values, out)
        for name in ("P1a", "P1b", "P2a", "P2b"):
            assert 0.0 <= out[name] <= P_MAX, (name, values, out)  # the documented pressure range
        counters = fmu.slave.getInteger([fmu.vr["n_nu_clamped"], fmu.vr["n_saturated"]])
        assert min(counters) >= 0

    q0 = [0.85, 1.34, 1.26, 0.99, 10.0, 10.0]
    counts = run_draws(
        fmu,
        ("q1", "q2", "q1dot", "q2dot", "S1", "S2"),
        q0,
        [0.3, 0.3, 3.0, 3.0, 10.0, 10.0],
        check_ok,
        seed=99,
    )
    assert counts["ok"] > 50 and counts["failed"] > 50, counts


@pytest.mark.parametrize("value", [1e300, -1e300, math.nan, math.inf])
def test_controller_with_an_absurd_velocity_is_refused_naming_the_input(
    controller_fmu: Path, open_fmu, value: float
) -> None:
    fmu = open_fmu(controller_fmu)
    fmu.initialize()
    fmu.set(q1dot=value)
    status, errors = step_once(fmu, 0.0)
    assert status == 2, (status, errors)  # a failed step: fmi2Discard on both binaries
    assert len(errors) == 1 and "controller input q1dot" in errors[0], errors
    assert all(math.isfinite(v) for v in fmu.get("P1a", "P1b", "P2a", "P2b", "nu1", "nu2"))
