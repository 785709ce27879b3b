"""The one call-state table in C: ``fmi2_call_states.h`` is generated from ``slave_base.CALL_STATES``
(co-simulation) merged with ``model_exchange_states.ME_CALL_STATES``, and both C FMI layers
(``fmus/c/python_host/``, ``fmus/c/models/``) check their calls against its masks."""

from __future__ import annotations

import re

from softarm.fmus.c_sources import (
    COMMON_SOURCE,
    MODELS_DIR,
    PYTHON_HOST_SOURCE,
    call_states_header,
    models_sources,
    python_host_sources,
    state_constant,
)
from softarm.fmus.model_exchange_states import ALL_STATES, ME_CALL_STATES, ME_ONLY_STATES, fmi2_call_states
from softarm.fmus.slave_base import CALL_STATES, STATES

SETTERS = {f"fmi2Set{t}" for t in ("Real", "Integer", "Boolean", "String")}


def checks(source: str, call: str) -> bool:
    """Whether a C layer checks ``call`` against its mask (one call, or a table of masks per type)."""
    return f"CHECK_STATE({call})" in source or f"MASK_{call}," in source or f"MASK_{call}}}" in source


def masks(header: str) -> dict[str, frozenset[str]]:
    """``call -> states`` read back from the generated header's ``#define MASK_...`` lines."""
    constants = dict(re.findall(r"\b(ST_\w+) = (\d+)", header))
    names = {int(constants[state_constant(s)]): s for s in ALL_STATES}
    out = {}
    for call, bits in re.findall(r"#define MASK_(\w+) \((.*)\)$", header, flags=re.MULTILINE):
        out[call] = frozenset(names[int(constants[c])] for c in re.findall(r"1u << (ST_\w+)", bits))
    return out


def test_the_header_holds_exactly_the_table() -> None:
    header = call_states_header()
    assert masks(header) == fmi2_call_states()
    # the state names the C messages use, in the order of the ST_ constants: co-simulation's first
    listed = re.search(r"#define FMI2_STATE_NAME_LIST (.*)$", header, flags=re.MULTILINE).group(1)
    assert tuple(re.findall(r'"([^"]*)"', listed)) == ALL_STATES == (*STATES, *ME_ONLY_STATES)
    assert all(f"{state_constant(s)} = {k}" in header for k, s in enumerate(ALL_STATES))


def test_each_interface_keeps_its_own_table_in_the_union() -> None:
    """Restricted to one interface's states, the merged mask is that interface's table (the states are
    disjoint but for instantiated, initialization mode, terminated and error, where both tables agree)."""
    merged = fmi2_call_states()
    for call, states in CALL_STATES.items():
        assert merged[call] & set(STATES) == states, call
    for call, states in ME_CALL_STATES.items():
        assert states <= merged[call], call
        assert merged[call] & set(ME_ONLY_STATES) == states & set(ME_ONLY_STATES), call


def test_the_native_layer_checks_every_call_of_the_table() -> None:
    source = (MODELS_DIR / "fmi2_functions.c").read_text(encoding="utf-8")
    assert [call for call in fmi2_call_states() if not checks(source, call)] == []
    assert "is not allowed in state" not in source  # the refusal is the common one


def test_the_python_host_checks_every_call_but_the_setters() -> None:
    """A setter's variables are checked first (the message says when each can be set): the slave does it."""
    source = PYTHON_HOST_SOURCE.read_text(encoding="utf-8")
    unchecked = [call for call in CALL_STATES if not checks(source, call)]
    assert unchecked == [call for call in CALL_STATES if call in SETTERS]
    assert "is not allowed in state" not in source


def test_both_layers_compile_in_the_common_file() -> None:
    assert COMMON_SOURCE in python_host_sources() and COMMON_SOURCE in models_sources()
    assert PYTHON_HOST_SOURCE in python_host_sources() and PYTHON_HOST_SOURCE not in models_sources()
    assert all(p.is_file() for p in (*python_host_sources(), *models_sources()))
