"""The FMI 2.0 Model Exchange state machine, for the native FMUs that offer Model Exchange (the plant).

The Python FMUs are co-simulation only: their state machine is :data:`fmus.slave_base.CALL_STATES`. A
Model Exchange instance of a native FMU moves through the states of FMI 2.0 section 3.2.3 instead; the
ones it shares with co-simulation (instantiated, initialization mode, terminated, error) keep their
names, and two are its own: :data:`EVENT_MODE` and :data:`CONTINUOUS_TIME_MODE`. An instance is in the
states of one interface only, so that one mask per call (the union of both tables,
:func:`fmi2_call_states`) checks both: ``softarm build --native`` writes it into ``fmi2_call_states.h``.
"""

from __future__ import annotations

from .slave_base import CALL_STATES, ERROR, INITIALIZATION_MODE, INSTANTIATED, STATES, TERMINATED

EVENT_MODE = "event mode"
CONTINUOUS_TIME_MODE = "continuous time mode"
#: the Model Exchange states that co-simulation does not have
ME_ONLY_STATES = (EVENT_MODE, CONTINUOUS_TIME_MODE)
#: every state of a native FMU's instance, co-simulation's first (the C constants ST_... in this order)
ALL_STATES = (*STATES, *ME_ONLY_STATES)

_RUNNING = frozenset((EVENT_MODE, CONTINUOUS_TIME_MODE))
_AFTER_INITIALIZATION = _RUNNING | {TERMINATED, ERROR}
_ANY_STATE = frozenset((INSTANTIATED, INITIALIZATION_MODE, *_AFTER_INITIALIZATION))
_GETTING = _AFTER_INITIALIZATION | {INITIALIZATION_MODE}
_SETTING = _RUNNING | {INSTANTIATED, INITIALIZATION_MODE}
_TYPES = ("Real", "Integer", "Boolean", "String")

#: the states in which each call is allowed in Model Exchange (FMI 2.0 section 3.2.3, as the Reference
#: FMUs' masks); a set is further limited per variable (a fixed parameter before fmi2ExitInitializationMode,
#: a tunable one also in event mode, an input in every state but terminated and error)
ME_CALL_STATES: dict[str, frozenset[str]] = {
    "fmi2SetupExperiment": frozenset((INSTANTIATED,)),
    "fmi2EnterInitializationMode": frozenset((INSTANTIATED,)),
    "fmi2ExitInitializationMode": frozenset((INITIALIZATION_MODE,)),
    "fmi2Terminate": _RUNNING,
    **{
        f"fmi2Get{t}": _AFTER_INITIALIZATION | {INITIALIZATION_MODE}
        for t in ("Real", "Integer", "Boolean", "String")
    },
    **{
        f"fmi2Set{t}": _RUNNING | {INSTANTIATED, INITIALIZATION_MODE}
        for t in ("Real", "Integer", "Boolean", "String")
    },
    "fmi2GetFMUstate": _ANY_STATE,
    "fmi2SetFMUstate": _ANY_STATE,
    "fmi2GetDirectionalDerivative": _GETTING,
    "fmi2EnterEventMode": _RUNNING,
    "fmi2NewDiscreteStates": frozenset((EVENT_MODE,)),
    "fmi2EnterContinuousTimeMode": frozenset((EVENT_MODE,)),
    "fmi2CompletedIntegratorStep": frozenset((CONTINUOUS_TIME_MODE,)),
    "fmi2SetTime": _RUNNING,
    "fmi2SetContinuousStates": frozenset((CONTINUOUS_TIME_MODE,)),
    "fmi2GetEventIndicators": _GETTING,
    "fmi2GetContinuousStates": _GETTING,
    "fmi2GetDerivatives": _AFTER_INITIALIZATION,
    "fmi2GetNominalsOfContinuousStates": _AFTER_INITIALIZATION | {INSTANTIATED},
}

#: fmi2GetDirectionalDerivative in co-simulation (FMI 2.0 section 4.2.4); the Python FMUs do not offer it
CS_DIRECTIONAL_DERIVATIVE_STATES = frozenset(s for s in STATES if s != INSTANTIATED)


def fmi2_call_states() -> dict[str, frozenset[str]]:
    """Per FMI call, the states of either interface in which a native FMU allows it (the union of
    :data:`~fmus.slave_base.CALL_STATES` and :data:`ME_CALL_STATES`), calls of co-simulation first."""
    cs = {**CALL_STATES, "fmi2GetDirectionalDerivative": CS_DIRECTIONAL_DERIVATIVE_STATES}
    merged = {call: states | ME_CALL_STATES.get(call, frozenset()) for call, states in cs.items()}
    merged.update({call: states for call, states in ME_CALL_STATES.items() if call not in cs})
    return merged
