"""The cases of the ``fmi`` level for an FMI 3.0 FMU, each played in a process of its own.

``python -m softarm.orchestrator.study.qualify.fmi3_cases CASE FMU CONFIG_JSON`` plays one case as
:mod:`.fmi_cases` does for FMI 2.0, through the same :func:`.fmi_cases.play` (the same announcements
``call NAME``, the same JSON line last, a FAIL naming an unexpected error), in FMI 3.0's state machine:
Instantiated, Initialization Mode, then Step Mode, or Event Mode first where the FMU has clocks (FMI 3.0
needs ``eventModeUsed = true`` for them).

The host steps on the grid ``k * step``. An input clock of constant interval is activated at each
communication point that is one of its activations (``shift + j * interval``): Event Mode
(``fmi3EnterEventMode`` unless the FMU is in it already), ``fmi3SetClock``, the clocked inputs, the
clocked outputs read, ``fmi3UpdateDiscreteStates`` until no update is needed, ``fmi3EnterStepMode``;
then the other inputs, ``fmi3DoStep`` and the other outputs. An event the FMU signals
(``eventHandlingNeeded``) is handled in an Event Mode after the step. Inputs are held at their start
values (0 without one).

Expected answers follow FMI 3.0: a value reference the FMU does not have, a get of the wrong type and a
fixed parameter set after initialisation are errors (a status worse than fmi3Warning). Calls in a state
where FMI 3.0 does not allow them (a step before initialisation, Step Mode calls of Event Mode, a clocked
variable read in Step Mode, a NaN input) are host errors: the case passes and says what the FMU chose,
unless it crashes, hangs or answers a wrong value with fmi3OK. The cases FMI 2.0 has as well are
:mod:`.fmi_cases`' own, played over this module's host.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from . import fmi_cases
from .fmi_cases import FMI3_NAMES, CaseCalls, Host, _finite, _result, _StatusError, call, status_of

__all__ = ["CASES"]

_REFUSED = 2  # fmi3Discard or worse: the call was refused
_MAX_UPDATES = 100  # fmi3UpdateDiscreteStates calls in one Event Mode
FMI3_CALLS = CaseCalls("fmi3", "FMI 3.0", "Float64", "FMUState", "DeserializeFMUState", FMI3_NAMES)


class _Host(Host):
    """An FMI 3.0 FMU."""

    calls = FMI3_CALLS

    def __init__(self, path: str, config: dict[str, Any]) -> None:
        super().__init__(path, config)
        self.clocks = list(self.interface.clocks.values())
        self.event_mode = bool(self.clocks)
        self._loggers: list[Any] = []

    def clocked(self, variables: list[Any], clocked: bool, event_mode: bool) -> list[Any]:
        """The ``variables`` that are (``clocked``) or are not clocked; none are without Event Mode."""
        return [v for v in variables if (event_mode and bool(v.clocks)) == clocked]

    def instance(self, name: str = "qualify", event_mode: bool | None = None) -> Any:
        from fmpy.fmi3 import FMU3Slave

        def logger(env: Any, status: int, category: Any, message: bytes) -> None:
            self.log.append(f"[{status}] {(message or b'').decode(errors='replace')}")

        self._loggers.append(logger)  # alive as long as the process
        slave = self._slave(FMU3Slave, name)
        used = self.event_mode if event_mode is None else event_mode
        call(
            "fmi3InstantiateCoSimulation",
            slave.instantiate,
            loggingOn=True,
            eventModeUsed=used,
            logMessage=logger,
        )
        slave.qualify_event_mode = used  # the host's own bookkeeping on fmpy's object
        slave.qualify_mode = "instantiated"
        slave.qualify_clocked = {}
        return slave

    def start(self, slave: Any) -> None:
        call("fmi3EnterInitializationMode", slave.enterInitializationMode, startTime=0.0)
        self.hold_inputs(slave, self.inputs)  # every input may be set here, clocked or not
        call("fmi3ExitInitializationMode", slave.exitInitializationMode)
        slave.qualify_mode = "event" if slave.qualify_event_mode else "step"

    def hold_inputs(self, slave: Any, inputs: list[Any]) -> None:
        if inputs:
            values = [float(v.start) if v.start is not None else 0.0 for v in inputs]
            call("fmi3SetFloat64", slave.setFloat64, [v.value_reference for v in inputs], values)

    def ticking(self, t: float) -> list[Any]:
        """The input clocks of constant interval that activate at ``t``."""
        found = []
        for c in self.clocks:
            if c.causality != "input" or c.interval_variability != "constant" or not c.interval:
                continue
            j = round((t - c.shift) / c.interval)
            if j >= 0 and abs(c.shift + j * c.interval - t) <= 1e-9 * max(1.0, abs(t)):
                found.append(c)
        return found

    def event(self, slave: Any, t: float, ticking: list[Any], hold: bool = True) -> None:
        """One Event Mode: the clocks activated, their inputs set (``hold``), their outputs read, the
        discrete states updated, Step Mode."""
        if slave.qualify_mode == "step":
            call("fmi3EnterEventMode", slave.enterEventMode)
        if ticking:
            active = {c.value_reference for c in ticking}
            call("fmi3SetClock", slave.setClock, [c.value_reference for c in ticking], [True] * len(ticking))
            fed = [v for v in self.clocked(self.inputs, True, True) if set(v.clocks) <= active]
            self.hold_inputs(slave, fed if hold else [])
            read = [v for v in self.clocked(self.outputs, True, True) if set(v.clocks) <= active]
            if read:
                values = call("fmi3GetFloat64", slave.getFloat64, [v.value_reference for v in read])
                slave.qualify_clocked.update(zip((v.name for v in read), values, strict=True))
        for _ in range(_MAX_UPDATES):
            update, terminate, *_ = call("fmi3UpdateDiscreteStates", slave.updateDiscreteStates)
            if not update or terminate:
                break
        call("fmi3EnterStepMode", slave.enterStepMode)
        slave.qualify_mode = "step"

    def run(self, slave: Any, steps: int, first: int = 0, hold: bool = True) -> list[float]:
        """Step ``steps`` times from step index ``first``, the inputs set to their start values before
        each (``hold``, else left as they are); every Float64 output after each step, in order (a clocked
        one as read at its clock's latest activation)."""
        trace: list[float] = []
        event_mode = slave.qualify_event_mode
        plain = self.clocked(self.outputs, False, event_mode)
        for k in range(first, first + steps):
            t = k * self.step
            if event_mode:
                ticking = self.ticking(t)
                if ticking or slave.qualify_mode == "event":
                    self.event(slave, t, ticking, hold)
            if hold:
                self.hold_inputs(slave, self.clocked(self.inputs, False, event_mode))
            handled, terminate, _, _ = call("fmi3DoStep", slave.doStep, t, self.step)
            if event_mode and handled and not terminate:
                self.event(slave, t + self.step, [])
            values = (
                call("fmi3GetFloat64", slave.getFloat64, [v.value_reference for v in plain]) if plain else []
            )
            now = dict(zip((v.name for v in plain), values, strict=True))
            trace += [
                now[v.name] if v.name in now else slave.qualify_clocked.get(v.name, math.nan)
                for v in self.outputs
            ]
        return trace

    def reset(self, slave: Any) -> None:
        super().reset(slave)
        slave.qualify_mode, slave.qualify_clocked = "instantiated", {}

    def get_state(self, slave: Any) -> Any:
        """The FMU state, and the clocked outputs as last read (which a restored state reads again)."""
        slave.qualify_kept = dict(slave.qualify_clocked)
        return super().get_state(slave)

    def set_state(self, slave: Any, state: Any) -> None:
        super().set_state(slave, state)
        slave.qualify_clocked = dict(slave.qualify_kept)

    def lifecycle(self) -> str:
        mode = "Event Mode at each clock activation" if self.event_mode else "Step Mode"
        return f"instantiate, initialisation, steps ({mode}), terminate, free"


# ------------------------------------------------------------------------------------------- cases
# (FMI 3.0's own: the others are fmi_cases')
def step_mode(host: _Host, config: dict[str, Any]) -> dict[str, str]:
    """Calls Step Mode does not allow: the FMU's answers (no crash, no wrong value with fmi3OK)."""
    slave = host.instance()
    host.start(slave)
    if slave.qualify_mode == "event":
        host.event(slave, 0.0, [])  # on to Step Mode
    found = []
    again = status_of("fmi3EnterStepMode", slave.enterStepMode)
    found.append(f"fmi3EnterStepMode in Step Mode: {FMI3_NAMES.get(again, again)}")
    update = status_of("fmi3UpdateDiscreteStates", slave.updateDiscreteStates)
    found.append(f"fmi3UpdateDiscreteStates in Step Mode: {FMI3_NAMES.get(update, update)}")
    clocked = host.clocked(host.outputs, True, True)
    if clocked:
        got = status_of("fmi3GetFloat64", slave.getFloat64, [clocked[0].value_reference])
        found.append(
            f"fmi3GetFloat64 of the clocked {clocked[0].name} in Step Mode: {FMI3_NAMES.get(got, got)}"
        )
    if not host.event_mode:
        enter = status_of("fmi3EnterEventMode", slave.enterEventMode)
        found.append(f"fmi3EnterEventMode with eventModeUsed = false: {FMI3_NAMES.get(enter, enter)}")
    host.free(slave)
    refused = (
        "refused" if all(": fmi3OK" not in f and ": fmi3Warning" not in f for f in found) else "tolerated"
    )
    return _result("PASS", refused, f"host errors, the FMU's choice: {'; '.join(found)}")


def wrong_type(host: _Host, config: dict[str, Any]) -> dict[str, str]:
    """A Float64 output read as Int32, Boolean and Float32: in Step Mode, or, if every output is clocked,
    in Event Mode at its clock's first activation (where it may be read)."""
    plain = host.clocked(host.outputs, False, host.event_mode)
    ticking = host.ticking(0.0)
    clocked = [v for v in host.outputs if v.clocks and set(v.clocks) <= {c.value_reference for c in ticking}]
    if not plain and not clocked:
        return _result("N/A", "-", "the FMU has no Float64 output that it must answer for at t = 0")
    var = plain[0] if plain else clocked[0]
    slave = host.instance()
    host.start(slave)
    where = "Step Mode"
    if plain and slave.qualify_mode == "event":
        host.event(slave, 0.0, [])
    elif not plain:  # Event Mode (entered at the end of initialisation), the clock active
        references = [c.value_reference for c in ticking]
        call("fmi3SetClock", slave.setClock, references, [True] * len(references))
        where = "Event Mode, its clock active"
    answers = []
    for kind in ("Int32", "Boolean", "Float32"):
        status = status_of(f"fmi3Get{kind}", getattr(slave, f"get{kind}"), [var.value_reference])
        answers.append((kind, status))
    host.free(slave)
    text = ", ".join(f"fmi3Get{k}: {FMI3_NAMES[s]}" for k, s in answers)
    if any(s < _REFUSED for _, s in answers):
        return _result(
            "FAIL", text, f"the Float64 output {var.name} was read as another type without an error ({where})"
        )
    return _result(
        "PASS", text, f"the Float64 output {var.name} cannot be read as Int32, Boolean or Float32 ({where})"
    )


def nan_input(host: _Host, config: dict[str, Any]) -> dict[str, str]:
    if not host.inputs:
        return _result("N/A", "-", "the FMU has no Float64 input")
    var = host.inputs[0]
    slave = host.instance()  # NaN set in Initialization Mode, where any input may be set, and kept
    call("fmi3EnterInitializationMode", slave.enterInitializationMode, startTime=0.0)
    host.hold_inputs(slave, host.inputs)
    put = status_of("fmi3SetFloat64", slave.setFloat64, [var.value_reference], [math.nan])
    outputs: list[float] = []
    stepped = None
    if put < _REFUSED:
        stepped = status_of("fmi3ExitInitializationMode", slave.exitInitializationMode)
        if stepped < _REFUSED:
            slave.qualify_mode = "event" if slave.qualify_event_mode else "step"
            try:
                outputs = host.run(slave, 1, hold=False)
            except _StatusError as exc:
                stepped = exc.status
    host.free(slave)
    if put >= _REFUSED:
        return _result(
            "PASS", "refused at set", f"NaN on {var.name}: fmi3SetFloat64 returned {FMI3_NAMES[put]}"
        )
    if stepped is not None and stepped >= _REFUSED:
        return _result(
            "PASS", "refused later", f"NaN on {var.name}: a later call returned {FMI3_NAMES[stepped]}"
        )
    if not _finite(outputs):
        return _result(
            "FAIL", "NaN output, fmi3OK", f"NaN on {var.name} accepted and passed on to the outputs"
        )
    return _result(
        "PASS", "accepted", f"NaN on {var.name} accepted; the outputs stay finite (the FMU's choice)"
    )


def event_mode(host: _Host, config: dict[str, Any]) -> dict[str, str]:
    """A clocked FMU stepped with Event Mode and, if it accepts it, without: the same outputs."""
    if not host.clocks:
        return _result("N/A", "-", "the FMU declares no clocks (it runs without Event Mode)")
    steps = int(config["steps"])
    with_events = host.whole_run(steps)
    if not _finite(with_events):
        return _result("FAIL", "non-finite output", "an output was NaN or infinite in Event Mode")
    try:
        plain_slave = host.instance("plain", event_mode=False)
    except _StatusError as exc:
        return _result(
            "PASS",
            "Event Mode only",
            f"clocks activated in Event Mode for {steps} steps; without Event Mode the FMU refused to "
            f"instantiate ({FMI3_NAMES.get(exc.status, exc.status)}), which FMI 3.0 allows a clocked FMU",
        )
    host.start(plain_slave)
    plain = host.run(plain_slave, steps)
    call("fmi3Terminate", plain_slave.terminate)
    host.free(plain_slave)
    if not host.same(plain, with_events):
        return _result(
            "FAIL",
            "outputs differ",
            f"{steps} steps with Event Mode at each clock activation differ from the same steps without it",
        )
    return _result(
        "PASS",
        "identical",
        f"{steps} steps with Event Mode at each clock activation equal the steps without it bit for bit",
    )


CASES = {
    "smoke": fmi_cases.smoke,
    "instantiate-free": fmi_cases.instantiate_free,
    "lifecycle": fmi_cases.lifecycle,
    "reset": fmi_cases.reset,
    "out-of-order": fmi_cases.out_of_order,
    "step-mode": step_mode,
    "unknown-vr": fmi_cases.unknown_vr,
    "wrong-type": wrong_type,
    "fixed-after-init": fmi_cases.fixed_after_init,
    "nan-input": nan_input,
    "fmu-state": fmi_cases.fmu_state,
    "event-mode": event_mode,
    "trace": fmi_cases.trace,
}


def main(argv: list[str]) -> int:
    return fmi_cases.play(_Host, CASES, argv)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
