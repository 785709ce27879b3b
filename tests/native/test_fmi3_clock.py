"""The FMI 3.0 controller's clock: a host in event mode activates ``sample_clock`` at each tick t_k =
t_start + k*T and reads the tick's outputs; a host without event mode steps it as plain co-simulation. Both
give the FMI 2.0 controller's numbers: the outputs of tick k are the ones the FMI 2.0 controller publishes
after its step from t_k (the same sample on the same inputs; a host in event mode reads them one sample
earlier, at t_k instead of t_k + T, which is what event mode is for)."""

from __future__ import annotations

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import (
    fmi3Float64,
    fmi3IntervalChanged,
    fmi3IntervalQualifier,
    fmi3IntervalUnchanged,
    fmi3ValueReference,
)
from softarm.fmus.model_exchange_states import EVENT_MODE
from softarm.fmus.slave_base import INITIALIZATION_MODE

ERR = 3
T = 1e-3
INPUTS = {
    "q1": (0.85, 0.02),
    "q2": (1.3, 0.02),
    "q1dot": (0.0, 0.1),
    "q2dot": (0.0, 0.1),
    "S1": (5.0, 0.5),
    "S2": (3.0, 0.5),
}


def _outputs(d) -> tuple[list[int], list[int]]:
    real = [v.valueReference for v in d.md.modelVariables if v.causality == "output" and v.type == "Float64"]
    ints = [v.valueReference for v in d.md.modelVariables if v.causality == "output" and v.type == "Int32"]
    return real, ints


def _inputs(rng, n: int) -> list[dict[str, float]]:
    return [{k: c + w * rng.uniform(-1, 1) for k, (c, w) in INPUTS.items()} for _ in range(n)]


