"""The default 40 s study with the native plant as a model-exchange component, and fmpy's own
model-exchange simulation of the plant, against the same plant in co-simulation.

Every 40 s run is made once per session (the fixtures below); the tests compare them.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.study.runs import exchange_from_results, load_scenario, read_exchange, verify
from softarm.orchestrator.system import Solver, System, apply_overrides
from softarm.orchestrator.table import Results

pytestmark = pytest.mark.slow

#: the tolerances given to the variable-step methods (the description's rtol, atol)
VARIABLE_STEP = {
    "cvode": Solver("cvode", rtol=1e-10, atol=1e-12),
    "rk45": Solver("rk45", rtol=1e-8, atol=1e-10),
}
#: the issue's bound on the joint angles of a variable-step solver against the CS plant [rad]
Q_BOUND = 1e-6


@pytest.fixture(scope="session")
def study(fmu_dir: Path, native_fmus: dict[str, Path], to_native) -> System:
    """The default study (run A, 40 s) with the native plant and controller."""
    system, _ = load_scenario("default", fmu_dir)
    return to_native(system)


@pytest.fixture(scope="session")
def cs_run(study: System) -> Results:
    """The default study with the plant in co-simulation: the reference of every comparison here."""
    return simulate(study, validate=False)


@pytest.fixture(scope="session")
def me_run(study: System, with_plant) -> Callable[[str, Solver], tuple[Results, float]]:
    """``me_run(key, solver) -> (results, wall time [s])``: the study with the plant integrated by the
    master as model exchange, each one made once per session."""
    made: dict[str, tuple[Results, float]] = {}

    def run(key: str, solver: Solver) -> tuple[Results, float]:
        if key not in made:
            start = time.perf_counter()
            results = simulate(with_plant(study, "model-exchange", solver), validate=False)
            made[key] = (results, time.perf_counter() - start)
        return made[key]

    return run


def _q(results: Results) -> np.ndarray:
    return np.column_stack([results["plant.q1"], results["plant.q2"]])


def test_rk4_gives_the_co_simulation_plants_exchange_table_bit_for_bit(
    study: System, cs_run: Results, me_run
) -> None:
    me, wall = me_run("rk4", Solver("rk4"))  # h_max = 1e-3 s = the step: one RK4 step, as the CS plant
    print(f"\nME rk4: {wall:.2f} s wall (CS plant: {cs_run.wall_time:.2f} s stepping)")
    # the same operations in the same order, the same inputs: identity, so compared exactly
    np.testing.assert_array_equal(exchange_from_results(me, study), exchange_from_results(cs_run, study))
    np.testing.assert_array_equal(me.data, cs_run.data)  # and every recorded column


@pytest.mark.parametrize("key", sorted(VARIABLE_STEP))
def test_variable_step_solvers_follow_the_co_simulation_plant(cs_run: Results, me_run, key: str) -> None:
    me, wall = me_run(key, VARIABLE_STEP[key])
    dq = np.abs(_q(me) - _q(cs_run)).max(axis=0)
    print(f"\nME {key} {VARIABLE_STEP[key]}: max|dq| = {dq} rad, {wall:.2f} s wall")
    assert me.status == "ok" and len(me.data) == len(cs_run.data) == 40001
    # the bound; the difference is the CS plant's RK4 error at 1 ms plus the solver's (its rtol)
    assert dq.max() <= Q_BOUND


def test_scipy_bdf_follows_the_co_simulation_plant_over_5_s(study: System, with_plant) -> None:
    # BDF through solve_ivp restarts each 1 ms step from scratch (about 2.4 s wall per simulated second):
    # 5 s of the study, not 40
    short = apply_overrides(study, ["experiment.stop=5.0"])
    cs = simulate(short, validate=False)
    start = time.perf_counter()
    me = simulate(with_plant(short, "model-exchange", Solver("bdf", rtol=1e-10, atol=1e-12)), validate=False)
    dq = np.abs(_q(me) - _q(cs)).max(axis=0)
    print(f"\nME bdf over 5 s: max|dq| = {dq} rad, {time.perf_counter() - start:.2f} s wall")
    assert dq.max() <= Q_BOUND


def test_the_model_exchange_only_plant_swapped_in_passes_the_acceptance_checks(
    study: System, cs_run: Results, me_plant: Path, native_fmus: dict[str, Path], tmp_path: Path
) -> None:
    """``softarm run --plant PlantME.fmu``: runs A and B with the master's default solver (CVODE,
    rtol 1e-8), AC1-AC10 by ``softarm verify``, AC11 against the CS plant's exchange table."""
    out = tmp_path / "run"
    command = [sys.executable, "-m", "softarm.orchestrator.study.app.cli", "run", "--out", str(out)]
    options = [
        "--plant",
        str(me_plant),
        "--controller",
        str(native_fmus["SoftArmController"]),
        "--no-figures",
    ]
    start = time.perf_counter()
    proc = subprocess.run([*command, *options], capture_output=True, text=True, timeout=900, check=False)
    print(f"\nsoftarm run --plant {me_plant.name}: {time.perf_counter() - start:.1f} s wall (runs A and B)")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    checks = verify(out)
    for c in checks:
        print(f"{c.id} {'PASS' if c.passed else 'FAIL'} {c.values}")
    assert [c.id for c in checks] == [f"AC{i}" for i in range(1, 11)]
    assert all(c.passed for c in checks), [c.id for c in checks if not c.passed]
    # AC11 (docs/model.md, the acceptance checks), its thresholds verbatim: against the exchange table of
    # the CS plant (which meets AC11 against the independent reference, tests/test_spec_reference.py)
    from softarm.controller.parameters import true_pi_new
    from softarm.orchestrator.study.direct import EXCHANGE_COLUMNS

    me = read_exchange(out)
    cs = dict(zip(EXCHANGE_COLUMNS, exchange_from_results(cs_run, study).T, strict=True))

    def worst(names: tuple[str, ...], scale: float | np.ndarray = 1.0) -> float:
        return float(
            max(
                np.abs(me[n] - cs[n]).max() / s
                for n, s in zip(names, np.broadcast_to(scale, len(names)), strict=True)
            )
        )

    dq, dS = worst(("q1", "q2")), worst(("S1", "S2"))
    dP = worst(("P1a", "P1b", "P2a", "P2b"), 1e5)
    dpi = worst(tuple(f"pihat{j}" for j in range(1, 9)), np.asarray(true_pi_new()))
    print(
        f"AC11 vs CS: max|dq| {dq:.3g} rad, |dS| {dS:.3g} N.m/rad, |dP| {dP:.3g} bar, |dpihat|/Pi {dpi:.3g}"
    )
    assert dq <= 5e-5 and dS <= 0.05 and dP <= 0.02 and dpi <= 1e-3


