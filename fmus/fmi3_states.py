"""The FMI 3.0 state machine of the native FMUs (``SoftArmPlantNative3.fmu`` ...): the one table of the
states in which each FMI 3.0 call is allowed, for co-simulation and for Model Exchange.

An instance of an FMI 3.0 FMU moves through the states of FMI 3.0 sections 2.3, 3.2 and 4.2. The native
FMUs have no structural parameters (so no configuration modes), no intermediate update and no scheduled
execution, which leaves six states: :data:`INSTANTIATED`, :data:`INITIALIZATION_MODE`,
:data:`EVENT_MODE` (Model Exchange, and co-simulation instantiated with ``eventModeUsed``),
:data:`STEP_MODE` (co-simulation), :data:`CONTINUOUS_TIME_MODE` (Model Exchange) and :data:`TERMINATED`.
FMI 3.0 has no error state: a call that returns ``fmi3Error`` leaves the instance in state 'terminated'
(section 2.3.1), from where a host may read the values, restore an earlier FMU state or reset.

The two interfaces share the event mode, so that each call has one mask per interface:
:func:`fmi3_call_states_header` writes ``fmi3_call_states.h`` with ``MASK_CS_<call>`` and
``MASK_ME_<call>`` (one bit per state, ``ST_...`` in the order of :data:`STATES`) for
``fmus/c/models/fmi3_functions.c``. A set is further limited per variable (a fixed parameter before
``fmi3ExitInitializationMode``, an input and a tunable parameter in event and step mode, in continuous
time mode only a continuous input), a clock's calls per clock, and a clocked variable can be read only
while its clock is active (the layer checks these and names the variable).
"""

from __future__ import annotations

from .model_exchange_states import CONTINUOUS_TIME_MODE, EVENT_MODE
from .slave_base import INITIALIZATION_MODE, INSTANTIATED, TERMINATED

STEP_MODE = "step mode"
#: every state of an FMI 3.0 instance of a native FMU (the C constants ST_... in this order)
STATES = (INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, STEP_MODE, CONTINUOUS_TIME_MODE, TERMINATED)

