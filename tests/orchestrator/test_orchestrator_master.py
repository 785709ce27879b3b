"""The master's stepping semantics, recording and failure handling, with in-process fakes."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest
from softarm.orchestrator.errors import SimulationError, SimulationInterruptedError
from softarm.orchestrator.master import simulate
from softarm.orchestrator.slaves import FunctionSlave, LogMessage
from softarm.orchestrator.system import system_from_dict


def test_gauss_seidel_derives_controller_first_and_has_no_delay(loop):
    # plant listed first, but it has no direct feedthrough: the derived order is [controller, plant].
    # Each step the controller sees x_k and the plant integrates with y_k = -x_k: x_{k+1} = x_k / 2
    # with h = 0.5, so x_k = 2**-k exactly (dyadic, exact equality is the right tolerance).
    system, slaves = loop()
    res = simulate(system, slaves)
    k = np.arange(9)
    x = 2.0**-k
    assert [c for c, _ in slaves["controller"].calls[:1]] == ["setup"]
    np.testing.assert_array_equal(res["plant.x"], x)
    np.testing.assert_array_equal(res["controller.x"], x)  # inputs: value applied over [t_k, t_k+1)
    np.testing.assert_array_equal(res["controller.y"], -x)  # computed at t_k from x_k (final row: stepped)
    np.testing.assert_array_equal(res["plant.u"], -x)  # P_k applied over [t_k, t_k+1)
    assert res.status == "ok" and res.time_reached == 4.0  # 0 + 8 * 0.5, exact


def test_jacobi_uses_the_previous_outputs(loop):
    # Jacobi: over [t_k, t_k+1) the plant gets the controller output read at t_k, i.e. computed in the
    # step before from x_{k-1}: x_{k+1} = x_k - h x_{k-1}, with the controller's initial output -x_0.
    system, slaves = loop("jacobi")
    res = simulate(system, slaves)
    x, y = [1.0], [-1.0]
    for _ in range(8):
        x.append(x[-1] + 0.5 * y[-1])
        y.append(-x[-2])
    np.testing.assert_array_equal(res["plant.x"], x)  # dyadic values: exact
    np.testing.assert_array_equal(res["controller.y"], y)
    np.testing.assert_array_equal(res["plant.u"], y)
    np.testing.assert_array_equal(res["controller.x"], x)


def _counter_and_echo(algorithm: str) -> tuple[list[float], list[float]]:
    """Counter (n += 1 per step) listed and forced first; echo stores the input it sees in each doStep."""
    seen: list[float] = []
    n = {"n": 0.0}

    def count(t: float, h: float, _: Mapping[str, float]) -> dict[str, float]:
        n["n"] += 1.0
        return {"n": n["n"]}

    def echo(t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        seen.append(inputs["n"])
        return {"seen": inputs["n"]}

    system = system_from_dict(
        {
            "experiment": {"stop": 5.0, "step": 1.0, "algorithm": algorithm, "order": ["counter", "echo"]},
            "components": {"counter": {}, "echo": {}},
            "connections": ["counter.n -> echo.n"],
        }
    )
    slaves = {
        "counter": FunctionSlave("counter", outputs={"n": 0.0}, step=count, feedthrough=False),
        "echo": FunctionSlave("echo", outputs={"seen": -1.0}, inputs={"n": 0.0}, step=echo),
    }
    res = simulate(system, slaves)
    return seen, list(res["counter.n"])


def test_gauss_seidel_sees_this_steps_upstream_outputs_jacobi_the_previous():
    # small integers: exact
    seen_gs, _ = _counter_and_echo("gauss-seidel")
    seen_j, counter_j = _counter_and_echo("jacobi")
    assert seen_gs[:5] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert seen_j == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert counter_j == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # Jacobi rows: outputs at t_k


def test_explicit_order_moore_first_records_what_consumer_used(make_system, make_integrator, make_negator):
    # order [plant, controller]: the plant feeds a later instance, so it is recorded after its doStep;
    # in every row a connected input equals its source output (exact: dyadic values).
    system = make_system(order=["plant", "controller"])
    res = simulate(system, {"plant": make_integrator(), "controller": make_negator()})
    x = 2.0 ** -np.arange(10)
    np.testing.assert_array_equal(res["plant.x"][:8], x[1:9])
    np.testing.assert_array_equal(res["controller.x"], res["plant.x"])
    np.testing.assert_array_equal(res["plant.u"], res["controller.y"])


def test_final_row_hold_repeats_the_last_controller_output(loop):
    system, slaves = loop(final_row="hold")
    res = simulate(system, slaves)
    x = 2.0 ** -np.arange(9)
    np.testing.assert_array_equal(res["plant.x"], x)  # exact (dyadic)
    np.testing.assert_array_equal(res["controller.y"], [*(-x[:8]), -x[7]])
    assert [c for c in slaves["controller"].calls if c[0] == "do_step"][-1] == ("do_step", 3.5)


def test_final_row_step_steps_only_after_step_instances_once_more(loop):
    system, slaves = loop()
    simulate(system, slaves)
    steps = lambda name: [t for c, t in slaves[name].calls if c == "do_step"]  # noqa: E731
    assert steps("plant") == [0.5 * k for k in range(8)]  # exact: k * 0.5
    assert steps("controller") == [0.5 * k for k in range(9)]  # one extra step at t_N


def test_time_grid_is_exact_and_do_step_gets_grid_points(make_system, make_integrator, make_negator):
    # t_k = t0 + k h from an integer k: compared exactly with the same float expression (no drift).
    t0, h, n = 0.1, 1e-3, 1000
    system = make_system(start=t0, stop=t0 + n * h, step=h)
    slaves = {"plant": make_integrator(), "controller": make_negator()}
    res = simulate(system, slaves)
    assert len(res) == n + 1
    assert np.all(res.time == t0 + np.arange(n + 1) * h)
    plant_steps = np.array([t for c, t in slaves["plant"].calls if c == "do_step"])
    assert np.all(plant_steps == t0 + np.arange(n) * h)


def test_step_that_does_not_divide_the_interval_is_refused(make_system, make_integrator, make_negator):
    from softarm.orchestrator.errors import SystemDescriptionError

    with pytest.raises(SystemDescriptionError, match=r"experiment.step = 0.3 does not divide"):
        make_system(stop=1.0, step=0.3)


def test_record_every_keeps_start_and_final_time(make_system, make_integrator, make_negator):
    system = make_system(stop=5.0, step=0.5, record_every=3)  # N = 10: rows at k = 0, 3, 6, 9, 10
    res = simulate(system, {"plant": make_integrator(), "controller": make_negator()})
    np.testing.assert_array_equal(res.time, [0.0, 1.5, 3.0, 4.5, 5.0])  # exact: k * 0.5
    np.testing.assert_array_equal(res["plant.x"], 2.0 ** -np.array([0, 3, 6, 9, 10]))


def test_record_selection_and_units(make_system, make_integrator, make_negator):
    system = system_from_dict(
        {
            "experiment": {"stop": 1.0, "step": 0.5},
            "components": {"plant": {}, "controller": {}},
            "connections": ["plant.x -> controller.x", "controller.y -> plant.u"],
            "record": {"variables": ["controller.*", "plant.x"]},
        }
    )
    res = simulate(system, {"plant": make_integrator(), "controller": make_negator()})
    assert res.columns == ("time", "controller.x", "controller.y", "plant.x")
    assert res.units == ("s", "m", "m/s", "m")


def _failing(slave: FunctionSlave, at: float, exc: BaseException) -> FunctionSlave:

    def step(t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        if t >= at:
            slave.log.append(LogMessage("controller", "ERROR", "logStatusError", "gain table exhausted"))
            raise exc
        return {"y": -inputs["x"]}

    slave._step_fn = step
    return slave


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_slave_exception_stops_run_and_keeps_rows(algorithm, make_system, make_integrator, make_negator):
    system = make_system(algorithm)
    slaves = {"plant": make_integrator(), "controller": _failing(make_negator(), 2.0, ValueError("boom"))}
    with pytest.raises(SimulationError) as info:
        simulate(system, slaves)
    err = info.value
    assert err.instance == "controller" and err.call == "doStep"
    assert err.time == 2.0  # t_4 = 4 * 0.5, exact
    assert "ValueError: boom" in str(err) and "gain table exhausted" in str(err)
    assert "at t = 2 s" in str(err)
    np.testing.assert_array_equal(err.result.time, [0.0, 0.5, 1.0, 1.5])  # rows before t_4, exact
    assert err.result.status == "error" and err.result.time_reached == 2.0
    assert [c for c, _ in slaves["plant"].calls][-1] == "free"  # failed run: freed, not terminated
    assert "terminate" not in [c for c, _ in slaves["plant"].calls]


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_a_slave_call_error_reads_as_its_own_message(algorithm, make_system, make_integrator, make_negator):
    # our own errors are shown as they are; another exception keeps its type's name (ValueError: boom)
    from softarm.orchestrator.errors import SlaveCallError

    failing = _failing(make_negator(), 1.0, SlaveCallError("fmi2DoStep", 3))
    res = simulate(
        make_system(algorithm), {"plant": make_integrator(), "controller": failing}, raise_on_error=False
    )
    assert res.error.reason == "fmi2DoStep returned status 3 (error)"
    assert "SlaveCallError" not in str(res.error)
    assert str(res.error).startswith(
        "instance 'controller' in doStep at t = 1 s: fmi2DoStep returned status 3"
    )


def test_non_finite_output_is_detected_with_name_and_time(make_system, make_integrator, make_negator):
    plant = make_integrator()
    plant._step_fn = lambda t, h, i: {"x": np.nan if t >= 1.0 else 1.0}
    with pytest.raises(SimulationError) as info:
        simulate(make_system(), {"plant": plant, "controller": make_negator()})
    err = info.value
    assert err.instance == "plant" and err.call == "getReal" and err.time == 1.0  # t_2, exact
    assert "non-finite value x = nan" in str(err)
    assert len(err.result) == 2


def test_error_can_be_returned_instead_of_raised(make_system, make_integrator, make_negator):
    slaves = {"plant": make_integrator(), "controller": _failing(make_negator(), 1.0, RuntimeError("no"))}
    res = simulate(make_system(), slaves, raise_on_error=False)
    assert res.status == "error" and isinstance(res.error, SimulationError) and len(res) == 2


def test_keyboard_interrupt_keeps_rows_and_reports_time_reached(make_system, make_integrator, make_negator):
    slaves = {"plant": make_integrator(), "controller": _failing(make_negator(), 1.5, KeyboardInterrupt())}
    with pytest.raises(SimulationInterruptedError, match=r"t = 1.5 s") as info:
        simulate(make_system(), slaves)
    res = info.value.result
    assert res.status == "interrupted" and res.time_reached == 1.5  # t_3, exact
    np.testing.assert_array_equal(res.time, [0.0, 0.5, 1.0])
    assert [c for c, _ in slaves["plant"].calls][-2:] == ["terminate", "free"]


def _signalling(slave: FunctionSlave, at: float, times: int = 1) -> FunctionSlave:
    """``slave`` whose step sends SIGINT to this process ``times`` times at ``t >= at``, once."""
    import os
    import signal

    sent: list[float] = []

    def step(t: float, h: float, inputs: Mapping[str, float]) -> dict[str, float]:
        if t >= at and not sent:
            sent.append(t)
            for _ in range(times):
                os.kill(os.getpid(), signal.SIGINT)
        return {"y": -inputs["x"]}

    slave._step_fn = step
    return slave


def test_ctrl_c_inside_a_step_stops_at_the_next_communication_point(
    make_system, make_integrator, make_negator
):
    import signal

    slaves = {"plant": make_integrator(), "controller": _signalling(make_negator(), 1.5)}
    res = simulate(make_system(), slaves, raise_on_error=False)
    # the step at t = 1.5 runs to its end (no exception inside the slave); the loop stops before t = 2.0
    assert res.status == "interrupted" and res.time_reached == 2.0 and "t = 2 s" in str(res.error)
    np.testing.assert_array_equal(res.time, [0.0, 0.5, 1.0, 1.5])  # every completed row is kept
    assert [c for c, _ in slaves["plant"].calls][-2:] == ["terminate", "free"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_a_second_ctrl_c_interrupts_at_once(make_system, make_integrator, make_negator):
    slaves = {"plant": make_integrator(), "controller": _signalling(make_negator(), 1.5, times=2)}
    res = simulate(make_system(), slaves, raise_on_error=False)
    assert res.status == "interrupted"
    np.testing.assert_array_equal(res.time, [0.0, 0.5, 1.0])  # the step at 1.5 did not complete


def test_an_ignored_sigint_stays_ignored(make_system, make_integrator, make_negator):
    import signal

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as under nohup
    try:
        slaves = {"plant": make_integrator(), "controller": _signalling(make_negator(), 1.5)}
        res = simulate(make_system(), slaves)
        assert res.status == "ok" and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


def test_setup_failure_is_reported_at_start_time(make_system, make_integrator, make_negator):
    bad = make_negator()

    def setup(*args: object) -> None:
        raise OSError("cannot extract")

    bad.setup = setup  # type: ignore[method-assign]
    with pytest.raises(SimulationError) as info:
        simulate(make_system(start=1.0, stop=2.0), {"plant": make_integrator(), "controller": bad})
    assert info.value.call == "setup" and info.value.time == 1.0 and len(info.value.result) == 0


def test_parameters_reach_the_slave_and_progress_is_reported():
    plant = FunctionSlave(
        "plant", outputs={"x": 0.0}, step=lambda t, h, i: {}, parameters={"m": 1.0}, feedthrough=False
    )
    system = system_from_dict(
        {"experiment": {"stop": 1.0, "step": 0.25}, "components": {"plant": {"parameters": {"m": 2}}}}
    )
    seen: list[tuple[int, int, float]] = []
    simulate(system, {"plant": plant}, progress=lambda k, n, t: seen.append((k, n, t)), progress_every=2)
    assert plant.parameters == {"m": 2.0}
    assert seen == [(0, 4, 0.0), (2, 4, 0.5), (4, 4, 1.0)]  # exact: k * 0.25


def test_every_column_holds_its_own_variable():
    # several outputs and unconnected inputs per instance: each column must map to its own variable
    src = FunctionSlave(
        "src",
        outputs={"a": 1.0, "b": 2.0, "c": 3.0},
        inputs={"spare": 7.0},
        step=lambda t, h, i: {"a": 1.0 + t + h, "b": 2.0 + t + h, "c": 3.0 + t + h},
        feedthrough=False,
        units={"b": "Pa"},
    )
    sink = FunctionSlave(
        "sink",
        outputs={"sum": 0.0},
        inputs={"a": 0.0, "c": 0.0, "k": 0.5},
        step=lambda t, h, i: {"sum": i["a"] + i["c"] + i["k"]},
    )
    system = system_from_dict(
        {
            "experiment": {"stop": 1.0, "step": 0.25},
            "components": {"src": {}, "sink": {}},
            "connections": ["src.a -> sink.a", "src.c -> sink.c"],
        }
    )
    res = simulate(system, {"src": src, "sink": sink})
    t = np.arange(5) * 0.25
    assert res.columns == (
        "time",
        "src.spare",
        "src.a",
        "src.b",
        "src.c",
        "sink.a",
        "sink.c",
        "sink.k",
        "sink.sum",
    )
    # all values are sums of quarters: exact
    np.testing.assert_array_equal(res["src.a"], 1.0 + t)
    np.testing.assert_array_equal(res["src.b"], 2.0 + t)
    np.testing.assert_array_equal(res["src.c"], 3.0 + t)
    np.testing.assert_array_equal(res["sink.c"], 3.0 + t)
    np.testing.assert_array_equal(res["src.spare"], 7.0)
    np.testing.assert_array_equal(res["sink.k"], 0.5)
    np.testing.assert_array_equal(res["sink.sum"], 4.5 + 2 * t)  # sink (feedthrough) recorded after its step
    assert res.unit("src.b") == "Pa"


def test_controller_initial_outputs_come_from_the_plants_initial_state(make_system, make_negator):
    # the plant's output start value is 0, its value after initialisation 3: the plant leaves
    # initialisation first, so the controller's initial output (used by Jacobi on [t0, t1)) is -3
    plant = FunctionSlave(
        "plant",
        outputs={"x": 0.0},
        inputs={"u": 0.0},
        feedthrough=False,
        init=lambda i: {"x": 3.0},
        step=lambda t, h, i: {},
    )
    res = simulate(make_system("jacobi"), {"plant": plant, "controller": make_negator()})
    assert res["controller.y"][0] == -3.0 and res["plant.u"][0] == -3.0  # exact


def test_an_instance_leaves_initialisation_after_the_input_free_outputs_it_reads() -> None:
    # a plant whose state x does not depend on its input but whose sensor s does (s = x + u), and a
    # controller (y = -x - s) that must see the plant's initial x: the controller is listed first and
    # both have direct feedthrough, yet the plant leaves initialisation first
    import dataclasses

    seen: list[float] = []
    plant = FunctionSlave(
        "plant",
        outputs={"x": 0.0, "s": 0.0},
        step=lambda t, h, i: {},
        inputs={"u": 0.0},
        init=lambda i: {"x": 3.0, "s": 3.0 + i["u"]},
    )
    plant.variables["x"] = dataclasses.replace(plant.variables["x"], depends_on=())  # x: no feedthrough

    def controller_init(inputs: Mapping[str, float]) -> dict[str, float]:
        seen.append(inputs["x"])
        return {"y": -inputs["x"] - inputs["s"]}

    controller = FunctionSlave(
        "controller",
        outputs={"y": 0.0},
        step=lambda t, h, i: {"y": -i["x"] - i["s"]},
        inputs={"x": 0.0, "s": 0.0},
        init=controller_init,
    )
    system = system_from_dict(
        {
            "experiment": {"stop": 1.0, "step": 0.5, "order": ["controller", "plant"]},
            "components": {"controller": {}, "plant": {}},
            "connections": ["plant.x -> controller.x", "plant.s -> controller.s", "controller.y -> plant.u"],
        }
    )
    res = simulate(system, {"plant": plant, "controller": controller})
    assert seen == [3.0]  # the plant's initial state, not its start value 0 (the old order's)
    assert res["controller.y"][0] == -6.0  # from x = 3 and s = 3 + u(start 0): exact small integers