def _plant_parameters(study: System) -> dict[str, float]:
    return {k: float(v) for k, v in study.component("plant").parameters.items()}


def test_fmpys_model_exchange_simulation_of_the_plant_alone_stays_at_rest(native_fmus) -> None:
    from fmpy import simulate_fmu

    names = ["q1", "q2", "q1dot", "q2dot", "der(q1dot)", "der(q2dot)"]
    result = simulate_fmu(
        str(native_fmus["SoftArmPlant"]),
        fmi_type="ModelExchange",
        stop_time=40.0,
        output_interval=1e-3,
        relative_tolerance=1e-10,
        output=names,
    )
    moved = {n: float(np.abs(result[n] - result[n][0]).max()) for n in names[:4]}
    acceleration = max(abs(result["der(q1dot)"][0]), abs(result["der(q2dot)"][0]))
    print(
        f"\nat rest: the largest change of each state over 40 s {moved}; acceleration at t = 0 {acceleration}"
    )
    assert (result["q1"][0], result["q1dot"][0], result["q2dot"][0]) == (0.85, 0.0, 0.0)  # q1_0, at rest
    # the holding pressures balance gravity to rounding: the residual acceleration moves a joint by
    # at most a0 T^2 / 2 over T = 40 s, far below the bound
    assert acceleration * 40.0**2 / 2 < 1e-10
    # the bound: CVODE's absolute tolerance (rtol * nominal = 1e-10) on states that should not move,
    # times 10 for the steps' accumulation
    assert max(moved.values()) <= 1e-9


def test_fmpys_model_exchange_simulation_driven_by_the_studys_pressures_follows_the_cs_plant(
    study: System, cs_run: Results, native_fmus
) -> None:
    from fmpy import simulate_fmu

    pressures = ("P1a", "P1b", "P2a", "P2b")
    t = cs_run.time
    P = np.column_stack([cs_run[f"plant.{n}"] for n in pressures])  # P_k, applied on [t_k, t_k+1)
    # zero-order hold: each t_k twice, with P_k-1 then P_k (fmpy's input event at a repeated time)
    signal = np.zeros(
        2 * len(t) - 1, dtype=[("time", float)] + [(n, float) for n in (*pressures, "tau_ext1", "tau_ext2")]
    )
    signal["time"] = np.repeat(t, 2)[1:]
    for j, n in enumerate(pressures):
        signal[n] = np.repeat(P[:, j], 2)[:-1]
    start = time.perf_counter()
    result = simulate_fmu(
        str(native_fmus["SoftArmPlant"]),
        fmi_type="ModelExchange",
        stop_time=40.0,
        output_interval=1e-3,
        relative_tolerance=1e-10,
        start_values=_plant_parameters(study),
        input=signal,
        output=["q1", "q2"],
    )
    wall = time.perf_counter() - start
    at = np.searchsorted(result["time"], t)  # the first row at each t_k (q is continuous at an input event)
    np.testing.assert_array_equal(result["time"][at], t)
    dq = np.array([np.abs(result[n][at] - cs_run[f"plant.{n}"]).max() for n in ("q1", "q2")])
    print(
        f"\nfmpy ModelExchange (CVODE rtol 1e-10) driven by the study's pressures: max|dq| = {dq} rad, "
        f"{wall:.1f} s"
    )
    assert dq.max() <= Q_BOUND
