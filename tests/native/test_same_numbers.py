"""The native FMUs give the pythonfmu FMUs' numbers: the exchange tables of both kinds of FMU, run
through the same master, agree within 1e-12 rad in q and 1e-9 relative in S, P and pihat (they are in
fact bit for bit equal: the C mirrors plant/ and controller/ operation by operation), and so do the
acceptance verdicts. Shorter stop times than the study's 40 s keep the suite fast; the full default
study is compared once."""

from __future__ import annotations

import numpy as np
import pytest

SCENARIOS = [
    pytest.param("default", ["experiment.stop=3.0"], id="default"),
    pytest.param("constant-stiffness", ["experiment.stop=3.0"], id="constant-stiffness"),
    pytest.param(
        "default", ["experiment.stop=3.0", "controller.stiffness_source=estimate"], id="source-estimate"
    ),
    pytest.param(
        "default", ["experiment.stop=3.0", "controller.stiffness_source=measured"], id="source-measured"
    ),
    pytest.param(
        "default",
        ["experiment.stop=3.0", "experiment.algorithm=jacobi", "controller.delay_compensation=model"],
        id="jacobi-model",
    ),
    pytest.param(
        "default",
        ["experiment.stop=3.0", "experiment.algorithm=jacobi", "controller.delay_compensation=euler"],
        id="jacobi-euler",
    ),
    # the disturbance study with its pulses moved into the first seconds
    pytest.param(
        "disturbance", ["experiment.stop=2.0", "pulse.start=1.0", "pulse.duration=0.05"], id="disturbance"
    ),
]


@pytest.mark.parametrize(("scenario", "overrides"), SCENARIOS)
def test_exchange_tables_agree(run_both, same_exchange, scenario: str, overrides: list[str]) -> None:
    from softarm.orchestrator.study.runs import exchange_from_results

    system, python, native = run_both(scenario, overrides)
    assert python.error is None and native.error is None
    diffs = same_exchange(exchange_from_results(python, system), exchange_from_results(native, system))
    print(f"{scenario} {overrides}: max difference per column (q absolute, others relative):", diffs)
    # every recorded variable, not only the exchange columns (counters, nu, S_hat, tau)
    assert python.columns == native.columns
    for name in python.columns:
        a, b = np.asarray(python[name], float), np.asarray(native[name], float)
        # 1e-9 relative (the SPEC's bound for S, P, pihat) on every other variable too
        assert np.allclose(a, b, rtol=1e-9, atol=1e-300, equal_nan=True), name


def test_fifty_random_parameter_sets_of_the_robustness_sweep_agree(
    fmu_dir, native_fmus, to_native, same_exchange
) -> None:
    from softarm.orchestrator.master import simulate
    from softarm.orchestrator.study.runs import exchange_from_results
    from softarm.orchestrator.study.sweep.description import load_sweep
    from softarm.orchestrator.study.sweep.sampling import make_samples
    from softarm.orchestrator.study.sweep.task import apply_values
    from softarm.orchestrator.system import apply_overrides

    spec, base = load_sweep("robustness", fmu_dir)
    samples = make_samples(spec)
    chosen = samples[:: max(1, len(samples) // 50)][:50]  # spread over the grid (all stiffness sources)
    assert len(chosen) == 50
    worst: dict[str, float] = {}
    for sample in chosen:
        system = apply_overrides(apply_values(base, sample.values), ["experiment.stop=0.3"])
        python = simulate(system, validate=False, raise_on_error=False)
        native = simulate(to_native(system), validate=False, raise_on_error=False)
        assert (python.error is None) == (native.error is None), sample
        diffs = same_exchange(exchange_from_results(python, system), exchange_from_results(native, system))
        worst = {name: max(worst.get(name, 0.0), d) for name, d in diffs.items()}
    print("50 parameter sets: max difference per column (q absolute, others relative):", worst)


def test_the_default_study_of_40_s_has_the_same_table_and_verdicts(run_both, same_exchange) -> None:
    from softarm.orchestrator.study.metrics import evaluate
    from softarm.orchestrator.study.runs import controller_parameters, exchange_from_results

    system, python_a, native_a = run_both("default", [])
    system_b, python_b, native_b = run_both("constant-stiffness", [])
    tables = {}
    for kind, a, b in (("python", python_a, python_b), ("native", native_a, native_b)):
        tables[kind] = (exchange_from_results(a, system), exchange_from_results(b, system_b))
    diffs = same_exchange(tables["python"][0], tables["native"][0])
    same_exchange(tables["python"][1], tables["native"][1])
    print("max difference per column (q absolute, others relative):", diffs)
    verdicts = {}
    for kind, a in (("python", python_a), ("native", native_a)):
        counters = (float(a["controller.n_nu_clamped"][-1]), float(a["controller.n_saturated"][-1]))
        checks = evaluate(*tables[kind], params=controller_parameters(system), counters=counters).checks
        verdicts[kind] = [(c.id, c.passed, c.values) for c in checks]
    assert verdicts["python"] == verdicts["native"]
    assert len(verdicts["python"]) == 10