_ANY = frozenset(STATES)
#: the value types the native FMUs have (FMI 3.0 names), and the scalar types they refuse
TYPES = ("Float64", "Int32", "Boolean", "String")
OTHER_TYPES = ("Float32", "Int8", "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "Binary")


def _table(running: frozenset[str], interface_calls: dict[str, frozenset[str]]) -> dict[str, frozenset[str]]:
    """The calls both interfaces have, with ``running`` the states after initialization (not terminated),
    followed by the interface's own calls."""
    initialized = running | {TERMINATED}
    return {
        "fmi3EnterInitializationMode": frozenset((INSTANTIATED,)),
        "fmi3ExitInitializationMode": frozenset((INITIALIZATION_MODE,)),
        "fmi3Terminate": running,
        "fmi3Reset": _ANY,
        "fmi3SetDebugLogging": _ANY,
        # FMI 3.0 section 2.3.2: start values can be read in instantiated already
        **{f"fmi3Get{t}": initialized | {INSTANTIATED, INITIALIZATION_MODE} for t in TYPES},
        **{f"fmi3Set{t}": running | {INSTANTIATED, INITIALIZATION_MODE} for t in TYPES},
        "fmi3GetFMUState": _ANY,
        "fmi3SetFMUState": _ANY,
        "fmi3FreeFMUState": _ANY,
        "fmi3SerializedFMUStateSize": _ANY,
        "fmi3SerializeFMUState": _ANY,
        "fmi3DeserializeFMUState": _ANY,
        "fmi3GetDirectionalDerivative": initialized | {INITIALIZATION_MODE},
        "fmi3UpdateDiscreteStates": frozenset((EVENT_MODE,)),
        # clocks (the controller's input clock; FMI 3.0 section 2.2.9, table of clock types): a periodic
        # input clock's interval and shift are read in initialization mode, the interval in event mode too;
        # the importer activates it in event mode
        "fmi3GetClock": frozenset((EVENT_MODE,)),
        "fmi3SetClock": frozenset((EVENT_MODE,)),
        "fmi3GetIntervalDecimal": frozenset((INITIALIZATION_MODE, EVENT_MODE)),
        "fmi3GetShiftDecimal": frozenset((INITIALIZATION_MODE,)),
        **interface_calls,
    }


#: co-simulation (FMI 3.0 section 4.2): the event mode only when instantiated with eventModeUsed
CS_CALL_STATES: dict[str, frozenset[str]] = _table(
    frozenset((EVENT_MODE, STEP_MODE)),
    {
        "fmi3EnterEventMode": frozenset((STEP_MODE,)),
        "fmi3EnterStepMode": frozenset((EVENT_MODE,)),
        "fmi3DoStep": frozenset((STEP_MODE,)),
    },
)

#: Model Exchange (FMI 3.0 section 3.2); fmi3EnterStepMode and fmi3DoStep are co-simulation's only
ME_CALL_STATES: dict[str, frozenset[str]] = _table(
    frozenset((EVENT_MODE, CONTINUOUS_TIME_MODE)),
    {
        "fmi3EnterEventMode": frozenset((CONTINUOUS_TIME_MODE,)),
        "fmi3EnterContinuousTimeMode": frozenset((EVENT_MODE,)),
        "fmi3CompletedIntegratorStep": frozenset((CONTINUOUS_TIME_MODE,)),
        "fmi3SetTime": frozenset((EVENT_MODE, CONTINUOUS_TIME_MODE)),
        "fmi3SetContinuousStates": frozenset((CONTINUOUS_TIME_MODE,)),
        "fmi3GetContinuousStateDerivatives": frozenset(
            (INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE, TERMINATED)
        ),
        "fmi3GetEventIndicators": frozenset(
            (INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE, TERMINATED)
        ),
        "fmi3GetContinuousStates": frozenset(
            (INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE, TERMINATED)
        ),
        "fmi3GetNominalsOfContinuousStates": frozenset(
            (INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE, TERMINATED)
        ),
        "fmi3GetNumberOfContinuousStates": _ANY,
        "fmi3GetNumberOfEventIndicators": _ANY,
    },
)

#: the states in which a variable of this causality and variability can be set, per interface (FMI 3.0
#: sections 2.3.2 to 2.3.5, 3.2.1, 4.2.1): (causality, variability) -> (co-simulation, Model Exchange)
SETTABLE: dict[tuple[str, str], tuple[frozenset[str], frozenset[str]]] = {
    ("parameter", "fixed"): (frozenset((INSTANTIATED, INITIALIZATION_MODE)),) * 2,
    ("parameter", "tunable"): (
        frozenset((INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, STEP_MODE)),
        frozenset((INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE)),
    ),
    ("input", "continuous"): (
        frozenset((INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, STEP_MODE)),
        frozenset((INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, CONTINUOUS_TIME_MODE)),
    ),
    ("input", "discrete"): (
        frozenset((INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE, STEP_MODE)),
        frozenset((INSTANTIATED, INITIALIZATION_MODE, EVENT_MODE)),
    ),
}


def state_constant(state: str) -> str:
    """The C name of a state of :data:`STATES` (``ST_STEP_MODE``)."""
    return "ST_" + state.upper().replace(" ", "_")


def _mask(states: frozenset[str]) -> str:
    bits = " | ".join(f"(1u << {state_constant(s)})" for s in STATES if s in states)
    return f"({bits})" if bits else "0u"


def _state_list(states: frozenset[str]) -> str:
    return ", ".join(f"'{s}'" for s in STATES if s in states)


def fmi3_call_states_header() -> str:
    """``fmi3_call_states.h``: the states (``ST_...``, their names), per call and interface the mask of the
    states that allow it (:data:`CS_CALL_STATES`, :data:`ME_CALL_STATES`), and per settable (causality,
    variability) the masks and the text of :data:`SETTABLE` for the setters' messages."""
    calls = list(CS_CALL_STATES) + [c for c in ME_CALL_STATES if c not in CS_CALL_STATES]
    lines = [
        "/* fmi3_call_states.h: generated by `softarm build --native` from fmus/fmi3_states.py, the one",
        " * table of the states in which each FMI 3.0 call is allowed: do not edit */",
        "#ifndef FMI3_CALL_STATES_H",
        "#define FMI3_CALL_STATES_H",
        "",
        "enum { " + ", ".join(f"{state_constant(s)} = {k}" for k, s in enumerate(STATES)) + " };",
        f"#define FMI3_N_STATES {len(STATES)}",
        "#define FMI3_STATE_NAME_LIST " + ", ".join(f'"{s}"' for s in STATES),
        "",
        "/* the states in which each call is allowed, per interface (0u: not a call of the interface) */",
    ]
    for call in calls:
        lines.append(f"#define MASK_CS_{call} {_mask(CS_CALL_STATES.get(call, frozenset()))}")
        lines.append(f"#define MASK_ME_{call} {_mask(ME_CALL_STATES.get(call, frozenset()))}")
    lines += ["", "/* where a variable can be set: (causality, variability) of model.h, per interface */"]
    for (causality, variability), (cs, me) in SETTABLE.items():
        key = f"{causality.upper()}_{variability.upper()}"
        lines.append(f"#define SETTABLE_CS_{key} {_mask(cs)}")
        lines.append(f"#define SETTABLE_ME_{key} {_mask(me)}")
        lines.append(f'#define SETTABLE_CS_{key}_TEXT "{_state_list(cs)}"')
        lines.append(f'#define SETTABLE_ME_{key}_TEXT "{_state_list(me)}"')
    lines += ["", "#endif", ""]
    return "\n".join(lines)
