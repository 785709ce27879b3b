"""A process instantiates each FMU once for all its samples (:class:`SampleCache`: reset between
samples) and records only what the metrics read; the metrics are those of a fresh run recording
everything, bit for bit (exact equality, NaN equal to NaN: the same computation)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from softarm.orchestrator.study.sweep.description import check_sweep
from softarm.orchestrator.study.sweep.sampling import make_samples
from softarm.orchestrator.study.sweep.task import SampleCache, make_job, metric_record, run_sample

SWEEP = {
    "base": "default",
    "set": {"experiment.stop": 0.4},
    "grid": {"controller.stiffness_source": ["estimate", "measured", "measured_corrected"]},
    "random": {"seed": 3, "samples": 2, "parameters": {"plant.m2": {"relative": 0.2}}},
}


def _same(a: dict[str, float], b: dict[str, float]) -> bool:
    return a.keys() == b.keys() and all(a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])) for k in a)


@pytest.fixture(scope="module")
def sweep(built_fmus: Path):
    spec, system = check_sweep(SWEEP, "test", Path.cwd(), built_fmus)
    return spec, system, make_samples(spec)


def test_a_cache_instantiates_once_and_gives_fresh_numbers(sweep) -> None:
    spec, system, samples = sweep
    job = make_job(system, spec.base, spec.metrics, spec.windows, False)
    cache = SampleCache()
    try:
        kept = [run_sample(job, "t", s.id, spec.expand(s.values), cache=cache) for s in samples]
        assert (cache.pool.created, cache.pool.reused) == (2, 2 * (len(samples) - 1))
    finally:
        cache.close()
    assert [r.instantiated for r in kept] == [2] + [0] * (len(samples) - 1)
    fresh = [run_sample(job, "t", s.id, spec.expand(s.values)) for s in samples]
    assert all(r.status == "ok" for r in kept + fresh)
    for a, b in zip(kept, fresh, strict=True):
        assert _same(a.metrics, b.metrics), a.sample


def test_the_metrics_of_a_recorded_subset_are_those_of_everything_recorded(sweep) -> None:
    spec, system, samples = sweep
    subset = make_job(system, spec.base, spec.metrics, spec.windows, False)
    everything = make_job(system, spec.base, spec.metrics, spec.windows, True)  # keep: all recorded
    assert everything["record"] is None and subset["record"] == list(metric_record(system))
    assert "controller.n_saturated" in subset["record"] and len(subset["record"]) == 22
    for s in samples[:3]:
        a = run_sample(subset, "t", s.id, spec.expand(s.values))
        b = run_sample(everything, "t", s.id, spec.expand(s.values))
        assert a.results is None and b.results["data"].shape[1] > len(subset["record"]) + 1
        assert _same(a.metrics, b.metrics), s.id


def test_no_subset_without_the_outputs_the_metrics_need(sweep, tmp_path) -> None:
    """A controller without the exchange table's outputs: everything recorded as the system says (the
    metrics then say what is missing)."""
    import dataclasses

    _, system, _ = sweep
    other = dataclasses.replace(
        system,
        components=tuple(
            dataclasses.replace(c, rename={"pihat1": "no_such_output"}) if c.name == "controller" else c
            for c in system.components
        ),
    )
    assert metric_record(other) is None
    assert metric_record(dataclasses.replace(system, components=system.components[:1])) is None


def test_the_exchange_table_of_a_sample_is_the_run_s_in_either_layout(sweep) -> None:
    """A sample's exchange table is built column by column (column-major, as its metrics read it):
    the values of the row-major table of the same results, bit for bit."""
    import numpy as np
    from softarm.orchestrator.study.runs import exchange_from_results
    from softarm.orchestrator.study.sweep.task import apply_values
    from softarm.orchestrator.table import Results

    spec, base, samples = sweep
    job = make_job(base, spec.base, spec.metrics, spec.windows, True)
    values = spec.expand(samples[0].values)
    kept = run_sample(job, "t", samples[0].id, values).results
    system = apply_values(base, values)  # the sample's plant: the stiffness column depends on it
    results = Results(tuple(kept["columns"]), (None,) * len(kept["columns"]), kept["data"])
    rows = exchange_from_results(results, system)
    columns = exchange_from_results(results, system, column_major=True)
    assert rows.flags.c_contiguous and columns.flags.f_contiguous
    assert np.array_equal(rows.view(np.int64), columns.view(np.int64))
    assert np.array_equal(kept["exchange"].view(np.int64), rows.view(np.int64))


def test_the_controller_s_parameters_are_made_once_per_set_of_values(sweep) -> None:
    """The controller's parameters are remembered by their values and the start time: the same values
    give the same (frozen) object; any that changes, also one that compares equal but differs in sign
    (``0.0`` and ``-0.0``), gives its own, built from it."""
    import dataclasses

    from softarm.orchestrator.study.runs import controller_parameters
    from softarm.orchestrator.study.sweep.task import apply_values

    _, base, _ = sweep
    measured, again, estimate = (
        apply_values(base, {"controller.stiffness_source": source})
        for source in ("measured", "measured", "estimate")
    )
    assert measured is not again and controller_parameters(measured) is controller_parameters(again)
    assert controller_parameters(measured).stiffness_source == "measured"
    assert controller_parameters(estimate).stiffness_source == "estimate"
    slower = apply_values(base, {"controller.K_s1": 4.0})
    assert controller_parameters(slower).K_s[0] == 4.0 and controller_parameters(base).K_s[0] != 4.0
    for start in (0.0, -0.0):
        system = dataclasses.replace(base, experiment=dataclasses.replace(base.experiment, start=start))
        assert str(controller_parameters(system).t_start) == str(start)
