"""The wired system in libcosim and Ecos, set up through each tool's API and from our exported SSP.

Both hosts are Jacobi masters (every doStep on the values exchanged after the previous step, one
sample of loop delay), so each is compared with our own master in Jacobi mode on the same scenario, with the
controller's ``delay_compensation = "model"`` (what :func:`orchestrator.study.ssp.export_ssp` writes for such
hosts). The 40 s runs A (default scenario) and B (constant stiffness) of each host set up through its
API must pass AC1-AC10; the runs from the SSP are compared with the master over :data:`SSP_STEPS`.

Every host run is a ``host_runner.py`` subprocess (a host failure cannot abort the test session); all
of them are started together and run in parallel with our master.
"""

from __future__ import annotations

import numpy as np
import pytest
from softarm.orchestrator.master import simulate
from softarm.orchestrator.results import Results
from softarm.orchestrator.study.acceptance import format_results, run_checks
from softarm.orchestrator.study.runs import controller_parameters, exchange_from_results
from softarm.orchestrator.study.ssp import export_ssp

pytestmark = pytest.mark.interop

FULL_STEPS = 40000  # 40 s at 1 ms: the acceptance runs
SSP_STEPS = 5000  # 5 s at 1 ms: the runs from the SSP, compared with the master only
JACOBI = ("experiment.algorithm=jacobi", "controller.delay_compensation=model")
STATE = ("plant.q1", "plant.q2", "plant.q1dot", "plant.q2dot")
PRESSURES = tuple(f"controller.{n}" for n in ("P1a", "P1b", "P2a", "P2b"))
CONTROLLER = (*PRESSURES, *(f"controller.{n}" for n in ("q1d", "q2d", "Sd1", "Sd2")))
PIHAT = tuple(f"controller.pihat{j}" for j in range(1, 9))
RUNS = ("libcosim-api", "ecos-api", "libcosim-ssp", "ecos-ssp")

# Tolerances against our master (Jacobi). All three run the same FMU code in the same order on the same
# values; the only difference is the time base: libcosim keeps time in integer nanoseconds and passes
# doStep the difference of two double time points, e.g. h = 0.0010000000000012221 s at t = 8.001 s, so
# its RK4 steps differ by ~1e-16 relative. Measured over 40 s: Ecos 0 (bit-identical: tested with exact
# equality), libcosim 4.8e-14 rad and 2.6e-14 relative in P and pihat. libcosim's bound, 1e-13 (README
# "Other FMI hosts"), is twice the measured value, so a libm or numpy change in the last bits does not
# fail it, and 9 orders of magnitude below AC7's 1e-4 rad: a different coupling, a shifted sample or a
# changed integration fails it by far.
LIBCOSIM_Q_ATOL = 1e-13  # rad and rad/s
LIBCOSIM_RTOL = 1e-13  # pressures [Pa, ~1e5] and pihat, relative
# the delay compensation (docs/model.md), one-sample delay with delay_compensation = model (joint 1, joint 2),
# as printed there
S10_1A_MODEL = {
    "AC1": ((0.099, 0.132), {"abs": 6e-4}),
    "AC3": ((0.92, 0.54), {"abs": 6e-3}),  # mrad
    "AC7": ((4.3e-6, 18e-6), {"rel": 0.05}),  # rad, 2 significant digits
}
LIBCOSIM_JITTERED_STEP = 0.0010000000000012221  # the h libcosim passes at t = 8.001 s (1 ms nominal)


def as_results(samples: dict[str, np.ndarray], n_steps: int, h: float) -> Results:
    """Host samples (sample k = after k steps) as a Results table with row k at t_k = k h."""
    names = sorted(samples)
    data = np.column_stack([np.arange(n_steps + 1) * h, *(samples[n][: n_steps + 1] for n in names)])
    return Results(("time", *names), ("s", *(None for _ in names)), data)


def test_plant_outputs_are_valid_in_initialization_mode(plant_init_mode_outputs) -> None:
    # libcosim and Ecos read the plant's outputs in initialization mode (its InitialUnknowns) and pass
    # them to the controller before its exitInitializationMode; with q = 0 the controller's sample-0
    # preview divides by zero, libcosim stops, Ecos ignores the error and runs the controller frozen
    got, start = plant_init_mode_outputs
    assert got == start, f"plant outputs in initialization mode {got}, expected the initial state {start}"