def _fmi2_controller(path, unzipped):
    md = fmpy.read_model_description(str(path))
    f = FMU2Slave(
        guid=md.guid,
        unzipDirectory=fmpy.extract(str(path), unzipdir=str(unzipped)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="c2",
    )
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return f


def test_the_clock_is_declared_periodic_with_the_sample_period(native3_fmus) -> None:
    import zipfile
    from xml.etree import ElementTree as ET

    md = fmpy.read_model_description(str(native3_fmus["SoftArmController"]))
    clock = next(v for v in md.modelVariables if v.type == "Clock")
    T_start = next(v for v in md.modelVariables if v.name == "T").start
    with zipfile.ZipFile(native3_fmus["SoftArmController"]) as archive:
        xml = ET.fromstring(archive.read("modelDescription.xml"))
    attributes = xml.find("ModelVariables/Clock").attrib  # fmpy does not read intervalDecimal
    assert (attributes["intervalDecimal"], attributes["shiftDecimal"]) == ("0.001", "0")
    assert (clock.name, clock.causality, clock.variability, clock.intervalVariability) == (
        "sample_clock",
        "input",
        "discrete",
        "constant",
    )
    assert float(attributes["intervalDecimal"]) == float(T_start) == T
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert outputs and all(v.clocks == [clock] for v in outputs)
    assert md.coSimulation.hasEventMode
    # the other FMUs have no clock and no event mode
    for name in ("SoftArmPlant", "TorquePulse"):
        other = fmpy.read_model_description(str(native3_fmus[name]))
        assert (
            not any(v.type == "Clock" for v in other.modelVariables) and not other.coSimulation.hasEventMode
        )


def test_ticks_in_event_mode_plain_steps_and_the_fmi2_controller_give_the_same_numbers(
    open_fmi3, native_fmus, tmp_path
) -> None:
    """300 ticks on random inputs: the outputs of each tick (read while the clock is active) equal those
    after the plain FMI 3.0 step and after the FMI 2.0 step from the same time (identity)."""
    ticked = open_fmi3("SoftArmController", event_mode=True)
    plain = open_fmi3("SoftArmController")
    fmi2 = _fmi2_controller(native_fmus["SoftArmController"], tmp_path)
    real, ints = _outputs(ticked)
    vr = ticked.vr
    try:
        for d in (ticked, plain):
            d.fmu.enterInitializationMode(startTime=0.0)
        # initialization computes the outputs too (clocked ones can be read in initialization mode)
        assert ticked.fmu.getFloat64(real) == plain.fmu.getFloat64(real)
        for d in (ticked, plain):
            d.fmu.exitInitializationMode()
        for k, u in enumerate(_inputs(np.random.default_rng(3), 300)):
            names, values = [vr[n] for n in u], list(u.values())
            t = k * T  # t0 + k*T
            # event mode: at the tick, inputs in, clock on, the tick's outputs out, then on to the next tick
            if k > 0:
                ticked.fmu.enterEventMode()
            ticked.fmu.setFloat64(names, values)
            ticked.fmu.setClock([vr["sample_clock"]], [True])
            assert ticked.fmu.getClock([vr["sample_clock"]]) == [True]
            y_tick = ticked.fmu.getFloat64(real) + ticked.fmu.getInt32(ints)
            ticked.fmu.updateDiscreteStates()
            assert ticked.fmu.getClock([vr["sample_clock"]]) == [False]
            ticked.fmu.enterStepMode()
            ticked.fmu.doStep(t, T)
            # plain co-simulation and FMI 2.0: the step from t_k publishes the same sample
            plain.fmu.setFloat64(names, values)
            plain.fmu.doStep(t, T)
            fmi2.setReal(names, values)
            fmi2.doStep(t, T)
            y_plain = plain.fmu.getFloat64(real) + plain.fmu.getInt32(ints)
            y_fmi2 = fmi2.getReal(real) + fmi2.getInteger(ints)
            assert y_tick == y_plain == y_fmi2, k
        assert ticked.log == plain.log  # the same warnings (nu clamped ...), at the same sample times
    finally:
        fmi2.fmi2FreeInstance(fmi2.component)


def test_two_ticks_are_a_plain_step_of_two_samples(open_fmi3) -> None:
    """A plain step of 2T runs two samples on the inputs held: its outputs are those of the second of two
    ticks with the same inputs (identity), here from a start time other than 0."""
    ticked = open_fmi3("SoftArmController", event_mode=True)
    plain = open_fmi3("SoftArmController")
    real, _ = _outputs(ticked)
    vr = ticked.vr
    t0 = 0.25
    for d in (ticked, plain):
        d.fmu.enterInitializationMode(startTime=t0)
        d.fmu.exitInitializationMode()
    for j, u in enumerate(_inputs(np.random.default_rng(4), 50)):
        names, values = [vr[n] for n in u], list(u.values())
        plain.fmu.setFloat64(names, values)
        plain.fmu.doStep(t0 + 2 * j * T, 2 * T)
        for k in (2 * j, 2 * j + 1):
            if k > 0:
                ticked.fmu.enterEventMode()
            ticked.fmu.setFloat64(names, values)
            ticked.fmu.setClock([vr["sample_clock"]], [True])
            y_tick = ticked.fmu.getFloat64(real)
            ticked.fmu.updateDiscreteStates()
            ticked.fmu.enterStepMode()
            ticked.fmu.doStep(t0 + k * T, T)
        assert y_tick == plain.fmu.getFloat64(real), j


def test_interval_shift_and_the_clock_state(open_fmi3) -> None:
    d = open_fmi3("SoftArmController", event_mode=True)
    f, clock = d.fmu, (fmi3ValueReference * 1)(d.vr["sample_clock"])
    d.to(INITIALIZATION_MODE)
    interval, qualifier, shift = (fmi3Float64 * 1)(), (fmi3IntervalQualifier * 1)(), (fmi3Float64 * 1)()
    f.getIntervalDecimal(clock, interval, qualifier)
    assert (interval[0], qualifier[0]) == (T, fmi3IntervalChanged)
    f.getIntervalDecimal(clock, interval, qualifier)
    assert (interval[0], qualifier[0]) == (T, fmi3IntervalUnchanged)
    f.getShiftDecimal(clock, shift)
    assert shift[0] == 0.0
    # in initialization mode the clocked outputs can be read (FMI 3.0 section 2.2.9.3)
    assert d.status(lambda: f.getFloat64([d.vr["P1a"]])) == 0
    f.exitInitializationMode()
    assert f.getClock(list(clock)) == [False]


@pytest.mark.parametrize(
    ("misuse", "expected"),
    [
        (
            lambda d: (d.fmu.enterStepMode(), d.fmu.doStep(0.0, 1e-3)),
            "fmi3DoStep at t = 0.0 s: the step to t = 0.001 s passes the tick of the clock sample_clock at "
            "t = 0.0 s",
        ),
        (
            lambda d: (d.tick(), d.fmu.enterStepMode(), d.fmu.doStep(0.0, 2e-3)),
            "fmi3DoStep at t = 0.0 s: the step to t = 0.002 s passes the tick of the clock sample_clock at "
            "t = 0.001 s",
        ),
        (
            lambda d: (d.tick(), d.fmu.setClock([d.vr["sample_clock"]], [True])),
            "fmi3SetClock at t = 0.0 s: the clock sample_clock ticks next at t = 0.001 s (every 0.001 s from "
            "startTime)",
        ),
        (
            lambda d: (
                d.tick(),
                d.fmu.enterStepMode(),
                d.fmu.doStep(0.0, 5e-4),
                d.fmu.enterEventMode(),
                d.fmu.setClock([d.vr["sample_clock"]], [True]),
            ),
            "fmi3SetClock at t = 0.0005 s: the clock sample_clock ticks next at t = 0.001 s",
        ),
        (
            lambda d: (d.fmu.setClock([d.vr["sample_clock"]], [True]), d.fmu.enterStepMode()),
            "fmi3EnterStepMode: the clock sample_clock is active: fmi3UpdateDiscreteStates ends its tick "
            "first",
        ),
        (
            lambda d: (d.tick(), d.fmu.getFloat64([d.vr["P1a"]])),
            "fmi3GetFloat64: P1a (value reference {P1a}) is clocked by sample_clock (value reference "
            "{sample_clock}), which is not active",
        ),
        (
            lambda d: (d.tick(), d.fmu.enterStepMode(), d.fmu.getInt32([d.vr["n_saturated"]])),
            "fmi3GetInt32: n_saturated (value reference",
        ),
    ],
)
def test_a_host_in_event_mode_that_misses_a_tick_is_told_which(misuse, expected: str, open_fmi3) -> None:
    d = open_fmi3("SoftArmController", event_mode=True)
    d.to(EVENT_MODE)
    assert d.status(lambda: misuse(d)) == ERR
    text = expected.format(**d.vr)
    assert any(m.startswith(text) for m in d.messages()), (text, d.messages())


def test_with_event_mode_the_sample_period_must_be_the_clocks(open_fmi3) -> None:
    """T = 2 ms contradicts the constant 1 ms clock when the host ticks it; without event mode a step of
    n*T runs n samples of any T, as in FMI 2.0."""
    ticked = open_fmi3("SoftArmController", event_mode=True)
    ticked.fmu.setFloat64([ticked.vr["T"]], [2e-3])
    ticked.fmu.enterInitializationMode(startTime=0.0)
    assert ticked.status(ticked.fmu.exitInitializationMode) == ERR
    assert ticked.messages()[-1].startswith(
        "exitInitializationMode failed: T = 0.002 s differs from the interval 0.001 s of the clock "
        "sample_clock (intervalVariability = constant)"
    )
    plain = open_fmi3("SoftArmController")
    plain.fmu.setFloat64([plain.vr["T"]], [2e-3])
    plain.fmu.enterInitializationMode(startTime=0.0)
    plain.fmu.exitInitializationMode()
    plain.fmu.doStep(0.0, 4e-3)
    assert plain.log == []


def test_a_state_taken_at_a_tick_replays_it(open_fmi3) -> None:
    """getFMUState in event mode, serialized and restored: the clock is inactive after the restore (its
    activation belongs to the event mode it was set in); activating it again replays the same tick."""
    d = open_fmi3("SoftArmController", event_mode=True)
    f, vr = d.fmu, d.vr
    real, _ = _outputs(d)
    d.to(EVENT_MODE)
    inputs = _inputs(np.random.default_rng(5), 40)
    for k, u in enumerate(inputs[:20]):
        if k > 0:
            f.enterEventMode()
        f.setFloat64([vr[n] for n in u], list(u.values()))
        d.tick()
        f.enterStepMode()
        f.doStep(k * T, T)
    f.enterEventMode()
    data = f.serializeFMUState(f.getFMUState())

    def run() -> list[list[float]]:
        rows = []
        for k, u in enumerate(inputs[20:], start=20):
            if k > 20:
                f.enterEventMode()
            f.setFloat64([vr[n] for n in u], list(u.values()))
            f.setClock([vr["sample_clock"]], [True])
            rows.append(f.getFloat64(real))
            f.updateDiscreteStates()
            f.enterStepMode()
            f.doStep(k * T, T)
        return rows

    first = run()
    f.setFMUState(f.deserializeFMUState(data))
    assert f.getClock([vr["sample_clock"]]) == [False]
    assert run() == first


def test_fmpy_without_event_mode_simulates_it_and_with_event_mode_cannot_read_it(native3_fmus) -> None:
    """fmpy's simulate_fmu does not activate clocks: with eventModeUsed = false (its default) the
    controller runs as plain co-simulation; with use_event_mode it records the outputs in step mode, where
    an inactive clock's variables cannot be read, and the FMU says so."""
    path = str(native3_fmus["SoftArmController"])
    result = fmpy.simulate_fmu(path, stop_time=0.05, output_interval=T)
    assert result["time"][-1] == pytest.approx(0.05, abs=1e-12)  # fmpy's grid, rounding only
    messages: list[str] = []
    with pytest.raises(Exception, match="fmi3GetFloat64 failed"):
        fmpy.simulate_fmu(
            path,
            stop_time=0.05,
            use_event_mode=True,
            debug_logging=True,
            logger=lambda env, status, category, message: messages.append(message.decode()),
        )
    assert any("is clocked by sample_clock" in m for m in messages), messages