def test_plant_takes_one_substep_for_a_host_rounded_step(instance_factory, plant_info) -> None:
    # a host that passes h as a difference of double time points gives 1 ms +- a few ulp(t); the plant
    # must integrate that with one RK4 step like 1 ms, not split it in two (then the state differs by
    # ~1e-12, with one step by ~5e-15: the 1e-13 bound separates the two by > 10x either way)
    t0 = 8.001
    states = []
    for name, h in (("nominal", 1e-3), ("rounded", LIBCOSIM_JITTERED_STEP)):
        plant = instance_factory(plant_info, name)
        plant.slave.setupExperiment(startTime=t0)
        plant.slave.enterInitializationMode()
        plant.slave.setReal(plant.vrs(("P1a", "P1b", "P2a", "P2b")), [93904.2, 54389.8, 56640.7, 34035.6])
        plant.slave.exitInitializationMode()
        plant.slave.doStep(currentCommunicationPoint=t0, communicationStepSize=h)
        states.append(np.array(plant.slave.getReal(plant.vrs(("q1", "q2", "q1dot", "q2dot")))))
    assert np.max(np.abs(states[0] - states[1])) < 1e-13, states[0] - states[1]


@pytest.fixture(scope="module")
def study(scenario, ecos_ready, host_jobs, make_host_request, tmp_path_factory, plant_init_mode_outputs):
    """Start every host run, run our master meanwhile, collect everything."""
    got, start = plant_init_mode_outputs
    if got != start:  # fail in a second, not after a minute of host runs (see the test above)
        pytest.fail(f"the plant's outputs in initialization mode are {got}, not its initial state {start}")
    work = tmp_path_factory.mktemp("study")
    system_a = scenario("default", *JACOBI)
    system_b = scenario("constant-stiffness", *JACOBI)
    # what `softarm export-ssp default OUT.ssp` writes: the Gauss-Seidel scenario, adapted for Jacobi hosts
    ssp = export_ssp(scenario("default"), work / "default.ssp")
    for host in ("libcosim", "ecos"):
        for tag, system in (("A", system_a), ("B", system_b)):
            name = f"{host}-api-{tag}"
            host_jobs.start(name, make_host_request(host, system, FULL_STEPS, work / f"{name}.npz"))
        name = f"{host}-ssp-A"
        host_jobs.start(name, make_host_request(host, system_a, SSP_STEPS, work / f"{name}.npz", ssp=ssp))
    master = simulate(system_a)
    runs = {name: host_jobs.result(name) for name in list(host_jobs.jobs)}
    return {"master": master, "runs": runs, "system_a": system_a, "system_b": system_b}


@pytest.mark.parametrize("run", RUNS)
def test_host_equals_our_jacobi_master(study, run) -> None:
    host = study["runs"][f"{run}-A"]
    master = study["master"]
    n = host.n_steps + 1
    # sample k (after k host steps) and master row k are both the outputs at t_k
    if run.startswith("ecos"):
        for c in (*STATE, *CONTROLLER, *PIHAT):
            np.testing.assert_array_equal(host[c], master[c][:n], err_msg=f"{run}: {c}")
        return
    q_err = max(float(np.max(np.abs(host[c] - master[c][:n]))) for c in STATE)
    assert q_err <= LIBCOSIM_Q_ATOL, f"{run}: max |q - q_master| = {q_err:.3g}"
    for c in (*CONTROLLER, *PIHAT):
        np.testing.assert_allclose(host[c], master[c][:n], rtol=LIBCOSIM_RTOL, atol=0, err_msg=f"{run}: {c}")


@pytest.mark.parametrize("host", ("libcosim", "ecos"))
def test_hosts_sample_inputs_as_documented(study, host) -> None:
    run = study["runs"][f"{host}-api-A"]
    plant_p = np.column_stack([run[f"plant.{n}"] for n in ("P1a", "P1b", "P2a", "P2b")])
    ctrl_p = np.column_stack([run[c] for c in PRESSURES])
    if host == "libcosim":
        # its observer samples before the transfer: the plant's inputs at sample k+1 are those applied on
        # [t_k, t_k+1), i.e. the controller's outputs at sample k; at sample 0 they are what libcosim
        # transferred in initialization mode: the controller's initial output (its sample-0 result)
        np.testing.assert_array_equal(plant_p[1:], ctrl_p[:-1])
        np.testing.assert_array_equal(plant_p[0], ctrl_p[0])
    else:
        # Ecos shows after a step the inputs the plant holds on the next one: the controller's outputs now
        np.testing.assert_array_equal(plant_p, ctrl_p)
    # valid controller outputs right after initialisation: the plant's first interval is not a 0 Pa kick
    assert np.all(ctrl_p[0] > 1e4)


@pytest.mark.slow
@pytest.mark.parametrize("host", ("libcosim", "ecos"))
def test_acceptance_checks_pass_in_host(study, host) -> None:
    exchange = {}
    for tag, system in (("A", study["system_a"]), ("B", study["system_b"])):
        run = study["runs"][f"{host}-api-{tag}"]
        exchange[tag] = exchange_from_results(as_results(run.samples, run.n_steps, 1e-3), system)
    results = run_checks(exchange["A"], exchange["B"], controller_parameters(study["system_a"]))
    failed = [r for r in results if not r.passed]
    assert not failed, format_results(results)
    by_id = {r.id: r for r in results}
    for ac, (expected, tol) in S10_1A_MODEL.items():
        assert by_id[ac].values == pytest.approx(expected, **tol), format_results([by_id[ac]])
